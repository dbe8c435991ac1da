//! The clothed subject as an implicit surface: a signed distance to the body (BVH closest point,
//! sign from interpolated vertex normals) minus per-garment offsets with wrinkles, smoothly united
//! with skirt and hair volumes; sampled on a two-level grid (coarse everywhere, exact near the
//! surface).

use econ_geometry::{TriangleBvh, TriangleDistance};
use econ_types::Mesh;
use rayon::prelude::*;

use crate::outfit::{Hair, Layer, Outfit, Skirt, LABEL_SHOES, LABEL_SKIN, LABEL_HAIR};

type V3 = [f64; 3];

fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
fn normalize(a: V3) -> V3 {
    let n = norm(a).max(1e-12);
    scale(a, 1.0 / n)
}
fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// Which part of the body a vertex belongs to (from its dominant bone and the model's regions).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    Torso,
    Neck,
    Head,
    Arm,
    Hand,
    Leg,
    Foot,
}

/// Per-vertex material coordinates of the body: part, position along the part (see
/// [`Layer`]), and the rest-pose position (metres, world-aligned axes) used for textures and
/// wrinkle patterns so that they follow the body.
#[derive(Debug, Clone)]
pub struct BodySurface {
    /// Posed body, world-aligned metres (x right, y up, z toward the camera), no scaling.
    pub mesh: Mesh,
    pub part: Vec<Part>,
    pub along: Vec<f32>,
    pub rest_position: Vec<[f32; 3]>,
    /// Limb axis per vertex in the rest pose (unit, world-aligned), for ring-shaped folds.
    pub axis: Vec<[f32; 3]>,
    /// Rest-pose joints where wrinkles concentrate (elbows, knees, shoulders, hips, waist).
    pub wrinkle_joints_rest: Vec<V3>,
    pub vertex_normals: Vec<V3>,
}

/// The skirt volume placed on a posed body.
#[derive(Debug, Clone, Copy)]
pub struct PlacedSkirt {
    pub skirt: Skirt,
    pub waist_center: V3,
    /// Unit axis pointing down the skirt.
    pub axis: V3,
    /// Unit side and front directions perpendicular to the axis.
    pub side: V3,
    pub front: V3,
    /// Half extents of the waist along side and front.
    pub waist_half_side_m: f64,
    pub waist_half_front_m: f64,
}

/// The hair volume placed on a posed head.
#[derive(Debug, Clone, Copy)]
pub struct PlacedHair {
    pub hair: Hair,
    pub center: V3,
    pub up: V3,
    pub front: V3,
    pub side: V3,
    pub head_width_m: f64,
}

/// The implicit clothed surface.
pub struct ClothedField<'a> {
    pub body: &'a BodySurface,
    pub bvh: TriangleBvh,
    pub outfit: &'a Outfit,
    pub skirt: Option<PlacedSkirt>,
    pub hair: Option<PlacedHair>,
    /// Smooth-union radius between the body layer and the skirt/hair volumes.
    pub blend_m: f64,
}

/// One field sample: value (negative inside), its label and the nearest body vertex.
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    pub value: f64,
    pub label: u16,
    pub body_vertex: u32,
}

fn smooth_min(a: f64, b: f64, k: f64) -> f64 {
    if k <= 0.0 {
        return a.min(b);
    }
    let h = (0.5 + 0.5 * (b - a) / k).clamp(0.0, 1.0);
    b + (a - b) * h - k * h * (1.0 - h)
}

fn covers(layer: &Layer, part: Part, along: f64) -> bool {
    match part {
        Part::Torso => along >= layer.torso_from && along <= layer.torso_to,
        Part::Arm => along <= layer.arm_to,
        Part::Leg => along <= layer.leg_to,
        Part::Neck => along <= layer.neck_to,
        Part::Foot => layer.label == LABEL_SHOES,
        Part::Hand | Part::Head => false,
    }
}

