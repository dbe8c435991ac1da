//! IF-Nets+ shape completion (ECON_IF, econ-reference §6.2): the soft one-hot voxelisation of
//! the d-BiNI depth maps, ECON's body occupancy (surface voxels by triangle–box overlap OR
//! interior voxels by ±z ray parity), the query-point layout and coarse-to-fine evaluation
//! (33 → 65 → 129 → 257, the last level only interpolated), and the meshing of the field
//! (marching cubes, largest component, decimation, Humphrey smoothing) → the side mesh.

use econ_types::{DepthKind, DepthMap, Mesh};
use rayon::prelude::*;

/// Errors of the IF-Nets+ input preparation and evaluation.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum IfnetError {
    #[error("depth map `{which}` holds {kind:?}; world Z (DepthKind::WorldZ) is needed")]
    WrongKind { which: &'static str, kind: DepthKind },
    #[error(
        "depth maps are {front_w}×{front_h} and {back_w}×{back_h}; both must be the same square, twice the voxel resolution {voxel_res}"
    )]
    WrongSize { front_w: u32, front_h: u32, back_w: u32, back_h: u32, voxel_res: usize },
    #[error("voxel resolution {0} must be even and at least 2")]
    BadResolution(usize),
    #[error("marching-cubes resolution {0} must be a power of two ≥ 32 (ECON: 256 benchmark, 512 infer)")]
    BadMcubeResolution(usize),
    #[error("the occupancy model returned {got} values for {expected} query points")]
    WrongOutputLength { expected: usize, got: usize },
    #[error("no query point of the coarsest {0}³ grid is occupied (> 0.5): the model sees no body")]
    Empty(usize),
    #[error("body mesh: {0}")]
    BadMesh(String),
}

/// 2×2 average (torchvision ≤ 0.16 `Resize(256)` on a 512² tensor); NaN propagates.
fn halve(depth: &[f32], side: usize) -> Vec<f32> {
    let half = side / 2;
    let mut out = vec![0.0f32; half * half];
    for i in 0..half {
        for j in 0..half {
            let at = |r: usize, c: usize| depth[r * side + c];
            out[i * half + j] =
                (at(2 * i, 2 * j) + at(2 * i, 2 * j + 1) + at(2 * i + 1, 2 * j) + at(2 * i + 1, 2 * j + 1)) / 4.0;
        }
    }
    out
}

/// `TestDataset.depth_to_voxel`: front and back world-Z maps (2·`voxel_res` square) → a
/// `[k, i, j]` grid of `voxel_res³` (k ↑ = +Z toward the camera, i = image row down, j = +X),
/// value `frac` at `ceil(idx)` and `1 − frac` at `floor(idx)` per side, with
/// `idx = clip((Z+1)·0.5·voxel_res − 1, 0, voxel_res − 1)`; columns whose front index is exactly
/// `voxel_res/2 − 1` (Z = 0, i.e. no depth) are zeroed.
pub fn depth_voxels(front: &DepthMap, back: &DepthMap, voxel_res: usize) -> Result<Vec<f32>, IfnetError> {
    if voxel_res < 2 || voxel_res % 2 != 0 {
        return Err(IfnetError::BadResolution(voxel_res));
    }
    for (which, map) in [("front", front), ("back", back)] {
        if map.kind != DepthKind::WorldZ {
            return Err(IfnetError::WrongKind { which, kind: map.kind });
        }
    }
    let side = 2 * voxel_res;
    if [front.width, front.height, back.width, back.height].iter().any(|&d| d as usize != side) {
        return Err(IfnetError::WrongSize {
            front_w: front.width,
            front_h: front.height,
            back_w: back.width,
            back_h: back.height,
            voxel_res,
        });
    }
    let front_small = halve(&front.depth, side);
    let back_small = halve(&back.depth, side);
    let r = voxel_res;
    let mut grid = vec![0.0f32; r * r * r];
    let empty_idx = (r / 2 - 1) as f32;
    for pixel in 0..r * r {
        let valid = !front_small[pixel].is_nan();
        let z_front = if valid { front_small[pixel] } else { 0.0 };
        let z_back = if back_small[pixel].is_nan() || !valid { 0.0 } else { back_small[pixel] };
        let index = |z: f32| ((z + 1.0) * 0.5 * r as f32 - 1.0).clamp(0.0, (r - 1) as f32);
        let idx_front = index(z_front);
        if idx_front == empty_idx {
            continue;
        }
        for idx in [idx_front, index(z_back)] {
            let (lo, hi) = (idx.floor(), idx.ceil());
            let frac = idx - lo;
            grid[lo as usize * r * r + pixel] += 1.0 - frac;
            grid[hi as usize * r * r + pixel] += frac;
        }
    }
    Ok(grid)
}

