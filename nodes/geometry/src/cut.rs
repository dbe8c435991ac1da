//! Cutting a mesh where it comes near other surfaces, or where its vertex labels say so:
//! ECON_EX's side completion keeps the body only where the d-BiNI surfaces are absent.

use econ_engine::{Inputs, Node, NodeContext, NodeError, Outputs, ParamProblem, Params, PortSpec};
use econ_render::{ScreenMap, Viewpoint};
use econ_types::{Camera, DepthKind, DepthMap, Mesh, Metrics};

use crate::bvh::{TriangleBvh, TriangleDistance};
use crate::error::GeometryError;
use crate::topology::{face_components, keep_faces, remove_faces_by_vertex_mask, FaceRemoval};

/// Removes every face of `mesh` with a vertex closer than `distance` to any of `near`, or with
/// a vertex whose label is in `drop_labels`. Unreferenced vertices go too.
pub fn cut_near(mesh: &Mesh, near: &[&Mesh], distance: f64, drop_labels: &[String]) -> Result<Mesh, GeometryError> {
    let mut remove = vec![false; mesh.positions.len()];
    if let Some(labels) = &mesh.labels {
        let dropped: Vec<bool> = mesh.label_names.iter().map(|n| drop_labels.contains(n)).collect();
        for (r, &l) in remove.iter_mut().zip(labels) {
            *r = dropped.get(l as usize).copied().unwrap_or(false);
        }
    }
    let points: Vec<[f64; 3]> = mesh.positions.iter().map(|p| [p[0] as f64, p[1] as f64, p[2] as f64]).collect();
    for other in near {
        if other.triangles.is_empty() {
            continue;
        }
        let bvh = TriangleBvh::new(other)?;
        for (r, d) in remove.iter_mut().zip(bvh.distances(&points, TriangleDistance::Exact)) {
            *r |= d < distance;
        }
    }
    remove_faces_by_vertex_mask(mesh, &remove, FaceRemoval::AnyVertex)
}

econ_engine::params! {
    /// Params of `mesh.cut_near`.
    pub struct CutNearParams {
        /// Faces with a vertex closer than this to a `near_*` surface are removed (world units;
        /// ECON_EX: 0.02).
        distance: f64 = 0.02,
        /// Vertex labels whose faces are removed (ECON_EX drops face, hands and eyes).
        drop_labels: Vec<String> = vec!["face".into(), "left_hand".into(), "right_hand".into(), "eyes".into()],
    }
}
impl Params for CutNearParams {
    fn validate(&self) -> Vec<ParamProblem> {
        if self.distance.is_finite() && self.distance >= 0.0 {
            vec![]
        } else {
            vec![ParamProblem::new("distance", "must be finite and ≥ 0")]
        }
    }
}

/// `mesh.cut_near`: ECON_EX's completion cut.
pub struct CutNearNode;
impl Node for CutNearNode {
    const KIND: &'static str = "mesh.cut_near";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Removes the faces of `mesh` within `distance` of the `near_*` surfaces or carrying a dropped label (ECON_EX: the body minus face/hands/eyes, cut near the d-BiNI surfaces).";
    type Params = CutNearParams;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<Mesh>("mesh", "mesh to cut (e.g. the estimated body, with region labels)"),
            PortSpec::required::<Mesh>("near_a", "first surface to keep clear of"),
            PortSpec::optional::<Mesh>("near_b", "second surface"),
            PortSpec::optional::<Mesh>("near_c", "third surface"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Mesh>("mesh", "what is left")]
    }
    fn run(&self, _: &NodeContext<'_>, params: &CutNearParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        let mesh = inputs.get::<Mesh>("mesh")?;
        mesh.check().map_err(NodeError::invalid)?;
        let mut near = vec![inputs.get::<Mesh>("near_a")?];
        for port in ["near_b", "near_c"] {
            if let Some(m) = inputs.get_optional::<Mesh>(port)? {
                near.push(m);
            }
        }
        let cut = cut_near(mesh, &near, params.distance, &params.drop_labels).map_err(|e| NodeError::invalid(e.to_string()))?;
        Ok(Outputs::new().with("mesh", cut))
    }
}