impl<'a> ClothedField<'a> {
    /// Wrinkle displacement (metres, ≥ 0) of `layer` at a body vertex.
    fn wrinkle_m(&self, layer: &Layer, vertex: usize) -> f64 {
        if layer.wrinkle_base_m == 0.0 && layer.wrinkle_joint_m == 0.0 {
            return 0.0;
        }
        let rest = self.body.rest_position[vertex].map(|x| x as f64);
        let axis = self.body.axis[vertex].map(|x| x as f64);
        let mut near_joint = 0.0f64;
        for j in &self.body.wrinkle_joints_rest {
            let d2 = dot(sub(rest, *j), sub(rest, *j));
            near_joint = near_joint.max((-d2 / (2.0 * 0.06 * 0.06)).exp());
        }
        let amplitude = layer.wrinkle_base_m + layer.wrinkle_joint_m * near_joint;
        // Rings along the limb axis plus an oblique pattern.
        let oblique = normalize([0.6, 0.5, 0.62]);
        let t1 = std::f64::consts::TAU * dot(rest, axis) / layer.wavelengths_m[0] + layer.phases[0];
        let t2 = std::f64::consts::TAU * dot(rest, oblique) / layer.wavelengths_m[1] + layer.phases[1];
        let s = 0.65 * t1.sin() + 0.35 * t2.sin();
        amplitude * (1.0 + s)
    }

    /// The outermost layer covering a body vertex: (offset metres, label).
    fn layer_offset(&self, vertex: usize) -> (f64, u16) {
        let part = self.body.part[vertex];
        let along = self.body.along[vertex] as f64;
        let mut out = (0.0, LABEL_SKIN);
        for layer in &self.outfit.layers {
            if covers(layer, part, along) {
                out = (layer.thickness_m + self.wrinkle_m(layer, vertex), layer.label);
            }
        }
        out
    }

    /// Signed distance to the body and the nearest body vertex; `hint_face` carries the last
    /// query's nearest triangle (coherent grid order makes it nearly the answer).
    fn signed_body_distance(&self, p: V3, hint_face: &mut u32) -> (f64, u32) {
        let cp = self.bvh.closest_point_near(p, TriangleDistance::Exact, *hint_face);
        self.signed_from_closest(p, cp, hint_face)
    }

    fn signed_from_closest(&self, p: V3, cp: econ_geometry::ClosestPoint, hint_face: &mut u32) -> (f64, u32) {
        *hint_face = cp.face_idx;
        let tri = self.body.mesh.triangles[cp.face_idx as usize];
        let corners = tri.map(|v| self.body.mesh.positions[v as usize].map(|x| x as f64));
        let (w0, w1, w2) = barycentric(cp.point, corners[0], corners[1], corners[2]);
        let n = tri.map(|v| self.body.vertex_normals[v as usize]);
        let normal = add(add(scale(n[0], w0), scale(n[1], w1)), scale(n[2], w2));
        let side = dot(sub(p, cp.point), normal);
        let nearest = if w0 >= w1 && w0 >= w2 {
            tri[0]
        } else if w1 >= w2 {
            tri[1]
        } else {
            tri[2]
        };
        (if side < 0.0 { -cp.distance } else { cp.distance }, nearest)
    }

    fn skirt_value(&self, s: &PlacedSkirt, p: V3) -> f64 {
        let q = sub(p, s.waist_center);
        let h = dot(q, s.axis);
        let x = dot(q, s.side);
        let z = dot(q, s.front);
        let theta = z.atan2(x);
        let growth = s.skirt.flare * h.max(0.0);
        let ax = s.waist_half_side_m + s.skirt.waist_ease_m + growth;
        let az = s.waist_half_front_m + s.skirt.waist_ease_m + growth;
        let fold = s.skirt.fold_depth_m * (h / s.skirt.length_m).clamp(0.0, 1.0) * (s.skirt.n_folds as f64 * theta + s.skirt.fold_phase).sin();
        let rho = ((x / ax).powi(2) + (z / az).powi(2)).sqrt();
        let radial = (rho - 1.0) * ax.min(az) - fold;
        let radial = radial / (1.0 + s.skirt.flare * s.skirt.flare).sqrt();
        radial.max(-h - 0.01).max(h - s.skirt.length_m)
    }