/// Whether the triangle `v` (in voxel units, relative to the cell centre) overlaps the cell
/// `[−½, ½]³`: the separating-axis test over the 3 box normals, the triangle normal and the 9
/// edge × axis cross products. Touching counts as overlapping.
fn triangle_overlaps_cell(v: [[f64; 3]; 3]) -> bool {
    const H: f64 = 0.5;
    for a in 0..3 {
        let lo = v[0][a].min(v[1][a]).min(v[2][a]);
        let hi = v[0][a].max(v[1][a]).max(v[2][a]);
        if lo > H || hi < -H {
            return false;
        }
    }
    let edges: [[f64; 3]; 3] = std::array::from_fn(|e| std::array::from_fn(|a| v[(e + 1) % 3][a] - v[e][a]));
    let cross =
        |p: [f64; 3], q: [f64; 3]| [p[1] * q[2] - p[2] * q[1], p[2] * q[0] - p[0] * q[2], p[0] * q[1] - p[1] * q[0]];
    let dot = |p: [f64; 3], q: [f64; 3]| p[0] * q[0] + p[1] * q[1] + p[2] * q[2];
    let separated_on = |axis: [f64; 3]| {
        let radius = H * (axis[0].abs() + axis[1].abs() + axis[2].abs());
        let p = v.map(|q| dot(axis, q));
        p[0].min(p[1]).min(p[2]) > radius || p[0].max(p[1]).max(p[2]) < -radius
    };
    if separated_on(cross(edges[0], edges[1])) {
        return false;
    }
    for e in edges {
        for a in 0..3 {
            let mut unit = [0.0; 3];
            unit[a] = 1.0;
            if separated_on(cross(unit, e)) {
                return false;
            }
        }
    }
    true
}

/// Twice the signed area of `(a, b, q)` in the xy plane.
fn orient_2d(a: [f64; 2], b: [f64; 2], q: [f64; 2]) -> f64 {
    (b[0] - a[0]) * (q[1] - a[1]) - (b[1] - a[1]) * (q[0] - a[0])
}

/// Whether the edge `a → b` of a counter-clockwise triangle owns points exactly on it (so a
/// point on an edge shared by two triangles is counted once).
fn owns_edge(a: [f64; 2], b: [f64; 2]) -> bool {
    b[1] < a[1] || (b[1] == a[1] && b[0] < a[0])
}

