//! Marching cubes on a dense scalar grid: welded vertices (one per crossed grid edge),
//! watertight on closed level sets, oriented so normals point away from the inside.
//!
//! The case table is derived at first use from one rule applied per cube face: on a face
//! whose inside corners sit on a diagonal, the inside corners are separated. The rule only
//! looks at the face, so neighbouring cubes agree and the surface has no cracks.
//!
//! The extraction is edge based: z-slabs of cube layers run in parallel (rayon); each slab
//! slides over its slices computing the crossings of the x/y edges of a slice and of the z
//! edges of a layer once, stores their vertex ids in per-slice arrays (no hashing), then
//! triangulates the cubes of the layer. Rows of the grid that are entirely inside or
//! entirely outside are skipped. The first slice of each slab is owned by that slab; the
//! slab below refers to its vertices by their scan order, fixed up when slabs are joined.

use std::sync::OnceLock;

use econ_types::{Mesh, VoxelGrid};
use rayon::prelude::*;

use crate::error::GeometryError;

/// A read-only view of a dense scalar grid: sample `(i, j, k)` is at
/// `origin + (i, j, k) ∘ spacing` in world units, stored with x fastest
/// (`values[(k·ny + j)·nx + i]`).
#[derive(Debug, Clone, Copy)]
pub struct ScalarGridView<'a> {
    pub values: &'a [f32],
    /// Number of samples along x, y, z.
    pub dims: [usize; 3],
    /// World position of sample (0, 0, 0).
    pub origin: [f32; 3],
    /// World distance between neighbouring samples along x, y, z.
    pub spacing: [f32; 3],
}

impl<'a> ScalarGridView<'a> {
    /// A view of a cell-centred [`VoxelGrid`] (its samples sit at the cell centres).
    pub fn from_voxel_grid(grid: &'a VoxelGrid) -> Self {
        let dims = grid.dims.map(|d| d as usize);
        let spacing: [f32; 3] = std::array::from_fn(|a| (grid.max[a] - grid.min[a]) / grid.dims[a].max(1) as f32);
        let origin = std::array::from_fn(|a| grid.min[a] + 0.5 * spacing[a]);
        ScalarGridView { values: &grid.values, dims, origin, spacing }
    }
}

/// Which side of the iso level is the solid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InsideIs {
    /// Values below the iso level are inside (signed distance, negative inside).
    Below,
    /// Values above the iso level are inside (occupancy, density).
    Above,
}

/// Extracts the iso surface `value = iso` of a grid as a welded, outward-oriented mesh.
pub fn marching_cubes(grid: ScalarGridView<'_>, iso: f32, inside_is: InsideIs) -> Result<Mesh, GeometryError> {
    let [nx, ny, nz] = grid.dims;
    if nx.checked_mul(ny).and_then(|p| p.checked_mul(nz)) != Some(grid.values.len()) {
        return Err(GeometryError::InvalidGrid(format!(
            "{} values for dims {}×{}×{}",
            grid.values.len(),
            nx,
            ny,
            nz
        )));
    }
    if !iso.is_finite() {
        return Err(GeometryError::arg("iso level must be finite"));
    }
    if grid.spacing.iter().chain(&grid.origin).any(|s| !s.is_finite()) || grid.spacing.iter().any(|&s| s <= 0.0) {
        return Err(GeometryError::InvalidGrid("spacing must be positive and origin finite".into()));
    }
    if nx < 2 || ny < 2 || nz < 2 {
        return Ok(Mesh::default());
    }
    let n_layers = nz - 1;
    let n_slabs = (rayon::current_num_threads() * 4).clamp(1, n_layers.div_ceil(2).max(1));
    let slab_bounds: Vec<(usize, usize)> =
        (0..n_slabs).map(|s| (s * n_layers / n_slabs, (s + 1) * n_layers / n_slabs)).filter(|(a, b)| a < b).collect();
    let tables = case_table();
    let slabs: Vec<SlabOutput> = slab_bounds
        .par_iter()
        .map(|&(k0, k1)| extract_slab(&grid, iso, inside_is, tables, k0, k1, k1 == n_layers))
        .collect();
    // Every value is classified once per slab anyway, so the finiteness check rides along
    // (a separate pass cost as much as the classification).
    if slabs.iter().any(|s| s.saw_non_finite) {
        return Err(GeometryError::InvalidGrid("grid holds a non-finite value".into()));
    }
    let mut vertex_offsets = Vec::with_capacity(slabs.len() + 1);
    let mut total = 0u32;
    for s in &slabs {
        vertex_offsets.push(total);
        total += s.positions.len() as u32;
    }
    vertex_offsets.push(total);
    let triangles: Vec<[u32; 3]> = slabs
        .par_iter()
        .enumerate()
        .flat_map_iter(|(s, slab)| {
            let (own, next) = (vertex_offsets[s], vertex_offsets[s + 1]);
            slab.triangles.iter().map(move |t| {
                t.map(|id| if id & FOREIGN != 0 { next + (id & !FOREIGN) } else { own + id })
            })
        })
        .collect();
    let mut positions = Vec::with_capacity(total as usize);
    for s in slabs {
        positions.extend_from_slice(&s.positions);
    }
    Ok(Mesh::new(positions, triangles))
}

