//! The fitting objective (ECON Eq. 1, reference §3) and its analytic gradient.
//!
//! ECON renders the body with a soft rasteriser and compares images. Here every term is a sum
//! over body vertices or keypoints with **correspondences fixed for one iteration** (as ICP
//! does), rebuilt from a hard render of the current body at the start of each iteration:
//! - **normals**: each vertex visible from the front (back) that lands inside the clothed mask
//!   is compared with the clothed normal where it projects, `ρ(n_i − N(π(v_i)))` with ρ a
//!   smooth L1 per channel (ECON: L1 per pixel inside body ∩ mask). `n_i` is the area-weighted
//!   vertex normal of the posed mesh, the normal the renderer interpolates; `N` is bilinear in
//!   the 2×2 pixels around the vertex's projection at the iteration's start, so the term also
//!   moves vertices across the image — the derivative an image-space normal loss has through
//!   a differentiable renderer, and the one that centres a limb in its sleeve (with the pixel's
//!   normal held fixed the term cannot translate a limb, and the noisy landmarks place it);
//! - **silhouette**: vertices on the body's outline are pulled onto the clothed mask's
//!   boundary through its signed distance field φ, `ρ_s(φ(px))`, and every mask boundary pixel
//!   the body does not cover pulls its nearest outline vertex, `ρ_s(|px − b|)`, with
//!   ρ_s(d) = √(d² + 1) − 1 px (≈ |d|: the same constant push per unit of outline that
//!   ECON's `mean|S − G|` gives);
//! - **landmarks**: ECON's `mean_k c_k ‖m_k − g_k‖` (smoothed, ε = 1 px), in pixels;
//! - **prior**: `Σ ‖θ_j − θ_j⁰‖²` over the free joints and `Σ (β_k − β_k⁰)²` over the free
//!   shape coordinates, each with its own weight (not in ECON; 0 turns it off).
//!
//! With the correspondences fixed each term is a smooth function of the body parameters; its
//! gradient flows through linear blend skinning analytically ([`backprop`]), and the tests
//! check it against central differences of exactly this function.

use econ_body::rigid::{cross, Mat3};
use econ_body::{BodyModel, BodyParams, FitPieces, KeypointSource};
use econ_render::{Camera, Mesh, NormalMap};
use rayon::prelude::*;

use crate::edt::SignedDistance;
use crate::FitError;

/// Weights and rules of the objective.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectiveOptions {
    pub normal_weight: f64,
    pub silhouette_weight: f64,
    pub landmark_weight: f64,
    /// Landmark weight multiplier when the clothing is loose (ECON: 10).
    pub loose_landmark_factor: f64,
    /// Scale ε of the smoothed landmark distance `√(d² + ε²) − ε`, pixels on the observation
    /// grid: quadratic (a weak pull) within about ε of the detection, ≈ |d| beyond.
    pub landmark_smoothing_px: f64,
    /// Loose clothing when `Σ|S − G| / Σ G` exceeds this (ECON `cloth_overlap_thres` 0.5).
    pub cloth_overlap_thres: f64,
    /// Occluded when `Σ(G·S) / Σ S` is below this (ECON `body_overlap_thres`; 0 = never):
    /// the silhouette term is switched off and landmarks below 0.95 confidence are dropped.
    pub body_overlap_thres: f64,
    /// Weight of the pushes that make the body fill the mask — outline vertices inside it and
    /// uncovered mask pixels — relative to the pull of outline vertices outside it (1 = ECON's
    /// symmetric `|S − G|`; below 1 a body under loose clothing is not inflated to the cloth).
    pub silhouette_fill_weight: f64,
    pub prior_weight: f64,
    /// Weight of `Σ (β_k − β_k⁰)²` over the free shape coordinates: the estimate's shape as a
    /// prior (not in ECON; 0 = off). The clothed silhouette and normals see the clothes, not the
    /// body, and left alone the shape grows into them.
    pub shape_prior_weight: f64,
    /// Sample each vertex's target normal where the vertex projects now (bilinear in the 2×2
    /// pixels around its projection at the iteration's start), so the normal term also pulls
    /// the body across the image; off = the normal of that pixel, fixed for the iteration.
    pub normal_targets_follow_projection: bool,
    /// Side of the hard render that decides visibility and the outline.
    pub render_px: u32,
}

impl Default for ObjectiveOptions {
    fn default() -> Self {
        ObjectiveOptions {
            normal_weight: 80.0,
            silhouette_weight: 1.0,
            landmark_weight: 1.0,
            loose_landmark_factor: 10.0,
            landmark_smoothing_px: 1.0,
            cloth_overlap_thres: 0.5,
            body_overlap_thres: 0.0,
            silhouette_fill_weight: 0.1,
            prior_weight: 0.0,
            shape_prior_weight: 0.0,
            normal_targets_follow_projection: true,
            render_px: 256,
        }
    }
}

/// One landmark resolved to a model keypoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandmarkTarget {
    pub keypoint: usize,
    /// Pixel in the observation grid (x = column, y = row).
    pub pixel: [f64; 2],
    pub confidence: f64,
}