/// ECON's body occupancy (`VoxelGrid.from_mesh(mesh, R, loc=0, scale=2)`, §6.2) of a mesh in
/// world units over the cube [−1, 1]³ with `voxel_res` cells per axis, as a `[k, i, j]` grid
/// (k ↑ = +Z, i ↑ = image row down = −Y, j ↑ = +X), 1 = occupied.
///
/// A cell is occupied when a triangle overlaps it (separating-axis test) or its centre is
/// inside: the vertical line through the centre crosses the mesh an odd number of times both
/// above and below it. (The reference jitters the centres by ±0.05 cell at random; this
/// deterministic version does not.)
pub fn body_voxels(mesh: &Mesh, voxel_res: usize) -> Result<Vec<f32>, IfnetError> {
    if voxel_res < 2 || voxel_res % 2 != 0 {
        return Err(IfnetError::BadResolution(voxel_res));
    }
    mesh.check().map_err(IfnetError::BadMesh)?;
    let r = voxel_res;
    let scale = r as f64 / 2.0;
    // Voxel units: cell (x, y, z) spans [x, x+1] × [y, y+1] × [z, z+1], centre at +½.
    let cells: Vec<[f64; 3]> = mesh.positions.iter().map(|p| p.map(|c| (c as f64 + 1.0) * scale)).collect();
    let mut occupied = vec![false; r * r * r]; // [z][y][x], x fastest
    let xyz_index = |x: usize, y: usize, z: usize| (z * r + y) * r + x;

    let surface: Vec<usize> = mesh
        .triangles
        .par_iter()
        .fold(Vec::new, |mut out, t| {
            let v = t.map(|i| cells[i as usize]);
            let lo: [i64; 3] = std::array::from_fn(|a| v[0][a].min(v[1][a]).min(v[2][a]).floor() as i64 - 1);
            let hi: [i64; 3] = std::array::from_fn(|a| v[0][a].max(v[1][a]).max(v[2][a]).floor() as i64 + 1);
            let clamp = |c: i64| c.clamp(0, r as i64 - 1) as usize;
            for z in clamp(lo[2])..=clamp(hi[2]) {
                for y in clamp(lo[1])..=clamp(hi[1]) {
                    for x in clamp(lo[0])..=clamp(hi[0]) {
                        let centre = [x as f64 + 0.5, y as f64 + 0.5, z as f64 + 0.5];
                        let rel = v.map(|q| std::array::from_fn(|a| q[a] - centre[a]));
                        if triangle_overlaps_cell(rel) {
                            out.push(xyz_index(x, y, z));
                        }
                    }
                }
            }
            out
        })
        .reduce(Vec::new, |mut a, mut b| {
            a.append(&mut b);
            a
        });
    for c in surface {
        occupied[c] = true;
    }

    // Interior: crossings of the vertical lines through the cell centres.
    let mut crossings: Vec<(u32, f64)> = mesh
        .triangles
        .par_iter()
        .fold(Vec::new, |mut out, t| {
            let v3 = t.map(|i| cells[i as usize]);
            let mut p = v3.map(|q| [q[0], q[1]]);
            let mut depth = v3.map(|q| q[2]);
            let area2 = orient_2d(p[0], p[1], p[2]);
            if area2 == 0.0 || !area2.is_finite() {
                return out;
            }
            if area2 < 0.0 {
                p.swap(1, 2);
                depth.swap(1, 2);
            }
            let range = |a: usize| {
                let lo = p.iter().map(|q| q[a]).fold(f64::INFINITY, f64::min);
                let hi = p.iter().map(|q| q[a]).fold(f64::NEG_INFINITY, f64::max);
                // Centres at c + ½ with lo ≤ c + ½ ≤ hi.
                ((lo - 0.5).ceil().max(0.0) as i64, (hi - 0.5).floor().min(r as f64 - 1.0) as i64)
            };
            let ((x0, x1), (y0, y1)) = (range(0), range(1));
            for y in y0.max(0)..=y1 {
                for x in x0.max(0)..=x1 {
                    let q = [x as f64 + 0.5, y as f64 + 0.5];
                    let w = [orient_2d(p[1], p[2], q), orient_2d(p[2], p[0], q), orient_2d(p[0], p[1], q)];
                    let edges = [(p[1], p[2]), (p[2], p[0]), (p[0], p[1])];
                    if (0..3).all(|e| w[e] > 0.0 || (w[e] == 0.0 && owns_edge(edges[e].0, edges[e].1))) {
                        let z = (w[0] * depth[0] + w[1] * depth[1] + w[2] * depth[2]) / (w[0] + w[1] + w[2]);
                        out.push(((y as usize * r + x as usize) as u32, z));
                    }
                }
            }
            out
        })
        .reduce(Vec::new, |mut a, mut b| {
            a.append(&mut b);
            a
        });
    crossings.par_sort_unstable_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let mut start = 0;
    while start < crossings.len() {
        let column = crossings[start].0 as usize;
        let mut end = start;
        while end < crossings.len() && crossings[end].0 as usize == column {
            end += 1;
        }
        let depths: Vec<f64> = crossings[start..end].iter().map(|c| c.1).collect();
        let (x, y) = (column % r, column / r);
        for z in 0..r {
            let centre = z as f64 + 0.5;
            let below = depths.partition_point(|&d| d < centre);
            let above = depths.len() - depths.partition_point(|&d| d <= centre);
            if below % 2 == 1 && above % 2 == 1 {
                occupied[xyz_index(x, y, z)] = true;
            }
        }
        start = end;
    }

    // [x, y, z] → [z, y, x] → flip y ⇒ [k, i, j].
    let mut grid = vec![0.0f32; r * r * r];
    grid.par_chunks_mut(r * r).enumerate().for_each(|(k, slab)| {
        for i in 0..r {
            for j in 0..r {
                if occupied[xyz_index(j, r - 1 - i, k)] {
                    slab[i * r + j] = 1.0;
                }
            }
        }
    });
    Ok(grid)
}

