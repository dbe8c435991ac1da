//! One synthetic subject from a seed: Anny body (sampled phenotype and pose), procedural
//! garments, the watertight clothed mesh (marching cubes of the clothed field, largest
//! component), ECON's crop framing and the ground-truth renders.

use std::collections::BTreeMap;
use std::time::Instant;

use econ_body::body::{posed_mesh, BodyFrame, BodyModel, BodyParams};
use econ_body::rigid::mat_vec;
use econ_body::{AnnyModel, AnnyPhenotype, Body};
use econ_geometry::{largest_component, marching_cubes, InsideIs, ScalarGridView};
use econ_render::{area_weighted_vertex_normals, render_cpu, Camera, Image, Mesh, Rendered, View};
use rayon::prelude::*;

use crate::field::{place_hair, place_skirt, sample_grid, BodySurface, ClothedField, Part};
use crate::outfit::{sample_outfit, Outfit, OutfitKind, LABEL_DRESS, LABEL_HAIR, LABEL_NAMES, LABEL_SHIRT, LABEL_SKIRT};
use crate::pose::{library_pose, sampled_pose, POSE_NAMES};
use crate::rng::{hash64, SplitMix64};
use crate::SynthError;

/// The two subject families of the dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Family {
    /// Tight clothing (shirt, trousers or shorts, sometimes a jacket) in varied poses, like CAPE.
    Poses,
    /// Loose garments (skirt, dress, coat) in milder poses, like the RenderPeople subset.
    Outfits,
}

impl Family {
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "poses" => Some(Family::Poses),
            "outfits" => Some(Family::Outfits),
            _ => None,
        }
    }
}

/// What to generate. Everything not given is derived from the seed.
#[derive(Debug, Clone, PartialEq)]
pub struct SubjectSpec {
    pub seed: u64,
    pub family: Family,
    pub outfit: Option<OutfitKind>,
    /// A library pose name (used exactly) or `None` (a library pose with seeded jitter and yaw).
    pub pose: Option<String>,
    /// Anny phenotype values by name; missing ones are sampled.
    pub phenotype: BTreeMap<String, f64>,
    pub resolution: u32,
    /// Marching-cubes grid spacing, metres.
    pub voxel_m: f64,
    /// Whether to add hair: `None` = from the seed.
    pub hair: Option<bool>,
}

impl SubjectSpec {
    pub fn new(seed: u64, family: Family) -> Self {
        SubjectSpec { seed, family, outfit: None, pose: None, phenotype: BTreeMap::new(), resolution: 512, voxel_m: 0.006, hair: None }
    }
}

/// Seconds spent per stage.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SubjectTimings {
    pub body_secs: f64,
    pub field_secs: f64,
    pub marching_cubes_secs: f64,
    pub labels_secs: f64,
    pub render_secs: f64,
}

/// A generated subject; everything in ECON's world frame (crop = world [-1, 1]²).
#[derive(Debug, Clone)]
pub struct Subject {
    /// The ground-truth clothed surface: watertight, one component, labels = [`LABEL_NAMES`],
    /// sRGB vertex colours.
    pub mesh: Mesh,
    /// The ground-truth body (Anny, world frame, `scale` = the crop scale).
    pub body: Body,
    /// The ground-truth body mesh with region labels, world frame.
    pub body_mesh: Mesh,
    pub outfit: Outfit,
    pub pose_name: String,
    /// World units per metre.
    pub world_per_m: f64,
    pub front: Rendered,
    pub back: Rendered,
    pub rgb_front: Image,
    pub rgb_back: Image,
    pub n_exact_samples: usize,
    pub timings: SubjectTimings,
}

/// Stream ids of the seeded generators (so that changing one draw leaves the others alone).
const STREAM_PHENOTYPE: u64 = 1;
const STREAM_POSE: u64 = 2;
const STREAM_OUTFIT: u64 = 3;

fn to_world_aligned(p: [f64; 3]) -> [f64; 3] {
    [p[0], p[2], -p[1]]
}

fn from_world_aligned(w: [f64; 3]) -> [f64; 3] {
    [w[0], -w[2], w[1]]
}