/// What the body is fitted to, on one square pixel grid of side `n_px`.
pub struct Observations<'a> {
    pub n_px: usize,
    pub normal_front: &'a NormalMap,
    pub normal_back: &'a NormalMap,
    pub mask: &'a [bool],
    pub mask_sdf: SignedDistance,
    /// Centres of mask pixels with a 4-neighbour outside the mask (or on the image border).
    pub mask_boundary: Vec<[f64; 2]>,
    pub mask_area: usize,
    pub landmarks: Vec<LandmarkTarget>,
}

impl<'a> Observations<'a> {
    pub fn new(
        normal_front: &'a NormalMap,
        normal_back: &'a NormalMap,
        mask: &'a econ_render::Mask,
        landmarks: Vec<LandmarkTarget>,
    ) -> Result<Observations<'a>, FitError> {
        let n_px = mask.width as usize;
        if mask.width != mask.height {
            return Err(FitError::Input(format!("the mask is {}×{}; fitting needs ECON's square crop", mask.width, mask.height)));
        }
        for (name, map) in [("normal_front", normal_front), ("normal_back", normal_back)] {
            if map.width != mask.width || map.height != mask.height {
                return Err(FitError::Input(format!(
                    "{name} is {}×{}, the mask {}×{}: all observations must share one pixel grid",
                    map.width, map.height, mask.width, mask.height
                )));
            }
            if let Some(k) = (0..map.mask.len()).find(|&k| map.mask[k] && !map.normal_in_world[k].iter().all(|v| v.is_finite())) {
                let n_bad = (0..map.mask.len()).filter(|&k| map.mask[k] && !map.normal_in_world[k].iter().all(|v| v.is_finite())).count();
                return Err(FitError::Input(format!(
                    "{name} has {n_bad} non-finite normals inside its mask (first at row {}, col {})",
                    k / n_px,
                    k % n_px
                )));
            }
        }
        let mask_area = mask.n_inside();
        if mask_area == 0 {
            return Err(FitError::Input("the mask is empty: there is no person to fit the body to".into()));
        }
        let mask_sdf = SignedDistance::of_mask(&mask.data, n_px, n_px);
        let inside = |i: isize, j: isize| i >= 0 && j >= 0 && (i as usize) < n_px && (j as usize) < n_px && mask.data[i as usize * n_px + j as usize];
        let mut mask_boundary = Vec::new();
        for i in 0..n_px as isize {
            for j in 0..n_px as isize {
                if inside(i, j) && !(inside(i - 1, j) && inside(i + 1, j) && inside(i, j - 1) && inside(i, j + 1)) {
                    mask_boundary.push([j as f64 + 0.5, i as f64 + 0.5]);
                }
            }
        }
        Ok(Observations { n_px, normal_front, normal_back, mask: &mask.data, mask_sdf, mask_boundary, mask_area, landmarks })
    }

    /// Continuous pixel (x = column, y = row) of a world point.
    pub fn pixel_of(&self, p: &[f64; 3]) -> [f64; 2] {
        let half = self.n_px as f64 / 2.0;
        [(p[0] + 1.0) * half, (1.0 - p[1]) * half]
    }

    /// d(pixel)/d(world x, y): x scales by n/2, y by −n/2.
    fn world_of_pixel_gradient(&self, g_px: [f64; 2]) -> [f64; 3] {
        let half = self.n_px as f64 / 2.0;
        [g_px[0] * half, -g_px[1] * half, 0.0]
    }

    /// The target of vertex `vertex` at world point `p` whose pixel `k` is inside `map`'s mask:
    /// bilinear in the 2×2 pixel centres around its projection when asked and all four are
    /// inside the mask, else the normal of pixel `k`.
    fn normal_target(&self, map: &NormalMap, vertex: u32, p: &[f64; 3], k: usize, interpolate: bool) -> NormalTarget {
        let at = |k: usize| map.normal_in_world[k].map(|x| x as f64);
        let fixed = NormalTarget::constant(vertex, at(k));
        if !interpolate {
            return fixed;
        }
        let px = self.pixel_of(p);
        let (x0, y0) = ((px[0] - 0.5).floor(), (px[1] - 0.5).floor());
        let n = self.n_px as f64;
        if x0 < 0.0 || y0 < 0.0 || x0 + 1.0 >= n || y0 + 1.0 >= n {
            return fixed;
        }
        let k00 = y0 as usize * self.n_px + x0 as usize;
        let ks = [k00, k00 + 1, k00 + self.n_px, k00 + self.n_px + 1];
        if !ks.iter().all(|&k| map.mask[k]) {
            return fixed;
        }
        NormalTarget { vertex, weight: 0.0, origin_px: [x0 + 0.5, y0 + 0.5], corners: ks.map(at) }
    }

    fn pixel_index(&self, px: [f64; 2]) -> Option<usize> {
        let (x, y) = (px[0].floor(), px[1].floor());
        let n = self.n_px as f64;
        (x >= 0.0 && y >= 0.0 && x < n && y < n).then(|| y as usize * self.n_px + x as usize)
    }
}