/// Checks named depth maps for the front pixel grid of ECON's square orthographic frame: all
/// the size of the first, square and non-empty, holding world Z. Returns the side in pixels.
pub(crate) fn check_front_grid_maps(maps: &[(&str, &DepthMap)]) -> Result<u32, GeometryError> {
    let Some(&(first, reference)) = maps.first() else {
        return Err(GeometryError::InvalidArgument("no depth maps".into()));
    };
    let (width, height) = (reference.width, reference.height);
    for &(what, map) in maps {
        if (map.width, map.height) != (width, height) {
            return Err(GeometryError::InvalidArgument(format!(
                "{what} is {}×{} but {first} is {width}×{height}",
                map.width, map.height
            )));
        }
        if map.kind != DepthKind::WorldZ {
            return Err(GeometryError::InvalidArgument(format!("{what} holds {:?} depths; world Z is needed", map.kind)));
        }
    }
    if width != height || width == 0 {
        return Err(GeometryError::InvalidArgument(format!("the depth maps are {width}×{height}; ECON's square frame is needed")));
    }
    Ok(width)
}

/// The clothed and body depth maps [`cut_covered`] reads: world Z (larger = nearer the front
/// camera) on the front pixel grid of ECON's orthographic frame (the image spans [-1, 1]).
pub struct CoverMaps<'a> {
    pub cloth_front: &'a DepthMap,
    pub cloth_back: &'a DepthMap,
    pub body_front: &'a DepthMap,
    pub body_back: &'a DepthMap,
}

/// Thresholds of [`cut_covered`], in world units.
#[derive(Debug, Clone, Copy)]
pub struct CoverRule {
    /// The clothed surface must lie farther than this beyond the body vertex.
    pub margin: f64,
    /// A body vertex counts as visible when it is within this of the body's own render.
    pub visibility_tolerance: f64,
    /// Also remove the pieces left that lie wholly inside the clothed volume.
    pub drop_enclosed_pieces: bool,
    /// Also remove body vertices that lie more than this in front of the clothed front surface
    /// or behind the clothed back surface (over the 3×3 pixels around their projection): the
    /// images see through the place they claim, so the fitted body is wrong there. 0 = off.
    pub outside_margin: f64,
}

/// What [`cut_covered`] removed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CoverReport {
    pub n_covered_vertices: usize,
    pub n_enclosed_pieces: usize,
    pub n_faces_removed: usize,
}