/// Samples the phenotype values that `given` leaves out (adults, moderate builds).
pub fn sample_phenotype(seed: u64, given: &BTreeMap<String, f64>) -> BTreeMap<String, f64> {
    let mut rng = SplitMix64::new(seed, STREAM_PHENOTYPE);
    let ranges = [("gender", 0.0, 1.0), ("age", 0.62, 0.92), ("muscle", 0.3, 0.75), ("weight", 0.3, 0.7), ("height", 0.3, 0.8), ("proportions", 0.35, 0.65)];
    let mut out = BTreeMap::new();
    for (name, lo, hi) in ranges {
        let drawn = rng.range(lo, hi);
        out.insert(name.to_string(), given.get(name).copied().unwrap_or(drawn));
    }
    out
}

fn bone_index(model: &AnnyModel, name: &str) -> Result<usize, SynthError> {
    model.bone_names().iter().position(|b| b == name).ok_or_else(|| SynthError::Model(format!("Anny has no bone `{name}`")))
}

fn part_of_bone(name: &str) -> Part {
    let starts = |p: &str| name.starts_with(p);
    if starts("upperarm") || starts("lowerarm") || starts("shoulder") {
        Part::Arm
    } else if starts("wrist") || starts("finger") || starts("metacarpal") {
        Part::Hand
    } else if starts("upperleg") || starts("lowerleg") {
        Part::Leg
    } else if starts("foot") || starts("toe") {
        Part::Foot
    } else if starts("neck") {
        Part::Neck
    } else if starts("head") || starts("eye") {
        Part::Head
    } else {
        Part::Torso
    }
}

/// The posed body with its material coordinates (world-aligned metres, unscaled).
fn body_surface(model: &AnnyModel, rest: &econ_body::AnnyRestState, posed_in_model: &[[f32; 3]]) -> Result<BodySurface, SynthError> {
    let skinning = model.skinning(rest);
    let names = model.bone_names();
    let head_of = |name: &str| -> Result<[f64; 3], SynthError> { Ok(rest.rest_bone_heads[bone_index(model, name)?]) };
    let hip_z = 0.5 * (head_of("upperleg01.L")?[2] + head_of("upperleg01.R")?[2]);
    let shoulder_z = 0.5 * (head_of("upperarm01.L")?[2] + head_of("upperarm01.R")?[2]);
    let neck_z = head_of("neck01")?[2];
    let head_z = head_of("head")?[2];
    let mut limb = BTreeMap::new();
    for side in ["L", "R"] {
        limb.insert(("arm", side), (head_of(&format!("upperarm01.{side}"))?, head_of(&format!("wrist.{side}"))?));
        limb.insert(("leg", side), (head_of(&format!("upperleg01.{side}"))?, head_of(&format!("foot.{side}"))?));
    }
    let n_vertices = rest.rest_vertices.len();
    let mut part = vec![Part::Torso; n_vertices];
    let mut along = vec![0f32; n_vertices];
    let mut axis = vec![[0f32, 1.0, 0.0]; n_vertices];
    for v in 0..n_vertices {
        let dominant = skinning.influences[v]
            .iter()
            .fold((0u16, f32::NEG_INFINITY), |best, &(j, w)| if w > best.1 { (j, w) } else { best })
            .0 as usize;
        let bone = &names[dominant];
        part[v] = part_of_bone(bone);
        let side = if bone.ends_with(".L") { "L" } else { "R" };
        let p = rest.rest_vertices[v].map(|x| x as f64);
        let limb_coordinate = |kind: &'static str| {
            let (a, b) = limb[&(kind, side)];
            let ab = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
            let len2 = ab.iter().map(|x| x * x).sum::<f64>().max(1e-9);
            let t = ((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1] + (p[2] - a[2]) * ab[2]) / len2;
            let dir = to_world_aligned(ab.map(|x| x / len2.sqrt()));
            (t, dir.map(|x| x as f32))
        };
        match part[v] {
            Part::Arm => (along[v], axis[v]) = limb_coordinate("arm").map_t(),
            Part::Leg => (along[v], axis[v]) = limb_coordinate("leg").map_t(),
            Part::Torso => along[v] = ((p[2] - hip_z) / (shoulder_z - hip_z)) as f32,
            Part::Neck => along[v] = ((p[2] - neck_z) / (head_z - neck_z)) as f32,
            _ => {}
        }
    }
    for (region, as_part) in [("left_hand", Part::Hand), ("right_hand", Part::Hand), ("left_foot", Part::Foot), ("right_foot", Part::Foot), ("head", Part::Head)] {
        for v in model.region_vertices(region).unwrap_or_default() {
            part[v as usize] = as_part;
        }
    }
    let mut inner = vec![false; n_vertices];
    for region in ["mouth", "tongue"] {
        for v in model.region_vertices(region).unwrap_or_default() {
            inner[v as usize] = true;
        }
    }
    let triangles: Vec<[u32; 3]> =
        model.triangles().iter().filter(|t| !t.iter().all(|&v| inner[v as usize])).copied().collect();
    let positions: Vec<[f32; 3]> =
        posed_in_model.iter().map(|v| to_world_aligned(v.map(|x| x as f64)).map(|x| x as f32)).collect();
    let mesh = Mesh::new(positions, triangles);
    let vertex_normals = area_weighted_vertex_normals(&mesh);
    let rest_position = rest.rest_vertices.iter().map(|v| to_world_aligned(v.map(|x| x as f64)).map(|x| x as f32)).collect();
    let mut wrinkle_joints_rest = Vec::new();
    for bone in ["lowerarm01.L", "lowerarm01.R", "lowerleg01.L", "lowerleg01.R", "upperarm01.L", "upperarm01.R", "upperleg01.L", "upperleg01.R"] {
        wrinkle_joints_rest.push(to_world_aligned(head_of(bone)?));
    }
    Ok(BodySurface { mesh, part, along, rest_position, axis, wrinkle_joints_rest, vertex_normals })
}