/// The body at one parameter vector, in f64 (the model's own posed vertices are f32, too
/// coarse for derivative checks).
pub struct BodyState<'m> {
    pub pieces: FitPieces<'m>,
    pub scale: f64,
    /// `model_to_world` as a matrix (orthonormal).
    pub model_to_world: Mat3,
    pub world_vertices: Vec<[f64; 3]>,
    /// Σ of the (area-weighted) world normals of the faces around each vertex.
    pub world_normal_sums: Vec<[f64; 3]>,
    pub world_keypoints: Vec<[f64; 3]>,
}

pub fn model_to_world_matrix(model: &dyn BodyModel) -> Mat3 {
    let cols = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]].map(|e| model.model_to_world(e));
    let mut m = [[0.0; 3]; 3];
    for (c, col) in cols.iter().enumerate() {
        for r in 0..3 {
            m[r][c] = col[r];
        }
    }
    m
}

fn mv(m: &Mat3, v: &[f64; 3]) -> [f64; 3] {
    econ_body::rigid::mat_vec(m, v)
}

fn mtv(m: &Mat3, v: &[f64; 3]) -> [f64; 3] {
    [
        m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
        m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
        m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2],
    ]
}

fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn norm(a: &[f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// Σ of the area-weighted normals `(b − a) × (c − a)` of the faces around each vertex.
pub fn vertex_normal_sums(positions: &[[f64; 3]], triangles: &[[u32; 3]]) -> Vec<[f64; 3]> {
    let mut sum = vec![[0.0f64; 3]; positions.len()];
    for t in triangles {
        let [a, b, c] = t.map(|v| positions[v as usize]);
        let n = cross(&[b[0] - a[0], b[1] - a[1], b[2] - a[2]], &[c[0] - a[0], c[1] - a[1], c[2] - a[2]]);
        for &v in t {
            add3(&mut sum[v as usize], n);
        }
    }
    sum
}

/// Turns a gradient with respect to the vertex normal sums into one with respect to the
/// vertex positions: for a face, `d/db = (c − a) × G`, `d/dc = G × (b − a)`, `d/da = −(d/db + d/dc)`
/// with `G` the summed gradient of its three vertices.
fn normal_sums_to_positions(positions: &[[f64; 3]], triangles: &[[u32; 3]], g_sums: &[[f64; 3]], g_positions: &mut [[f64; 3]]) {
    for t in triangles {
        let mut g = [0.0; 3];
        for &v in t {
            add3(&mut g, g_sums[v as usize]);
        }
        if g == [0.0; 3] {
            continue;
        }
        let [a, b, c] = t.map(|v| positions[v as usize]);
        let gb = cross(&[c[0] - a[0], c[1] - a[1], c[2] - a[2]], &g);
        let gc = cross(&g, &[b[0] - a[0], b[1] - a[1], b[2] - a[2]]);
        add3(&mut g_positions[t[1] as usize], gb);
        add3(&mut g_positions[t[2] as usize], gc);
        add3(&mut g_positions[t[0] as usize], [-(gb[0] + gc[0]), -(gb[1] + gc[1]), -(gb[2] + gc[2])]);
    }
}

impl<'m> BodyState<'m> {
    pub fn new(model: &'m dyn BodyModel, params: &BodyParams) -> Result<BodyState<'m>, FitError> {
        let pieces = model.fit_pieces(params).map_err(|e| FitError::Model(e.to_string()))?;
        let m2w = model_to_world_matrix(model);
        let scale = params.scale;
        let skin: Vec<[[f64; 4]; 3]> = pieces.posed.skinning_transforms.iter().map(|t| t.to_3x4()).collect();
        // Linear blend skinning, vertices in parallel (each vertex's arithmetic as in one loop).
        let model_vertices: Vec<[f64; 3]> = pieces
            .skinned_rest_vertices
            .par_iter()
            .zip(pieces.influences.par_iter())
            .with_min_len(1024)
            .map(|(rest, influences)| {
                let mut m = [[0.0f64; 4]; 3];
                for &(k, w) in influences {
                    let t = &skin[k as usize];
                    for r in 0..3 {
                        for c in 0..4 {
                            m[r][c] += w as f64 * t[r][c];
                        }
                    }
                }
                let p = rest.map(|x| x as f64);
                let mut out = [0.0; 3];
                for r in 0..3 {
                    out[r] = m[r][0] * p[0] + m[r][1] * p[1] + m[r][2] * p[2] + m[r][3];
                }
                out
            })
            .collect();
        let to_world = |p: &[f64; 3]| mv(&m2w, p).map(|x| x * scale);
        let world_keypoints = pieces
            .keypoint_sources
            .iter()
            .map(|source| match source {
                KeypointSource::Vertices(row) => {
                    let mut p = [0.0; 3];
                    for &(v, w) in row {
                        for k in 0..3 {
                            p[k] += w * model_vertices[v as usize][k];
                        }
                    }
                    to_world(&p)
                }
                KeypointSource::Joint(j) => to_world(&pieces.posed.joints_in_model[*j]),
            })
            .collect();
        let world_vertices: Vec<[f64; 3]> = model_vertices.iter().map(to_world).collect();
        let world_normal_sums = vertex_normal_sums(&world_vertices, model.triangles());
        Ok(BodyState { pieces, scale, model_to_world: m2w, world_vertices, world_normal_sums, world_keypoints })
    }

    /// World-frame unit normal of vertex `i` (area-weighted, as the renderer's).
    pub fn world_normal(&self, i: usize) -> [f64; 3] {
        let m = &self.world_normal_sums[i];
        let l = norm(m);
        if l == 0.0 { [0.0; 3] } else { m.map(|x| x / l) }
    }

    pub fn mesh(&self, triangles: &[[u32; 3]]) -> Mesh {
        Mesh::new(self.world_vertices.iter().map(|p| p.map(|x| x as f32)).collect(), triangles.to_vec())
    }
}

/// What the correspondences need of the body mesh's connectivity, built once per fit.
pub struct Topology {
    /// Interior edges as (vertex a, vertex b, face 1, face 2).
    pub edges: Vec<[u32; 4]>,
    /// Vertex neighbours (CSR): `neighbours[offsets[v]..offsets[v + 1]]`, sorted.
    offsets: Vec<u32>,
    neighbours: Vec<u32>,
}

impl Topology {
    pub fn new(triangles: &[[u32; 3]], n_vertices: usize) -> Topology {
        let mut half: Vec<(u32, u32, u32)> = Vec::with_capacity(3 * triangles.len());
        for (f, t) in triangles.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                half.push((a.min(b), a.max(b), f as u32));
            }
        }
        half.sort_unstable();
        let edges = half.windows(2).filter(|w| w[0].0 == w[1].0 && w[0].1 == w[1].1).map(|w| [w[0].0, w[0].1, w[0].2, w[1].2]).collect();
        let mut pairs: Vec<(u32, u32)> = half.iter().flat_map(|&(a, b, _)| [(a, b), (b, a)]).collect();
        pairs.sort_unstable();
        pairs.dedup();
        let mut offsets = vec![0u32; n_vertices + 1];
        for &(a, _) in &pairs {
            offsets[a as usize + 1] += 1;
        }
        for v in 0..n_vertices {
            offsets[v + 1] += offsets[v];
        }
        Topology { edges, offsets, neighbours: pairs.into_iter().map(|p| p.1).collect() }
    }

    fn is_neighbour(&self, v: u32, w: u32) -> bool {
        let range = self.offsets[v as usize] as usize..self.offsets[v as usize + 1] as usize;
        self.neighbours[range].binary_search(&w).is_ok()
    }

    /// Whether face `(a, b, c)` touches `v` or one of its neighbours.
    fn face_near_vertex(&self, face: &[u32; 3], v: u32) -> bool {
        face.iter().any(|&w| w == v || self.is_neighbour(v, w))
    }
}

/// A visible vertex and the clothed normals around where it projects: the target at pixel
/// `px` is the bilinear blend of `corners` (normals at the centres `origin`, `origin + (1, 0)`,
/// `origin + (0, 1)`, `origin + (1, 1)`), extended beyond the cell as the same polynomial so the
/// term stays smooth while correspondences are fixed. Equal corners: a constant target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalTarget {
    pub vertex: u32,
    pub weight: f64,
    pub origin_px: [f64; 2],
    pub corners: [[f64; 3]; 4],
}