/// [`marching_cubes`] on a cell-centred [`VoxelGrid`].
pub fn marching_cubes_voxel_grid(grid: &VoxelGrid, iso: f32, inside_is: InsideIs) -> Result<Mesh, GeometryError> {
    marching_cubes(ScalarGridView::from_voxel_grid(grid), iso, inside_is)
}

/// Marks a vertex id that belongs to the next slab's first slice (its scan-order index).
const FOREIGN: u32 = 1 << 31;
const NONE: u32 = u32::MAX;

struct SlabOutput {
    positions: Vec<[f32; 3]>,
    triangles: Vec<[u32; 3]>,
    saw_non_finite: bool,
}

/// Per-row summary of a slice: all outside, all inside, or mixed.
const ROW_OUTSIDE: u8 = 0;
const ROW_INSIDE: u8 = 1;
const ROW_MIXED: u8 = 2;

struct Slice {
    inside: Vec<u8>,
    row_state: Vec<u8>,
    /// Per row, the last vertex of its leading run of equal classes (`nx − 1` for a uniform
    /// row) and the first vertex of its trailing run (0 for a uniform row): Flying Edges'
    /// trim, so work on a row stays between its first and last crossing.
    run_end_left: Vec<u32>,
    run_start_right: Vec<u32>,
    /// Vertex id of the x edge (i, j)–(i+1, j); valid only where that edge is crossed.
    edge_x: Vec<u32>,
    /// Vertex id of the y edge (i, j)–(i, j+1); valid only where that edge is crossed.
    edge_y: Vec<u32>,
}

impl Slice {
    fn new(nx: usize, ny: usize) -> Self {
        Slice {
            inside: vec![0; nx * ny],
            row_state: vec![0; ny],
            run_end_left: vec![0; ny],
            run_start_right: vec![0; ny],
            edge_x: vec![NONE; nx * ny],
            edge_y: vec![NONE; nx * ny],
        }
    }

    /// Vertices `start..end` of row `a` (this slice) and row `b` (of `other`) where their
    /// classes can differ; outside it both rows sit in runs that agree.
    #[inline]
    fn differing_span(&self, a: usize, other: &Slice, b: usize, nx: usize) -> (usize, usize) {
        let start = if self.inside[a * nx] == other.inside[b * nx] {
            self.run_end_left[a].min(other.run_end_left[b]) as usize + 1
        } else {
            0
        };
        let end = if self.inside[a * nx + nx - 1] == other.inside[b * nx + nx - 1] {
            self.run_start_right[a].max(other.run_start_right[b]) as usize
        } else {
            nx
        };
        (start, end.max(start))
    }
}

/// Cells `start..end` of the cell row between rows `j`, `j + 1` of `lower` and `upper` that
/// can be mixed; the rest lie in runs whose eight corners agree.
#[inline]
fn mixed_cell_span(lower: &Slice, upper: &Slice, j: usize, nx: usize) -> (usize, usize) {
    let rows = [(lower, j), (lower, j + 1), (upper, j), (upper, j + 1)];
    let first = lower.inside[j * nx];
    let last = lower.inside[j * nx + nx - 1];
    let start = if rows.iter().all(|(s, r)| s.inside[r * nx] == first) {
        rows.iter().map(|(s, r)| s.run_end_left[*r]).min().unwrap_or(0) as usize
    } else {
        0
    };
    let end = if rows.iter().all(|(s, r)| s.inside[r * nx + nx - 1] == last) {
        rows.iter().map(|(s, r)| s.run_start_right[*r]).max().unwrap_or(0) as usize
    } else {
        nx - 1
    };
    (start, end.min(nx - 1).max(start))
}

