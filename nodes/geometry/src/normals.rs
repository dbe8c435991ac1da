//! Per-vertex normals from face normals, weighted by face area or by the corner angle.

use econ_types::Mesh;

use crate::vec3::{add, cross, dot, norm, normalize, scale, sub, to_f32, to_f64, V3};

/// How face normals are weighted when summed at a vertex.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NormalWeighting {
    /// Each face counts with its area (the sum of un-normalised cross products).
    Area,
    /// Each face counts with its interior angle at the vertex (Thürmer & Wüthrich 1998).
    Angle,
}

/// Unit normals per vertex, in the mesh's frame. Vertices without faces (or whose faces
/// cancel) get the zero vector.
pub fn vertex_normals(mesh: &Mesh, weighting: NormalWeighting) -> Vec<[f32; 3]> {
    let mut sums: Vec<V3> = vec![[0.0; 3]; mesh.positions.len()];
    for t in &mesh.triangles {
        let p = t.map(|v| to_f64(mesh.positions[v as usize]));
        let face_cross = cross(sub(p[1], p[0]), sub(p[2], p[0]));
        match weighting {
            NormalWeighting::Area => {
                for &v in t {
                    sums[v as usize] = add(sums[v as usize], face_cross);
                }
            }
            NormalWeighting::Angle => {
                let unit = normalize(face_cross);
                for corner in 0..3 {
                    let e1 = sub(p[(corner + 1) % 3], p[corner]);
                    let e2 = sub(p[(corner + 2) % 3], p[corner]);
                    let denominator = norm(e1) * norm(e2);
                    if denominator <= 0.0 {
                        continue;
                    }
                    let angle_rad = (dot(e1, e2) / denominator).clamp(-1.0, 1.0).acos();
                    let v = t[corner] as usize;
                    sums[v] = add(sums[v], scale(unit, angle_rad));
                }
            }
        }
    }
    sums.into_iter().map(|s| to_f32(normalize(s))).collect()
}

/// Unit face normals (zero for degenerate faces).
pub fn face_normals(mesh: &Mesh) -> Vec<[f32; 3]> {
    mesh.triangles
        .iter()
        .map(|t| {
            let p = t.map(|v| to_f64(mesh.positions[v as usize]));
            to_f32(normalize(cross(sub(p[1], p[0]), sub(p[2], p[0]))))
        })
        .collect()
}