impl NormalTarget {
    fn constant(vertex: u32, normal: [f64; 3]) -> NormalTarget {
        NormalTarget { vertex, weight: 0.0, origin_px: [0.0; 2], corners: [normal; 4] }
    }

    /// The target normal at pixel `px` and its derivatives along x and y.
    pub fn at(&self, px: [f64; 2]) -> ([f64; 3], [[f64; 3]; 2]) {
        let (tx, ty) = (px[0] - self.origin_px[0], px[1] - self.origin_px[1]);
        let [n00, n10, n01, n11] = self.corners;
        let mut n = [0.0; 3];
        let mut d = [[0.0; 3]; 2];
        for c in 0..3 {
            n[c] = (1.0 - ty) * ((1.0 - tx) * n00[c] + tx * n10[c]) + ty * ((1.0 - tx) * n01[c] + tx * n11[c]);
            d[0][c] = (1.0 - ty) * (n10[c] - n00[c]) + ty * (n11[c] - n01[c]);
            d[1][c] = (1.0 - tx) * (n01[c] - n00[c]) + tx * (n11[c] - n10[c]);
        }
        (n, d)
    }

    /// The nominal target (at the start of the iteration's cell).
    pub fn normal(&self) -> [f64; 3] {
        self.corners[0]
    }
}

/// Per-iteration correspondences (see the module docs) and the rules' outcome.
#[derive(Debug, Clone, Default)]
pub struct Targets {
    /// Visible vertices and their target normals, front and back views together.
    pub normals: Vec<NormalTarget>,
    /// Outline vertices and their weight (their share of the outline's projected length).
    pub outline: Vec<(u32, f64)>,
    /// (outline vertex, uncovered mask boundary pixel).
    pub cover: Vec<(u32, [f64; 2])>,
    pub n_mask_boundary: usize,
    pub landmarks: Vec<LandmarkTarget>,
    pub silhouette_factor: f64,
    pub landmark_factor: f64,
    pub cloth_overlap: f64,
    pub body_overlap: f64,
    pub loose: bool,
    pub occluded: bool,
}