trait MapT {
    fn map_t(self) -> (f32, [f32; 3]);
}
impl MapT for (f64, [f32; 3]) {
    fn map_t(self) -> (f32, [f32; 3]) {
        (self.0 as f32, self.1)
    }
}

fn keypoint(model: &AnnyModel, posed: &econ_body::body::PosedBody, name: &str) -> Result<[f64; 3], SynthError> {
    let _ = model;
    posed
        .keypoints
        .iter()
        .find(|k| k.name == name)
        .map(|k| to_world_aligned(k.position_m))
        .ok_or_else(|| SynthError::Model(format!("Anny has no keypoint `{name}`")))
}

/// Chooses outfit, pose name and pose for a spec.
fn choose(spec: &SubjectSpec) -> Result<(OutfitKind, String, BTreeMap<String, [f64; 3]>, bool), SynthError> {
    let mut outfit_rng = SplitMix64::new(spec.seed, STREAM_OUTFIT);
    let mut pose_rng = SplitMix64::new(spec.seed, STREAM_POSE);
    let drawn_outfit = match spec.family {
        Family::Poses => {
            let u = outfit_rng.unit();
            if u < 0.55 {
                OutfitKind::Tight
            } else if u < 0.75 {
                OutfitKind::Shorts
            } else {
                OutfitKind::Jacket
            }
        }
        Family::Outfits => [OutfitKind::Skirt, OutfitKind::Dress, OutfitKind::Coat][outfit_rng.index(3)],
    };
    let outfit = spec.outfit.unwrap_or(drawn_outfit);
    let hair_draw = outfit_rng.unit() < if spec.family == Family::Poses { 0.5 } else { 0.85 };
    let hair = spec.hair.unwrap_or(hair_draw);
    let (pose_name, pose) = match &spec.pose {
        Some(name) => {
            let pose = library_pose(name).ok_or_else(|| SynthError::UnknownPose(name.clone()))?;
            (name.clone(), pose)
        }
        None => {
            let (names, jitter, yaw_deg): (&[&str], f64, f64) = match spec.family {
                Family::Poses => (&POSE_NAMES, 1.0, 30.0),
                Family::Outfits => (&["standing", "walking", "arms_crossed", "dance"], 0.6, 25.0),
            };
            let base = names[pose_rng.index(names.len())];
            (format!("{base}+jitter"), sampled_pose(&mut pose_rng, base, jitter, yaw_deg.to_radians()))
        }
    };
    Ok((outfit, pose_name, pose, hair))
}