/// Network query point of integer coordinate `(cx, cy, cz)` on an `n_per_axis`-point grid:
/// `coord/(n−1)·(b_max − b_min) + b_min` with `b_min = (−1, +1, −1)`, `b_max = (+1, −1, +1)`.
/// The point is in grid_sample's frame (x ↔ j = +X, y ↔ i = image row down, z ↔ k = +Z), so
/// its y is −Y: the grid's `cy` grows with world +Y, as the mesh's vertices do.
pub fn query_point(cx: usize, cy: usize, cz: usize, n_per_axis: usize) -> [f32; 3] {
    let t = |c: usize| c as f32 / (n_per_axis - 1) as f32;
    [-1.0 + 2.0 * t(cx), 1.0 - 2.0 * t(cy), -1.0 + 2.0 * t(cz)]
}

/// ECON's level sizes: `2^5+1 … mcube_res+1` (256 → [33, 65, 129, 257]).
pub fn level_sizes(mcube_res: usize) -> Vec<usize> {
    let mut sizes = Vec::new();
    let mut n = 32;
    while n <= mcube_res {
        sizes.push(n + 1);
        n *= 2;
    }
    sizes
}

/// A dense occupancy field on the finest grid: `values[(cz·n + cy)·n + cx]`, `n` points per axis.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyField {
    pub n_per_axis: usize,
    pub values: Vec<f32>,
    /// How many points the model was asked about at each level (the last level: 0).
    pub n_queried_per_level: Vec<usize>,
}

/// Trilinear upsampling with `align_corners=True` from `n` to `2n − 1` points per axis
/// (even points copy, odd points average their two neighbours, axis by axis).
fn upsample(values: &[f32], n: usize) -> Vec<f32> {
    let m = 2 * n - 1;
    let lerp_axis = |src: &[f32], dims: [usize; 3], axis: usize| -> (Vec<f32>, [usize; 3]) {
        let mut out_dims = dims;
        out_dims[axis] = 2 * dims[axis] - 1;
        let [ox, oy, oz] = out_dims;
        let mut out = vec![0.0f32; ox * oy * oz];
        out.par_chunks_mut(ox * oy).enumerate().for_each(|(z, slab)| {
            for y in 0..oy {
                for x in 0..ox {
                    let mut c = [x, y, z];
                    let at = |c: [usize; 3]| src[(c[2] * dims[1] + c[1]) * dims[0] + c[0]];
                    let value = if c[axis] % 2 == 0 {
                        c[axis] /= 2;
                        at(c)
                    } else {
                        c[axis] /= 2;
                        let a = at(c);
                        c[axis] += 1;
                        0.5 * a + 0.5 * at(c)
                    };
                    slab[y * ox + x] = value;
                }
            }
        });
        (out, out_dims)
    };
    let (x, dims) = lerp_axis(values, [n, n, n], 0);
    let (y, dims) = lerp_axis(&x, dims, 1);
    let (z, dims) = lerp_axis(&y, dims, 2);
    debug_assert_eq!(dims, [m, m, m]);
    z
}

/// Binary dilation by a `k³` box (ECON: a box-filter convolution with zero padding, > 0).
fn dilate(mask: &[bool], n: usize, k: usize) -> Vec<bool> {
    let reach = k / 2;
    let mut current = mask.to_vec();
    for axis in 0..3 {
        let stride = [1, n, n * n][axis];
        let mut next = vec![false; current.len()];
        next.par_iter_mut().enumerate().for_each(|(idx, out)| {
            let c = (idx / stride) % n;
            let lo = c.saturating_sub(reach);
            let hi = (c + reach).min(n - 1);
            *out = (lo..=hi).any(|d| current[idx - c * stride + d * stride]);
        });
        current = next;
    }
    current
}

