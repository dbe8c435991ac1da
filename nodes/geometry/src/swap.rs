//! ECON's hand/face replacement (reference §7): the parts of the estimated body named by its
//! region labels replace what the normal integration made of them. The integrated surfaces
//! lose their vertices near a part — only where the nearest body vertex belongs to that part,
//! so a hand resting on a hip does not cut the hip — and the part meshes are handed on to be
//! fused with the rest.

use econ_engine::{Inputs, Node, NodeContext, NodeError, Outputs, ParamProblem, Params, PortSpec};
use econ_types::Mesh;

use crate::bvh::{TriangleBvh, TriangleDistance};
use crate::error::GeometryError;
use crate::topology::{concat, keep_faces, remove_faces_by_vertex_mask, FaceRemoval};

/// One body part to swap in: the body labels that make it and how close to it the
/// integrated surfaces are cut.
#[derive(Debug, Clone, PartialEq)]
pub struct SwapPart {
    pub labels: Vec<String>,
    pub distance: f64,
}

impl SwapPart {
    /// ECON's parts by name: `hand` (both hands, 0.08) and `face` (0.06).
    pub fn named(name: &str, hand_distance: f64, face_distance: f64) -> Option<SwapPart> {
        match name {
            "hand" => Some(SwapPart { labels: vec!["left_hand".into(), "right_hand".into()], distance: hand_distance }),
            "face" => Some(SwapPart { labels: vec!["face".into()], distance: face_distance }),
            _ => None,
        }
    }
}

fn label_mask(body: &Mesh, labels: &[String]) -> Vec<bool> {
    let Some(vertex_labels) = &body.labels else { return vec![false; body.positions.len()] };
    let wanted: Vec<bool> = body.label_names.iter().map(|n| labels.contains(n)).collect();
    vertex_labels.iter().map(|&l| wanted.get(l as usize).copied().unwrap_or(false)).collect()
}

/// The faces of `body` with at least one vertex labelled as in `labels` (ECON's
/// `apply_vertex_mask`), unreferenced vertices dropped.
pub fn select_part(body: &Mesh, labels: &[String]) -> Mesh {
    let in_part = label_mask(body, labels);
    let keep: Vec<bool> = body.triangles.iter().map(|t| t.iter().any(|&v| in_part[v as usize])).collect();
    keep_faces(body, &keep)
}

/// Removes from `surface` every vertex (and its faces) closer than `part.distance` to the
/// part's mesh whose nearest body point lies on a triangle with a corner in the part — ECON's
/// `part_removal` (it asks the nearest body vertex; here the corners of the nearest body
/// triangle, exact rather than nearest-vertex).
pub fn remove_near_part(surface: &Mesh, body: &Mesh, body_bvh: &TriangleBvh, part: &SwapPart, part_mesh: &Mesh) -> Result<Mesh, GeometryError> {
    if part_mesh.triangles.is_empty() || surface.positions.is_empty() {
        return Ok(surface.clone());
    }
    let in_part = label_mask(body, &part.labels);
    let part_bvh = TriangleBvh::new(part_mesh)?;
    let points: Vec<[f64; 3]> = surface.positions.iter().map(|p| p.map(|x| x as f64)).collect();
    let near_part = part_bvh.distances(&points, TriangleDistance::Exact);
    let remove: Vec<bool> = points
        .iter()
        .zip(&near_part)
        .map(|(&p, &d)| {
            d < part.distance && {
                let nearest = body_bvh.closest_point(p, TriangleDistance::Exact);
                body.triangles[nearest.face_idx as usize].iter().any(|&v| in_part[v as usize])
            }
        })
        .collect();
    remove_faces_by_vertex_mask(surface, &remove, FaceRemoval::AnyVertex)
}

econ_engine::params! {
    /// Params of `mesh.swap_parts`.
    pub struct SwapPartsParams {
        /// Body parts to swap in: `hand`, `face` (ECON: `["hand"]`; empty = no swap, the
        /// surfaces pass through and `parts` is empty).
        parts: Vec<String> = vec!["hand".to_string()],
        /// Cut radius around the hands (ECON `hand_thres`, world units).
        hand_distance: f64 = 0.08,
        /// Cut radius around the face (ECON `face_thres`, world units).
        face_distance: f64 = 0.06,
    }
}

impl Params for SwapPartsParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut problems = Vec::new();
        for (i, p) in self.parts.iter().enumerate() {
            if SwapPart::named(p, 0.0, 0.0).is_none() {
                problems.push(ParamProblem::new(format!("parts[{i}]"), format!("`{p}` is not `hand` or `face`")));
            }
        }
        for (field, d) in [("hand_distance", self.hand_distance), ("face_distance", self.face_distance)] {
            if !(d.is_finite() && d >= 0.0) {
                problems.push(ParamProblem::new(field, "must be a non-negative distance"));
            }
        }
        problems
    }
}

/// `mesh.swap_parts`: ECON's hand/face replacement.
pub struct SwapPartsNode;