/// Generates a subject. `cancel` is polled between stages and grid slices.
pub fn generate_subject(spec: &SubjectSpec, cancel: &dyn Fn() -> bool) -> Result<Subject, SynthError> {
    if !(16..=econ_render::MAX_RESOLUTION).contains(&spec.resolution) {
        return Err(SynthError::Invalid(format!("resolution {} is outside 16..={}", spec.resolution, econ_render::MAX_RESOLUTION)));
    }
    if !(spec.voxel_m.is_finite() && (0.002..=0.05).contains(&spec.voxel_m)) {
        return Err(SynthError::Invalid(format!("voxel size {} m is outside 0.002..=0.05", spec.voxel_m)));
    }
    let started = Instant::now();
    let mut timings = SubjectTimings::default();
    let model = AnnyModel::embedded().map_err(|e| SynthError::Model(e.to_string()))?;
    let shape = sample_phenotype(spec.seed, &spec.phenotype);
    let phenotype = AnnyPhenotype::from_map(&shape).map_err(|e| SynthError::Invalid(e.to_string()))?;
    let (outfit_kind, pose_name, pose_rotvecs, with_hair) = choose(spec)?;
    let mut outfit_rng = SplitMix64::new(spec.seed, STREAM_OUTFIT ^ 0xABCD);
    let outfit = sample_outfit(&mut outfit_rng, outfit_kind, with_hair);
    let rest = model.rest_state(&phenotype).map_err(|e| SynthError::Model(e.to_string()))?;
    let pose = model.pose_from_rotvecs(&pose_rotvecs, [0.0; 3]).map_err(|e| SynthError::Invalid(e.to_string()))?;
    let posed = model.pose_rest_state(&rest, &pose).map_err(|e| SynthError::Model(e.to_string()))?;
    let surface = body_surface(model, &rest, &posed.vertices_in_model)?;
    timings.body_secs = started.elapsed().as_secs_f64();

    // Garment volumes placed on the posed body.
    let hips = (keypoint(model, &posed, "left_hip")?, keypoint(model, &posed, "right_hip")?);
    let knees = (keypoint(model, &posed, "left_knee")?, keypoint(model, &posed, "right_knee")?);
    let ears = (keypoint(model, &posed, "left_ear")?, keypoint(model, &posed, "right_ear")?);
    let nose = keypoint(model, &posed, "nose")?;
    let neck = to_world_aligned(posed.joints_in_model[bone_index(model, "neck01")?]);
    let ear_mid = [(ears.0[0] + ears.1[0]) / 2.0, (ears.0[1] + ears.1[1]) / 2.0, (ears.0[2] + ears.1[2]) / 2.0];
    let facing = {
        let f = [nose[0] - ear_mid[0], 0.0, nose[2] - ear_mid[2]];
        let n = (f[0] * f[0] + f[2] * f[2]).sqrt().max(1e-9);
        [f[0] / n, 0.0, f[2] / n]
    };
    let skirt = outfit.skirt.map(|s| place_skirt(s, &surface, hips, knees, facing));
    let hair = outfit.hair.map(|h| place_hair(h, ears, nose, neck));
    let bvh = econ_geometry::TriangleBvh::new(&surface.mesh).map_err(|e| SynthError::Model(e.to_string()))?;
    let field = ClothedField { body: &surface, bvh, outfit: &outfit, skirt, hair, blend_m: 0.015 };

    // Bounds: the body, the skirt and the hair, with a margin.
    let margin = 0.05 + 2.0 * spec.voxel_m;
    let mut min = [f64::INFINITY; 3];
    let mut max = [f64::NEG_INFINITY; 3];
    let mut include = |p: [f64; 3], r: f64| {
        for a in 0..3 {
            min[a] = min[a].min(p[a] - r);
            max[a] = max[a].max(p[a] + r);
        }
    };
    for p in &surface.mesh.positions {
        include(p.map(|x| x as f64), margin);
    }
    if let Some(s) = &skirt {
        let reach = s.waist_half_side_m.max(s.waist_half_front_m) + s.skirt.waist_ease_m + s.skirt.flare * s.skirt.length_m + s.skirt.fold_depth_m + margin;
        include(s.waist_center, reach);
        let hem = [0, 1, 2].map(|a| s.waist_center[a] + s.axis[a] * s.skirt.length_m);
        include(hem, reach);
    }
    if let Some(h) = &hair {
        include(h.center, 1.0 * h.head_width_m + h.hair.volume_m + margin);
    }
    let grid = sample_grid(&field, min, max, spec.voxel_m, cancel).ok_or(SynthError::Cancelled)?;
    if cancel() {
        return Err(SynthError::Cancelled);
    }
    timings.field_secs = started.elapsed().as_secs_f64() - timings.body_secs;

    let t_mc = Instant::now();
    let view = ScalarGridView {
        values: &grid.values,
        dims: grid.dims,
        origin: grid.origin.map(|x| x as f32),
        spacing: [grid.spacing_m as f32; 3],
    };
    let raw = marching_cubes(view, 0.0, InsideIs::Below).map_err(|e| SynthError::Model(e.to_string()))?;
    let mut mesh = largest_component(&raw);
    if mesh.triangles.is_empty() {
        return Err(SynthError::Model("the clothed surface is empty".into()));
    }
    timings.marching_cubes_secs = t_mc.elapsed().as_secs_f64();

    // Labels and colours from the field at each vertex.
    let t_labels = Instant::now();
    let samples: Vec<crate::field::Sample> =
        mesh.positions.par_iter().with_min_len(256).map(|p| field.sample(p.map(|x| x as f64))).collect();
    let labels: Vec<u16> = samples.iter().map(|s| s.label).collect();
    let colors: Vec<[u8; 3]> = samples
        .iter()
        .enumerate()
        .map(|(v, s)| albedo(&outfit, s.label, surface.rest_position[s.body_vertex as usize], mesh.positions[v], spec.seed, v))
        .collect();
    timings.labels_secs = t_labels.elapsed().as_secs_f64();

    // Framing: centred, the longer side of the silhouette filling 90 % of the crop.
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in &mesh.positions {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a] as f64);
            hi[a] = hi[a].max(p[a] as f64);
        }
    }
    let center = [0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a]));
    let longer_side_m = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    let world_per_m = 1.8 / longer_side_m;
    for p in mesh.positions.iter_mut() {
        *p = [0, 1, 2].map(|a| ((p[a] as f64 - center[a]) * world_per_m) as f32);
    }
    mesh.labels = Some(labels);
    mesh.label_names = LABEL_NAMES.iter().map(|s| s.to_string()).collect();
    mesh.colors = Some(colors);

    // The body in the same frame: root translation t with U₀ᵀ·t = the model-frame shift.
    let shift_in_model = from_world_aligned(center.map(|x| -x));
    let u0 = model.reference_orientations()[0];
    let root_translation_m = mat_vec(&u0, &shift_in_model);
    let body_params = BodyParams {
        shape: shape.clone(),
        expression: BTreeMap::new(),
        pose_rotvecs_rad: pose_rotvecs.clone(),
        root_translation_m,
        scale: world_per_m,
    };
    let posed_framed = model.evaluate(&body_params).map_err(|e| SynthError::Model(e.to_string()))?;
    let body_mesh = posed_mesh(model, &posed_framed, BodyFrame::World, world_per_m);
    let expected = surface.mesh.positions[0].map(|x| x as f64);
    let got = body_mesh.positions[0];
    let mismatch = (0..3).map(|a| ((expected[a] - center[a]) * world_per_m - got[a] as f64).abs()).fold(0.0, f64::max);
    if mismatch > 1e-4 {
        return Err(SynthError::Model(format!("body framing mismatch of {mismatch} world units (root translation convention)")));
    }
    let body = Body {
        model_id: model.model_id().to_string(),
        joints_m: posed_framed.joints_in_model.iter().map(|&j| econ_body::body::to_frame(model, j, BodyFrame::World, world_per_m)).collect(),
        params: body_params,
        left_hand_pca: Vec::new(),
        right_hand_pca: Vec::new(),
        flat_hand_mean: false,
        frame: BodyFrame::World,
        joint_names: model.joint_names().to_vec(),
        joint_parents: model.joint_parents().to_vec(),
    };
    if cancel() {
        return Err(SynthError::Cancelled);
    }

    let t_render = Instant::now();
    let camera = Camera::orthographic(spec.resolution);
    let (front, back) = rayon::join(|| render_cpu(&mesh, &camera, View::Front), || render_cpu(&mesh, &camera, View::Back));
    let rgb_front = shade(&mesh, &front, [-0.35, 0.45, 1.0]);
    let rgb_back = shade(&mesh, &back, [0.35, 0.45, -1.0]);
    timings.render_secs = t_render.elapsed().as_secs_f64();

    Ok(Subject {
        mesh,
        body,
        body_mesh,
        outfit,
        pose_name,
        world_per_m,
        front,
        back,
        rgb_front,
        rgb_back,
        n_exact_samples: grid.n_exact_samples,
        timings,
    })
}