impl Targets {
    pub fn build(
        state: &BodyState<'_>,
        triangles: &[[u32; 3]],
        topology: &Topology,
        obs: &Observations<'_>,
        options: &ObjectiveOptions,
    ) -> Targets {
        let r = options.render_px as usize;
        let mesh = state.mesh(triangles);
        let camera = Camera::orthographic(options.render_px);
        // Only which triangle each pixel shows (visibility and the body's silhouette) is used.
        let [front, back] = econ_render::render_front_back_faces_cpu(&mesh, &camera).unwrap_or_else(|_| {
            let empty = econ_render::FaceIndexMap { width: camera.width, height: camera.height, face: vec![econ_render::FaceIndexMap::BACKGROUND; r * r] };
            [empty.clone(), empty]
        });
        let render_pixel = |p: &[f64; 3]| -> Option<(usize, usize)> {
            let half = r as f64 / 2.0;
            let (x, y) = (((p[0] + 1.0) * half).floor(), ((1.0 - p[1]) * half).floor());
            (x >= 0.0 && y >= 0.0 && x < r as f64 && y < r as f64).then(|| (y as usize, x as usize))
        };
        let body_at = |i: usize, j: usize| front.face[i * r + j] != econ_render::FaceIndexMap::BACKGROUND;
        // Visibility: the render shows the vertex's own neighbourhood at its pixel (so the
        // target normal belongs to the same piece of surface) and the vertex faces the camera.
        let shows_vertex = |face: u32, v: u32| {
            face != econ_render::FaceIndexMap::BACKGROUND && topology.face_near_vertex(&triangles[face as usize], v)
        };
        // Per vertex chunk in parallel, concatenated in vertex order (the same lists as one loop).
        let visible_targets = || {
            let chunks: Vec<(Vec<NormalTarget>, Vec<NormalTarget>)> = state
                .world_vertices
                .par_chunks(VERTEX_CHUNK)
                .enumerate()
                .map(|(chunk, points)| {
                    let (mut front_targets, mut back_targets) = (Vec::new(), Vec::new());
                    for (offset, p) in points.iter().enumerate() {
                        let v = chunk * VERTEX_CHUNK + offset;
                        let Some((i, j)) = render_pixel(p) else { continue };
                        let Some(k) = obs.pixel_index(obs.pixel_of(p)) else { continue };
                        if !obs.mask[k] {
                            continue;
                        }
                        let n = state.world_normal(v);
                        if n[2] > 0.1 && shows_vertex(front.face[i * r + j], v as u32) && obs.normal_front.mask[k] {
                            front_targets.push(obs.normal_target(obs.normal_front, v as u32, p, k, options.normal_targets_follow_projection));
                        }
                        if n[2] < -0.1 && shows_vertex(back.face[i * r + j], v as u32) && obs.normal_back.mask[k] {
                            back_targets.push(obs.normal_target(obs.normal_back, v as u32, p, k, options.normal_targets_follow_projection));
                        }
                    }
                    (front_targets, back_targets)
                })
                .collect();
            let front_targets: Vec<NormalTarget> = chunks.iter().flat_map(|c| c.0.iter().copied()).collect();
            let back_targets: Vec<NormalTarget> = chunks.iter().flat_map(|c| c.1.iter().copied()).collect();
            (front_targets, back_targets)
        };
        // Each vertex stands for its share of the projected surface, as a pixel sum does
        // (an unweighted mean would let the dense hands, face and feet dominate).
        let vertex_areas = || {
            let mut vertex_area = vec![0.0f64; state.world_vertices.len()];
            for t in triangles {
                let [a, b, c] = t.map(|v| state.world_vertices[v as usize]);
                let area = norm(&cross(&[b[0] - a[0], b[1] - a[1], b[2] - a[2]], &[c[0] - a[0], c[1] - a[1], c[2] - a[2]])) / 6.0;
                for &v in t {
                    vertex_area[v as usize] += area;
                }
            }
            vertex_area
        };
        let ((front_targets, back_targets), vertex_area) = rayon::join(visible_targets, vertex_areas);
        let mut normals = Vec::with_capacity(front_targets.len() + back_targets.len());
        for list in [front_targets, back_targets] {
            let projected = |v: u32| vertex_area[v as usize] * state.world_normal(v as usize)[2].abs();
            let total: f64 = list.iter().map(|t| projected(t.vertex)).sum();
            if total > 0.0 {
                normals.extend(list.into_iter().map(|t| NormalTarget { weight: 0.5 * projected(t.vertex) / total, ..t }));
            }
        }
        // Outline: vertices of edges between a front- and a back-facing face that sit next to
        // background in the body's render.
        let face_z: Vec<f64> = triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|v| state.world_vertices[v as usize]);
                (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
            })
            .collect();
        let mut is_outline = vec![false; state.world_vertices.len()];
        for e in &topology.edges {
            if (face_z[e[2] as usize] > 0.0) != (face_z[e[3] as usize] > 0.0) {
                is_outline[e[0] as usize] = true;
                is_outline[e[1] as usize] = true;
            }
        }
        let next_to_background = |i: usize, j: usize| {
            (i.saturating_sub(1)..=(i + 1).min(r - 1)).any(|a| (j.saturating_sub(1)..=(j + 1).min(r - 1)).any(|b| !body_at(a, b)))
        };
        let on_outline: Vec<bool> = (0..state.world_vertices.len())
            .map(|v| is_outline[v] && render_pixel(&state.world_vertices[v]).is_some_and(|(i, j)| next_to_background(i, j)))
            .collect();
        let mut length = vec![0.0f64; state.world_vertices.len()];
        for e in &topology.edges {
            let (a, b) = (e[0] as usize, e[1] as usize);
            if on_outline[a] && on_outline[b] && (face_z[e[2] as usize] > 0.0) != (face_z[e[3] as usize] > 0.0) {
                let (p, q) = (state.world_vertices[a], state.world_vertices[b]);
                let half = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt() / 2.0;
                length[a] += half;
                length[b] += half;
            }
        }
        let total_length: f64 = length.iter().sum();
        let outline: Vec<(u32, f64)> = (0..state.world_vertices.len())
            .filter(|&v| on_outline[v] && length[v] > 0.0)
            .map(|v| (v as u32, length[v] / total_length))
            .collect();
        // Coverage: mask boundary pixels outside the body's render pull their nearest outline vertex.
        let mut outline_px: Vec<([f64; 2], u32)> =
            outline.iter().map(|&(v, _)| (obs.pixel_of(&state.world_vertices[v as usize]), v)).collect();
        outline_px.sort_by(|a, b| a.0[0].total_cmp(&b.0[0]));
        let scale_to_render = r as f64 / obs.n_px as f64;
        let mut cover = Vec::new();
        for b in &obs.mask_boundary {
            let (i, j) = (((b[1] * scale_to_render) as usize).min(r - 1), ((b[0] * scale_to_render) as usize).min(r - 1));
            if body_at(i, j) || outline_px.is_empty() {
                continue;
            }
            if let Some(v) = nearest(&outline_px, *b) {
                cover.push((v, *b));
            }
        }
        // ECON's rules on the body's render against the mask, on the render grid (the mask
        // sampled at the render pixels' centres).
        let (mut mismatch, mut overlap, mut body_area, mut mask_area) = (0usize, 0usize, 0usize, 0usize);
        let to_obs = obs.n_px as f64 / r as f64;
        let obs_index: Vec<usize> = (0..r).map(|i| (((i as f64 + 0.5) * to_obs) as usize).min(obs.n_px - 1)).collect();
        for i in 0..r {
            let row = obs_index[i] * obs.n_px;
            for j in 0..r {
                let body = body_at(i, j);
                let g = obs.mask[row + obs_index[j]];
                mismatch += (body != g) as usize;
                overlap += (body && g) as usize;
                body_area += body as usize;
                mask_area += g as usize;
            }
        }
        let cloth_overlap = mismatch as f64 / mask_area.max(1) as f64;
        let body_overlap = if body_area == 0 { 0.0 } else { overlap as f64 / body_area as f64 };
        let loose = cloth_overlap > options.cloth_overlap_thres;
        let occluded = body_overlap < options.body_overlap_thres;
        let landmarks = obs
            .landmarks
            .iter()
            .map(|l| LandmarkTarget { confidence: if occluded && l.confidence <= 0.95 { 0.0 } else { l.confidence }, ..*l })
            .collect();
        Targets {
            normals,
            outline,
            cover,
            n_mask_boundary: obs.mask_boundary.len(),
            landmarks,
            silhouette_factor: if occluded { 0.0 } else { 1.0 },
            landmark_factor: if loose { options.loose_landmark_factor } else { 1.0 },
            cloth_overlap,
            body_overlap,
            loose,
            occluded,
        }
    }
}

