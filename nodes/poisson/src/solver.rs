//! Screened Poisson reconstruction: density-adaptive splatting, hierarchical degree-1 B-spline
//! FEM on block-sparse dyadic grids, cascadic conjugate-gradient solve, crack-free extraction.
//!
//! # Method (Kazhdan, Bolitho, Hoppe 2006; Kazhdan & Hoppe 2013)
//! The implicit function is `χ = Σ_levels Σ_nodes x_{L,n} φ_{L,n}`, a sum of trilinear hat
//! functions of every level `L` (grid spacing `2^-L` in the unit cube). Level `full_depth`
//! is complete; finer levels only hold nodes near the samples (a narrow band). Each sample's
//! normal is splatted, weighted by its estimated surface area, at a depth chosen from the local
//! sampling density (`samples_per_node`), and the vector field is expressed exactly on the
//! finest level by refinement. The right-hand side `b = ∫ ∇φ · V` is computed on the finest
//! level and restricted (transpose of refinement) to every coarser one, so every level sees
//! the same Galerkin system `(K + α S) χ = b`, `K` the stiffness, `S` the screening matrix
//! `Σ_i a_i φ(p_i) φ(p_i)`. Solved coarse to fine: each level corrects the coarser sum on its
//! band with preconditioned CG; outside the band the finer coefficients stay zero.
//!
//! # Extraction
//! Outside a level's band the total field is exactly the trilinear interpolation of the coarser
//! total, so a cell there can only cross the iso-value if its parent cell does. Cells are
//! therefore tracked coarse to fine (children of candidate cells plus every band cell), and the
//! final surface is polygonised on one virtual finest grid: no octree levels meet in the
//! output, hence no cracks. The iso-value is the area-weighted mean of `χ` at the samples.

use rayon::prelude::*;

use crate::extract::{cell_loops, edge_start};
use crate::grid::{
    child_cell_blocks, dilate_nodes, dilated_blocks, layout_from, parent_blocks, prolong, prolong_cells, reach_blocks, restrict, sort_dedup_coords,
    KeyMap, Layout, BLOCK_NODES,
};
use crate::operator::{conjugate_gradient, Operator};
use crate::PoissonError;

/// Settings of one reconstruction (see the node params for their meaning).
#[derive(Debug, Clone)]
pub struct PoissonSettings {
    pub depth: u32,
    /// B-spline degree: 1 (trilinear hat functions on the grid nodes) or 2 (triquadratic
    /// B-splines centred on the grid cells).
    pub degree: u32,
    pub point_weight: f64,
    pub samples_per_node: f64,
    pub scale: f64,
    pub full_depth: u32,
    /// CG iterations per band level.
    pub iterations: u32,
    /// Refuse runs whose estimated memory exceeds this many bytes.
    pub max_memory_bytes: u64,
}

impl Default for PoissonSettings {
    fn default() -> Self {
        PoissonSettings {
            depth: 10,
            degree: 1,
            point_weight: 2.0,
            samples_per_node: 1.5,
            scale: 1.1,
            full_depth: 5,
            iterations: 8,
            max_memory_bytes: 16 << 30,
        }
    }
}

/// Counters of one run, for reports and tests.
#[derive(Debug, Clone, Default)]
pub struct PoissonStats {
    pub iso_value: f32,
    /// Mean density depth d of the samples (clamped to `full_depth ..= depth`); each sample
    /// is splatted at level ⌈d⌉.
    pub mean_splat_depth: f64,
    pub n_finest_band_nodes: usize,
    pub n_unknowns: usize,
}

/// The unit-cube frame of the reconstruction.
pub(crate) struct Cube {
    pub origin: [f64; 3],
    pub side: f64,
}

struct LevelPoints {
    /// Slots of the 8 cell corners of every point at this level.
    slots: Vec<[u32; 8]>,
    weights: Vec<[f32; 8]>,
}

/// Trilinear weights of `u` (unit cube) at `level`: the cell's min node and 8 corner weights.
fn cell_weights(u: [f64; 3], level: u32) -> ([i32; 3], [f32; 8]) {
    let n = (1u32 << level) as f64;
    let mut base = [0i32; 3];
    let mut frac = [0f64; 3];
    for a in 0..3 {
        let g = (u[a] * n).clamp(0.0, n - 1e-9);
        base[a] = g.floor() as i32;
        frac[a] = g - base[a] as f64;
    }
    let w = std::array::from_fn(|k| {
        let wx = if k & 1 == 1 { frac[0] } else { 1.0 - frac[0] };
        let wy = if k & 2 == 2 { frac[1] } else { 1.0 - frac[1] };
        let wz = if k & 4 == 4 { frac[2] } else { 1.0 - frac[2] };
        (wx * wy * wz) as f32
    });
    (base, w)
}

fn corner(base: [i32; 3], k: usize) -> [i32; 3] {
    [base[0] + (k & 1) as i32, base[1] + ((k >> 1) & 1) as i32, base[2] + ((k >> 2) & 1) as i32]
}

/// Quadratic B-spline weights of `u` at `level`: the first of the 3×3×3 cells whose splines
/// (centred on cell centres, support 3 cells) cover `u`, and the 3 weights per axis.
pub(crate) fn quadratic_weights(u: [f64; 3], level: u32) -> ([i32; 3], [[f32; 3]; 3]) {
    let n = (1u32 << level) as f64;
    let mut first = [0i32; 3];
    let mut w = [[0f32; 3]; 3];
    for a in 0..3 {
        let t = (u[a] * n).clamp(0.0, n - 1e-9);
        let c = t.floor();
        let f = t - c;
        first[a] = c as i32 - 1;
        w[a] = [(0.5 * (1.0 - f) * (1.0 - f)) as f32, (0.75 - (f - 0.5) * (f - 0.5)) as f32, (0.5 * f * f) as f32];
    }
    (first, w)
}

/// Cell blocks holding the 3×3×3 quadratic splines of every point at `level` (sorted).
fn cell_point_blocks(units: &[[f64; 3]], level: u32) -> Vec<[i32; 3]> {
    let mut out = Vec::with_capacity(units.len() * 2);
    for &u in units {
        let (first, _) = quadratic_weights(u, level);
        let last = [first[0] + 2, first[1] + 2, first[2] + 2];
        if first.iter().all(|&x| x >= 0) && (0..3).all(|a| first[a] >> 3 == last[a] >> 3) {
            out.push([first[0] >> 3, first[1] >> 3, first[2] >> 3]);
            continue;
        }
        for k in 0..8 {
            let c = [first[0] + 2 * (k & 1) as i32, first[1] + 2 * ((k >> 1) & 1) as i32, first[2] + 2 * ((k >> 2) & 1) as i32];
            if c.iter().all(|&x| x >= 0) {
                out.push([c[0] >> 3, c[1] >> 3, c[2] >> 3]);
            }
        }
    }
    sort_dedup_coords(&mut out);
    out
}