/// `Seg3dLossless._forward_faster` (§6.2): evaluates all points of the coarsest level, then at
/// each finer level only the not-yet-evaluated points near the upsampled iso-0.5 boundary
/// (dilated by 9³ at level 1, 7³ at level 2, 3³ after), and only upsamples at the last level.
/// `query` gets network query points (see [`query_point`]) and returns one occupancy each.
pub fn coarse_to_fine<E: From<IfnetError>>(
    mcube_res: usize,
    mut query: impl FnMut(&[[f32; 3]]) -> Result<Vec<f32>, E>,
) -> Result<OccupancyField, E> {
    if mcube_res < 32 || !mcube_res.is_power_of_two() {
        return Err(IfnetError::BadMcubeResolution(mcube_res).into());
    }
    let sizes = level_sizes(mcube_res);
    let n_final = *sizes.last().expect("≥ 1 level");
    let mut n = sizes[0];
    let stride = (n_final - 1) / (n - 1);
    let points: Vec<[f32; 3]> = (0..n * n * n)
        .map(|idx| query_point((idx % n) * stride, (idx / n % n) * stride, (idx / (n * n)) * stride, n_final))
        .collect();
    let mut occupancy = checked(query(&points)?, points.len())?;
    if !occupancy.iter().any(|&v| v > 0.5) {
        return Err(IfnetError::Empty(n).into());
    }
    let mut n_queried = vec![points.len()];
    let mut calculated = vec![true; n * n * n];
    for (level, &size) in sizes.iter().enumerate().skip(1) {
        let binary: Vec<f32> = occupancy.iter().map(|&v| if v > 0.5 { 1.0 } else { 0.0 }).collect();
        let valid = upsample(&binary, n);
        occupancy = upsample(&occupancy, n);
        let previous = std::mem::take(&mut calculated);
        let previous_n = n;
        n = size;
        if level == sizes.len() - 1 {
            n_queried.push(0);
            break;
        }
        let boundary: Vec<bool> = valid.iter().map(|&v| v > 0.0 && v < 1.0).collect();
        let kernel = match level {
            1 => 9,
            2 => 7,
            _ => 3,
        };
        let mut todo = dilate(&boundary, n, kernel);
        calculated = vec![false; n * n * n];
        for (idx, &done) in previous.iter().enumerate() {
            if done {
                let (x, y, z) = (idx % previous_n, idx / previous_n % previous_n, idx / (previous_n * previous_n));
                let fine = (2 * z * n + 2 * y) * n + 2 * x;
                calculated[fine] = true;
                todo[fine] = false;
            }
        }
        let stride = (n_final - 1) / (n - 1);
        let indices: Vec<usize> = (0..todo.len()).filter(|&i| todo[i]).collect();
        let points: Vec<[f32; 3]> = indices
            .iter()
            .map(|&idx| query_point((idx % n) * stride, (idx / n % n) * stride, (idx / (n * n)) * stride, n_final))
            .collect();
        n_queried.push(points.len());
        if !points.is_empty() {
            let values = checked(query(&points)?, points.len())?;
            for (&idx, v) in indices.iter().zip(values) {
                occupancy[idx] = v;
                calculated[idx] = true;
            }
        }
    }
    Ok(OccupancyField { n_per_axis: n, values: occupancy, n_queried_per_level: n_queried })
}

fn checked(values: Vec<f32>, expected: usize) -> Result<Vec<f32>, IfnetError> {
    if values.len() != expected {
        return Err(IfnetError::WrongOutputLength { expected, got: values.len() });
    }
    Ok(values)
}

/// `export_mesh` (§6.2): drops index 0 along every axis, extracts the 0.5 iso surface and maps
/// sample index `idx` of the remaining `n − 1` to world `2·idx/(n − 2) − 1` (x ↔ cx, y ↔ cy,
/// z ↔ cz: already the world frame). Faces point out of the occupied region.
pub fn field_to_mesh(field: &OccupancyField) -> Result<Mesh, econ_geometry::GeometryError> {
    let n = field.n_per_axis;
    let m = n - 1;
    let mut trimmed = Vec::with_capacity(m * m * m);
    for z in 1..n {
        for y in 1..n {
            let row = (z * n + y) * n;
            trimmed.extend_from_slice(&field.values[row + 1..row + n]);
        }
    }
    let spacing = 2.0 / (m - 1) as f32;
    let view =
        econ_geometry::ScalarGridView { values: &trimmed, dims: [m, m, m], origin: [-1.0; 3], spacing: [spacing; 3] };
    econ_geometry::marching_cubes(view, 0.5, econ_geometry::InsideIs::Above)
}

