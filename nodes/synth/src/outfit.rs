//! Garment descriptions (which body parts each layer covers, thickness, wrinkles, skirts, hair)
//! and their seeded sampling per garment family.

use crate::rng::SplitMix64;

/// Per-vertex label names of the clothed mesh, in label order.
pub const LABEL_NAMES: [&str; 9] = ["skin", "shirt", "trousers", "shoes", "jacket", "skirt", "dress", "coat", "hair"];
pub const LABEL_SKIN: u16 = 0;
pub const LABEL_SHIRT: u16 = 1;
pub const LABEL_TROUSERS: u16 = 2;
pub const LABEL_SHOES: u16 = 3;
pub const LABEL_JACKET: u16 = 4;
pub const LABEL_SKIRT: u16 = 5;
pub const LABEL_DRESS: u16 = 6;
pub const LABEL_COAT: u16 = 7;
pub const LABEL_HAIR: u16 = 8;

/// Which garment set a subject wears.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutfitKind {
    /// Tight shirt and long trousers.
    Tight,
    /// Tight shirt and shorts.
    Shorts,
    /// Tight top and a flared skirt.
    Skirt,
    /// A loose dress (top and flared skirt in one).
    Dress,
    /// Shirt, trousers and a jacket with collar.
    Jacket,
    /// Trousers and a knee-length coat with collar.
    Coat,
}

impl OutfitKind {
    pub const NAMES: [&'static str; 6] = ["tight", "shorts", "skirt", "dress", "jacket", "coat"];

    pub fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "tight" => OutfitKind::Tight,
            "shorts" => OutfitKind::Shorts,
            "skirt" => OutfitKind::Skirt,
            "dress" => OutfitKind::Dress,
            "jacket" => OutfitKind::Jacket,
            "coat" => OutfitKind::Coat,
            _ => return None,
        })
    }

    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }

    /// True for outfits with a flared lower part (skirt, dress, coat).
    pub fn is_loose(self) -> bool {
        matches!(self, OutfitKind::Skirt | OutfitKind::Dress | OutfitKind::Coat)
    }
}

/// An offset layer over the body: covers torso heights ≥ `torso_from` and ≤ `torso_to`
/// (0 = hip joints, 1 = shoulder joints), arms to `arm_to` and legs to `leg_to` (0 = the
/// limb's root joint, 1 = wrist/ankle; negative = not at all), the neck to `neck_to`.
#[derive(Debug, Clone, Copy)]
pub struct Layer {
    pub label: u16,
    pub torso_from: f64,
    pub torso_to: f64,
    pub arm_to: f64,
    pub leg_to: f64,
    pub neck_to: f64,
    pub thickness_m: f64,
    /// Wrinkle half-amplitude away from joints, and the extra at joints (metres).
    pub wrinkle_base_m: f64,
    pub wrinkle_joint_m: f64,
    /// Two wrinkle wavelengths (metres) and phases.
    pub wavelengths_m: [f64; 2],
    pub phases: [f64; 2],
}

/// A flared skirt: a solid of revolution about the axis from the waist toward the knees.
#[derive(Debug, Clone, Copy)]
pub struct Skirt {
    pub label: u16,
    pub length_m: f64,
    /// Radius growth per metre down the axis.
    pub flare: f64,
    pub n_folds: u32,
    pub fold_depth_m: f64,
    pub fold_phase: f64,
    /// Extra radius at the waist beyond the body's waist extent.
    pub waist_ease_m: f64,
}

/// A hair volume on the head.
#[derive(Debug, Clone, Copy)]
pub struct Hair {
    /// How far down behind the head it reaches (metres below the ears).
    pub nape_drop_m: f64,
    pub volume_m: f64,
}