struct SlabContext<'g, 'v> {
    grid: &'g ScalarGridView<'v>,
    iso: f32,
    inside_is: InsideIs,
}

impl SlabContext<'_, '_> {
    /// Classifies slice `k`; returns false when it holds a non-finite value.
    fn classify(&self, k: usize, slice: &mut Slice) -> bool {
        let [nx, ny, _] = self.grid.dims;
        let values = &self.grid.values[k * nx * ny..(k + 1) * nx * ny];
        let iso = self.iso;
        let mut n_finite = 0usize;
        for j in 0..ny {
            let row = &values[j * nx..(j + 1) * nx];
            let out = &mut slice.inside[j * nx..(j + 1) * nx];
            let mut n_inside = 0usize;
            match self.inside_is {
                InsideIs::Below => {
                    for (o, &v) in out.iter_mut().zip(row) {
                        *o = (v < iso) as u8;
                        n_inside += *o as usize;
                        n_finite += v.is_finite() as usize;
                    }
                }
                InsideIs::Above => {
                    for (o, &v) in out.iter_mut().zip(row) {
                        *o = (v > iso) as u8;
                        n_inside += *o as usize;
                        n_finite += v.is_finite() as usize;
                    }
                }
            }
            slice.row_state[j] = if n_inside == 0 {
                ROW_OUTSIDE
            } else if n_inside == nx {
                ROW_INSIDE
            } else {
                ROW_MIXED
            };
            if slice.row_state[j] == ROW_MIXED {
                let (first, last) = (out[0], out[nx - 1]);
                let leading = out.iter().position(|&v| v != first).unwrap_or(nx);
                let trailing_start = out.iter().rposition(|&v| v != last).map_or(0, |p| p + 1);
                slice.run_end_left[j] = (leading - 1) as u32;
                slice.run_start_right[j] = trailing_start as u32;
            } else {
                slice.run_end_left[j] = (nx - 1) as u32;
                slice.run_start_right[j] = 0;
            }
        }
        n_finite == nx * ny
    }

    #[inline]
    fn crossing(&self, a: f32, b: f32) -> f32 {
        let t = (self.iso - a) / (b - a);
        t.clamp(0.0, 1.0)
    }

    /// Assigns ids to the crossed x and y edges of slice `k`, in scan order. When `own` is
    /// false the ids are `FOREIGN | scan index` and no positions are pushed.
    fn emit_xy(&self, k: usize, slice: &mut Slice, own: bool, positions: &mut Vec<[f32; 3]>) {
        let [nx, ny, _] = self.grid.dims;
        let values = &self.grid.values[k * nx * ny..(k + 1) * nx * ny];
        let (o, s) = (self.grid.origin, self.grid.spacing);
        let z = o[2] + k as f32 * s[2];
        let mut n_foreign = 0u32;
        let mut push = |p: [f32; 3], positions: &mut Vec<[f32; 3]>| -> u32 {
            if own {
                positions.push(p);
                (positions.len() - 1) as u32
            } else {
                n_foreign += 1;
                FOREIGN | (n_foreign - 1)
            }
        };
        for j in 0..ny {
            let y = o[1] + j as f32 * s[1];
            let state = slice.row_state[j];
            let do_x = state == ROW_MIXED;
            let do_y = j + 1 < ny && !(state != ROW_MIXED && slice.row_state[j + 1] == state);
            if !do_x && !do_y {
                continue;
            }
            let base = j * nx;
            // x edges L..R−1 of this row; y edges where rows j and j + 1 can differ. Ids are
            // assigned in vertex order (x edge before y edge at each vertex), as before the trim.
            let (x_start, x_end) =
                if do_x { (slice.run_end_left[j] as usize, slice.run_start_right[j] as usize) } else { (0, 0) };
            let (y_start, y_end) = if do_y { slice.differing_span(j, slice, j + 1, nx) } else { (0, 0) };
            let (lo, hi) = match (x_start < x_end, y_start < y_end) {
                (true, true) => (x_start.min(y_start), x_end.max(y_end)),
                (true, false) => (x_start, x_end),
                (false, true) => (y_start, y_end),
                (false, false) => continue,
            };
            for i in lo..hi {
                let here = slice.inside[base + i];
                if i + 1 < nx && i >= x_start && i < x_end && here != slice.inside[base + i + 1] {
                    let t = self.crossing(values[base + i], values[base + i + 1]);
                    slice.edge_x[base + i] = push([o[0] + (i as f32 + t) * s[0], y, z], positions);
                }
                if i >= y_start && i < y_end && here != slice.inside[base + nx + i] {
                    let t = self.crossing(values[base + i], values[base + nx + i]);
                    slice.edge_y[base + i] = push([o[0] + i as f32 * s[0], y + t * s[1], z], positions);
                }
            }
        }
    }