/// Blocks holding the 8 cell corners of every point at `level` (sorted).
fn point_blocks(units: &[[f64; 3]], level: u32) -> Vec<[i32; 3]> {
    let mut out = Vec::with_capacity(units.len() * 2);
    for &u in units {
        let (base, _) = cell_weights(u, level);
        let (c0, c7) = (corner(base, 0), corner(base, 7));
        if (0..3).all(|a| c0[a] >> 3 == c7[a] >> 3) {
            out.push([c0[0] >> 3, c0[1] >> 3, c0[2] >> 3]);
            continue;
        }
        for k in 0..8 {
            let c = [if k & 1 == 1 { c7[0] } else { c0[0] }, if k & 2 == 2 { c7[1] } else { c0[1] }, if k & 4 == 4 { c7[2] } else { c0[2] }];
            out.push([c[0] >> 3, c[1] >> 3, c[2] >> 3]);
        }
    }
    sort_dedup_coords(&mut out);
    out
}

fn level_points(units: &[[f64; 3]], layout: &Layout) -> LevelPoints {
    let (slots, weights) = units
        .par_iter()
        .map(|&u| {
            let (base, w) = cell_weights(u, layout.level);
            let mut s = [u32::MAX; 8];
            layout.box_slots(base, [2, 2, 2], &mut s);
            (s, w)
        })
        .unzip();
    LevelPoints { slots, weights }
}

/// 1-D hat-function integrals: mass (×h) and stiffness (×1/h), by offset −1, 0, +1 and
/// whether the node sits on the domain boundary (half support).
fn mass_1d(offset: i32, boundary: bool) -> f64 {
    match offset {
        0 if boundary => 1.0 / 3.0,
        0 => 2.0 / 3.0,
        _ => 1.0 / 6.0,
    }
}
fn stiffness_1d(offset: i32, boundary: bool) -> f64 {
    match offset {
        0 if boundary => 1.0,
        0 => 2.0,
        _ => -1.0,
    }
}

/// 27-point stiffness stencils for the 8 boundary classes (bit a set: node on a face ⊥ axis a).
fn stiffness_stencils(h: f64) -> [[f32; 27]; 8] {
    std::array::from_fn(|class| {
        let bnd = [class & 1 == 1, class & 2 == 2, class & 4 == 4];
        std::array::from_fn(|o| {
            let d = [(o % 3) as i32 - 1, ((o / 3) % 3) as i32 - 1, (o / 9) as i32 - 1];
            let m: [f64; 3] = std::array::from_fn(|a| mass_1d(d[a], bnd[a]));
            let s: [f64; 3] = std::array::from_fn(|a| stiffness_1d(d[a], bnd[a]));
            (h * (s[0] * m[1] * m[2] + m[0] * s[1] * m[2] + m[0] * m[1] * s[2])) as f32
        })
    })
}