/// Removes the body under loose clothing. A vertex goes when it is the body's visible surface
/// from the front (back) camera and the clothed front (back) surface lies more than `margin`
/// beyond it over the 3×3 pixels around its projection, with the other clothed surface on its
/// far side. Body surfaces hidden by the body itself (a torso behind an arm) stay: the clothed
/// maps do not see them either, and they fill what the 2.5D surfaces miss. Then, with
/// `drop_enclosed_pieces`, every connected piece left whose vertices all project inside both
/// clothed maps, more than `margin` behind the front and before the back surface, goes too
/// (e.g. inner thighs under a skirt). With `outside_margin` > 0, vertices outside the clothed
/// depth interval of their pixel by more than that go as well (a limb the body fit placed at
/// another depth than the images show it, which the completion would keep beside the
/// integrated one).
pub fn cut_covered(mesh: &Mesh, maps: &CoverMaps<'_>, rule: CoverRule) -> Result<(Mesh, CoverReport), GeometryError> {
    let width = check_front_grid_maps(&[
        ("cloth_front", maps.cloth_front),
        ("cloth_back", maps.cloth_back),
        ("body_front", maps.body_front),
        ("body_back", maps.body_back),
    ])?;
    let height = width;
    // The renders' own front view of ECON's frame, so a vertex lands on the pixel that drew it.
    let screen = ScreenMap::new(&Camera::orthographic(width), Viewpoint::Front)
        .map_err(|e| GeometryError::InvalidArgument(format!("the depth maps' frame: {e}")))?;
    let at = |map: &DepthMap, i: i64, j: i64| -> f64 {
        if i < 0 || j < 0 || i >= width as i64 || j >= height as i64 {
            f64::NAN
        } else {
            map.depth[(j as usize) * width as usize + i as usize] as f64
        }
    };
    let pixel_of = |p: [f32; 3]| -> (i64, i64) {
        let v = screen.project(p);
        (v.sx.floor() as i64, v.sy.floor() as i64)
    };
    // The nearest (farthest) clothed front (back) depth over the 3×3 block; NaN when any of it
    // is outside the clothing.
    let block = |map: &DepthMap, i: i64, j: i64, nearest: bool| -> f64 {
        let mut best = if nearest { f64::NEG_INFINITY } else { f64::INFINITY };
        for dj in -1..=1 {
            for di in -1..=1 {
                let d = at(map, i + di, j + dj);
                if d.is_nan() {
                    return f64::NAN;
                }
                best = if nearest { best.max(d) } else { best.min(d) };
            }
        }
        best
    };
    let mut remove = vec![false; mesh.positions.len()];
    for (r, p) in remove.iter_mut().zip(&mesh.positions) {
        let (i, j) = pixel_of(*p);
        let z = p[2] as f64;
        let (front, back) = (at(maps.cloth_front, i, j), at(maps.cloth_back, i, j));
        if front.is_nan() || back.is_nan() {
            continue;
        }
        let seen_from_front = z >= at(maps.body_front, i, j) - rule.visibility_tolerance;
        let seen_from_back = z <= at(maps.body_back, i, j) + rule.visibility_tolerance;
        // Comparisons with NaN are false: a vertex off the body renders stays.
        let covered_front = seen_from_front && block(maps.cloth_front, i, j, false) > z + rule.margin && back < z;
        let covered_back = seen_from_back && block(maps.cloth_back, i, j, true) < z - rule.margin && front > z;
        // In front of the nearest clothed front depth around it, or behind the farthest back one.
        let outside = rule.outside_margin > 0.0
            && (z > block(maps.cloth_front, i, j, true) + rule.outside_margin
                || z < block(maps.cloth_back, i, j, false) - rule.outside_margin);
        *r = covered_front || covered_back || outside;
    }
    let n_covered_vertices = remove.iter().filter(|&&r| r).count();
    let mut cut = remove_faces_by_vertex_mask(mesh, &remove, FaceRemoval::AnyVertex)?;
    let mut n_enclosed_pieces = 0;
    if rule.drop_enclosed_pieces && !cut.triangles.is_empty() {
        let enclosed_vertex: Vec<bool> = cut
            .positions
            .iter()
            .map(|p| {
                let (i, j) = pixel_of(*p);
                let z = p[2] as f64;
                at(maps.cloth_back, i, j) + rule.margin < z && z < at(maps.cloth_front, i, j) - rule.margin
            })
            .collect();
        let (piece_of_face, n_pieces) = face_components(&cut);
        let mut enclosed = vec![true; n_pieces];
        for (t, &piece) in cut.triangles.iter().zip(&piece_of_face) {
            if !t.iter().all(|&v| enclosed_vertex[v as usize]) {
                enclosed[piece as usize] = false;
            }
        }
        n_enclosed_pieces = enclosed.iter().filter(|&&e| e).count();
        if n_enclosed_pieces > 0 {
            let keep: Vec<bool> = piece_of_face.iter().map(|&c| !enclosed[c as usize]).collect();
            cut = keep_faces(&cut, &keep);
        }
    }
    let report = CoverReport { n_covered_vertices, n_enclosed_pieces, n_faces_removed: mesh.triangles.len() - cut.triangles.len() };
    Ok((cut, report))
}