/// Vertices per parallel work item of the visibility pass.
const VERTEX_CHUNK: usize = 2048;

/// The outline vertex nearest to `p` (list sorted by x): scan both ways from `p`'s x until
/// the x distance alone exceeds the best distance.
fn nearest(sorted: &[([f64; 2], u32)], p: [f64; 2]) -> Option<u32> {
    let start = sorted.partition_point(|e| e.0[0] < p[0]);
    let mut best = (f64::INFINITY, None);
    let mut scan = |entries: &mut dyn Iterator<Item = &([f64; 2], u32)>| {
        for e in entries {
            if (e.0[0] - p[0]).powi(2) > best.0 {
                break;
            }
            let d = (e.0[0] - p[0]).powi(2) + (e.0[1] - p[1]).powi(2);
            if d < best.0 {
                best = (d, Some(e.1));
            }
        }
    };
    scan(&mut sorted[start..].iter());
    scan(&mut sorted[..start].iter().rev());
    best.1
}

/// The weighted terms of the objective.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Terms {
    pub normal: f64,
    pub silhouette: f64,
    pub landmarks: f64,
    pub prior: f64,
}

impl Terms {
    pub fn total(&self) -> f64 {
        self.normal + self.silhouette + self.landmarks + self.prior
    }
}

/// Gradients of the data terms with respect to the body's world vertices and keypoints.
pub struct WorldGradient {
    pub vertices: Vec<[f64; 3]>,
    pub keypoints: Vec<[f64; 3]>,
}