/// Reconstructs a closed mesh from oriented points (world frame). Returns positions,
/// triangles (CCW seen from outside) and run counters.
pub fn reconstruct(
    positions: &[[f32; 3]],
    normals: &[[f32; 3]],
    weights: Option<&[f32]>,
    settings: &PoissonSettings,
    cancelled: &(dyn Fn() -> bool + Sync),
) -> Result<(Vec<[f32; 3]>, Vec<[u32; 3]>, PoissonStats), PoissonError> {
    let cube = check_input(positions, normals, weights, settings)?;
    let depth = settings.depth;
    // Degree 2 needs at least 4 cells per axis on its coarsest level (its boundary functions
    // fold one cell deep at both ends).
    let l0 = settings.full_depth.min(depth).max(if settings.degree == 2 { 2 } else { 1 });
    let units: Vec<[f64; 3]> = positions
        .iter()
        .map(|p| std::array::from_fn(|a| (p[a] as f64 - cube.origin[a]) / cube.side))
        .collect();
    let n_points = units.len();
    estimate_memory(point_blocks(&units, depth).len(), settings)?;
    let sample_weight = |i: usize| weights.map(|w| w[i] as f64).unwrap_or(1.0);

    // Density at the kernel level: points per cell area around each sample, from quadratic
    // B-spline splats of the samples evaluated with the same splines.
    let kernel_level = depth.saturating_sub(2).max(1);
    let kernel_layout = layout_from(kernel_level, cell_point_blocks(&units, kernel_level));
    let kernel_w: Vec<([i32; 3], [[f32; 3]; 3])> = units.iter().map(|&u| quadratic_weights(u, kernel_level)).collect();
    let mut counts = vec![0.0f32; kernel_layout.n_slots()];
    let for_cells = |first: [i32; 3], w: &[[f32; 3]; 3], f: &mut dyn FnMut(usize, f32)| {
        let mut slots = [u32::MAX; 27];
        kernel_layout.box_slots(first, [3, 3, 3], &mut slots);
        for z in 0..3 {
            for y in 0..3 {
                for x in 0..3 {
                    let s = slots[x + 3 * y + 9 * z];
                    if s != u32::MAX {
                        f(s as usize, w[0][x] * w[1][y] * w[2][z]);
                    }
                }
            }
        }
    };
    for (i, (first, w)) in kernel_w.iter().enumerate() {
        let sw = sample_weight(i) as f32;
        for_cells(*first, w, &mut |s, wk| counts[s] += wk * sw);
    }
    let h_kernel = 1.0 / (1u64 << kernel_level) as f64;
    // For a plane crossing the grid the interpolated count is on average ∫ b² = 11/20 of the
    // samples per cell area (b the 1-D quadratic B-spline).
    let norm = 20.0 / 11.0;
    let mut areas = vec![0f64; n_points];
    let mut splat_depths = vec![0f64; n_points];
    for i in 0..n_points {
        let (first, w) = &kernel_w[i];
        let mut acc = 0.0f64;
        for_cells(*first, w, &mut |s, wk| acc += (wk * counts[s]) as f64);
        let per_cell = (norm * acc).max(1e-6);
        areas[i] = sample_weight(i) * h_kernel * h_kernel / per_cell;
        let d = kernel_level as f64 + (per_cell / settings.samples_per_node).log(4.0);
        splat_depths[i] = d.clamp(l0 as f64, depth as f64);
    }
    drop(counts);
    let mean_splat_depth = splat_depths.iter().sum::<f64>() / n_points as f64;
    let total_area: f64 = areas.iter().sum();
    // Each sample's normal goes wholly to the first level at which its neighbourhood holds at
    // most `samples_per_node` samples per node, ⌈d⌉ (what PoissonRecon 18.75 does in effect).
    // Splitting it linearly between ⌊d⌋ and ⌈d⌉ instead put most of the normal field one
    // level too coarse wherever d sits just above an integer: on human_200k at depth 10
    // (d ≈ 9.1 nearly everywhere) 91 % went to depth 9, and P2S out→GT was 3.04e-5 instead
    // of 2.56e-5.
    let splat_levels: Vec<u32> = splat_depths.iter().map(|&d| (d.ceil() as u32).clamp(l0, depth)).collect();

    // Splat area-weighted normals at their depths as cell-centred quadratic B-splines (the
    // box filter convolved with itself three times, as in the 2006 paper) and refine them to
    // the finest level.
    let mut field_v: Option<(Layout, [Vec<f32>; 3])> = None;
    for level in l0..=depth {
        if cancelled() {
            return Err(PoissonError::Cancelled);
        }
        let h = 1.0 / (1u64 << level) as f64;
        let here: Vec<usize> = (0..n_points).filter(|&i| splat_levels[i] == level).collect();
        let here_units: Vec<[f64; 3]> = here.iter().map(|&i| units[i]).collect();
        let mut blocks = cell_point_blocks(&here_units, level);
        if let Some((coarse_layout, coarse)) = &field_v {
            blocks.extend(child_cell_blocks(coarse_layout, |s| coarse.iter().any(|c| c[s] != 0.0)));
        }
        let layout = layout_from(level, blocks);
        let mut v: [Vec<f32>; 3] = match &field_v {
            Some((cl, c)) => std::array::from_fn(|a| prolong_cells(cl, &c[a], &layout)),
            None => std::array::from_fn(|_| vec![0.0; layout.n_slots()]),
        };
        for &i in &here {
            let (first, w) = quadratic_weights(units[i], level);
            let scale = areas[i] / (h * h * h);
            let n = normals[i];
            let len = ((n[0] as f64).powi(2) + (n[1] as f64).powi(2) + (n[2] as f64).powi(2)).sqrt();
            let dir: [f64; 3] = std::array::from_fn(|a| scale * n[a] as f64 / len);
            let mut slots = [u32::MAX; 27];
            layout.box_slots(first, [3, 3, 3], &mut slots);
            for z in 0..3 {
                for y in 0..3 {
                    for x in 0..3 {
                        let s = slots[x + 3 * y + 9 * z] as usize;
                        if s != u32::MAX as usize {
                            let wk = (w[0][x] * w[1][y] * w[2][z]) as f64;
                            for a in 0..3 {
                                v[a][s] += (wk * dir[a]) as f32;
                            }
                        }
                    }
                }
            }
        }
        field_v = Some((layout, v));
    }
    let (v_layout, v) = field_v.ok_or(PoissonError::Failed("no levels".into()))?;
    if settings.degree == 2 {
        let problem = crate::quadratic::Problem { units: &units, areas: &areas, total_area, cube: &cube, settings, l0 };
        let (mesh, mut stats) = crate::quadratic::solve(&problem, v_layout, v, cancelled)?;
        stats.mean_splat_depth = mean_splat_depth;
        return Ok((mesh.0, mesh.1, stats));
    }

    // Divergence right-hand side on the finest level: b_n = ∫ ∇φ_n · V. Cell c's spline
    // reaches nodes c-1 ..= c+2.
    let h_fine = 1.0 / (1u64 << depth) as f64;
    let mut fine_blocks = reach_blocks(&v_layout, |s| v.iter().any(|c| c[s] != 0.0), 1, 2);
    fine_blocks.extend(point_blocks(&units, depth));
    let fine_layout = layout_from(depth, fine_blocks);
    let b_fine = divergence(&v_layout, &v, &fine_layout, h_fine);
    drop(v);
    drop(v_layout);

    // Per level (fine → coarse): layout, rhs, active nodes.
    struct Level {
        layout: Layout,
        rhs: Vec<f32>,
        active: Vec<bool>,
    }
    let mut levels: Vec<Level> = Vec::new();
    {
        let mut fine_layout = fine_layout;
        let mut b_fine = b_fine;
        let mut active = vec![false; fine_layout.n_slots()];
        for (s, a) in active.iter_mut().enumerate() {
            *a = b_fine[s] != 0.0;
        }
        mark_point_corners(&units, &fine_layout, &mut active);
        // The finest band also holds every node the stiffness couples to those (their 27
        // neighbours), so that the finest correction can decay over one more node instead of
        // being clamped to zero right where the divergence ends (human_200k at depth 9: P2S
        // 4.36e-5 / 4.82e-5 → 4.23e-5 / 4.69e-5 for a band of 1.34 M instead of 1.00 M nodes).
        for b in dilated_blocks(&fine_layout, |s| active[s]) {
            fine_layout.ensure_block(b);
        }
        active.resize(fine_layout.n_slots(), false);
        b_fine.resize(fine_layout.n_slots(), 0.0);
        let mut active = dilate_nodes(&fine_layout, &active);
        mask_domain(&fine_layout, &mut active);
        levels.push(Level { layout: fine_layout, rhs: b_fine, active });
    }
    for level in (l0..depth).rev() {
        let fine = levels.last().ok_or(PoissonError::Failed("no levels".into()))?;
        let mut blocks = parent_blocks(&fine.layout, |s| fine.active[s]);
        blocks.extend(point_blocks(&units, level));
        if level == l0 {
            let last = (1i32 << level) / 8;
            for z in 0..=last {
                for y in 0..=last {
                    for x in 0..=last {
                        blocks.push([x, y, z]);
                    }
                }
            }
        }
        let layout = layout_from(level, blocks);
        let rhs = restrict(&fine.layout, &fine.rhs, &layout);
        let fine_mask: Vec<f32> = fine.active.iter().map(|&a| a as u8 as f32).collect();
        let coarse_mask = restrict(&fine.layout, &fine_mask, &layout);
        let mut active: Vec<bool> = coarse_mask.iter().map(|&m| m > 0.0).collect();
        if level == l0 {
            active.fill(true);
        }
        mark_point_corners(&units, &layout, &mut active);
        mask_domain(&layout, &mut active);
        levels.push(Level { layout, rhs, active });
    }
    levels.reverse();

    // Cascadic solve, coarse → fine, tracking candidate cells for extraction.
    let iso_band = 0.25f32;
    let mut total: Option<(Layout, Vec<f32>)> = None;
    let mut candidates: Vec<[i32; 3]> = Vec::new();
    let mut n_unknowns = 0usize;
    let mut n_finest_band_nodes = 0usize;
    let mut iso_value = 0.0f32;
    let mut mesh = (Vec::new(), Vec::new());
    let n_levels = levels.len();
    for (li, lev) in levels.into_iter().enumerate() {
        if cancelled() {
            return Err(PoissonError::Cancelled);
        }
        let Level { mut layout, mut rhs, mut active } = lev;
        let level = layout.level;
        // Extend by the one-node dilation of the band and by children of candidate cells.
        for b in dilated_blocks(&layout, |s| active[s]) {
            layout.ensure_block(b);
        }
        // Consecutive candidates mostly share their children's blocks: skip the repeats (an
        // existing block is a no-op, so the layout's block order is unchanged).
        let mut previous = [[i32::MIN; 3]; 8];
        for c in &candidates {
            let mut here = [[0i32; 3]; 8];
            for (k, h) in here.iter_mut().enumerate() {
                // The children's corner nodes 2c and 2c + 2 per axis (2(c + 1) >> 3 = (c + 1) >> 2).
                let n = corner(*c, k);
                *h = [n[0] >> 2, n[1] >> 2, n[2] >> 2];
            }
            for k in 0..8 {
                if !previous.contains(&here[k]) && !here[..k].contains(&here[k]) {
                    layout.ensure_block(here[k]);
                }
            }
            previous = here;
        }
        rhs.resize(layout.n_slots(), 0.0);
        active.resize(layout.n_slots(), false);
        let h = 1.0 / (1u64 << level) as f64;
        let stencils = stiffness_stencils(h);
        let points = level_points(&units, &layout);
        // Screening weight α·a_i, scaled by 2^L so that it keeps its strength relative to the
        // stiffness (∝ h) at every level.
        let alpha = settings.point_weight * (1u64 << level) as f64;
        let coef: Vec<f32> = areas.iter().map(|&a| (alpha * a) as f32).collect();

        let mut field = match &total {
            Some((cl, c)) => prolong(cl, c, &layout, f32::NAN),
            None => vec![0.0; layout.n_slots()],
        };
        if total.is_none() {
            for s in 0..field.len() {
                let n = layout.node_of_slot(s);
                if n.iter().any(|&c| c > layout.n_max) {
                    field[s] = f32::NAN;
                }
            }
        }
        let coarse_clean: Vec<f32> = field.par_iter().map(|&v| if v.is_finite() { v } else { 0.0 }).collect();
        let op = Operator::new(&layout, &stencils, &active, &points.slots, &points.weights, &coef);
        let mut a_coarse = vec![0.0f32; layout.n_slots()];
        op.apply(&coarse_clean, &mut a_coarse);
        drop(coarse_clean);
        rhs.par_iter_mut().zip(&a_coarse).zip(&active).for_each(|((r, &a), &act)| *r = if act { *r - a } else { 0.0 });
        drop(a_coarse);
        let mut diag = vec![0.0f32; layout.n_slots()];
        diag.par_chunks_mut(BLOCK_NODES).enumerate().for_each(|(bi, d)| {
            for (l, d) in d.iter_mut().enumerate() {
                let s = bi * BLOCK_NODES + l;
                if active[s] {
                    let n = layout.node_of_slot(s);
                    let class: usize = (0..3).map(|a| ((n[a] == 0 || n[a] == layout.n_max) as usize) << a).sum();
                    *d = stencils[class][13];
                }
            }
        });
        for ((sl, w), &c) in points.slots.iter().zip(&points.weights).zip(&coef) {
            for k in 0..8 {
                if sl[k] != u32::MAX {
                    diag[sl[k] as usize] += c * w[k] * w[k];
                }
            }
        }
        let max_iters = if li == 0 { 300 } else { settings.iterations as usize };
        // The correction goes straight into `field` (NaN stays NaN where the coarser sum is
        // undefined).
        conjugate_gradient(&op, diag, rhs, &mut field, max_iters, if li == 0 { 1e-6 } else { 1e-5 });
        drop(op);
        n_unknowns += active.iter().filter(|&&a| a).count();
        if li == 0 && settings.point_weight == 0.0 {
            // Unscreened, the Neumann system fixes χ only up to a constant (the coarse CG picks
            // one at random); finer levels cannot change it. Shift the samples' mean to 0 so
            // that the iso-surface lies inside the tracked band.
            let mut sum = 0.0f64;
            for ((s, w), &a) in points.slots.iter().zip(&points.weights).zip(&areas) {
                sum += a * (0..8).map(|k| (w[k] * field[s[k] as usize]) as f64).sum::<f64>();
            }
            let mean = (sum / total_area) as f32;
            for f in field.iter_mut().filter(|f| f.is_finite()) {
                *f -= mean;
            }
        }

        if li + 1 < n_levels {
            candidates = scan_cells(&layout, &field, |min, max| min <= iso_band && max >= -iso_band);
        } else {
            n_finest_band_nodes = active.iter().filter(|&&a| a).count();
            let mut sum = 0.0f64;
            for ((s, w), &a) in points.slots.iter().zip(&points.weights).zip(&areas) {
                let v: f64 = (0..8).map(|k| (w[k] * field[s[k] as usize]) as f64).sum();
                sum += a * v;
            }
            iso_value = (sum / total_area) as f32;
            if !iso_value.is_finite() || iso_value.abs() > iso_band {
                return Err(PoissonError::Failed(format!(
                    "iso-value {iso_value} outside the tracked band ±{iso_band}: the normals may be inconsistent"
                )));
            }
            mesh = polygonise(&layout, &field, iso_value, &cube, None);
            // Closed pieces enclosing less than one finest cell are below the resolution of
            // the field: a pocket of the level set, e.g. air trapped between toes that fused
            // across a gap narrower than the splatting kernel.
            let cell = cube.side / layout.n_max as f64;
            mesh = drop_subcell_components(mesh.0, mesh.1, cell * cell * cell);
        }
        total = Some((layout, field));
    }
    let stats = PoissonStats { iso_value, mean_splat_depth, n_finest_band_nodes, n_unknowns };
    Ok((mesh.0, mesh.1, stats))
}