/// trimesh's `filter_humphrey` (HC Laplacian smoothing, uniform weights): each iteration
/// moves every vertex to its neighbours' mean `q`, then pushes it back by
/// `β·b + (1 − β)·mean(b of the neighbours)` with `b = q − (α·original + (1 − α)·previous)`.
pub fn humphrey_smooth(mesh: &Mesh, alpha: f64, beta: f64, iterations: usize) -> Mesh {
    let n = mesh.positions.len();
    let mut neighbours: Vec<Vec<u32>> = vec![Vec::new(); n];
    for t in &mesh.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            if a != b {
                neighbours[a as usize].push(b);
                neighbours[b as usize].push(a);
            }
        }
    }
    neighbours.par_iter_mut().for_each(|row| {
        row.sort_unstable();
        row.dedup();
    });
    let mean_of = |values: &[[f64; 3]], v: usize, own: [f64; 3]| -> [f64; 3] {
        let row = &neighbours[v];
        if row.is_empty() {
            return own;
        }
        let mut sum = [0.0; 3];
        for &w in row {
            for a in 0..3 {
                sum[a] += values[w as usize][a];
            }
        }
        sum.map(|s| s / row.len() as f64)
    };
    let original: Vec<[f64; 3]> = mesh.positions.iter().map(|p| p.map(f64::from)).collect();
    let mut current = original.clone();
    for _ in 0..iterations {
        let previous = current.clone();
        let moved: Vec<[f64; 3]> = (0..n).into_par_iter().map(|v| mean_of(&previous, v, previous[v])).collect();
        let push: Vec<[f64; 3]> = (0..n)
            .into_par_iter()
            .map(|v| std::array::from_fn(|a| moved[v][a] - (alpha * original[v][a] + (1.0 - alpha) * previous[v][a])))
            .collect();
        current = (0..n)
            .into_par_iter()
            .map(|v| {
                let push_mean = mean_of(&push, v, [0.0; 3]);
                std::array::from_fn(|a| moved[v][a] - (beta * push[v][a] + (1.0 - beta) * push_mean[a]))
            })
            .collect();
    }
    let mut out = mesh.clone();
    out.positions = current.iter().map(|p| p.map(|c| c as f32)).collect();
    out.normals = None;
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn constant_map(side: u32, z: f32) -> DepthMap {
        DepthMap { width: side, height: side, kind: DepthKind::WorldZ, depth: vec![z; (side * side) as usize] }
    }

    #[test]
    fn integer_depth_indices_put_all_weight_in_one_voxel_per_side() {
        // r = 8: front Z = 0.5 → idx (1.5)·4 − 1 = 5; back Z = −0.5 → idx 0.5·4 − 1 = 1.
        let grid = depth_voxels(&constant_map(16, 0.5), &constant_map(16, -0.5), 8).unwrap();
        let column: Vec<f32> = (0..8).map(|k| grid[k * 64 + 9]).collect();
        assert_eq!(column, vec![0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
    }

    #[test]
    fn fractional_indices_split_linearly_and_empty_columns_stay_zero() {
        // r = 8: front Z = 0.6 → idx 5.4: 0.6 at k=5, 0.4 at k=6. Back NaN → Z 0 → idx 3.
        let mut back = constant_map(16, f32::NAN);
        back.depth[0] = 0.0;
        let mut front = constant_map(16, 0.6);
        // Pixel block (0,0) has no front depth (NaN) → column zeroed (front idx = 3).
        front.depth[0] = f32::NAN;
        let grid = depth_voxels(&front, &back, 8).unwrap();
        let column = |p: usize| (0..8).map(|k| grid[k * 64 + p]).collect::<Vec<f32>>();
        let c = column(9);
        assert!((c[5] - 0.6).abs() < 1e-5 && (c[6] - 0.4).abs() < 1e-5 && (c[3] - 1.0).abs() < 1e-6, "{c:?}");
        assert!(column(0).iter().all(|&v| v == 0.0));
    }

    #[test]
    fn query_grid_corners_follow_the_flipped_y_bounds_and_levels_double() {
        assert_eq!(query_point(0, 0, 0, 33), [-1.0, 1.0, -1.0]);
        assert_eq!(query_point(32, 32, 32, 33), [1.0, -1.0, 1.0]);
        assert_eq!(query_point(16, 16, 16, 33), [0.0, 0.0, 0.0]);
        assert_eq!(level_sizes(256), vec![33, 65, 129, 257]);
        assert_eq!(level_sizes(512), vec![33, 65, 129, 257, 513]);
    }

    #[test]
    fn depth_maps_in_pixel_units_are_refused() {
        let mut front = constant_map(16, 0.5);
        front.kind = DepthKind::AxialPx;
        let err = depth_voxels(&front, &constant_map(16, 0.0), 8).unwrap_err();
        assert!(matches!(err, IfnetError::WrongKind { which: "front", .. }));
    }

    #[test]
    fn a_cube_between_cell_faces_fills_exactly_its_cells_in_k_i_j_order() {
        // A box from x ∈ [−0.5, 0.25], y ∈ [0.25, 0.75], z ∈ [−0.75, 0] at r = 8 (cell 0.25):
        // its faces sit on cell faces, so the SAT marks the cells on both sides of each face
        // (touching counts) and the interior is the cells whose centres are inside.
        let corners = (0..8)
            .map(|c| {
                let x = if c & 1 == 0 { -0.5 } else { 0.25 };
                let y = if c & 2 == 0 { 0.25 } else { 0.75 };
                let z = if c & 4 == 0 { -0.75 } else { 0.0 };
                [x, y, z]
            })
            .collect();
        let mesh = Mesh::new(
            corners,
            vec![
                [0, 2, 1],
                [1, 2, 3],
                [4, 5, 6],
                [5, 7, 6],
                [0, 1, 4],
                [1, 5, 4],
                [2, 6, 3],
                [3, 6, 7],
                [0, 4, 2],
                [2, 4, 6],
                [1, 3, 5],
                [3, 7, 5],
            ],
        );
        let grid = body_voxels(&mesh, 8).unwrap();
        // Centres: x cells 2..=4 (−0.375…0.125), y cells 5..=6, z cells 1..=3 are inside;
        // touching widens each range by one on both sides.
        let expected = |lo: usize, hi: usize, c: usize| c + 1 >= lo && c <= hi + 1;
        for k in 0..8 {
            for i in 0..8 {
                for j in 0..8 {
                    let y = 7 - i;
                    let want = expected(2, 4, j) && expected(5, 6, y) && expected(1, 3, k);
                    assert_eq!(grid[(k * 8 + i) * 8 + j] == 1.0, want, "cell k{k} i{i} j{j}");
                }
            }
        }
    }

    #[test]
    fn upsampling_keeps_even_points_and_averages_odd_ones() {
        let values: Vec<f32> = (0..8).map(|i| i as f32).collect(); // 2³, value = x + 2y + 4z
        let up = upsample(&values, 2);
        assert_eq!(up.len(), 27);
        for z in 0..3 {
            for y in 0..3 {
                for x in 0..3 {
                    let expected = x as f32 / 2.0 + y as f32 + 2.0 * z as f32;
                    assert_eq!(up[(z * 3 + y) * 3 + x], expected);
                }
            }
        }
    }

    #[test]
    fn humphrey_smoothing_removes_noise_but_keeps_the_volume_that_plain_laplacian_loses() {
        let mut noisy = Mesh::icosphere(3, 0.5, [0.0; 3]);
        for (v, p) in noisy.positions.iter_mut().enumerate() {
            let bump = if v % 2 == 0 { 1.02 } else { 0.98 };
            *p = p.map(|c| c * bump);
        }
        let radii = |m: &Mesh| {
            m.positions.iter().map(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() as f64).collect::<Vec<f64>>()
        };
        let mean = |r: &[f64]| r.iter().sum::<f64>() / r.len() as f64;
        let spread = |r: &[f64]| r.iter().map(|x| (x - mean(r)).abs()).fold(0.0, f64::max);
        let (before, hc) = (radii(&noisy), radii(&humphrey_smooth(&noisy, 0.1, 0.5, 10)));
        let plain = radii(&econ_geometry::laplacian_smooth(&noisy, 10, 1.0).unwrap());
        assert!(spread(&hc) < 0.8 * spread(&before), "noise {} → {}", spread(&before), spread(&hc));
        // Umbrella smoothing shrinks a sphere every iteration; HC pushes the vertices back.
        assert!(
            (mean(&hc) - 0.5).abs() < 0.5 * (mean(&plain) - 0.5).abs(),
            "HC {} vs plain {}",
            mean(&hc),
            mean(&plain)
        );
        assert_eq!(humphrey_smooth(&noisy, 0.1, 0.5, 0).positions, noisy.positions);
    }
}