    fn hair_value(&self, hp: &PlacedHair, p: V3) -> f64 {
        let w = hp.head_width_m;
        let c = add(add(hp.center, scale(hp.up, 0.2 * w)), scale(hp.front, -0.1 * w));
        let q = sub(p, c);
        let radii = [0.55 * w + hp.hair.volume_m, 0.72 * w + hp.hair.volume_m, 0.66 * w + hp.hair.volume_m];
        let local = [dot(q, hp.side) / radii[0], dot(q, hp.up) / radii[1], dot(q, hp.front) / radii[2]];
        let ellipsoid = (norm(local) - 1.0) * radii[0].min(radii[1]).min(radii[2]);
        let r = sub(p, hp.center);
        let front_cut = dot(r, hp.front) - 0.25 * w;
        let above_brow = 0.55 * w - dot(r, hp.up);
        let face_cut = front_cut.min(above_brow);
        // Above the ears everywhere; below them only behind the head, down to the nape drop.
        let up = dot(r, hp.up);
        let allowed = (-up).min((dot(r, hp.front) + 0.1 * w).max(-up - hp.hair.nape_drop_m));
        ellipsoid.max(face_cut).max(allowed)
    }

    /// The field at a point (world-aligned metres).
    pub fn sample(&self, p: V3) -> Sample {
        let mut no_hint = u32::MAX;
        self.sample_near(p, &mut no_hint)
    }

    /// The largest offset any garment layer puts on the body (thickness plus the wrinkles'
    /// peak, `2·amplitude`).
    fn max_layer_offset_m(&self) -> f64 {
        self.outfit
            .layers
            .iter()
            .map(|l| l.thickness_m + 2.0 * (l.wrinkle_base_m + l.wrinkle_joint_m))
            .fold(0.0, f64::max)
    }

    /// The field value alone, exactly [`sample_near`](Self::sample_near)'s, but with the body
    /// query bounded where a skirt makes it irrelevant: outside the body, farther than
    /// `v_skirt + blend + max offset`, the body layer cannot change `smooth_min(body, skirt)`
    /// (the polynomial smooth min returns the smaller argument exactly once the two differ by
    /// the blend radius). Points inside the body are always within `inside_radius_m` of its
    /// surface (a bound on the body's inscribed radius), so the search radius never drops
    /// below it and the sign is never lost.
    ///
    /// Also returns the signed body distance when the search found the body.
    pub fn value_near(&self, p: V3, hint_face: &mut u32, inside_radius_m: f64) -> (f64, Option<f64>) {
        let Some(s) = &self.skirt else {
            let (sample, d_body) = self.sample_with_body_distance(p, hint_face);
            return (sample.value, Some(d_body));
        };
        let v_skirt = self.skirt_value(s, p);
        let radius = (v_skirt + self.blend_m + self.max_layer_offset_m()).max(inside_radius_m);
        let (mut value, d_body) = match self.bvh.closest_point_within(p, TriangleDistance::Exact, *hint_face, radius) {
            Some(cp) => {
                let (d_body, vertex) = self.signed_from_closest(p, cp, hint_face);
                let (offset, _) = self.layer_offset(vertex as usize);
                (smooth_min(d_body - offset, v_skirt, self.blend_m), Some(d_body))
            }
            None => (v_skirt, None),
        };
        if let Some(h) = &self.hair {
            value = smooth_min(value, self.hair_value(h, p), self.blend_m);
        }
        (value, d_body)
    }