fn mark_point_corners(units: &[[f64; 3]], layout: &Layout, active: &mut [bool]) {
    for &u in units {
        let (base, _) = cell_weights(u, layout.level);
        let mut slots = [u32::MAX; 8];
        layout.box_slots(base, [2, 2, 2], &mut slots);
        for s in slots {
            if s != u32::MAX {
                active[s as usize] = true;
            }
        }
    }
}

fn mask_domain(layout: &Layout, active: &mut [bool]) {
    for (s, a) in active.iter_mut().enumerate() {
        if *a && layout.node_of_slot(s).iter().any(|&c| c > layout.n_max) {
            *a = false;
        }
    }
}

/// 1-D integrals of the hat at node 0 (value and derivative, unit spacing) against the
/// quadratic B-spline of cell `c` (centred at `c + ½`), for `c` = −2 ..= 1.
fn hat_spline_integrals() -> ([f64; 4], [f64; 4]) {
    let hat = |x: f64| (1.0 - x.abs()).max(0.0);
    let dhat = |x: f64| if x > -1.0 && x < 0.0 { 1.0 } else if x > 0.0 && x < 1.0 { -1.0 } else { 0.0 };
    let spline = |x: f64| {
        let a = x.abs();
        if a < 0.5 {
            0.75 - a * a
        } else if a < 1.5 {
            0.5 * (1.5 - a) * (1.5 - a)
        } else {
            0.0
        }
    };
    // Both are polynomials (degree ≤ 2) on every half-unit interval: 2-point Gauss is exact.
    let g = 0.5 / 3f64.sqrt();
    let mut m = [0.0; 4];
    let mut d = [0.0; 4];
    for (k, c) in (-2i32..=1).enumerate() {
        for j in -8..8 {
            let mid = 0.25 + 0.5 * j as f64;
            for x in [mid - 0.5 * g, mid + 0.5 * g] {
                let b = spline(x - (c as f64 + 0.5));
                m[k] += 0.25 * hat(x) * b;
                d[k] += 0.25 * dhat(x) * b;
            }
        }
    }
    (m, d)
}

