//! Laplacian and Taubin (λ|μ) smoothing with uniform (umbrella) weights over mesh edges.

use econ_types::Mesh;

use crate::error::{check_mesh, GeometryError};

/// Unique neighbours of each vertex, in compressed rows (sorted within a row).
pub(crate) fn vertex_neighbours(mesh: &Mesh) -> (Vec<u32>, Vec<u32>) {
    let n = mesh.positions.len();
    let mut pairs: Vec<(u32, u32)> = Vec::with_capacity(mesh.triangles.len() * 6);
    for t in &mesh.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            if a != b {
                pairs.push((a, b));
                pairs.push((b, a));
            }
        }
    }
    pairs.sort_unstable();
    pairs.dedup();
    let mut row_start = vec![0u32; n + 1];
    for &(a, _) in &pairs {
        row_start[a as usize + 1] += 1;
    }
    for i in 0..n {
        row_start[i + 1] += row_start[i];
    }
    (row_start, pairs.into_iter().map(|(_, b)| b).collect())
}

fn umbrella_step(positions: &mut [[f32; 3]], row_start: &[u32], neighbours: &[u32], factor: f32) {
    let previous = positions.to_vec();
    for (v, p) in positions.iter_mut().enumerate() {
        let row = &neighbours[row_start[v] as usize..row_start[v + 1] as usize];
        if row.is_empty() {
            continue;
        }
        let mut mean = [0.0f64; 3];
        for &w in row {
            for a in 0..3 {
                mean[a] += previous[w as usize][a] as f64;
            }
        }
        for a in 0..3 {
            let m = mean[a] / row.len() as f64;
            p[a] = (previous[v][a] as f64 + factor as f64 * (m - previous[v][a] as f64)) as f32;
        }
    }
}

/// `iterations` steps of `p ← p + λ·(mean of neighbours − p)`. Shrinks the mesh.
pub fn laplacian_smooth(mesh: &Mesh, iterations: usize, lambda: f32) -> Result<Mesh, GeometryError> {
    check_mesh(mesh)?;
    if !(lambda > 0.0 && lambda <= 1.0) {
        return Err(GeometryError::arg(format!("lambda must be in (0, 1], got {lambda}")));
    }
    let (row_start, neighbours) = vertex_neighbours(mesh);
    let mut out = mesh.clone();
    for _ in 0..iterations {
        umbrella_step(&mut out.positions, &row_start, &neighbours, lambda);
    }
    out.normals = None;
    Ok(out)
}

/// Taubin's λ|μ smoothing (SIGGRAPH 1995): alternating steps with `λ > 0` and `μ < −λ`
/// (e.g. 0.5 / −0.53), which smooths without the shrinking of plain Laplacian smoothing.
pub fn taubin_smooth(mesh: &Mesh, iterations: usize, lambda: f32, mu: f32) -> Result<Mesh, GeometryError> {
    check_mesh(mesh)?;
    if !(lambda > 0.0 && lambda <= 1.0) {
        return Err(GeometryError::arg(format!("lambda must be in (0, 1], got {lambda}")));
    }
    if !(mu < -lambda && mu >= -1.0) {
        return Err(GeometryError::arg(format!("mu must be in [-1, -lambda), got {mu}")));
    }
    let (row_start, neighbours) = vertex_neighbours(mesh);
    let mut out = mesh.clone();
    for _ in 0..iterations {
        umbrella_step(&mut out.positions, &row_start, &neighbours, lambda);
        umbrella_step(&mut out.positions, &row_start, &neighbours, mu);
    }
    out.normals = None;
    Ok(out)
}