const NORMAL_EPS: f64 = 0.02;

fn add3(a: &mut [f64; 3], b: [f64; 3]) {
    for k in 0..3 {
        a[k] += b[k];
    }
}

/// The data terms (no prior) at `state` with fixed `targets`, and their gradient when asked.
pub fn data_terms(
    state: &BodyState<'_>,
    triangles: &[[u32; 3]],
    targets: &Targets,
    obs: &Observations<'_>,
    options: &ObjectiveOptions,
    mut gradient: Option<&mut WorldGradient>,
) -> Terms {
    let mut terms = Terms::default();
    // Normals.
    let wn = options.normal_weight;
    let mut g_sums = gradient.as_ref().map(|_| vec![[0.0f64; 3]; state.world_vertices.len()]);
    for t in &targets.normals {
        let (v, w) = (t.vertex as usize, t.weight);
        let m = state.world_normal_sums[v];
        let l = norm(&m);
        if l == 0.0 {
            continue;
        }
        let n = m.map(|x| x / l);
        let (target, d_target) = t.at(obs.pixel_of(&state.world_vertices[v]));
        let mut g_n = [0.0; 3];
        for c in 0..3 {
            let d = n[c] - target[c];
            let s = (d * d + NORMAL_EPS * NORMAL_EPS).sqrt();
            terms.normal += wn * w * (s - NORMAL_EPS);
            g_n[c] = wn * w * d / s;
        }
        if let Some(g) = gradient.as_deref_mut() {
            // Through the target: the vertex's pixel moves across the normal map.
            let g_px = [0, 1].map(|a| -(0..3).map(|c| g_n[c] * d_target[a][c]).sum::<f64>());
            if g_px != [0.0; 2] {
                add3(&mut g.vertices[v], obs.world_of_pixel_gradient(g_px));
            }
        }
        if let Some(g_sums) = g_sums.as_mut() {
            // n = m/|m|: dL/dm = (I − n nᵀ)/|m| · dL/dn.
            let radial = dot(&g_n, &n);
            add3(&mut g_sums[v], [0, 1, 2].map(|k| (g_n[k] - radial * n[k]) / l));
        }
    }
    if let (Some(g), Some(g_sums)) = (gradient.as_deref_mut(), g_sums.as_ref()) {
        normal_sums_to_positions(&state.world_vertices, triangles, g_sums, &mut g.vertices);
    }
    // Silhouette.
    let ws = options.silhouette_weight * targets.silhouette_factor;
    if ws > 0.0 {
        for &(v, share) in &targets.outline {
            let w_outline = ws * share;
            let p = state.world_vertices[v as usize];
            let px = obs.pixel_of(&p);
            let (phi, grad_phi) = obs.mask_sdf.sample(px[0], px[1]);
            let side = if phi > 0.0 { 1.0 } else { options.silhouette_fill_weight };
            let s = (phi * phi + 1.0).sqrt();
            terms.silhouette += w_outline * side * (s - 1.0);
            if let Some(g) = gradient.as_deref_mut() {
                let k = w_outline * side * phi / s;
                add3(&mut g.vertices[v as usize], obs.world_of_pixel_gradient([k * grad_phi[0], k * grad_phi[1]]));
            }
        }
        let w_cover = if targets.n_mask_boundary == 0 { 0.0 } else { ws * options.silhouette_fill_weight / targets.n_mask_boundary as f64 };
        for &(v, b) in &targets.cover {
            let px = obs.pixel_of(&state.world_vertices[v as usize]);
            let d = [px[0] - b[0], px[1] - b[1]];
            let s = (d[0] * d[0] + d[1] * d[1] + 1.0).sqrt();
            terms.silhouette += w_cover * (s - 1.0);
            if let Some(g) = gradient.as_deref_mut() {
                add3(&mut g.vertices[v as usize], obs.world_of_pixel_gradient([w_cover * d[0] / s, w_cover * d[1] / s]));
            }
        }
    }
    // Landmarks.
    let wl = options.landmark_weight * targets.landmark_factor;
    if wl > 0.0 && !targets.landmarks.is_empty() {
        let w = wl / targets.landmarks.len() as f64;
        let eps = options.landmark_smoothing_px;
        for l in &targets.landmarks {
            if l.confidence == 0.0 {
                continue;
            }
            let px = obs.pixel_of(&state.world_keypoints[l.keypoint]);
            let d = [px[0] - l.pixel[0], px[1] - l.pixel[1]];
            let s = (d[0] * d[0] + d[1] * d[1] + eps * eps).sqrt();
            terms.landmarks += w * l.confidence * (s - eps);
            if let Some(g) = gradient.as_deref_mut() {
                let k = w * l.confidence / s;
                add3(&mut g.keypoints[l.keypoint], obs.world_of_pixel_gradient([k * d[0], k * d[1]]));
            }
        }
    }
    terms
}