/// `b_n = ∫ ∇φ_n · V` on the nodes of `layout`, `V` a cell-centred quadratic B-spline field on
/// `v_layout` (same level).
fn divergence(v_layout: &Layout, v: &[Vec<f32>; 3], layout: &Layout, h: f64) -> Vec<f32> {
    let (m, d) = hat_spline_integrals();
    // Per axis of the field, the 1-D taps over cell offsets c − n = −2 ..= 1 along each grid
    // axis: D along the field's axis, M along the others, h² folded into the z taps. The
    // stencil h² D M M is separable, so it runs axis by axis.
    let taps: [[[f32; 4]; 3]; 3] = std::array::from_fn(|axis| {
        std::array::from_fn(|a| {
            let scale = if a == 2 { h * h } else { 1.0 };
            std::array::from_fn(|k| (scale * if a == axis { d[k] } else { m[k] }) as f32)
        })
    });
    let mut out = vec![0.0f32; layout.n_slots()];
    out.par_chunks_mut(BLOCK_NODES).enumerate().for_each_init(
        || (vec![0.0f32; 11 * 11 * 11], vec![0.0f32; 11 * 11 * 8], vec![0.0f32; 11 * 8 * 8]),
        |(buf, t1, t2), (bi, out)| {
            let b = layout.blocks[bi];
            let lo = [b[0] * 8 - 2, b[1] * 8 - 2, b[2] * 8 - 2];
            for axis in 0..3 {
                v_layout.gather_box(&v[axis], lo, [11, 11, 11], 0.0, buf);
                if buf.iter().all(|&x| x == 0.0) {
                    continue;
                }
                let [tx, ty, tz] = &taps[axis];
                for zy in 0..11 * 11 {
                    let row = &buf[zy * 11..zy * 11 + 11];
                    for x in 0..8 {
                        t1[zy * 8 + x] = tx[0] * row[x] + tx[1] * row[x + 1] + tx[2] * row[x + 2] + tx[3] * row[x + 3];
                    }
                }
                for z in 0..11 {
                    for y in 0..8 {
                        let at = |k: usize| &t1[(z * 11 + y + k) * 8..][..8];
                        let (r0, r1, r2, r3) = (at(0), at(1), at(2), at(3));
                        for x in 0..8 {
                            t2[(z * 8 + y) * 8 + x] = ty[0] * r0[x] + ty[1] * r1[x] + ty[2] * r2[x] + ty[3] * r3[x];
                        }
                    }
                }
                for z in 0..8 {
                    for yx in 0..64 {
                        let at = |k: usize| t2[(z + k) * 64 + yx];
                        out[z * 64 + yx] += tz[0] * at(0) + tz[1] * at(1) + tz[2] * at(2) + tz[3] * at(3);
                    }
                }
            }
        },
    );
    out
}

/// Min corners of cells (all 8 corners finite) whose value range passes `keep(min, max)`.
fn scan_cells(layout: &Layout, field: &[f32], keep: impl Fn(f32, f32) -> bool + Sync) -> Vec<[i32; 3]> {
    let n_max = layout.n_max;
    let mut out: Vec<[i32; 3]> = (0..layout.n_blocks())
        .into_par_iter()
        .map_init(
            || vec![0.0f32; 729],
            |buf, bi| {
                let b = layout.blocks[bi];
                let lo = [b[0] * 8, b[1] * 8, b[2] * 8];
                layout.gather_box(field, lo, [9, 9, 9], f32::NAN, buf);
                let mut found = Vec::new();
                for z in 0..8 {
                    for y in 0..8 {
                        for x in 0..8 {
                            let g = [lo[0] + x as i32, lo[1] + y as i32, lo[2] + z as i32];
                            if g.iter().any(|&c| c >= n_max) {
                                continue;
                            }
                            let vals = cell_values(buf, [x, y, z], 9);
                            if vals.iter().any(|v| !v.is_finite()) {
                                continue;
                            }
                            let (mn, mx) = vals.iter().fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
                            if keep(mn, mx) {
                                found.push(g);
                            }
                        }
                    }
                }
                found
            },
        )
        .flatten()
        .collect();
    sort_dedup_coords(&mut out);
    out
}