    /// A bound on how deep inside the body any point can be: half the body's smallest
    /// bounding-box extent (from inside, the nearest box face is at most that far, and the
    /// surface lies before it).
    pub fn inside_radius_bound_m(&self) -> f64 {
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for p in &self.body.mesh.positions {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a] as f64);
                hi[a] = hi[a].max(p[a] as f64);
            }
        }
        (0..3).map(|a| 0.5 * (hi[a] - lo[a])).fold(f64::INFINITY, f64::min)
    }

    /// [`sample_near`](Self::sample_near) plus the signed body distance it used.
    fn sample_with_body_distance(&self, p: V3, hint_face: &mut u32) -> (Sample, f64) {
        let (d_body, vertex) = self.signed_body_distance(p, hint_face);
        (self.finish_sample(p, d_body, vertex), d_body)
    }

    /// [`sample`](Self::sample) for a run of neighbouring points: `hint_face` starts at
    /// `u32::MAX` and carries the nearest body triangle from one point to the next.
    pub fn sample_near(&self, p: V3, hint_face: &mut u32) -> Sample {
        let (d_body, vertex) = self.signed_body_distance(p, hint_face);
        self.finish_sample(p, d_body, vertex)
    }

    fn finish_sample(&self, p: V3, d_body: f64, vertex: u32) -> Sample {
        let (offset, layer_label) = self.layer_offset(vertex as usize);
        let mut value = d_body - offset;
        let mut label = layer_label;
        if let Some(s) = &self.skirt {
            let v = self.skirt_value(s, p);
            if v < value {
                label = s.skirt.label;
            }
            value = smooth_min(value, v, self.blend_m);
        }
        if let Some(h) = &self.hair {
            let v = self.hair_value(h, p);
            if v < value {
                label = LABEL_HAIR;
            }
            value = smooth_min(value, v, self.blend_m);
        }
        Sample { value, label, body_vertex: vertex }
    }
}

/// Barycentric coordinates of `p` (on the triangle's plane) in triangle `a b c`.
fn barycentric(p: V3, a: V3, b: V3, c: V3) -> (f64, f64, f64) {
    let v0 = sub(b, a);
    let v1 = sub(c, a);
    let v2 = sub(p, a);
    let d00 = dot(v0, v0);
    let d01 = dot(v0, v1);
    let d11 = dot(v1, v1);
    let d20 = dot(v2, v0);
    let d21 = dot(v2, v1);
    let denom = d00 * d11 - d01 * d01;
    if denom.abs() < 1e-30 {
        return (1.0, 0.0, 0.0);
    }
    let v = (d11 * d20 - d01 * d21) / denom;
    let w = (d00 * d21 - d01 * d20) / denom;
    (1.0 - v - w, v, w)
}

/// A dense grid of field values: sample `(i, j, k)` at `origin + (i, j, k)·spacing`, x fastest.
pub struct SampledGrid {
    pub values: Vec<f32>,
    pub dims: [usize; 3],
    pub origin: [f64; 3],
    pub spacing_m: f64,
    pub n_exact_samples: usize,
}