econ_engine::params! {
    /// Params of `mesh.cut_covered`.
    pub struct CutCoveredParams {
        /// A visible body vertex goes when the clothed surface lies farther than this beyond it
        /// (world units; 0.04 = 10 px at 512², twice ECON_EX's proximity cut).
        margin: f64 = 0.04,
        /// A body vertex is visible when it lies within this of the body's own render (world
        /// units).
        visibility_tolerance: f64 = 0.01,
        /// Also remove the pieces left wholly between the clothed front and back surfaces, more
        /// than `margin` from both along the view axis.
        drop_enclosed_pieces: bool = false,
        /// Also remove the body vertices that lie more than this in front of the clothed front surface or behind
        /// the clothed back surface (world units; the images see through where they are: a limb the fit put at
        /// another depth, which would stand beside the integrated one). 0 = off.
        outside_margin: f64 = 0.0,
    }
}
impl Params for CutCoveredParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut problems = vec![];
        for (field, value) in
            [("margin", self.margin), ("visibility_tolerance", self.visibility_tolerance), ("outside_margin", self.outside_margin)]
        {
            if !(value.is_finite() && value >= 0.0) {
                problems.push(ParamProblem::new(field, "must be finite and ≥ 0"));
            }
        }
        problems
    }
}

/// `mesh.cut_covered`: the body under loose clothing leaves ECON_EX's completion.
pub struct CutCoveredNode;
impl Node for CutCoveredNode {
    const KIND: &'static str = "mesh.cut_covered";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Removes the body where loose clothing covers it: vertices the body's own renders see, with \
        the clothed d-BiNI surface more than `margin` beyond them, and the pieces left wholly inside the clothed volume \
        (not in ECON, which keeps the legs under a skirt; measured in docs/ablation.md).";
    type Params = CutCoveredParams;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<Mesh>("mesh", "the body to cut (e.g. ECON_EX's completion)"),
            PortSpec::required::<DepthMap>("cloth_front", "clothed front depth, world Z on the front grid (d-BiNI)"),
            PortSpec::required::<DepthMap>("cloth_back", "clothed back depth, world Z on the front grid (d-BiNI)"),
            PortSpec::required::<DepthMap>("body_front", "the body's front render depth, world Z"),
            PortSpec::required::<DepthMap>("body_back", "the body's back render depth, world Z on the front grid"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<Mesh>("mesh", "what is left"),
            PortSpec::required::<Metrics>("stats", "n_covered_vertices, n_enclosed_pieces, n_faces_removed"),
        ]
    }
    fn run(&self, _: &NodeContext<'_>, params: &CutCoveredParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        let mesh = inputs.get::<Mesh>("mesh")?;
        mesh.check().map_err(NodeError::invalid)?;
        let maps = CoverMaps {
            cloth_front: inputs.get::<DepthMap>("cloth_front")?,
            cloth_back: inputs.get::<DepthMap>("cloth_back")?,
            body_front: inputs.get::<DepthMap>("body_front")?,
            body_back: inputs.get::<DepthMap>("body_back")?,
        };
        let rule = CoverRule {
            margin: params.margin,
            visibility_tolerance: params.visibility_tolerance,
            drop_enclosed_pieces: params.drop_enclosed_pieces,
            outside_margin: params.outside_margin,
        };
        let (cut, report) = cut_covered(mesh, &maps, rule).map_err(|e| NodeError::invalid(e.to_string()))?;
        let mut stats = Metrics::default();
        stats.insert("n_covered_vertices", report.n_covered_vertices as f64);
        stats.insert("n_enclosed_pieces", report.n_enclosed_pieces as f64);
        stats.insert("n_faces_removed", report.n_faces_removed as f64);
        Ok(Outputs::new().with("mesh", cut).with("stats", stats))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::topology::concat;

    fn strip(z: f32, n: usize) -> Mesh {
        // A row of unit squares along x at height z.
        let mut positions = Vec::new();
        let mut triangles = Vec::new();
        for i in 0..=n {
            positions.push([i as f32, 0.0, z]);
            positions.push([i as f32, 1.0, z]);
        }
        for i in 0..n as u32 {
            let (a, b, c, d) = (2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 3);
            triangles.push([a, c, d]);
            triangles.push([a, d, b]);
        }
        Mesh::new(positions, triangles)
    }

    #[test]
    fn faces_near_another_surface_or_with_dropped_labels_are_removed() {
        let mut mesh = strip(0.0, 4);
        // Vertices 8 and 9 (x = 4) are "hand".
        mesh.label_names = vec!["skin".into(), "left_hand".into()];
        let mut labels = vec![0u16; mesh.positions.len()];
        labels[8] = 1;
        labels[9] = 1;
        mesh.labels = Some(labels);
        // A small patch 0.01 above x ∈ [0, 1]: the first square is within 0.02.
        let mut near = strip(0.01, 1);
        near.positions.iter_mut().for_each(|p| p[0] *= 0.5);
        let cut = cut_near(&mesh, &[&near], 0.02, &["left_hand".to_string()]).unwrap();
        // Square 0 (within 0.02 of the patch) and square 3 (hand vertices at x = 4) go;
        // squares 1 and 2 (x ∈ [1, 3]) stay.
        let xs: Vec<f32> = cut.triangles.iter().flat_map(|t| t.iter().map(|&v| cut.positions[v as usize][0])).collect();
        assert_eq!(cut.triangles.len(), 4, "{xs:?}");
        assert!(xs.iter().all(|&x| (1.0..=3.0).contains(&x)), "{xs:?}");
    }

    /// A `size`² grid of world-Z depths (ECON's frame: pixel (i, j) covers x ∈ [-1 + 2i/size, …],
    /// y from the top), `value(x, y)` at the pixel centres, NaN where it returns NaN.
    fn depth_map(size: u32, value: impl Fn(f64, f64) -> f64) -> DepthMap {
        let mut map = DepthMap::new(size, size, DepthKind::WorldZ);
        for j in 0..size {
            for i in 0..size {
                let x = -1.0 + (i as f64 + 0.5) * 2.0 / size as f64;
                let y = 1.0 - (j as f64 + 0.5) * 2.0 / size as f64;
                map.depth[(j * size + i) as usize] = value(x, y) as f32;
            }
        }
        map
    }

    /// A flat square facing the camera at depth `z`, centred on (cx, cy), side `side`, 4×4 quads.
    fn square(cx: f32, cy: f32, side: f32, z: f32) -> Mesh {
        let n = 4;
        let mut positions = Vec::new();
        let mut triangles = Vec::new();
        for b in 0..=n {
            for a in 0..=n {
                let x = cx - side / 2.0 + side * a as f32 / n as f32;
                let y = cy - side / 2.0 + side * b as f32 / n as f32;
                positions.push([x, y, z]);
            }
        }
        for b in 0..n as u32 {
            for a in 0..n as u32 {
                let v = b * (n as u32 + 1) + a;
                triangles.push([v, v + 1, v + n as u32 + 2]);
                triangles.push([v, v + n as u32 + 2, v + n as u32 + 1]);
            }
        }
        Mesh::new(positions, triangles)
    }

    /// The scene: a body "leg" (square at z = 0, x around −0.5) under a loose "skirt" whose front
    /// lies 0.1 before and back 0.1 behind it; a body "torso" (square at z = 0, x around +0.5) in a
    /// tight shirt 0.01 before it; and a hidden body piece (square at z = −0.05 around (0.5,
    /// −0.5)) behind a body "arm" at z = 0.05, the cloth front 0.06 (the arm's sleeve).
    fn scene() -> (Mesh, [DepthMap; 4]) {
        let leg = square(-0.5, 0.5, 0.3, 0.0);
        let torso = square(0.5, 0.5, 0.3, 0.0);
        let hidden = square(0.5, -0.5, 0.3, -0.05);
        let body = concat(&[&leg, &torso, &hidden]);
        // One depth per region (leg, torso, hidden piece), NaN elsewhere.
        let regions = |[leg, torso, hidden]: [f64; 3]| {
            let inside = |x: f64, y: f64, cx: f64, cy: f64| (x - cx).abs() < 0.25 && (y - cy).abs() < 0.25;
            depth_map(64, move |x, y| {
                if inside(x, y, -0.5, 0.5) {
                    leg
                } else if inside(x, y, 0.5, 0.5) {
                    torso
                } else if inside(x, y, 0.5, -0.5) {
                    hidden
                } else {
                    f64::NAN
                }
            })
        };
        let cloth_front = regions([0.1, 0.01, 0.06]);
        let cloth_back = regions([-0.1, -0.2, -0.2]);
        // The body's renders: the arm (0.05) hides the piece behind it from the front.
        let body_front = regions([0.0, 0.0, 0.05]);
        let body_back = regions([-0.02, -0.15, -0.15]);
        (body, [cloth_front, cloth_back, body_front, body_back])
    }

    fn maps(m: &[DepthMap; 4]) -> CoverMaps<'_> {
        CoverMaps { cloth_front: &m[0], cloth_back: &m[1], body_front: &m[2], body_back: &m[3] }
    }

    const RULE: CoverRule = CoverRule { margin: 0.04, visibility_tolerance: 0.01, drop_enclosed_pieces: false, outside_margin: 0.0 };

    #[test]
    fn the_body_under_loose_clothing_goes_and_tight_or_hidden_body_stays() {
        let (body, m) = scene();
        let (cut, report) = cut_covered(&body, &maps(&m), RULE).unwrap();
        // The leg square is 25 vertices, all covered; the torso's and the hidden piece's 50 stay.
        assert_eq!(report.n_covered_vertices, 25);
        assert_eq!(report.n_enclosed_pieces, 0);
        assert_eq!(report.n_faces_removed, 32);
        assert_eq!(cut.positions.len(), 50);
        assert!(cut.positions.iter().all(|p| p[0] > 0.0), "only the leg (x < 0) goes");
        // A margin beyond the skirt's 0.1 keeps the leg too.
        let (kept, report) = cut_covered(&body, &maps(&m), CoverRule { margin: 0.11, ..RULE }).unwrap();
        assert_eq!((kept.triangles.len(), report.n_covered_vertices), (body.triangles.len(), 0));
    }

    #[test]
    fn enclosed_pieces_go_only_when_asked() {
        let (body, m) = scene();
        // The hidden piece lies 0.11 behind the sleeve and 0.15 before the back: enclosed.
        let (cut, report) = cut_covered(&body, &maps(&m), CoverRule { drop_enclosed_pieces: true, ..RULE }).unwrap();
        assert_eq!(report.n_enclosed_pieces, 1);
        assert_eq!(cut.positions.len(), 25);
        assert!(cut.positions.iter().all(|p| p[1] > 0.0 && p[0] > 0.0), "only the torso stays");
    }

    #[test]
    fn body_outside_the_clothed_depth_interval_goes_only_when_asked() {
        let (mut body, m) = scene();
        // The torso square moved 0.1 toward the front camera: 0.09 in front of its shirt, where
        // the front image sees the shirt, so the fitted body is wrong there.
        for p in body.positions.iter_mut().filter(|p| p[0] > 0.0 && p[1] > 0.0) {
            p[2] = 0.1;
        }
        let (_, report) = cut_covered(&body, &maps(&m), RULE).unwrap();
        assert_eq!(report.n_covered_vertices, 25, "off: only the leg under the skirt goes");
        let (cut, report) = cut_covered(&body, &maps(&m), CoverRule { outside_margin: 0.04, ..RULE }).unwrap();
        assert_eq!(report.n_covered_vertices, 50, "the leg and the displaced torso go");
        assert!(cut.positions.iter().all(|p| p[1] < 0.0), "only the hidden piece stays");
        // A margin beyond the 0.09 keeps the torso.
        let (_, report) = cut_covered(&body, &maps(&m), CoverRule { outside_margin: 0.1, ..RULE }).unwrap();
        assert_eq!(report.n_covered_vertices, 25);
    }

    #[test]
    fn mismatched_or_non_world_maps_are_errors() {
        let (body, mut m) = scene();
        m[3] = DepthMap::new(32, 32, DepthKind::WorldZ);
        let e = cut_covered(&body, &maps(&m), RULE).unwrap_err().to_string();
        assert!(e.contains("body_back is 32×32"), "{e}");
        let (_, mut m) = scene();
        m[1].kind = DepthKind::AxialPx;
        let e = cut_covered(&body, &maps(&m), RULE).unwrap_err().to_string();
        assert!(e.contains("cloth_back") && e.contains("world Z"), "{e}");
    }
}