fn cell_values(buf: &[f32], c: [usize; 3], stride: usize) -> [f32; 8] {
    std::array::from_fn(|k| buf[(c[0] + (k & 1)) + stride * (c[1] + ((k >> 1) & 1)) + stride * stride * (c[2] + ((k >> 2) & 1))])
}

/// Field values by node through a small direct-mapped cache of block lookups (consecutive
/// cells, sorted with z fastest, revisit the same few blocks).
pub(crate) struct CachedField<'a> {
    layout: &'a Layout,
    field: &'a [f32],
    lines: [(u64, u32); 64],
}

impl<'a> CachedField<'a> {
    pub(crate) fn new(layout: &'a Layout, field: &'a [f32]) -> Self {
        CachedField { layout, field, lines: [(u64::MAX, u32::MAX); 64] }
    }
    pub(crate) fn value(&mut self, n: [i32; 3]) -> f32 {
        if n.iter().any(|&c| c < 0) {
            return f32::NAN;
        }
        let b = [n[0] >> 3, n[1] >> 3, n[2] >> 3];
        let key = crate::grid::block_key(b);
        let line = (b[0] as usize & 3) | ((b[1] as usize & 3) << 2) | ((b[2] as usize & 3) << 4);
        let idx = if self.lines[line].0 == key {
            self.lines[line].1
        } else {
            let idx = self.layout.block_index(b).unwrap_or(u32::MAX);
            self.lines[line] = (key, idx);
            idx
        };
        if idx == u32::MAX {
            f32::NAN
        } else {
            self.field[idx as usize * BLOCK_NODES + ((n[0] & 7) + 8 * (n[1] & 7) + 64 * (n[2] & 7)) as usize]
        }
    }
}

/// Polygonises every finest-level cell that crosses `iso`; vertices are welded per grid edge.
///
/// In four passes, so that only the welding is sequential: the loops of every cell (parallel);
/// vertex numbers in cell order (sequential, a hash map per grid edge; a loop of ≥ 5 vertices
/// numbers its centre right after its own new vertices); the edge vertices' positions
/// (parallel); centres and triangles ring by ring.
///
/// `quadratic`: for degree 2, the finest level's B-spline coefficients (cell-indexed), from
/// which each edge vertex is placed at the exact root of the field along its edge (a
/// quadratic); `None` places it by the Hermite fit to the node values ([`edge_root`]).
pub(crate) fn polygonise(
    layout: &Layout,
    field: &[f32],
    iso: f32,
    cube: &Cube,
    quadratic: Option<(&Layout, &[f32])>,
) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let cells = scan_cells(layout, field, |mn, mx| mn < iso && mx >= iso);
    let n_axis = layout.n_max as u64 + 1;
    let scale = cube.side / layout.n_max as f64;

    // 1. Loops per cell: per chunk of cells, the loop lengths and their local edges in order.
    struct ChunkLoops {
        n_loops: Vec<u8>,
        loop_lens: Vec<u8>,
        edges: Vec<u8>,
    }
    const CHUNK: usize = 4096;
    let chunks: Vec<ChunkLoops> = cells
        .par_chunks(CHUNK)
        .map(|cells| {
            let mut values_of = CachedField::new(layout, field);
            let mut out = ChunkLoops { n_loops: Vec::with_capacity(cells.len()), loop_lens: Vec::new(), edges: Vec::new() };
            let mut loops = Vec::new();
            for &c in cells {
                let values: [f32; 8] = std::array::from_fn(|k| values_of.value(corner(c, k)));
                cell_loops(&values, iso, &mut loops);
                out.n_loops.push(loops.len() as u8);
                for lp in &loops {
                    out.loop_lens.push(lp.len() as u8);
                    out.edges.extend_from_slice(lp);
                }
            }
            out
        })
        .collect();

    // 2. Vertex numbers. `vertex_edges[v]`: the grid edge (start node, axis) of an edge vertex,
    // or `None` for a loop centre; rings as runs of `ring_vertices`.
    const CENTRE: ([i32; 3], u8) = ([i32::MIN; 3], u8::MAX);
    let mut vertex_of_edge: KeyMap<u32> = KeyMap::default();
    vertex_of_edge.reserve(cells.len() * 2);
    let mut vertex_edges: Vec<([i32; 3], u8)> = Vec::with_capacity(cells.len() * 2);
    let mut ring_vertices: Vec<u32> = Vec::with_capacity(cells.len() * 5);
    let mut ring_lens: Vec<u8> = Vec::with_capacity(cells.len() * 2);
    let mut centres: Vec<u32> = Vec::new();
    for (chunk, loops) in cells.chunks(CHUNK).zip(&chunks) {
        let (mut li, mut ei) = (0, 0);
        for (&c, &n_loops) in chunk.iter().zip(&loops.n_loops) {
            for _ in 0..n_loops {
                let len = loops.loop_lens[li] as usize;
                li += 1;
                for &e in &loops.edges[ei..ei + len] {
                    let (start, axis) = edge_start(e);
                    let n0 = [c[0] + start[0], c[1] + start[1], c[2] + start[2]];
                    let key = ((n0[2] as u64 * n_axis + n0[1] as u64) * n_axis + n0[0] as u64) * 3 + axis as u64;
                    let idx = *vertex_of_edge.entry(key).or_insert_with(|| {
                        vertex_edges.push((n0, axis as u8));
                        (vertex_edges.len() - 1) as u32
                    });
                    ring_vertices.push(idx);
                }
                ei += len;
                ring_lens.push(len as u8);
                if len >= 5 {
                    vertex_edges.push(CENTRE);
                    centres.push((vertex_edges.len() - 1) as u32);
                }
            }
        }
    }
    drop(vertex_of_edge);
    drop(chunks);

    // 3. Edge vertex positions.
    let mut positions: Vec<[f32; 3]> = vertex_edges
        .par_chunks(CHUNK)
        .flat_map_iter(|edges| {
            let mut values_of = CachedField::new(layout, field);
            let mut coefficients_of = quadratic.map(|(l, f)| CachedField::new(l, f));
            edges
                .iter()
                .map(|&(n0, axis)| {
                    if axis == CENTRE.1 {
                        return [0.0; 3];
                    }
                    let axis = axis as usize;
                    let mut n1 = n0;
                    n1[axis] += 1;
                    let t = match &mut coefficients_of {
                        None => edge_root(&mut |n| values_of.value(n), n0, n1, axis, iso),
                        Some(c) => crate::quadratic::edge_root(&mut |n| c.value(n), n0, axis, layout.n_max, iso).unwrap_or_else(|| {
                            let (x0, x1) = (values_of.value(n0) as f64, values_of.value(n1) as f64);
                            (iso as f64 - x0) / (x1 - x0)
                        }),
                    }
                    .clamp(1e-3, 1.0 - 1e-3);
                    let mut p = [0f32; 3];
                    for a in 0..3 {
                        let g = n0[a] as f64 + if a == axis { t } else { 0.0 };
                        p[a] = (cube.origin[a] + g * scale) as f32;
                    }
                    p
                })
                .collect::<Vec<_>>()
        })
        .collect();
    drop(vertex_edges);

    // 4. Centres and triangles.
    let mut triangles: Vec<[u32; 3]> = Vec::with_capacity(ring_vertices.len());
    let mut at = 0;
    let mut next_centre = centres.iter();
    for &len in &ring_lens {
        let ring = &ring_vertices[at..at + len as usize];
        at += len as usize;
        match ring.len() {
            3 => triangles.push([ring[0], ring[1], ring[2]]),
            4 => {
                let d = |a: u32, b: u32| {
                    let (p, q) = (positions[a as usize], positions[b as usize]);
                    (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f32>()
                };
                if d(ring[0], ring[2]) <= d(ring[1], ring[3]) {
                    triangles.push([ring[0], ring[1], ring[2]]);
                    triangles.push([ring[0], ring[2], ring[3]]);
                } else {
                    triangles.push([ring[1], ring[2], ring[3]]);
                    triangles.push([ring[1], ring[3], ring[0]]);
                }
            }
            n => {
                let mut centre = [0f32; 3];
                for &v in ring {
                    for a in 0..3 {
                        centre[a] += positions[v as usize][a] / n as f32;
                    }
                }
                let ci = *next_centre.next().expect("a centre per long loop");
                positions[ci as usize] = centre;
                for k in 0..n {
                    triangles.push([ci, ring[k], ring[(k + 1) % n]]);
                }
            }
        }
    }
    (positions, triangles)
}

