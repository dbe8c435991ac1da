//! Voxelisation of a triangle mesh into an occupancy grid: surface voxels plus a solid
//! interior found by ray parity along the three axes with a majority vote, which tolerates
//! small holes (a ray through a hole sees an odd number of crossings and abstains).

use econ_types::{Mesh, VoxelGrid};
use rayon::prelude::*;

use crate::error::{check_mesh, GeometryError};

/// Where and how finely to voxelise.
#[derive(Debug, Clone, PartialEq)]
pub struct VoxelizeOptions {
    /// Cells along x, y, z.
    pub dims: [u32; 3],
    /// World box covered by the grid (cell-centred values, as [`VoxelGrid`]).
    pub min: [f32; 3],
    pub max: [f32; 3],
}

/// Occupancy grid of a mesh: 1 for cells inside or touched by the surface, 0 outside.
pub fn voxelize(mesh: &Mesh, options: &VoxelizeOptions) -> Result<VoxelGrid, GeometryError> {
    check_mesh(mesh)?;
    let dims = options.dims.map(|d| d as usize);
    if dims.iter().any(|&d| d == 0 || d > 4096) {
        return Err(GeometryError::arg(format!("grid dims must be in 1..=4096, got {:?}", options.dims)));
    }
    if (0..3).any(|a| !(options.max[a] > options.min[a]) || !options.min[a].is_finite() || !options.max[a].is_finite()) {
        return Err(GeometryError::arg("grid box must have max > min on every axis"));
    }
    let n_cells = dims[0] * dims[1] * dims[2];
    let spacing: [f64; 3] = std::array::from_fn(|a| (options.max[a] - options.min[a]) as f64 / dims[a] as f64);
    // Vertices in continuous cell coordinates: cell centre (i, j, k) is at integer (i, j, k).
    let cell_coords: Vec<[f64; 3]> = mesh
        .positions
        .iter()
        .map(|p| std::array::from_fn(|a| (p[a] as f64 - options.min[a] as f64) / spacing[a] - 0.5))
        .collect();

    let votes: Vec<(Vec<u8>, Vec<u8>)> =
        (0..3).into_par_iter().map(|axis| parity_votes(mesh, &cell_coords, dims, axis)).collect();
    let mut occupancy = vec![0f32; n_cells];
    occupancy.par_iter_mut().enumerate().for_each(|(c, o)| {
        let (mut n_inside, mut n_valid) = (0, 0);
        for (inside, valid) in &votes {
            n_valid += valid[c] as u32;
            n_inside += inside[c] as u32;
        }
        if n_valid > 0 && 2 * n_inside > n_valid {
            *o = 1.0;
        }
    });
    mark_surface(mesh, &cell_coords, dims, &mut occupancy);
    Ok(VoxelGrid { dims: options.dims, min: options.min, max: options.max, values: occupancy })
}

#[inline]
fn cell_index(dims: [usize; 3], c: [usize; 3]) -> usize {
    (c[2] * dims[1] + c[1]) * dims[0] + c[0]
}

/// Twice the signed area of `(a, b, q)`, exactly antisymmetric in `a`, `b`.
#[inline]
fn edge_function(a: [f64; 2], b: [f64; 2], q: [f64; 2]) -> f64 {
    let orient = |a: [f64; 2], b: [f64; 2]| (b[0] - a[0]) * (q[1] - a[1]) - (b[1] - a[1]) * (q[0] - a[0]);
    if (a[0], a[1]) <= (b[0], b[1]) { orient(a, b) } else { -orient(b, a) }
}

/// Whether the edge `a → b` of a counter-clockwise triangle owns points exactly on it
/// (a tie rule under which exactly one of two triangles sharing an edge claims it).
#[inline]
fn owns_edge(a: [f64; 2], b: [f64; 2]) -> bool {
    b[1] < a[1] || (b[1] == a[1] && b[0] < a[0])
}