impl Node for SwapPartsNode {
    const KIND: &'static str = "mesh.swap_parts";
    const VERSION: u32 = 1;
    const DOC: &'static str = "ECON's hand/face swap: cuts the integrated front/back surfaces near the body's hand (0.08) and face (0.06) parts, only where the nearest body point belongs to the part, and outputs the parts to fuse in their place.";
    type Params = SwapPartsParams;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<Mesh>("front", "front surface (d-BiNI)"),
            PortSpec::required::<Mesh>("back", "back surface (d-BiNI)"),
            PortSpec::required::<Mesh>("body", "estimated body with region labels (left_hand, right_hand, face, …)"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<Mesh>("front", "front surface without the swapped parts"),
            PortSpec::required::<Mesh>("back", "back surface without the swapped parts"),
            PortSpec::required::<Mesh>("parts", "the body parts to fuse in (empty when `parts` is empty)"),
        ]
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &SwapPartsParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        let (front, back, body) = (inputs.get::<Mesh>("front")?, inputs.get::<Mesh>("back")?, inputs.get::<Mesh>("body")?);
        for m in [front, back, body] {
            m.check().map_err(NodeError::invalid)?;
        }
        let parts: Vec<SwapPart> = params
            .parts
            .iter()
            .filter_map(|p| SwapPart::named(p, params.hand_distance, params.face_distance))
            .collect();
        if !parts.is_empty() && body.labels.is_none() {
            return Err(NodeError::invalid("the body mesh has no region labels to find its parts by"));
        }
        let (mut front, mut back) = (front.clone(), back.clone());
        let mut part_meshes = Vec::new();
        if !parts.is_empty() {
            let body_bvh = TriangleBvh::new(body).map_err(|e| NodeError::invalid(e.to_string()))?;
            // ECON's order: face first, then hands.
            let mut ordered = parts.clone();
            ordered.sort_by_key(|p| !p.labels.iter().any(|l| l == "face"));
            for part in &ordered {
                ctx.check_cancelled()?;
                let part_mesh = select_part(body, &part.labels);
                if part_mesh.triangles.is_empty() {
                    return Err(NodeError::invalid(format!("the body has no vertices labelled {:?}", part.labels)));
                }
                front = remove_near_part(&front, body, &body_bvh, part, &part_mesh).map_err(|e| NodeError::invalid(e.to_string()))?;
                back = remove_near_part(&back, body, &body_bvh, part, &part_mesh).map_err(|e| NodeError::invalid(e.to_string()))?;
                part_meshes.push(part_mesh);
            }
        }
        let parts_mesh = concat(&part_meshes.iter().collect::<Vec<_>>());
        Ok(Outputs::new().with("front", front).with("back", back).with("parts", parts_mesh))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A row of unit squares along x at height z, with labels per column of vertices.
    fn strip(z: f32, n: usize, hand_from_col: usize) -> Mesh {
        let mut positions = Vec::new();
        let mut triangles = Vec::new();
        let mut labels = Vec::new();
        for i in 0..=n {
            positions.push([i as f32, 0.0, z]);
            positions.push([i as f32, 1.0, z]);
            labels.extend([(i >= hand_from_col) as u16; 2]);
        }
        for i in 0..n as u32 {
            let (a, b, c, d) = (2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 3);
            triangles.push([a, c, d]);
            triangles.push([a, d, b]);
        }
        let mut mesh = Mesh::new(positions, triangles);
        mesh.label_names = vec!["skin".into(), "left_hand".into()];
        mesh.labels = Some(labels);
        mesh
    }

    #[test]
    fn the_surface_loses_only_what_lies_near_the_part_and_over_it() {
        // Body: 6 squares at z = 0, hand from column 4 on (faces of squares 3..6 touch it).
        let body = strip(0.0, 6, 4);
        let part = SwapPart::named("hand", 0.5, 0.0).unwrap();
        let part_mesh = select_part(&body, &part.labels);
        assert_eq!(part_mesh.triangles.len(), 6, "squares 3, 4, 5 have a hand vertex");
        // The surface floats 0.3 above the body, shifted to x = 0.9, 1.9, …, 5.9. The vertex at
        // 2.9 is within 0.5 of the part (0.32) but over square 2, which has no hand corner: it
        // stays. From 3.9 on the vertices lie over hand triangles: they go.
        let mut surface = strip(0.3, 5, 99);
        surface.positions.iter_mut().for_each(|p| p[0] += 0.9);
        let bvh = TriangleBvh::new(&body).unwrap();
        let cut = remove_near_part(&surface, &body, &bvh, &part, &part_mesh).unwrap();
        let max_x = cut.positions.iter().map(|p| p[0]).fold(f32::MIN, f32::max);
        assert!((max_x - 2.9).abs() < 1e-6, "{max_x}");
        assert_eq!(cut.triangles.len(), 4);
        // With a radius too small to reach, nothing goes.
        let far = SwapPart { distance: 0.1, ..part };
        assert_eq!(remove_near_part(&surface, &body, &bvh, &far, &part_mesh).unwrap().triangles.len(), 10);
    }
}