/// Removes the connected components whose enclosed volume (in absolute value) is below
/// `min_volume`, always keeping the one of largest volume, and drops their vertices.
pub(crate) fn drop_subcell_components(positions: Vec<[f32; 3]>, triangles: Vec<[u32; 3]>, min_volume: f64) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let n = positions.len();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn find(p: &mut [u32], mut x: u32) -> u32 {
        while p[x as usize] != x {
            p[x as usize] = p[p[x as usize] as usize];
            x = p[x as usize];
        }
        x
    }
    for t in &triangles {
        for k in 1..3 {
            let (a, b) = (find(&mut parent, t[0]), find(&mut parent, t[k]));
            if a != b {
                parent[a.max(b) as usize] = a.min(b);
            }
        }
    }
    let mut volume = vec![0f64; n];
    let mut n_triangles = vec![0usize; n];
    for t in &triangles {
        let r = find(&mut parent, t[0]) as usize;
        let [a, b, c] = t.map(|i| positions[i as usize].map(|x| x as f64));
        volume[r] += (a[0] * (b[1] * c[2] - b[2] * c[1]) + a[1] * (b[2] * c[0] - b[0] * c[2]) + a[2] * (b[0] * c[1] - b[1] * c[0])) / 6.0;
        n_triangles[r] += 1;
    }
    let largest = (0..n).filter(|&r| n_triangles[r] > 0).max_by(|&a, &b| volume[a].abs().total_cmp(&volume[b].abs())).unwrap_or(0);
    let keep_root = |r: usize| r == largest || volume[r].abs() >= min_volume;
    if (0..n).all(|r| n_triangles[r] == 0 || keep_root(r)) {
        return (positions, triangles);
    }
    let roots: Vec<usize> = (0..n as u32).map(|v| find(&mut parent, v) as usize).collect();
    let mut new_index = vec![u32::MAX; n];
    let mut kept = Vec::with_capacity(n);
    for v in 0..n {
        if keep_root(roots[v]) {
            new_index[v] = kept.len() as u32;
            kept.push(positions[v]);
        }
    }
    let triangles = triangles.into_iter().filter(|t| keep_root(roots[t[0] as usize])).map(|t| t.map(|i| new_index[i as usize])).collect();
    (kept, triangles)
}

/// Where `iso` crosses the grid edge `n0 → n1` (`n1 = n0 + e_axis`), as a fraction of the edge.
///
/// Linear interpolation of the two end values is exact for the trilinear field but places
/// vertices on the chords of a surface that is smooth across cells. Instead, fit along the
/// edge the quadratic that matches both end values and the ratio of the end slopes, each slope
/// a central difference over the neighbouring nodes (Hermite-style, as PoissonRecon's default
/// non-linear fit), and take its root; fall back to linear where that is undefined.
fn edge_root(value_at: &mut impl FnMut([i32; 3]) -> f32, n0: [i32; 3], n1: [i32; 3], axis: usize, iso: f32) -> f64 {
    let (x0, x1) = (value_at(n0) as f64, value_at(n1) as f64);
    let iso = iso as f64;
    let linear = (iso - x0) / (x1 - x0);
    let mut before = n0;
    before[axis] -= 1;
    let mut after = n1;
    after[axis] += 1;
    let (xb, xa) = (value_at(before) as f64, value_at(after) as f64);
    let delta = x1 - x0;
    let (s0, s1) = (0.5 * (x1 - xb), 0.5 * (xa - x0));
    let mean = 0.5 * (s0 + s1);
    if !(xb.is_finite() && xa.is_finite()) || mean * delta <= 0.0 {
        return linear;
    }
    // Scale the slopes so that they average to the secant: the Hermite cubic is then quadratic.
    let scale = delta / mean;
    let (d0, d1) = (s0 * scale, s1 * scale);
    let c = 3.0 * delta - d1 - 2.0 * d0;
    // Solve x0 + d0 t + c t² = iso on [0, 1].
    let (a, b, k) = (c, d0, x0 - iso);
    let mut sum = 0.0;
    let mut count = 0;
    if a.abs() < 1e-12 * (b.abs() + k.abs()) {
        if b != 0.0 {
            let t = -k / b;
            if (0.0..=1.0).contains(&t) {
                sum += t;
                count += 1;
            }
        }
    } else {
        let disc = b * b - 4.0 * a * k;
        if disc >= 0.0 {
            let r = disc.sqrt();
            // Numerically stable pair of roots.
            let q = -0.5 * (b + b.signum() * r);
            let roots = [q / a, if q != 0.0 { k / q } else { f64::NAN }];
            for t in roots {
                if (0.0..=1.0).contains(&t) {
                    sum += t;
                    count += 1;
                }
            }
        }
    }
    if count == 0 {
        linear
    } else {
        sum / count as f64
    }
}