/// Samples `field` on a grid over `[min, max]` at `spacing_m`: exactly on a grid `STRIDE`
/// times coarser, then in two halving steps exactly wherever a cell of the level above may
/// hold the surface (a corner within 1.5 of its diagonals), trilinearly elsewhere (where the
/// sign is certain).
pub fn sample_grid(field: &ClothedField<'_>, min: V3, max: V3, spacing_m: f64, cancel: &dyn Fn() -> bool) -> Option<SampledGrid> {
    const STRIDE: usize = 4;
    let dims: [usize; 3] = std::array::from_fn(|a| ((max[a] - min[a]) / spacing_m).ceil() as usize + 1);
    let coarse_dims: [usize; 3] = std::array::from_fn(|a| (dims[a] - 1).div_ceil(STRIDE) + 1);
    let coarse_spacing = spacing_m * STRIDE as f64;
    let position = |i: usize, j: usize, k: usize, h: f64| [min[0] + i as f64 * h, min[1] + j as f64 * h, min[2] + k as f64 * h];
    let n_coarse = coarse_dims[0] * coarse_dims[1] * coarse_dims[2];
    // One coarse layer per task, sequential inside, so every hint chain (and with it which
    // face wins an exact distance tie) is the same whatever the thread count.
    let box_inside_radius_m = field.inside_radius_bound_m();
    let coarse_layers: Vec<(Vec<f64>, f64)> = (0..coarse_dims[2])
        .into_par_iter()
        .map(|k| {
            let mut layer = Vec::with_capacity(coarse_dims[0] * coarse_dims[1]);
            let mut hint = u32::MAX;
            let mut deepest_inside = 0f64;
            for j in 0..coarse_dims[1] {
                for i in 0..coarse_dims[0] {
                    let (value, d_body) = field.value_near(position(i, j, k, coarse_spacing), &mut hint, box_inside_radius_m);
                    deepest_inside = deepest_inside.max(-d_body.unwrap_or(0.0));
                    layer.push(value);
                }
            }
            (layer, deepest_inside)
        })
        .collect();
    // The distance to the body surface is 1-Lipschitz, so no point inside the body lies
    // deeper than the deepest coarse sample plus a coarse cell's diagonal.
    let inside_radius_m =
        (coarse_layers.iter().map(|(_, d)| *d).fold(0.0, f64::max) + coarse_spacing * 3f64.sqrt()).min(box_inside_radius_m);
    let coarse: Vec<f64> = coarse_layers.into_iter().flat_map(|(layer, _)| layer).collect();
    debug_assert_eq!(coarse.len(), n_coarse);
    if cancel() {
        return None;
    }
    // Two refinement steps, 4h → 2h → h: each samples exactly only inside the cells of the
    // level above that may hold the surface, so the exact shell thins with every level.
    let mid_dims: [usize; 3] = std::array::from_fn(|a| (dims[a] - 1).div_ceil(2) + 1);
    let (mid, n_exact_mid) = refine(field, &coarse, coarse_dims, mid_dims, min, 2.0 * spacing_m, inside_radius_m);
    if cancel() {
        return None;
    }
    let (values, n_exact_fine) = refine(field, &mid, mid_dims, dims, min, spacing_m, inside_radius_m);
    let values: Vec<f32> = values.into_iter().map(|v| v as f32).collect();
    let n_exact_samples = n_coarse + n_exact_mid + n_exact_fine;
    Some(SampledGrid { values, dims, origin: min, spacing_m, n_exact_samples })
}