    /// Assigns ids to the crossed z edges between slices `k` and `k + 1`.
    fn emit_z(&self, k: usize, lower: &Slice, upper: &Slice, edge_z: &mut [u32], positions: &mut Vec<[f32; 3]>) {
        let [nx, ny, _] = self.grid.dims;
        let plane = nx * ny;
        let values_lower = &self.grid.values[k * plane..(k + 1) * plane];
        let values_upper = &self.grid.values[(k + 1) * plane..(k + 2) * plane];
        let (o, s) = (self.grid.origin, self.grid.spacing);
        let z = o[2] + k as f32 * s[2];
        for j in 0..ny {
            let state = lower.row_state[j];
            if state != ROW_MIXED && upper.row_state[j] == state {
                continue;
            }
            let y = o[1] + j as f32 * s[1];
            let base = j * nx;
            let (start, end) = lower.differing_span(j, upper, j, nx);
            for i in start..end {
                if lower.inside[base + i] != upper.inside[base + i] {
                    let t = self.crossing(values_lower[base + i], values_upper[base + i]);
                    positions.push([o[0] + i as f32 * s[0], y, z + t * s[2]]);
                    edge_z[base + i] = (positions.len() - 1) as u32;
                }
            }
        }
    }

    fn triangulate(&self, lower: &Slice, upper: &Slice, edge_z: &[u32], tables: &CaseTable, triangles: &mut Vec<[u32; 3]>) {
        let [nx, ny, _] = self.grid.dims;
        for j in 0..ny - 1 {
            let states = [lower.row_state[j], lower.row_state[j + 1], upper.row_state[j], upper.row_state[j + 1]];
            if states[0] != ROW_MIXED && states.iter().all(|&s| s == states[0]) {
                continue;
            }
            let (r0, r1) = (j * nx, (j + 1) * nx);
            let (start, end) = mixed_cell_span(lower, upper, j, nx);
            for i in start..end {
                let case = lower.inside[r0 + i]
                    | lower.inside[r0 + i + 1] << 1
                    | lower.inside[r1 + i] << 2
                    | lower.inside[r1 + i + 1] << 3
                    | upper.inside[r0 + i] << 4
                    | upper.inside[r0 + i + 1] << 5
                    | upper.inside[r1 + i] << 6
                    | upper.inside[r1 + i + 1] << 7;
                if case == 0 || case == 255 {
                    continue;
                }
                let edge_id = |e: u8| -> u32 {
                    let e = e as usize;
                    match e {
                        0..=3 => {
                            let (dy, dz) = (e & 1, e >> 1);
                            let slice = if dz == 0 { lower } else { upper };
                            slice.edge_x[(j + dy) * nx + i]
                        }
                        4..=7 => {
                            let (dx, dz) = ((e - 4) & 1, (e - 4) >> 1);
                            let slice = if dz == 0 { lower } else { upper };
                            slice.edge_y[j * nx + i + dx]
                        }
                        _ => {
                            let (dx, dy) = ((e - 8) & 1, (e - 8) >> 1);
                            edge_z[(j + dy) * nx + i + dx]
                        }
                    }
                };
                for tri in tables.triangles(case) {
                    triangles.push(tri.map(edge_id));
                }
            }
        }
    }
}

