//! Cutting a mesh where it comes near other surfaces, or where its vertex labels say so:
//! ECON_EX's side completion keeps the body only where the d-BiNI surfaces are absent.

use econ_engine::{Inputs, Node, NodeContext, NodeError, Outputs, ParamProblem, Params, PortSpec};
use econ_types::Mesh;

use crate::bvh::{TriangleBvh, TriangleDistance};
use crate::error::GeometryError;
use crate::topology::{remove_faces_by_vertex_mask, FaceRemoval};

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

#[cfg(test)]
mod tests {
    use super::*;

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
}