/// Per-cell (inside, valid) votes from rays along `axis` through the cell centres.
fn parity_votes(mesh: &Mesh, cell_coords: &[[f64; 3]], dims: [usize; 3], axis: usize) -> (Vec<u8>, Vec<u8>) {
    let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
    let (nu, nv, na) = (dims[u], dims[v], dims[axis]);
    let crossings_per_face = mesh.triangles.par_iter().fold(Vec::new, |mut out: Vec<(u32, f64)>, t| {
        let p3 = t.map(|i| cell_coords[i as usize]);
        let mut p = p3.map(|q| [q[u], q[v]]);
        let mut depth = p3.map(|q| q[axis]);
        let area2 = (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[1][1] - p[0][1]) * (p[2][0] - p[0][0]);
        if area2 == 0.0 || !area2.is_finite() {
            return out;
        }
        if area2 < 0.0 {
            p.swap(1, 2);
            depth.swap(1, 2);
        }
        let lo = |c: usize| p.iter().map(|q| q[c]).fold(f64::INFINITY, f64::min).ceil().max(0.0);
        let hi = |c: usize, n: usize| p.iter().map(|q| q[c]).fold(f64::NEG_INFINITY, f64::max).floor().min(n as f64 - 1.0);
        let (u0, u1, v0, v1) = (lo(0), hi(0, nu), lo(1), hi(1, nv));
        if u0 > u1 || v0 > v1 {
            return out;
        }
        for iv in v0 as usize..=v1 as usize {
            for iu in u0 as usize..=u1 as usize {
                let q = [iu as f64, iv as f64];
                let w = [edge_function(p[1], p[2], q), edge_function(p[2], p[0], q), edge_function(p[0], p[1], q)];
                let edges = [(p[1], p[2]), (p[2], p[0]), (p[0], p[1])];
                let inside = (0..3).all(|e| w[e] > 0.0 || (w[e] == 0.0 && owns_edge(edges[e].0, edges[e].1)));
                if inside {
                    let sum = w[0] + w[1] + w[2];
                    let d = (w[0] * depth[0] + w[1] * depth[1] + w[2] * depth[2]) / sum;
                    out.push(((iv * nu + iu) as u32, d));
                }
            }
        }
        out
    });
    let mut crossings: Vec<(u32, f64)> = crossings_per_face.reduce(Vec::new, |mut a, mut b| {
        a.append(&mut b);
        a
    });
    crossings.par_sort_unstable_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let n_cells = dims[0] * dims[1] * dims[2];
    let mut inside = vec![0u8; n_cells];
    let mut valid = vec![1u8; n_cells];
    let mut start = 0;
    while start < crossings.len() {
        let column = crossings[start].0;
        let mut end = start;
        while end < crossings.len() && crossings[end].0 == column {
            end += 1;
        }
        let (iu, iv) = (column as usize % nu, column as usize / nu);
        let cell_at = |ia: usize| {
            let mut c = [0usize; 3];
            c[axis] = ia;
            c[u] = iu;
            c[v] = iv;
            cell_index(dims, c)
        };
        let depths: Vec<f64> = crossings[start..end].iter().map(|c| c.1).collect();
        if depths.len() % 2 == 1 {
            for ia in 0..na {
                valid[cell_at(ia)] = 0;
            }
        } else {
            for pair in depths.chunks_exact(2) {
                let first = pair[0].ceil().max(0.0);
                let last = pair[1].floor().min(na as f64 - 1.0);
                if first <= last {
                    for ia in first as usize..=last as usize {
                        inside[cell_at(ia)] = 1;
                    }
                }
            }
        }
        start = end;
    }
    (inside, valid)
}

/// Marks cells touched by the surface, sampling each triangle at under half a cell.
fn mark_surface(mesh: &Mesh, cell_coords: &[[f64; 3]], dims: [usize; 3], occupancy: &mut [f32]) {
    for t in &mesh.triangles {
        let p = t.map(|i| cell_coords[i as usize]);
        let edge_len = |a: [f64; 3], b: [f64; 3]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
        let longest = edge_len(p[0], p[1]).max(edge_len(p[1], p[2])).max(edge_len(p[2], p[0]));
        let n = (2.0 * longest).ceil().clamp(1.0, 1e4) as usize;
        for i in 0..=n {
            for j in 0..=n - i {
                let (s, r) = (i as f64 / n as f64, j as f64 / n as f64);
                let q: [f64; 3] = std::array::from_fn(|a| p[0][a] + s * (p[1][a] - p[0][a]) + r * (p[2][a] - p[0][a]));
                let c: [f64; 3] = q.map(|x| (x + 0.5).floor());
                if (0..3).all(|a| c[a] >= 0.0 && (c[a] as usize) < dims[a]) {
                    occupancy[cell_index(dims, c.map(|x| x as usize))] = 1.0;
                }
            }
        }
    }
}