fn extract_slab(
    grid: &ScalarGridView<'_>,
    iso: f32,
    inside_is: InsideIs,
    tables: &CaseTable,
    k0: usize,
    k1: usize,
    owns_last_slice: bool,
) -> SlabOutput {
    let [nx, ny, _] = grid.dims;
    let ctx = SlabContext { grid, iso, inside_is };
    let mut positions = Vec::new();
    let mut triangles = Vec::new();
    let mut lower = Slice::new(nx, ny);
    let mut upper = Slice::new(nx, ny);
    let mut edge_z = vec![NONE; nx * ny];
    let mut all_finite = ctx.classify(k0, &mut lower);
    ctx.emit_xy(k0, &mut lower, true, &mut positions);
    for k in k0..k1 {
        all_finite &= ctx.classify(k + 1, &mut upper);
        ctx.emit_z(k, &lower, &upper, &mut edge_z, &mut positions);
        let own = k + 1 < k1 || owns_last_slice;
        ctx.emit_xy(k + 1, &mut upper, own, &mut positions);
        ctx.triangulate(&lower, &upper, &edge_z, tables, &mut triangles);
        std::mem::swap(&mut lower, &mut upper);
    }
    SlabOutput { positions, triangles, saw_non_finite: !all_finite }
}

/// Triangles (as cube-edge indices 0..12) for each of the 256 corner configurations.
///
/// Corner `c` of a cube is at `(c & 1, (c >> 1) & 1, (c >> 2) & 1)`; bit `c` of a case is
/// set when corner `c` is inside. Edges 0–3 run along x at `(dy, dz) = (e & 1, e >> 1)`,
/// 4–7 along y at `(dx, dz)`, 8–11 along z at `(dx, dy)`.
pub(crate) struct CaseTable {
    offsets: [u16; 257],
    triangles: Vec<[u8; 3]>,
}

impl CaseTable {
    fn triangles(&self, case: u8) -> &[[u8; 3]] {
        let c = case as usize;
        &self.triangles[self.offsets[c] as usize..self.offsets[c + 1] as usize]
    }
}

pub(crate) fn case_table() -> &'static CaseTable {
    static TABLE: OnceLock<CaseTable> = OnceLock::new();
    TABLE.get_or_init(build_case_table)
}

fn corner_position(c: usize) -> [f64; 3] {
    [(c & 1) as f64, ((c >> 1) & 1) as f64, ((c >> 2) & 1) as f64]
}

/// The cube edge joining corners `a` and `b`, which differ in one axis.
fn edge_between(a: usize, b: usize) -> usize {
    let axis = (a ^ b).trailing_zeros() as usize;
    let base = a & !(1 << axis);
    let bit = |ax: usize| (base >> ax) & 1;
    match axis {
        0 => bit(1) + 2 * bit(2),
        1 => 4 + bit(0) + 2 * bit(2),
        _ => 8 + bit(0) + 2 * bit(1),
    }
}

fn edge_midpoint(e: usize) -> [f64; 3] {
    let (axis, a, b) = (e / 4, (e % 4) & 1, (e % 4) >> 1);
    let mut p = [0.0; 3];
    p[axis] = 0.5;
    let others = [(axis + 1) % 3, (axis + 2) % 3];
    let (lo, hi) = (others[0].min(others[1]), others[0].max(others[1]));
    p[lo] = a as f64;
    p[hi] = b as f64;
    p
}