/// sRGB albedo of a vertex: the label's colour with its texture (stripes, plaid, streaks).
fn albedo(outfit: &Outfit, label: u16, rest_m: [f32; 3], position_m: [f32; 3], seed: u64, vertex: usize) -> [u8; 3] {
    let base = outfit.colors[label as usize];
    let tau = std::f32::consts::TAU;
    let mut factor = 1.0f32;
    match label {
        LABEL_SHIRT if outfit.shirt_stripe_m > 0.0 => {
            if (tau * rest_m[1] / outfit.shirt_stripe_m as f32).sin() > 0.2 {
                factor = 0.65;
            }
        }
        LABEL_SKIRT | LABEL_DRESS if outfit.skirt_plaid => {
            let a = (tau * position_m[0] / 0.05).sin() > 0.6;
            let b = (tau * position_m[1] / 0.05).sin() > 0.6;
            factor = match (a, b) {
                (true, true) => 0.55,
                (true, false) | (false, true) => 0.78,
                _ => 1.0,
            };
        }
        LABEL_HAIR => {
            factor = 0.85 + 0.3 * ((tau * (position_m[0] + 0.3 * position_m[1]) / 0.012).sin() * 0.5 + 0.5);
        }
        _ => {}
    }
    // A little per-vertex grain so fabric does not look like plastic.
    let grain = (hash64(&[seed, vertex as u64]) >> 40) as f32 / (1u64 << 24) as f32;
    let factor = factor * (0.96 + 0.08 * grain);
    base.map(|c| ((c * factor).clamp(0.0, 1.0) * 255.0).round() as u8)
}