/// Everything a subject wears, with sRGB base colours per label.
#[derive(Debug, Clone)]
pub struct Outfit {
    pub kind: OutfitKind,
    /// Outer layers last: a later layer wins where both cover.
    pub layers: Vec<Layer>,
    pub skirt: Option<Skirt>,
    pub hair: Option<Hair>,
    pub colors: [[f32; 3]; LABEL_NAMES.len()],
    /// Texture: stripe period of the shirt (0 = plain) and plaid of skirts.
    pub shirt_stripe_m: f64,
    pub skirt_plaid: bool,
}

fn pick(rng: &mut SplitMix64, palette: &[[f32; 3]]) -> [f32; 3] {
    let c = palette[rng.index(palette.len())];
    let jitter = 0.06;
    c.map(|v| (v + (rng.signed() as f32) * jitter).clamp(0.02, 0.98))
}

fn wrinkles(rng: &mut SplitMix64) -> ([f64; 2], [f64; 2]) {
    (
        [rng.range(0.03, 0.06), rng.range(0.05, 0.09)],
        [rng.range(0.0, std::f64::consts::TAU), rng.range(0.0, std::f64::consts::TAU)],
    )
}

/// Samples the garments of `kind` from `rng`.
pub fn sample_outfit(rng: &mut SplitMix64, kind: OutfitKind, with_hair: bool) -> Outfit {
    let skin_tones: [[f32; 3]; 5] =
        [[0.96, 0.80, 0.69], [0.87, 0.67, 0.53], [0.72, 0.52, 0.38], [0.55, 0.38, 0.26], [0.38, 0.26, 0.18]];
    let shirts: [[f32; 3]; 7] = [
        [0.85, 0.85, 0.88],
        [0.20, 0.35, 0.65],
        [0.70, 0.15, 0.15],
        [0.20, 0.55, 0.35],
        [0.95, 0.80, 0.25],
        [0.45, 0.25, 0.55],
        [0.15, 0.15, 0.18],
    ];
    let trousers: [[f32; 3]; 5] = [[0.15, 0.20, 0.40], [0.25, 0.25, 0.27], [0.50, 0.42, 0.30], [0.10, 0.10, 0.12], [0.35, 0.40, 0.30]];
    let outer: [[f32; 3]; 5] = [[0.45, 0.30, 0.18], [0.20, 0.22, 0.25], [0.55, 0.10, 0.12], [0.30, 0.38, 0.22], [0.70, 0.65, 0.55]];
    let skirts: [[f32; 3]; 6] = [[0.75, 0.20, 0.35], [0.20, 0.30, 0.60], [0.15, 0.45, 0.40], [0.85, 0.60, 0.20], [0.12, 0.12, 0.14], [0.60, 0.45, 0.70]];
    let hairs: [[f32; 3]; 4] = [[0.10, 0.07, 0.05], [0.30, 0.18, 0.08], [0.65, 0.50, 0.25], [0.05, 0.05, 0.05]];

    let mut colors = [[0.5f32; 3]; LABEL_NAMES.len()];
    colors[LABEL_SKIN as usize] = pick(rng, &skin_tones);
    colors[LABEL_SHIRT as usize] = pick(rng, &shirts);
    colors[LABEL_TROUSERS as usize] = pick(rng, &trousers);
    colors[LABEL_SHOES as usize] = pick(rng, &[[0.12, 0.10, 0.09], [0.85, 0.85, 0.85], [0.35, 0.20, 0.12]]);
    colors[LABEL_JACKET as usize] = pick(rng, &outer);
    colors[LABEL_COAT as usize] = pick(rng, &outer);
    colors[LABEL_SKIRT as usize] = pick(rng, &skirts);
    colors[LABEL_DRESS as usize] = pick(rng, &skirts);
    colors[LABEL_HAIR as usize] = pick(rng, &hairs);

    let (wl, ph) = wrinkles(rng);
    let long_sleeves = rng.unit() < 0.5;
    let shirt = Layer {
        label: LABEL_SHIRT,
        torso_from: 0.12,
        torso_to: 2.0,
        arm_to: if long_sleeves { 0.97 } else { rng.range(0.25, 0.4) },
        leg_to: -1.0,
        neck_to: 0.1,
        thickness_m: 0.004,
        wrinkle_base_m: 0.0015,
        wrinkle_joint_m: 0.0045,
        wavelengths_m: wl,
        phases: ph,
    };
    let (wl, ph) = wrinkles(rng);
    let trouser_layer = |leg_to: f64| Layer {
        label: LABEL_TROUSERS,
        torso_from: -2.0,
        torso_to: 0.32,
        arm_to: -1.0,
        leg_to,
        neck_to: -1.0,
        thickness_m: 0.005,
        wrinkle_base_m: 0.0015,
        wrinkle_joint_m: 0.005,
        wavelengths_m: wl,
        phases: ph,
    };
    let shoes = Layer {
        label: LABEL_SHOES,
        torso_from: 9.0,
        torso_to: 9.0,
        arm_to: -1.0,
        leg_to: -1.0,
        neck_to: -1.0,
        thickness_m: 0.008,
        wrinkle_base_m: 0.0,
        wrinkle_joint_m: 0.0,
        wavelengths_m: [0.05, 0.05],
        phases: [0.0, 0.0],
    };
    let (wl, ph) = wrinkles(rng);
    let outer_layer = |label: u16, torso_from: f64| Layer {
        label,
        torso_from,
        torso_to: 2.0,
        arm_to: 0.95,
        leg_to: -1.0,
        neck_to: 0.5,
        thickness_m: 0.014,
        wrinkle_base_m: 0.002,
        wrinkle_joint_m: 0.005,
        wavelengths_m: [wl[0] * 1.3, wl[1] * 1.3],
        phases: ph,
    };
    let skirt = |rng: &mut SplitMix64, label: u16, length_range_m: (f64, f64), flare_range: (f64, f64)| Skirt {
        label,
        length_m: rng.range(length_range_m.0, length_range_m.1),
        flare: rng.range(flare_range.0, flare_range.1),
        n_folds: 7 + rng.index(6) as u32,
        fold_depth_m: rng.range(0.012, 0.025),
        fold_phase: rng.range(0.0, std::f64::consts::TAU),
        waist_ease_m: 0.01,
    };
    let mut layers = Vec::new();
    let mut skirt_volume = None;
    match kind {
        OutfitKind::Tight => layers.extend([trouser_layer(0.95), shirt]),
        OutfitKind::Shorts => layers.extend([trouser_layer(rng.range(0.3, 0.5)), shirt]),
        OutfitKind::Skirt => {
            layers.push(shirt);
            skirt_volume = Some(skirt(rng, LABEL_SKIRT, (0.38, 0.55), (0.45, 0.7)));
        }
        OutfitKind::Dress => {
            let mut top = shirt;
            top.label = LABEL_DRESS;
            top.thickness_m = 0.008;
            top.arm_to = rng.range(0.15, 0.35);
            layers.push(top);
            skirt_volume = Some(skirt(rng, LABEL_DRESS, (0.5, 0.75), (0.35, 0.6)));
        }
        OutfitKind::Jacket => layers.extend([trouser_layer(0.95), shirt, outer_layer(LABEL_JACKET, -0.15)]),
        OutfitKind::Coat => {
            layers.extend([trouser_layer(0.95), shirt, outer_layer(LABEL_COAT, 0.0)]);
            skirt_volume = Some(Skirt { waist_ease_m: 0.03, ..skirt(rng, LABEL_COAT, (0.6, 0.75), (0.32, 0.45)) });
        }
    }
    layers.insert(0, shoes);
    let hair = with_hair.then(|| Hair { nape_drop_m: rng.range(0.02, 0.14), volume_m: rng.range(0.012, 0.03) });
    let shirt_stripe_m = if rng.unit() < 0.4 { rng.range(0.025, 0.06) } else { 0.0 };
    let skirt_plaid = rng.unit() < 0.5;
    Outfit { kind, layers, skirt: skirt_volume, hair, colors, shirt_stripe_m, skirt_plaid }
}