fn build_case_table() -> CaseTable {
    use crate::vec3::{cross, dot, scale, sub};
    let mut offsets = [0u16; 257];
    let mut triangles = Vec::new();
    for case in 0..256usize {
        let inside = |c: usize| (case >> c) & 1 == 1;
        let mut next = [usize::MAX; 12];
        for axis in 0..3 {
            for side in 0..2 {
                let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
                let corners: [usize; 4] = [(0, 0), (1, 0), (1, 1), (0, 1)].map(|(cu, cv)| (side << axis) | (cu << u) | (cv << v));
                let mut face_normal = [0.0; 3];
                face_normal[axis] = if side == 1 { 1.0 } else { -1.0 };
                let crossed: Vec<usize> = (0..4).filter(|&i| inside(corners[i]) != inside(corners[(i + 1) % 4])).collect();
                let mut segments: Vec<(usize, usize, [f64; 3])> = Vec::new();
                let centroid = |sel: &dyn Fn(usize) -> bool| {
                    let picked: Vec<usize> = corners.iter().copied().filter(|&c| sel(c)).collect();
                    let mut m = [0.0; 3];
                    for &c in &picked {
                        m = crate::vec3::add(m, corner_position(c));
                    }
                    scale(m, 1.0 / picked.len() as f64)
                };
                match crossed.len() {
                    2 => {
                        let e = [0, 1].map(|n| edge_between(corners[crossed[n]], corners[(crossed[n] + 1) % 4]));
                        let g = sub(centroid(&|c| !inside(c)), centroid(&|c| inside(c)));
                        segments.push((e[0], e[1], g));
                    }
                    4 => {
                        let face_centre = centroid(&|_| true);
                        for i in (0..4).filter(|&i| inside(corners[i])) {
                            let before = edge_between(corners[(i + 3) % 4], corners[i]);
                            let after = edge_between(corners[i], corners[(i + 1) % 4]);
                            segments.push((before, after, sub(face_centre, corner_position(corners[i]))));
                        }
                    }
                    _ => {}
                }
                for (a, b, g) in segments {
                    // Walk with the inside on the left seen from outside the surface:
                    // direction = g × face_normal, g pointing from inside to outside.
                    let direction = cross(g, face_normal);
                    let (from, to) = if dot(sub(edge_midpoint(b), edge_midpoint(a)), direction) >= 0.0 { (a, b) } else { (b, a) };
                    debug_assert_eq!(next[from], usize::MAX, "case {case}: edge {from} has two successors");
                    next[from] = to;
                }
            }
        }
        let mut visited = [false; 12];
        for start in 0..12 {
            if next[start] == usize::MAX || visited[start] {
                continue;
            }
            let mut polygon = vec![start];
            visited[start] = true;
            let mut e = next[start];
            while e != start {
                visited[e] = true;
                polygon.push(e);
                e = next[e];
            }
            let mut tris = Vec::new();
            if !triangulate_loop(&polygon, &mut tris) {
                // Unreachable for cube loops (checked by a test over all cases); a fan keeps
                // the surface closed even if it is not.
                tris = (1..polygon.len() - 1).map(|w| [polygon[0], polygon[w], polygon[w + 1]]).collect();
            }
            triangles.extend(tris.into_iter().map(|t| t.map(|e| e as u8)));
        }
        offsets[case + 1] = triangles.len() as u16;
    }
    CaseTable { offsets, triangles }
}

/// Whether cube edges `a` and `b` lie on a common cube face.
fn share_a_face(a: usize, b: usize) -> bool {
    let corners = |e: usize| {
        let (axis, u, v) = (e / 4, (e % 4) & 1, (e % 4) >> 1);
        let others = [(axis + 1) % 3, (axis + 2) % 3];
        let (lo, hi) = (others[0].min(others[1]), others[0].max(others[1]));
        let c0 = (u << lo) | (v << hi);
        [c0, c0 | (1 << axis)]
    };
    let (ca, cb) = (corners(a), corners(b));
    // A face is fixed by one axis and side: the four corners must agree on some bit.
    (0..3).any(|axis| {
        let bit = (ca[0] >> axis) & 1;
        ca.iter().chain(&cb).all(|&c| (c >> axis) & 1 == bit)
    })
}