/// The gradient of the data terms with respect to the pose, root translation and scale, from
/// their world gradient: per joint the derivative along the model-frame rotation of its
/// subtree about its posed head, mapped through the joint's twist Jacobian.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamGradient {
    /// d/dθ_j for every joint.
    pub rotvecs: Vec<[f64; 3]>,
    pub root_translation: [f64; 3],
    pub scale: f64,
}

pub fn backprop(state: &BodyState<'_>, g: &WorldGradient) -> ParamGradient {
    let pieces = &state.pieces;
    let n_joints = pieces.posed.skinning_transforms.len();
    // A_k = Σ w (u × g_model), B_k = Σ w g_model, u = T_k r (the point moved by bone k).
    let mut a = vec![[0.0f64; 3]; n_joints];
    let mut b = vec![[0.0f64; 3]; n_joints];
    let mut total_model = [0.0f64; 3];
    let mut scale_gradient = 0.0;
    let s = state.scale;
    let to_model = |gw: &[f64; 3]| mtv(&state.model_to_world, gw).map(|x| x * s);
    for (i, gw) in g.vertices.iter().enumerate() {
        if gw.iter().all(|&x| x == 0.0) {
            continue;
        }
        let gm = to_model(gw);
        add3(&mut total_model, gm);
        scale_gradient += dot(gw, &state.world_vertices[i]) / s;
        let r = pieces.skinned_rest_vertices[i].map(|x| x as f64);
        for &(k, w) in &pieces.influences[i] {
            let (k, w) = (k as usize, w as f64);
            let u = pieces.posed.skinning_transforms[k].apply(&r);
            add3(&mut a[k], cross(&u, &gm).map(|x| x * w));
            add3(&mut b[k], gm.map(|x| x * w));
        }
    }
    // Keypoints: vertex combinations spread onto their vertices' bones; joint heads move with
    // their own bone (which does not move them) and every ancestor.
    for (kp, gw) in g.keypoints.iter().enumerate() {
        if gw.iter().all(|&x| x == 0.0) {
            continue;
        }
        let gm = to_model(gw);
        add3(&mut total_model, gm);
        scale_gradient += dot(gw, &state.world_keypoints[kp]) / s;
        match &pieces.keypoint_sources[kp] {
            KeypointSource::Vertices(row) => {
                for &(v, wv) in row {
                    let r = pieces.skinned_rest_vertices[v as usize].map(|x| x as f64);
                    for &(k, w) in &pieces.influences[v as usize] {
                        let (k, w) = (k as usize, w as f64 * wv);
                        let u = pieces.posed.skinning_transforms[k].apply(&r);
                        add3(&mut a[k], cross(&u, &gm).map(|x| x * w));
                        add3(&mut b[k], gm.map(|x| x * w));
                    }
                }
            }
            KeypointSource::Joint(j) => {
                let p = pieces.posed.joints_in_model[*j];
                add3(&mut a[*j], cross(&p, &gm));
                add3(&mut b[*j], gm);
            }
        }
    }
    // Subtree sums: parents precede children.
    let joint_parents = joint_parents_of(pieces);
    for j in (0..n_joints).rev() {
        if let Some(p) = joint_parents[j] {
            let (aj, bj) = (a[j], b[j]);
            add3(&mut a[p], aj);
            add3(&mut b[p], bj);
        }
    }
    let rotvecs = (0..n_joints)
        .map(|j| {
            let head = pieces.posed.joints_in_model[j];
            let c = cross(&head, &b[j]);
            let twist = [a[j][0] - c[0], a[j][1] - c[1], a[j][2] - c[2]];
            mtv(&pieces.twist_jacobians[j], &twist)
        })
        .collect();
    ParamGradient { rotvecs, root_translation: mtv(&pieces.translation_jacobian, &total_model), scale: scale_gradient }
}

/// Parent of each joint as an index (the kinematic tree of the pieces' model).
fn joint_parents_of(pieces: &FitPieces<'_>) -> Vec<Option<usize>> {
    pieces.joint_parents.iter().map(|&p| (p >= 0).then_some(p as usize)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_outline_vertex_matches_brute_force() {
        let mut state = 7u64;
        let mut next = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 * 100.0
        };
        let mut points: Vec<([f64; 2], u32)> = (0..200).map(|k| ([next(), next()], k)).collect();
        points.sort_by(|a, b| a.0[0].total_cmp(&b.0[0]));
        for _ in 0..500 {
            let p = [next() * 1.2 - 10.0, next() * 1.2 - 10.0];
            let d2 = |q: [f64; 2]| (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2);
            let brute = points.iter().min_by(|a, b| d2(a.0).total_cmp(&d2(b.0))).unwrap().1;
            assert_eq!(nearest(&points, p), Some(brute));
        }
        assert_eq!(nearest(&[], [0.0, 0.0]), None);
    }
}