fn check_input(
    positions: &[[f32; 3]],
    normals: &[[f32; 3]],
    weights: Option<&[f32]>,
    settings: &PoissonSettings,
) -> Result<Cube, PoissonError> {
    if positions.is_empty() {
        return Err(PoissonError::NoPoints);
    }
    if normals.len() != positions.len() {
        return Err(PoissonError::NormalCount { n_points: positions.len(), n_normals: normals.len() });
    }
    if let Some(i) = positions.iter().position(|p| p.iter().any(|c| !c.is_finite())) {
        return Err(PoissonError::NonFinitePosition { index: i });
    }
    if let Some(i) = normals.iter().position(|n| {
        let len2 = n.iter().map(|&c| c as f64 * c as f64).sum::<f64>();
        !(len2.is_finite() && len2 > 1e-20)
    }) {
        return Err(PoissonError::ZeroNormal { index: i });
    }
    if let Some(w) = weights {
        if w.len() != positions.len() {
            return Err(PoissonError::WeightCount { n_points: positions.len(), n_weights: w.len() });
        }
        if let Some(i) = w.iter().position(|&x| !(x.is_finite() && x > 0.0)) {
            return Err(PoissonError::BadWeight { index: i });
        }
    }
    if !(1..=16).contains(&settings.depth) {
        return Err(PoissonError::Depth { depth: settings.depth });
    }
    if !(1..=2).contains(&settings.degree) {
        return Err(PoissonError::Degree { degree: settings.degree });
    }
    if settings.degree == 2 && settings.depth < 2 {
        return Err(PoissonError::Depth { depth: settings.depth });
    }
    let mut lo = [f64::MAX; 3];
    let mut hi = [f64::MIN; 3];
    for p in positions {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a] as f64);
            hi[a] = hi[a].max(p[a] as f64);
        }
    }
    let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f64::max);
    let magnitude = (0..3).map(|a| lo[a].abs().max(hi[a].abs())).fold(0.0, f64::max);
    if extent <= 1e-6 * magnitude.max(1e-30) {
        return Err(PoissonError::Coincident);
    }
    let side = extent * settings.scale;
    let origin = std::array::from_fn(|a| 0.5 * (lo[a] + hi[a]) - 0.5 * side);
    Ok(Cube { origin, side })
}

/// Bytes per finest-band slot: about a dozen f32 / bool arrays live at the finest level.
const BYTES_PER_SLOT: u64 = 4 * 12;

/// Refuses a run before allocating when the finest band alone would exceed the limit: the
/// band is at least the blocks holding the samples, about doubled by splat kernels and halos.
pub(crate) fn estimate_memory(n_sample_blocks: usize, settings: &PoissonSettings) -> Result<(), PoissonError> {
    let needed = n_sample_blocks as u64 * BLOCK_NODES as u64 * BYTES_PER_SLOT * 2;
    if needed > settings.max_memory_bytes {
        return Err(PoissonError::Memory { depth: settings.depth, needed_bytes: needed, limit_bytes: settings.max_memory_bytes });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hat_spline_integrals_reproduce_constants_and_integrate_by_parts() {
        let (m, d) = hat_spline_integrals();
        // The splines are a partition of unity: Σ_c ∫ φ B_c = ∫ φ = 1 and Σ_c ∫ φ' B_c = 0.
        assert!((m.iter().sum::<f64>() - 1.0).abs() < 1e-12, "{m:?}");
        assert!(d.iter().sum::<f64>().abs() < 1e-12, "{d:?}");
        // Symmetry about the node: cells −2 and 1, −1 and 0 mirror each other.
        assert!((m[0] - m[3]).abs() < 1e-12 && (m[1] - m[2]).abs() < 1e-12);
        assert!((d[0] + d[3]).abs() < 1e-12 && (d[1] + d[2]).abs() < 1e-12);
        assert!(d[2] < 0.0 && d[1] > 0.0);
    }

    #[test]
    fn components_below_the_volume_threshold_are_dropped() {
        // A unit tetrahedron (volume 1/6) and a tiny one (volume 1/6000), both CCW outside.
        let tet = |o: f32, s: f32| -> Vec<[f32; 3]> { vec![[o, 0.0, 0.0], [o + s, 0.0, 0.0], [o, s, 0.0], [o, 0.0, s]] };
        let mut positions = tet(0.0, 1.0);
        positions.extend(tet(5.0, 0.1));
        let faces = |b: u32| vec![[b, b + 2, b + 1], [b, b + 1, b + 3], [b, b + 3, b + 2], [b + 1, b + 2, b + 3]];
        let mut triangles = faces(0);
        triangles.extend(faces(4));
        let (p, t) = drop_subcell_components(positions.clone(), triangles.clone(), 1e-3);
        assert_eq!((p.len(), t.len()), (4, 4));
        assert!(t.iter().flatten().all(|&i| i < 4));
        let (p, t) = drop_subcell_components(positions, triangles, 1e-5);
        assert_eq!((p.len(), t.len()), (8, 8), "both kept above the threshold");
    }

    #[test]
    fn edge_root_is_exact_for_linear_and_quadratic_profiles() {
        // Linear along x: root where it crosses.
        let mut lin = |n: [i32; 3]| n[0] as f32 - 0.3;
        let t = edge_root(&mut lin, [0, 0, 0], [1, 0, 0], 0, 0.0);
        assert!((t - 0.3).abs() < 1e-6, "{t}");
        // A parabola x² − 0.5 sampled at nodes: central slopes are exact for it.
        let mut quad = |n: [i32; 3]| (n[0] as f32).powi(2) - 0.5;
        let t = edge_root(&mut quad, [0, 0, 0], [1, 0, 0], 0, 0.0);
        assert!((t - 0.5f64.sqrt()).abs() < 1e-3, "{t}");
        // Missing neighbours fall back to linear interpolation.
        let mut holey = |n: [i32; 3]| if n[0] < 0 || n[0] > 1 { f32::NAN } else { n[0] as f32 - 0.25 };
        assert!((edge_root(&mut holey, [0, 0, 0], [1, 0, 0], 0, 0.0) - 0.25).abs() < 1e-6);
    }
}