/// Triangulates a loop of cube-edge vertices so that no diagonal joins two vertices on a
/// common cube face: such a diagonal would also be an edge of the neighbouring cube's
/// surface and become non-manifold. Returns false when no such triangulation exists.
fn triangulate_loop(polygon: &[usize], out: &mut Vec<[usize; 3]>) -> bool {
    let m = polygon.len();
    if m < 3 {
        return m == 0;
    }
    if m == 3 {
        out.push([polygon[0], polygon[1], polygon[2]]);
        return true;
    }
    // The triangle on edge (p0, p1) has some apex pk; its sides (p1, pk) and (pk, p0) are
    // diagonals unless they are loop edges.
    for k in 2..m {
        let diagonal_ok = |a: usize, b: usize| !share_a_face(polygon[a], polygon[b]);
        if (k > 2 && !diagonal_ok(1, k)) || (k < m - 1 && !diagonal_ok(k, 0)) {
            continue;
        }
        let mut attempt = vec![[polygon[0], polygon[1], polygon[k]]];
        let right: Vec<usize> = polygon[1..=k].to_vec();
        let left: Vec<usize> = polygon[k..].iter().chain(&polygon[..1]).copied().collect();
        if (right.len() < 3 || triangulate_loop(&right, &mut attempt)) && (left.len() < 3 || triangulate_loop(&left, &mut attempt)) {
            out.extend(attempt);
            return true;
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute force over every cell and edge: the trimmed extraction must find exactly the
    /// crossed edges and the table's triangles of every mixed cell, also where a field's
    /// border is inside (rows whose two ends disagree) and runs start or end mid-row.
    #[test]
    fn trimmed_rows_find_every_crossed_edge_and_mixed_cell_of_random_fields() {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for trial in 0..40 {
            let dims = [2 + (next() % 9) as usize, 2 + (next() % 7) as usize, 2 + (next() % 5) as usize];
            let n = dims[0] * dims[1] * dims[2];
            // Sparse, clustered and dense fields: long uniform runs as well as noise.
            let density = [0.05, 0.5, 0.95][trial % 3];
            let values: Vec<f32> = (0..n).map(|_| if (next() % 1000) as f64 / 1000.0 < density { -1.0 } else { 1.0 }).collect();
            let grid = ScalarGridView { values: &values, dims, origin: [0.0; 3], spacing: [1.0; 3] };
            let mesh = marching_cubes(grid, 0.0, InsideIs::Below).unwrap();
            let inside = |i: usize, j: usize, k: usize| (values[(k * dims[1] + j) * dims[0] + i] < 0.0) as u8;
            let mut crossed = 0;
            let mut n_triangles = 0;
            for k in 0..dims[2] {
                for j in 0..dims[1] {
                    for i in 0..dims[0] {
                        let here = inside(i, j, k);
                        crossed += (i + 1 < dims[0] && here != inside(i + 1, j, k)) as usize;
                        crossed += (j + 1 < dims[1] && here != inside(i, j + 1, k)) as usize;
                        crossed += (k + 1 < dims[2] && here != inside(i, j, k + 1)) as usize;
                        if i + 1 < dims[0] && j + 1 < dims[1] && k + 1 < dims[2] {
                            let mut case = 0u8;
                            for c in 0..8 {
                                case |= inside(i + (c & 1), j + ((c >> 1) & 1), k + (c >> 2)) << c;
                            }
                            n_triangles += case_table().triangles(case).len();
                        }
                    }
                }
            }
            assert_eq!(mesh.positions.len(), crossed, "trial {trial} dims {dims:?}");
            assert_eq!(mesh.triangles.len(), n_triangles, "trial {trial} dims {dims:?}");
            let n_vertices = mesh.positions.len() as u32;
            assert!(mesh.triangles.iter().flatten().all(|&v| v < n_vertices), "trial {trial}");
        }
    }

    #[test]
    fn every_case_uses_each_crossed_edge_in_exactly_one_closed_loop() {
        let table = case_table();
        for case in 0..=255u8 {
            let mut uses = [0usize; 12];
            for t in table.triangles(case) {
                for &e in t {
                    uses[e as usize] += 1;
                }
            }
            for e in 0..12usize {
                let crossed = {
                    let (axis, a, b) = (e / 4, (e % 4) & 1, (e % 4) >> 1);
                    let others = [(axis + 1) % 3, (axis + 2) % 3];
                    let (lo, hi) = (others[0].min(others[1]), others[0].max(others[1]));
                    let c0 = (a << lo) | (b << hi);
                    let c1 = c0 | (1 << axis);
                    ((case >> c0) & 1) != ((case >> c1) & 1)
                };
                assert_eq!(crossed, uses[e] > 0, "case {case} edge {e}");
            }
        }
        // No triangle side other than a face segment joins two vertices of one face.
        for case in 0..=255u8 {
            let tris = table.triangles(case);
            let mut side_uses = std::collections::HashMap::new();
            for t in tris {
                for k in 0..3 {
                    let (a, b) = (t[k].min(t[(k + 1) % 3]), t[k].max(t[(k + 1) % 3]));
                    *side_uses.entry((a, b)).or_insert(0) += 1;
                }
            }
            for ((a, b), uses) in side_uses {
                if uses == 2 {
                    assert!(!share_a_face(a as usize, b as usize), "case {case}: diagonal {a}-{b} lies on a face");
                }
            }
        }
        assert_eq!(table.triangles(0).len(), 0);
        assert_eq!(table.triangles(1).len(), 1);
    }
}
