//! Area-weighted vertex normals, as the renderer interpolates them (PyTorch3D's
//! `verts_normals_padded`, which ECON renders).

use econ_types::Mesh;

/// Unit per-vertex normals: the sum of the (unnormalised, i.e. twice-area-weighted) normals of
/// the incident triangles, normalised. Vertices without a non-degenerate triangle get a zero
/// normal. Triangles indexing past the vertices are ignored.
pub fn area_weighted_vertex_normals(mesh: &Mesh) -> Vec<[f64; 3]> {
    let n_vertices = mesh.positions.len();
    let mut sum = vec![[0.0f64; 3]; n_vertices];
    for tri in &mesh.triangles {
        if tri.iter().any(|&v| v as usize >= n_vertices) {
            continue;
        }
        let [a, b, c] = tri.map(|v| mesh.positions[v as usize].map(|x| x as f64));
        let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let face_normal = [e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]];
        for &v in tri {
            for k in 0..3 {
                sum[v as usize][k] += face_normal[k];
            }
        }
    }
    for n in &mut sum {
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if len > 0.0 && len.is_finite() {
            *n = n.map(|x| x / len);
        } else {
            *n = [0.0; 3];
        }
    }
    sum
}