/// One refinement step: the grid `fine_dims` at `spacing_m` (`origin` shared, twice as dense
/// as `coarse`). A fine sample is exact when any corner of the coarse cell around it is within
/// `1.5` cell diagonals of the surface (a margin over the field's slope and the layer-offset
/// steps between body vertices), trilinear otherwise, where the cell cannot hold a crossing.
/// One z slice per task with its own hint chain, so the result does not depend on threads.
fn refine(
    field: &ClothedField<'_>,
    coarse: &[f64],
    coarse_dims: [usize; 3],
    fine_dims: [usize; 3],
    origin: V3,
    spacing_m: f64,
    inside_radius_m: f64,
) -> (Vec<f64>, usize) {
    const RATIO: usize = 2;
    let band = 1.5 * (RATIO as f64 * spacing_m) * 3f64.sqrt();
    let coarse_at = |i: usize, j: usize, k: usize| coarse[(k * coarse_dims[1] + j) * coarse_dims[0] + i];
    let cell = |i: usize, n: usize| {
        let c = (i / RATIO).min(n - 2);
        (c, (i as f64 / RATIO as f64 - c as f64).clamp(0.0, 1.0))
    };
    let slices: Vec<(Vec<f64>, usize)> = (0..fine_dims[2])
        .into_par_iter()
        .map(|k| {
            let mut slice = vec![0f64; fine_dims[0] * fine_dims[1]];
            let mut n_exact = 0;
            let mut hint = u32::MAX;
            let (ck, fk) = cell(k, coarse_dims[2]);
            for j in 0..fine_dims[1] {
                let (cj, fj) = cell(j, coarse_dims[1]);
                for i in 0..fine_dims[0] {
                    let (ci, fi) = cell(i, coarse_dims[0]);
                    let mut corners = [0f64; 8];
                    let mut far = true;
                    for (c, corner) in corners.iter_mut().enumerate() {
                        let v = coarse_at(ci + (c & 1), cj + ((c >> 1) & 1), ck + (c >> 2));
                        *corner = v;
                        far &= v.abs() > band;
                    }
                    let value = if far {
                        let lerp = |a: f64, b: f64, t: f64| a + (b - a) * t;
                        let x00 = lerp(corners[0], corners[1], fi);
                        let x10 = lerp(corners[2], corners[3], fi);
                        let x01 = lerp(corners[4], corners[5], fi);
                        let x11 = lerp(corners[6], corners[7], fi);
                        lerp(lerp(x00, x10, fj), lerp(x01, x11, fj), fk)
                    } else {
                        n_exact += 1;
                        let p = [origin[0] + i as f64 * spacing_m, origin[1] + j as f64 * spacing_m, origin[2] + k as f64 * spacing_m];
                        field.value_near(p, &mut hint, inside_radius_m).0
                    };
                    slice[j * fine_dims[0] + i] = value;
                }
            }
            (slice, n_exact)
        })
        .collect();
    let mut values = Vec::with_capacity(fine_dims[0] * fine_dims[1] * fine_dims[2]);
    let mut n_exact = 0;
    for (slice, n) in slices {
        values.extend_from_slice(&slice);
        n_exact += n;
    }
    (values, n_exact)
}

/// Places a skirt on the posed body: waist 10 cm above the hip joints' midpoint, axis toward
/// the knees' midpoint, waist extents from the torso vertices at the waist.
pub fn place_skirt(skirt: Skirt, body: &BodySurface, hips: (V3, V3), knees: (V3, V3), facing: V3) -> PlacedSkirt {
    let hip_mid = scale(add(hips.0, hips.1), 0.5);
    let knee_mid = scale(add(knees.0, knees.1), 0.5);
    let down = normalize(add(normalize(sub(knee_mid, hip_mid)), [0.0, -1.0, 0.0]));
    let waist_center = add(hip_mid, scale(down, -0.09));
    let side0 = sub(hips.0, hips.1);
    let front = normalize(sub(facing, scale(down, dot(facing, down))));
    let side = normalize(cross(down, front));
    let side = if dot(side, side0) < 0.0 { scale(side, -1.0) } else { side };
    let mut half_side: f64 = 0.05;
    let mut half_front: f64 = 0.05;
    for (v, p) in body.mesh.positions.iter().enumerate() {
        if !matches!(body.part[v], Part::Torso | Part::Leg) {
            continue;
        }
        let q = sub(p.map(|x| x as f64), waist_center);
        let h = dot(q, down);
        if (-0.02..=0.06).contains(&h) {
            half_side = half_side.max(dot(q, side).abs());
            half_front = half_front.max(dot(q, front).abs());
        }
    }
    PlacedSkirt { skirt, waist_center, axis: down, side, front, waist_half_side_m: half_side, waist_half_front_m: half_front }
}

/// Places hair from the ear and nose keypoints and the neck joint (world-aligned metres).
pub fn place_hair(hair: Hair, ears: (V3, V3), nose: V3, neck: V3) -> PlacedHair {
    let center = scale(add(ears.0, ears.1), 0.5);
    let head_width_m = norm(sub(ears.0, ears.1)).max(0.08);
    let front0 = normalize(sub(nose, center));
    let up0 = normalize(sub(center, neck));
    let side = normalize(cross(up0, front0));
    let front = normalize(cross(side, up0));
    let up = normalize(cross(front, side));
    PlacedHair { hair, center, up, front, side, head_width_m }
}