/// RGB render from a face-index map and normals: albedo of the face × (ambient + Lambert),
/// white background.
pub fn shade(mesh: &Mesh, rendered: &Rendered, light_in_world: [f64; 3]) -> Image {
    let (width, height) = (rendered.face.width, rendered.face.height);
    let mut image = Image { width, height, channels: 3, data: vec![1.0; width as usize * height as usize * 3] };
    let n = (light_in_world.iter().map(|x| x * x).sum::<f64>()).sqrt();
    let light = light_in_world.map(|x| (x / n) as f32);
    let colors = mesh.colors.as_deref();
    for (pixel, &face) in rendered.face.face.iter().enumerate() {
        if face == econ_types::FaceIndexMap::BACKGROUND || face as usize >= mesh.triangles.len() {
            continue;
        }
        let tri = mesh.triangles[face as usize];
        let mut albedo = [0.7f32; 3];
        if let Some(colors) = colors {
            for c in 0..3 {
                albedo[c] = tri.iter().map(|&v| colors[v as usize][c] as f32 / 255.0).sum::<f32>() / 3.0;
            }
        }
        let normal = rendered.normal.normal_in_world[pixel];
        let lambert = (normal[0] * light[0] + normal[1] * light[1] + normal[2] * light[2]).max(0.0);
        let shading = 0.3 + 0.75 * lambert;
        for c in 0..3 {
            image.data[pixel * 3 + c] = (albedo[c] * shading).clamp(0.0, 1.0);
        }
    }
    image
}
