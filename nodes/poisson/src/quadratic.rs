//! Degree 2: the implicit function as a sum over levels of triquadratic B-splines centred on
//! the grid cells (support 3 cells per axis), on the same block-sparse layouts as degree 1
//! but indexed by cell (slot coordinate = cell index `0 .. 2^L`).
//!
//! # Basis and boundary
//! The 1-D function of cell `c` is the quadratic B-spline `B_c(x) = B(x − c − ½)` (unit cell
//! width). At the cube faces the splines that stick out are folded back by reflection
//! (`B_{−1}` onto cell 0, `B_N` onto cell `N − 1`), so every function has zero normal
//! derivative at the faces (Neumann) and the spaces stay nested: refinement is the exact
//! two-scale relation `B_c = ¼ B'_{2c−1} + ¾ B'_{2c} + ¾ B'_{2c+1} + ¼ B'_{2c+2}` with the
//! same reflection on the fine level. Mass, stiffness and divergence couple cells up to two
//! apart (5×5×5); their 1-D integrals are exact (Gauss–Legendre on the unit intervals where
//! the products are polynomials of degree ≤ 4), per coordinate, so that the folded rows at
//! the faces come out of the same code.
//!
//! # Extraction
//! The value at a grid node (a knot of every spline) is the mean of the 2×2×2 coefficients
//! around it, so the finest field is evaluated exactly at the corners of the virtual finest
//! grid and polygonised there as for degree 1; each edge vertex sits at the exact root of the
//! field along its edge (a quadratic). Candidate cells are tracked coarse → fine with the
//! convex-hull property: on a cell the field lies between the least and largest of its 27
//! coefficients, and a child's coefficients are convex combinations of its parent's.

use rayon::prelude::*;

use crate::grid::{dilate_nodes, kept_near_faces, layout_from, reach_blocks, refine_box_to_block, sort_dedup_coords, Layout, BLOCK_NODES};
use crate::operator::{conjugate_gradient, BandOperator};
use crate::solver::{drop_subcell_components, polygonise, quadratic_weights, Cube, PoissonSettings, PoissonStats};
use crate::PoissonError;

type Mesh = (Vec<[f32; 3]>, Vec<[u32; 3]>);

/// The degree-independent part of a reconstruction, handed over by the solver.
pub(crate) struct Problem<'a> {
    /// Sample positions in the unit cube.
    pub units: &'a [[f64; 3]],
    /// Sample areas (unit-cube frame).
    pub areas: &'a [f64],
    pub total_area: f64,
    pub cube: &'a Cube,
    pub settings: &'a PoissonSettings,
    /// The complete coarse level (≥ 2).
    pub l0: u32,
}

// ---------------------------------------------------------------------------------------
// 1-D integrals

/// The quadratic B-spline centred at 0 (support −1.5 .. 1.5) and its derivative.
fn spline(x: f64) -> f64 {
    let a = x.abs();
    if a < 0.5 {
        0.75 - a * a
    } else if a < 1.5 {
        0.5 * (1.5 - a) * (1.5 - a)
    } else {
        0.0
    }
}
fn dspline(x: f64) -> f64 {
    let a = x.abs();
    if a < 0.5 {
        -2.0 * x
    } else if a < 1.5 {
        -x.signum() * (1.5 - a)
    } else {
        0.0
    }
}

/// Folded index of spline `k` on `n` cells (`k` in −1 ..= n).
fn fold(k: i64, n: i64) -> i64 {
    if k < 0 {
        -1 - k
    } else if k >= n {
        2 * n - 1 - k
    } else {
        k
    }
}

/// Basis function `c` of `n` cells (value, derivative) at `x` in `0 .. n`: the spline of cell
/// `c` plus its reflections that reach into the domain.
fn basis(c: i64, n: i64, x: f64) -> (f64, f64) {
    let (mut v, mut d) = (0.0, 0.0);
    for k in [c, -1 - c, 2 * n - 1 - c] {
        if (-1..=n).contains(&k) && fold(k, n) == c {
            let t = x - k as f64 - 0.5;
            v += spline(t);
            d += dspline(t);
        }
    }
    (v, d)
}

/// 3-point Gauss–Legendre on `[j, j + 1]`: exact for polynomials of degree ≤ 5.
fn gauss_unit(j: i64, f: &mut impl FnMut(f64) -> f64) -> f64 {
    let r = (0.6f64).sqrt() * 0.5;
    let m = j as f64 + 0.5;
    (5.0 * f(m - r) + 8.0 * f(m) + 5.0 * f(m + r)) / 18.0
}

/// Per-coordinate 1-D taps of one level, unit cell width: row `c`, tap `t` couples cell `c`
/// with cell `c + t − 2`; zero where that cell lies outside `0 .. n`.
pub(crate) struct Taps {
    n: usize,
    /// `∫ φ_c φ_{c+o}` and `∫ φ_c' φ_{c+o}'` (the folded basis with itself).
    pub mass: Vec<[f32; 5]>,
    pub stiffness: Vec<[f32; 5]>,
    /// `∫ φ_c' B_{c+o}` and `∫ φ_c B_{c+o}`: the basis against the plain (unfolded, clipped)
    /// splines of the splatted vector field.
    pub div: Vec<[f32; 5]>,
    pub div_mass: Vec<[f32; 5]>,
}

/// The four integrals of row `c` on `n` cells, exactly (f64).
fn row_integrals(c: i64, n: i64) -> [[f64; 5]; 4] {
    let mut out = [[0.0; 5]; 4];
    for t in 0..5 {
        let o = c + t as i64 - 2;
        if !(0..n).contains(&o) {
            continue;
        }
        // Both supports (with reflections) lie within cells c−2 ..= c+2 clipped to the domain.
        for j in (c - 3).max(0)..(c + 3).min(n) {
            let mut sums = [0.0f64; 4];
            for (q, s) in sums.iter_mut().enumerate() {
                *s = gauss_unit(j, &mut |x| {
                    let (v, d) = basis(c, n, x);
                    match q {
                        0 => v * basis(o, n, x).0,
                        1 => d * basis(o, n, x).1,
                        2 => d * spline(x - o as f64 - 0.5),
                        _ => v * spline(x - o as f64 - 0.5),
                    }
                });
            }
            for q in 0..4 {
                out[q][t] += sums[q];
            }
        }
    }
    out
}

impl Taps {
    pub fn new(level: u32) -> Self {
        let n = 1usize << level;
        let ni = n as i64;
        let mut taps = Taps { n, mass: vec![[0.0; 5]; n], stiffness: vec![[0.0; 5]; n], div: vec![[0.0; 5]; n], div_mass: vec![[0.0; 5]; n] };
        // Rows 3 ..= n−4 see no face: one computed row serves them all.
        let interior = (n >= 8).then(|| row_integrals(3, ni));
        for c in 0..ni {
            let r = match &interior {
                Some(r) if (3..=ni - 4).contains(&c) => *r,
                _ => row_integrals(c, ni),
            };
            let f = |k: usize| r[k].map(|x| x as f32);
            let i = c as usize;
            (taps.mass[i], taps.stiffness[i], taps.div[i], taps.div_mass[i]) = (f(0), f(1), f(2), f(3));
        }
        taps
    }
    /// Taps of global coordinate `g` (zero rows outside the domain).
    fn at<'a>(&self, table: &'a [[f32; 5]], g: i32) -> &'a [f32; 5] {
        const ZERO: [f32; 5] = [0.0; 5];
        if g >= 0 && (g as usize) < self.n {
            &table[g as usize]
        } else {
            &ZERO
        }
    }
}

/// The spline weights of `u` at `level` with the faces folded: the first of 3×3×3 cells (all
/// inside the domain) and the 3 weights per axis.
pub(crate) fn folded_weights(u: [f64; 3], level: u32) -> ([i32; 3], [[f32; 3]; 3]) {
    let n = 1i32 << level;
    let (mut first, mut w) = quadratic_weights(u, level);
    for a in 0..3 {
        if first[a] < 0 {
            w[a] = [w[a][0] + w[a][1], w[a][2], 0.0];
            first[a] = 0;
        } else if first[a] + 2 >= n {
            w[a] = [0.0, w[a][0], w[a][1] + w[a][2]];
            first[a] = n - 3;
        }
    }
    (first, w)
}

// ---------------------------------------------------------------------------------------
// Grid operations on cell-indexed layouts

/// Copies plane 1 onto plane 0 where the box starts at cell −1, and plane `n−1` (in cells)
/// onto plane `n` where the box holds cell `n`: the reflection of the folded basis.
fn reflect_box(buf: &mut [f32], size: usize, lo: [i32; 3], n_cells: i32) {
    let stride = [1, size, size * size];
    for a in 0..3 {
        let mut copy = |from: usize, to: usize| {
            for i in 0..size * size {
                // The two other coordinates of the plane.
                let (u, v) = (i % size, i / size);
                let (b, c) = match a {
                    0 => (u * stride[1], v * stride[2]),
                    1 => (u * stride[0], v * stride[2]),
                    _ => (u * stride[0], v * stride[1]),
                };
                buf[to * stride[a] + b + c] = buf[from * stride[a] + b + c];
            }
        };
        if lo[a] == -1 {
            copy(1, 0);
        }
        let top = n_cells - lo[a];
        if top >= 1 && (top as usize) < size {
            copy(top as usize - 1, top as usize);
        }
    }
}

/// Refinement to the next level: fine cell `j` is ¾ of its parent `j/2` plus ¼ of the parent's
/// neighbour on `j`'s side, the coarse field reflected at the faces; `fill` for coarse cells
/// that are not allocated.
pub(crate) fn prolong(coarse_layout: &Layout, coarse: &[f32], fine_layout: &Layout, fill: f32) -> Vec<f32> {
    let n_coarse = coarse_layout.n_max;
    let mut fine = vec![0.0f32; fine_layout.n_slots()];
    fine.par_chunks_mut(BLOCK_NODES).enumerate().for_each_init(
        || vec![0.0f32; 6 * 6 * 6],
        |buf, (bi, out)| {
            let fb = fine_layout.blocks[bi];
            let lo = [4 * fb[0] - 1, 4 * fb[1] - 1, 4 * fb[2] - 1];
            coarse_layout.gather_box(coarse, lo, [6, 6, 6], fill, buf);
            reflect_box(buf, 6, lo, n_coarse);
            let refine = |src: &[f32], stride: usize, l: usize| -> f32 {
                let p = (l >> 1) + 1;
                let q = if l & 1 == 1 { p + 1 } else { p - 1 };
                0.75 * src[p * stride] + 0.25 * src[q * stride]
            };
            refine_box_to_block(buf, 6, refine, out);
        },
    );
    fine
}

/// Restriction, the transpose of [`prolong`]: coarse `c` gathers ¼ ¾ ¾ ¼ of fine
/// `2c−1 ..= 2c+2` (reflected at the faces). Cells outside the domain get 0.
pub(crate) fn restrict(fine_layout: &Layout, fine: &[f32], coarse_layout: &Layout) -> Vec<f32> {
    const S: usize = 18;
    let n_fine = fine_layout.n_max;
    let n_coarse = coarse_layout.n_max;
    let mut coarse = vec![0.0f32; coarse_layout.n_slots()];
    coarse.par_chunks_mut(BLOCK_NODES).enumerate().for_each_init(
        || (vec![0.0f32; S * S * S], vec![0.0f32; S * S * 8], vec![0.0f32; S * 8 * 8]),
        |(buf, t1, t2), (bi, out)| {
            let cb = coarse_layout.blocks[bi];
            let lo = [16 * cb[0] - 1, 16 * cb[1] - 1, 16 * cb[2] - 1];
            fine_layout.gather_box(fine, lo, [S, S, S], 0.0, buf);
            reflect_box(buf, S, lo, n_fine);
            let gather = |src: &[f32], stride: usize, c: usize| -> f32 {
                0.25 * src[2 * c * stride] + 0.75 * src[(2 * c + 1) * stride] + 0.75 * src[(2 * c + 2) * stride] + 0.25 * src[(2 * c + 3) * stride]
            };
            for zy in 0..S * S {
                for x in 0..8 {
                    t1[zy * 8 + x] = gather(&buf[zy * S..], 1, x);
                }
            }
            for z in 0..S {
                for y in 0..8 {
                    for x in 0..8 {
                        t2[z * 64 + y * 8 + x] = gather(&t1[z * S * 8 + x..], 8, y);
                    }
                }
            }
            for z in 0..8 {
                for yx in 0..64 {
                    out[z * 64 + yx] = gather(&t2[yx..], 64, z);
                }
            }
            for (l, o) in out.iter_mut().enumerate() {
                let c = [cb[0] * 8 + (l & 7) as i32, cb[1] * 8 + ((l >> 3) & 7) as i32, cb[2] * 8 + (l >> 6) as i32];
                if c.iter().any(|&x| x >= n_coarse) {
                    *o = 0.0;
                }
            }
        },
    );
    coarse
}

/// Coarse blocks that receive the restriction of the fine cells where `keep` holds (fine `j`
/// reaches coarse `⌈(j−2)/2⌉ ..= ⌊(j+1)/2⌋`).
fn parent_blocks(fine: &Layout, keep: impl Fn(usize) -> bool) -> Vec<[i32; 3]> {
    let mut out = Vec::new();
    for (bi, b) in fine.blocks.iter().enumerate() {
        let Some((lo, hi)) = kept_near_faces(bi, &keep, 1, 1) else { continue };
        // Fine block b holds cells 8b ..= 8b+7: coarse 4b−1 ..= 4b+4. Below block b>>1 only
        // from fine cell 8b of an even block, above it only from 8b+7 of an odd one.
        let range = |a: usize| (if b[a] & 1 == 0 && lo[a] { -1 } else { 0 })..=(if b[a] & 1 == 1 && hi[a] { 1 } else { 0 });
        for dz in range(2) {
            for dy in range(1) {
                for dx in range(0) {
                    out.push([(b[0] >> 1) + dx, (b[1] >> 1) + dy, (b[2] >> 1) + dz]);
                }
            }
        }
    }
    out
}

/// Blocks holding the 3×3×3 (folded) cells of every point at `level`, sorted.
fn point_blocks(units: &[[f64; 3]], level: u32) -> Vec<[i32; 3]> {
    let mut out = Vec::with_capacity(units.len() * 2);
    for &u in units {
        let (first, _) = folded_weights(u, level);
        let (lo, hi) = (first.map(|c| c >> 3), first.map(|c| (c + 2) >> 3));
        for z in lo[2]..=hi[2] {
            for y in lo[1]..=hi[1] {
                for x in lo[0]..=hi[0] {
                    out.push([x, y, z]);
                }
            }
        }
    }
    sort_dedup_coords(&mut out);
    out
}

fn mark_point_cells(units: &[[f64; 3]], layout: &Layout, active: &mut [bool]) {
    let mut slots = [u32::MAX; 27];
    for &u in units {
        let (first, _) = folded_weights(u, layout.level);
        layout.box_slots(first, [3, 3, 3], &mut slots);
        for &s in &slots {
            if s != u32::MAX {
                active[s as usize] = true;
            }
        }
    }
}

fn mask_domain(layout: &Layout, active: &mut [bool]) {
    for (s, a) in active.iter_mut().enumerate() {
        if *a && layout.node_of_slot(s).iter().any(|&c| c >= layout.n_max) {
            *a = false;
        }
    }
}

/// `b_c = ∫ ∇φ_c · V` on the cells of `layout`, `V` a cell-centred quadratic B-spline field on
/// `v_layout` (same level): per field axis, separable 5-tap `h² D M M` stencils.
fn divergence(v_layout: &Layout, v: &[Vec<f32>; 3], layout: &Layout, taps: &Taps, h: f64) -> Vec<f32> {
    const S: usize = 12;
    let h2 = (h * h) as f32;
    let mut out = vec![0.0f32; layout.n_slots()];
    out.par_chunks_mut(BLOCK_NODES).enumerate().for_each_init(
        || (vec![0.0f32; S * S * S], vec![0.0f32; S * S * 8], vec![0.0f32; S * 8 * 8]),
        |(buf, t1, t2), (bi, out)| {
            let b = layout.blocks[bi];
            let lo = [b[0] * 8 - 2, b[1] * 8 - 2, b[2] * 8 - 2];
            for axis in 0..3 {
                v_layout.gather_box(&v[axis], lo, [S, S, S], 0.0, buf);
                if buf.iter().all(|&x| x == 0.0) {
                    continue;
                }
                let table = |a: usize| if a == axis { &taps.div[..] } else { &taps.div_mass[..] };
                let (tx, ty, tz) = (table(0), table(1), table(2));
                // Tap-major along x (taps differ per output cell near the faces): vectorises.
                let txt: [[f32; 8]; 5] = std::array::from_fn(|k| std::array::from_fn(|x| taps.at(tx, b[0] * 8 + x as i32)[k]));
                for zy in 0..S * S {
                    let row = &buf[zy * S..zy * S + S];
                    let mut acc = [0.0f32; 8];
                    for k in 0..5 {
                        let r = &row[k..k + 8];
                        for x in 0..8 {
                            acc[x] += txt[k][x] * r[x];
                        }
                    }
                    t1[zy * 8..zy * 8 + 8].copy_from_slice(&acc);
                }
                for z in 0..S {
                    for y in 0..8 {
                        let t = taps.at(ty, b[1] * 8 + y as i32);
                        let mut acc = [0.0f32; 8];
                        for k in 0..5 {
                            let i = (z * S + y + k) * 8;
                            let r = &t1[i..i + 8];
                            for x in 0..8 {
                                acc[x] += t[k] * r[x];
                            }
                        }
                        t2[(z * 8 + y) * 8..(z * 8 + y) * 8 + 8].copy_from_slice(&acc);
                    }
                }
                for z in 0..8 {
                    let t = taps.at(tz, b[2] * 8 + z as i32);
                    let mut acc = [0.0f32; 64];
                    for k in 0..5 {
                        let r = &t2[(z + k) * 64..(z + k) * 64 + 64];
                        for i in 0..64 {
                            acc[i] += t[k] * r[i];
                        }
                    }
                    for i in 0..64 {
                        out[z * 64 + i] += h2 * acc[i];
                    }
                }
            }
        },
    );
    out
}

// ---------------------------------------------------------------------------------------
// The band operator

/// Side of the halo box gathered around one block (two cells each side).
const HALO: usize = 12;
const HALO_CELLS: usize = HALO * HALO * HALO;
const ABSENT: u32 = u32::MAX;

/// One sample seen from one block: its first cell in halo coordinates and its weights.
#[derive(Clone, Copy)]
struct BlockSample {
    halo_first: [u8; 3],
    weights: [[f32; 3]; 3],
    coef: f32,
}

/// The screening rows of the cells of one block (where cells hold several samples each).
struct BlockRow {
    local: u16,
    row: [f32; 125],
}

enum Screening {
    Samples { start: Vec<u32>, samples: Vec<BlockSample> },
    Rows { start: Vec<u32>, rows: Vec<BlockRow> },
}

struct Operator<'a> {
    layout: &'a Layout,
    taps: &'a Taps,
    h: f32,
    neighbours: Vec<[u32; 27]>,
    any_active: Vec<bool>,
    active: &'a [bool],
    screening: Screening,
}

impl<'a> Operator<'a> {
    /// `n_applies`: how many times the operator will be applied (it decides whether per-cell
    /// screening rows pay for their construction).
    fn new(layout: &'a Layout, taps: &'a Taps, h: f64, active: &'a [bool], points: &LevelPoints, coef: &[f32], n_applies: usize) -> Self {
        let n_blocks = layout.n_blocks();
        let neighbours: Vec<[u32; 27]> = layout
            .blocks
            .par_iter()
            .map(|&b| {
                std::array::from_fn(|o| {
                    let nb = [b[0] + (o % 3) as i32 - 1, b[1] + ((o / 3) % 3) as i32 - 1, b[2] + (o / 9) as i32 - 1];
                    if nb.iter().any(|&c| c < 0) {
                        ABSENT
                    } else {
                        layout.block_index(nb).unwrap_or(ABSENT)
                    }
                })
            })
            .collect();
        let any_active = active.par_chunks(BLOCK_NODES).map(|a| a.iter().any(|&x| x)).collect();
        // (block, sample) pairs: every block that holds one of the sample's 27 cells.
        let mut pairs: Vec<(u32, u32)> = Vec::with_capacity(points.first.len() * 2);
        for (i, first) in points.first.iter().enumerate() {
            let blo = first.map(|c| c >> 3);
            let bhi = first.map(|c| (c + 2) >> 3);
            for bz in blo[2]..=bhi[2] {
                for by in blo[1]..=bhi[1] {
                    for bx in blo[0]..=bhi[0] {
                        if let Some(b) = layout.block_index([bx, by, bz]) {
                            pairs.push((b, i as u32));
                        }
                    }
                }
            }
        }
        pairs.sort_unstable();
        let mut start = vec![0u32; n_blocks + 1];
        for &(b, _) in &pairs {
            start[b as usize + 1] += 1;
        }
        for b in 0..n_blocks {
            start[b + 1] += start[b];
        }
        let samples: Vec<BlockSample> = pairs
            .par_iter()
            .map(|&(b, i)| {
                let block = layout.blocks[b as usize];
                let first = points.first[i as usize];
                BlockSample {
                    halo_first: std::array::from_fn(|a| (first[a] - (block[a] * 8 - 2)) as u8),
                    weights: points.weights[i as usize],
                    coef: coef[i as usize],
                }
            })
            .collect();
        drop(pairs);
        // Per-cell rows cost 125 multiply-adds per screened cell and apply, plus about 27 per
        // (block, sample, cell inside) pair to build; per-sample screening about 27 · 2 per
        // (block, sample) pair and apply. Rows where they are cheaper and fit in 256 MB.
        let n_screened: usize = (0..n_blocks)
            .into_par_iter()
            .map(|bi| {
                let mut hit = [false; BLOCK_NODES];
                for s in &samples[start[bi] as usize..start[bi + 1] as usize] {
                    for_inside(s, |l, _| hit[l] = true);
                }
                hit.iter().filter(|&&x| x).count()
            })
            .sum();
        let rows_bytes = n_screened * std::mem::size_of::<BlockRow>();
        let rows_cost = n_screened * 125 * n_applies + samples.len() * 27 * 27;
        let samples_cost = samples.len() * 54 * n_applies;
        let screening = if rows_cost < samples_cost && rows_bytes < 256 << 20 {
            build_rows(start, samples, n_blocks)
        } else {
            Screening::Samples { start, samples }
        };
        Operator { layout, taps, h: h as f32, neighbours, any_active, active, screening }
    }

    /// Block `bi`'s cells with a two-cell halo (0 where unallocated) into `buf`.
    fn gather_halo(&self, input: &[f32], bi: usize, buf: &mut [f32]) {
        let nb = &self.neighbours[bi];
        // Halo coordinate h ↔ block offset (h + 6) >> 3 (0, 1, 2), local (h + 6) & 7.
        for hz in 0..HALO {
            let (dz, lz) = ((hz + 6) >> 3, (hz + 6) & 7);
            for hy in 0..HALO {
                let (dy, ly) = ((hy + 6) >> 3, (hy + 6) & 7);
                let row = &mut buf[(hz * HALO + hy) * HALO..][..HALO];
                let base = lz * 64 + ly * 8;
                let at = |dx: usize| nb[dx + 3 * dy + 9 * dz];
                let copy = |row: &mut [f32], block: u32, from: usize, len: usize| {
                    if block == ABSENT {
                        row.fill(0.0);
                    } else {
                        let s = block as usize * BLOCK_NODES + base + from;
                        row.copy_from_slice(&input[s..s + len]);
                    }
                };
                copy(&mut row[0..2], at(0), 6, 2);
                copy(&mut row[2..10], at(1), 0, 8);
                copy(&mut row[10..12], at(2), 0, 2);
            }
        }
    }
}

/// Calls `f(local index, weight)` for the sample's cells that lie inside its block.
fn for_inside(s: &BlockSample, mut f: impl FnMut(usize, f32)) {
    for z in 0..3 {
        let lz = s.halo_first[2] as i32 + z as i32 - 2;
        if !(0..8).contains(&lz) {
            continue;
        }
        for y in 0..3 {
            let ly = s.halo_first[1] as i32 + y as i32 - 2;
            if !(0..8).contains(&ly) {
                continue;
            }
            for x in 0..3 {
                let lx = s.halo_first[0] as i32 + x as i32 - 2;
                if (0..8).contains(&lx) {
                    f((lx + 8 * ly + 64 * lz) as usize, s.weights[0][x] * s.weights[1][y] * s.weights[2][z]);
                }
            }
        }
    }
}

/// Per-cell screening rows `row[o] = Σ_samples coef w_cell w_{cell+o}` (o over 5×5×5), summed
/// in f64 in sample order.
fn build_rows(start: Vec<u32>, samples: Vec<BlockSample>, n_blocks: usize) -> Screening {
    let per_block: Vec<Vec<BlockRow>> = (0..n_blocks)
        .into_par_iter()
        .map(|bi| {
            // Row offset of box cell j (x + 3y + 9z) relative to box cell 0 in a 5×5×5 row.
            const BOX_IN_ROW: [usize; 27] = {
                let mut t = [0usize; 27];
                let mut j = 0;
                while j < 27 {
                    t[j] = j % 3 + 5 * ((j / 3) % 3) + 25 * (j / 9);
                    j += 1;
                }
                t
            };
            let mut index = vec![u32::MAX; BLOCK_NODES];
            let mut rows: Vec<(u16, [f64; 125])> = Vec::new();
            for s in &samples[start[bi] as usize..start[bi + 1] as usize] {
                let mut w = [0.0f64; 27];
                for z in 0..3 {
                    for y in 0..3 {
                        for x in 0..3 {
                            w[x + 3 * y + 9 * z] = s.weights[0][x] as f64 * s.weights[1][y] as f64 * s.weights[2][z] as f64;
                        }
                    }
                }
                let f = s.halo_first.map(|c| c as i32 - 2);
                for_inside(s, |l, _| {
                    if index[l] == u32::MAX {
                        index[l] = rows.len() as u32;
                        rows.push((l as u16, [0.0; 125]));
                    }
                    let row = &mut rows[index[l] as usize].1;
                    // This cell's position k in the sample's 3×3×3 box; box cell j sits at
                    // offset j − k, i.e. row index base + BOX_IN_ROW[j].
                    let k = [(l & 7) as i32 - f[0], ((l >> 3) & 7) as i32 - f[1], (l >> 6) as i32 - f[2]];
                    let wk = w[(k[0] + 3 * k[1] + 9 * k[2]) as usize] * s.coef as f64;
                    let base = ((2 - k[0]) + 5 * (2 - k[1]) + 25 * (2 - k[2])) as usize;
                    let row = &mut row[base..base + 63];
                    for j in 0..27 {
                        row[BOX_IN_ROW[j]] += wk * w[j];
                    }
                });
            }
            rows.into_iter().map(|(local, r)| BlockRow { local, row: r.map(|x| x as f32) }).collect()
        })
        .collect();
    let mut row_start = vec![0u32; n_blocks + 1];
    let mut rows = Vec::with_capacity(per_block.iter().map(|r| r.len()).sum());
    for (bi, r) in per_block.into_iter().enumerate() {
        rows.extend(r);
        row_start[bi + 1] = rows.len() as u32;
    }
    Screening::Rows { start: row_start, rows }
}

impl BandOperator for Operator<'_> {
    /// `out = mask ⊙ (K input) + S input`; returns `input · out`.
    fn apply(&self, input: &[f32], out: &mut [f32]) -> f64 {
        let taps = self.taps;
        let partial: Vec<f64> = out
            .par_chunks_mut(BLOCK_NODES)
            .enumerate()
            .map_init(
                || (vec![0.0f32; HALO_CELLS], vec![0.0f32; HALO * HALO * 8 * 2], vec![0.0f32; HALO * 64 * 2]),
                |(buf, tx, ty), (bi, out)| {
                    if !self.any_active[bi] {
                        out.fill(0.0);
                        return 0.0;
                    }
                    let b = self.layout.blocks[bi];
                    let act = &self.active[bi * BLOCK_NODES..(bi + 1) * BLOCK_NODES];
                    self.gather_halo(input, bi, buf);
                    // K = h (S M M + M S M + M M S), separably: along x, M u and S u; along y,
                    // M (S_x u) + S (M_x u) and M (M_x u); along z, M (…) + S (M M u).
                    let (mx, sx) = tx.split_at_mut(HALO * HALO * 8);
                    // Along x the taps differ per output cell (faces): transposed, tap-major,
                    // so that the 8 outputs of a row vectorise.
                    let along_x = |table: &[[f32; 5]]| -> [[f32; 8]; 5] { std::array::from_fn(|k| std::array::from_fn(|x| taps.at(table, b[0] * 8 + x as i32)[k])) };
                    let (tm, ts) = (along_x(&taps.mass), along_x(&taps.stiffness));
                    for zy in 0..HALO * HALO {
                        let row = &buf[zy * HALO..zy * HALO + HALO];
                        let (mut am, mut as_) = ([0.0f32; 8], [0.0f32; 8]);
                        for k in 0..5 {
                            let r = &row[k..k + 8];
                            for x in 0..8 {
                                am[x] += tm[k][x] * r[x];
                                as_[x] += ts[k][x] * r[x];
                            }
                        }
                        mx[zy * 8..zy * 8 + 8].copy_from_slice(&am);
                        sx[zy * 8..zy * 8 + 8].copy_from_slice(&as_);
                    }
                    let (two, mm) = ty.split_at_mut(HALO * 64);
                    for z in 0..HALO {
                        for y in 0..8 {
                            let g = b[1] * 8 + y as i32;
                            let (m, s) = (taps.at(&taps.mass, g), taps.at(&taps.stiffness, g));
                            let (mut t, mut u) = ([0.0f32; 8], [0.0f32; 8]);
                            for k in 0..5 {
                                let i = (z * HALO + y + k) * 8;
                                let (ms, ss) = (&mx[i..i + 8], &sx[i..i + 8]);
                                for x in 0..8 {
                                    t[x] += m[k] * ss[x] + s[k] * ms[x];
                                    u[x] += m[k] * ms[x];
                                }
                            }
                            let o = z * 64 + y * 8;
                            two[o..o + 8].copy_from_slice(&t);
                            mm[o..o + 8].copy_from_slice(&u);
                        }
                    }
                    for z in 0..8 {
                        let g = b[2] * 8 + z as i32;
                        let (m, s) = (taps.at(&taps.mass, g), taps.at(&taps.stiffness, g));
                        let mut acc = [0.0f32; 64];
                        for k in 0..5 {
                            let (a, c) = (&two[(z + k) * 64..(z + k) * 64 + 64], &mm[(z + k) * 64..(z + k) * 64 + 64]);
                            for i in 0..64 {
                                acc[i] += m[k] * a[i] + s[k] * c[i];
                            }
                        }
                        for i in 0..64 {
                            let l = z * 64 + i;
                            out[l] = if act[l] { self.h * acc[i] } else { 0.0 };
                        }
                    }
                    let halo_index = |c: [usize; 3]| c[0] + HALO * (c[1] + HALO * c[2]);
                    match &self.screening {
                        Screening::Samples { start, samples } => {
                            for s in &samples[start[bi] as usize..start[bi + 1] as usize] {
                                let f = s.halo_first.map(|c| c as usize);
                                let mut v = 0.0f32;
                                for z in 0..3 {
                                    for y in 0..3 {
                                        let row = &buf[halo_index([f[0], f[1] + y, f[2] + z])..][..3];
                                        let wyz = s.weights[1][y] * s.weights[2][z];
                                        v += wyz * (s.weights[0][0] * row[0] + s.weights[0][1] * row[1] + s.weights[0][2] * row[2]);
                                    }
                                }
                                let cv = s.coef * v;
                                if f.iter().all(|&c| (2..=7).contains(&c)) {
                                    // The whole 3×3×3 box lies inside the block.
                                    let l0 = (f[0] - 2) + 8 * (f[1] - 2) + 64 * (f[2] - 2);
                                    for z in 0..3 {
                                        for y in 0..3 {
                                            let wyz = cv * s.weights[1][y] * s.weights[2][z];
                                            let o = &mut out[l0 + 8 * y + 64 * z..][..3];
                                            for x in 0..3 {
                                                o[x] += wyz * s.weights[0][x];
                                            }
                                        }
                                    }
                                } else {
                                    for_inside(s, |l, w| out[l] += w * cv);
                                }
                            }
                        }
                        Screening::Rows { start, rows } => {
                            for r in &rows[start[bi] as usize..start[bi + 1] as usize] {
                                let l = r.local as usize;
                                let c = [(l & 7), (l >> 3) & 7, l >> 6];
                                let mut acc = 0.0f32;
                                for dz in 0..5 {
                                    for dy in 0..5 {
                                        let row = &buf[halo_index([c[0], c[1] + dy, c[2] + dz])..][..5];
                                        let o = 5 * dy + 25 * dz;
                                        for dx in 0..5 {
                                            acc += r.row[o + dx] * row[dx];
                                        }
                                    }
                                }
                                out[l] += acc;
                            }
                        }
                    }
                    (0..BLOCK_NODES)
                        .map(|l| buf[halo_index([(l & 7) + 2, ((l >> 3) & 7) + 2, (l >> 6) + 2])] as f64 * out[l] as f64)
                        .sum::<f64>()
                },
            )
            .collect();
        partial.iter().sum()
    }
}

/// The samples' folded 3×3×3 cells at one level: first cell, slots, weights.
struct LevelPoints {
    first: Vec<[i32; 3]>,
    slots: Vec<[u32; 27]>,
    weights: Vec<[[f32; 3]; 3]>,
}

impl LevelPoints {
    fn new(units: &[[f64; 3]], layout: &Layout) -> Self {
        let per: Vec<([i32; 3], [u32; 27], [[f32; 3]; 3])> = units
            .par_iter()
            .map(|&u| {
                let (first, w) = folded_weights(u, layout.level);
                let mut s = [u32::MAX; 27];
                layout.box_slots(first, [3, 3, 3], &mut s);
                (first, s, w)
            })
            .collect();
        let mut lp = LevelPoints { first: Vec::with_capacity(per.len()), slots: Vec::with_capacity(per.len()), weights: Vec::with_capacity(per.len()) };
        for (f, s, w) in per {
            lp.first.push(f);
            lp.slots.push(s);
            lp.weights.push(w);
        }
        lp
    }
    /// The field at sample `i` (NaN where a cell is missing or undefined).
    fn value(&self, i: usize, field: &[f32]) -> f64 {
        let (s, w) = (&self.slots[i], &self.weights[i]);
        let mut v = 0.0f64;
        for z in 0..3 {
            for y in 0..3 {
                for x in 0..3 {
                    let slot = s[x + 3 * y + 9 * z];
                    let f = if slot == u32::MAX { f32::NAN } else { field[slot as usize] };
                    v += (w[0][x] * w[1][y] * w[2][z]) as f64 * f as f64;
                }
            }
        }
        v
    }
}

// ---------------------------------------------------------------------------------------
// Extraction helpers

/// Cells (all 27 coefficients of their hull finite, reflected at the faces) whose hull range
/// passes `keep(min, max)`.
fn scan_hulls(layout: &Layout, field: &[f32], keep: impl Fn(f32, f32) -> bool + Sync) -> Vec<[i32; 3]> {
    const S: usize = 10;
    let n = layout.n_max;
    let mut out: Vec<[i32; 3]> = (0..layout.n_blocks())
        .into_par_iter()
        .map_init(
            || vec![0.0f32; S * S * S],
            |buf, bi| {
                let b = layout.blocks[bi];
                let lo = [b[0] * 8 - 1, b[1] * 8 - 1, b[2] * 8 - 1];
                layout.gather_box(field, lo, [S, S, S], f32::NAN, buf);
                reflect_box(buf, S, lo, n);
                let mut found = Vec::new();
                for z in 0..8 {
                    for y in 0..8 {
                        for x in 0..8 {
                            let g = [lo[0] + 1 + x as i32, lo[1] + 1 + y as i32, lo[2] + 1 + z as i32];
                            if g.iter().any(|&c| c >= n) {
                                continue;
                            }
                            let (mut mn, mut mx, mut finite) = (f32::MAX, f32::MIN, true);
                            for dz in 0..3 {
                                for dy in 0..3 {
                                    for dx in 0..3 {
                                        let v = buf[(x + dx) + S * ((y + dy) + S * (z + dz))];
                                        finite &= v.is_finite();
                                        mn = mn.min(v);
                                        mx = mx.max(v);
                                    }
                                }
                            }
                            if finite && keep(mn, mx) {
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

/// The field at the grid nodes (the knots): node `n` is the mean of the 2×2×2 coefficients
/// `n−1, n` per axis (reflected at the faces); NaN where one is undefined. On the blocks of
/// `layout` plus the blocks above them that hold node `8b + 8`.
fn node_values(layout: &Layout, field: &[f32]) -> (Layout, Vec<f32>) {
    const S: usize = 9;
    let n = layout.n_max;
    let mut blocks = layout.blocks.clone();
    blocks.extend(reach_blocks(layout, |s| field[s].is_finite(), 0, 1));
    let nodes = layout_from(layout.level, blocks);
    let mut values = vec![f32::NAN; nodes.n_slots()];
    values.par_chunks_mut(BLOCK_NODES).enumerate().for_each_init(
        || vec![0.0f32; S * S * S],
        |buf, (bi, out)| {
            let b = nodes.blocks[bi];
            let lo = [b[0] * 8 - 1, b[1] * 8 - 1, b[2] * 8 - 1];
            layout.gather_box(field, lo, [S, S, S], f32::NAN, buf);
            reflect_box(buf, S, lo, n);
            for z in 0..8 {
                for y in 0..8 {
                    for x in 0..8 {
                        let g = [b[0] * 8 + x as i32, b[1] * 8 + y as i32, b[2] * 8 + z as i32];
                        if g.iter().any(|&c| c > n) {
                            continue;
                        }
                        let mut s = 0.0f32;
                        for k in 0..8 {
                            s += buf[(x + (k & 1)) + S * ((y + ((k >> 1) & 1)) + S * (z + (k >> 2)))];
                        }
                        out[x + 8 * y + 64 * z] = 0.125 * s;
                    }
                }
            }
        },
    );
    (nodes, values)
}

/// Where `iso` crosses the grid edge from node `n0` along `axis` on the degree-2 field with
/// coefficients `coef` (cell-indexed, `n_cells` per axis), as a fraction of the edge: along
/// the edge the field is exactly the quadratic of the three line coefficients `g_{i−1}, g_i,
/// g_{i+1}` (each the mean over the 2×2 cells around the edge), and its root in `[0, 1]` is
/// unique when the end values straddle `iso`. `None` where a coefficient is missing.
pub(crate) fn edge_root(coef: &mut impl FnMut([i32; 3]) -> f32, n0: [i32; 3], axis: usize, n_cells: i32, iso: f32) -> Option<f64> {
    let clamp = |c: i32| c.clamp(0, n_cells - 1);
    let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
    let mut g = [0.0f64; 3];
    for (k, gk) in g.iter_mut().enumerate() {
        let mut s = 0.0f64;
        for q in 0..4 {
            let mut cell = [0i32; 3];
            cell[axis] = clamp(n0[axis] - 1 + k as i32);
            cell[b] = clamp(n0[b] - 1 + (q & 1) as i32);
            cell[c] = clamp(n0[c] - 1 + (q >> 1) as i32);
            s += coef(cell) as f64;
        }
        *gk = 0.25 * s;
    }
    if g.iter().any(|v| !v.is_finite()) {
        return None;
    }
    // f(t) = ½(1−t)² g0 + (¾ − (t−½)²) g1 + ½ t² g2 − iso = k0 + k1 t + k2 t².
    let k0 = 0.5 * (g[0] + g[1]) - iso as f64;
    let k1 = g[1] - g[0];
    let k2 = 0.5 * g[0] - g[1] + 0.5 * g[2];
    let f1 = k0 + k1 + k2;
    if k0 == 0.0 {
        return Some(0.0);
    }
    if f1 == 0.0 {
        return Some(1.0);
    }
    if k0 * f1 > 0.0 {
        return None;
    }
    if k2.abs() <= 1e-12 * (k1.abs() + k0.abs()) {
        return (k1 != 0.0).then(|| (-k0 / k1).clamp(0.0, 1.0));
    }
    let disc = (k1 * k1 - 4.0 * k2 * k0).max(0.0);
    let q = -0.5 * (k1 + k1.signum() * disc.sqrt());
    let roots = [q / k2, if q != 0.0 { k0 / q } else { f64::NAN }];
    // Exactly one root lies in [0, 1] (the end values differ in sign); take the nearer one.
    roots.into_iter().filter(|t| t.is_finite()).min_by(|a, b| dist01(*a).total_cmp(&dist01(*b))).map(|t| t.clamp(0.0, 1.0))
}

fn dist01(t: f64) -> f64 {
    if t < 0.0 {
        -t
    } else if t > 1.0 {
        t - 1.0
    } else {
        0.0
    }
}

// ---------------------------------------------------------------------------------------
// The solve

/// Degree-2 hierarchy, cascadic solve and extraction; `v_layout`, `v`: the splatted normal
/// field refined to the finest level.
pub(crate) fn solve(
    problem: &Problem<'_>,
    v_layout: Layout,
    v: [Vec<f32>; 3],
    cancelled: &(dyn Fn() -> bool + Sync),
) -> Result<(Mesh, PoissonStats), PoissonError> {
    let Problem { units, areas, total_area, cube, settings, l0 } = *problem;
    let depth = settings.depth;
    let h_fine = 1.0 / (1u64 << depth) as f64;
    let fine_taps = Taps::new(depth);
    // V's cell k reaches basis cells k−2 ..= k+2.
    let mut fine_blocks = reach_blocks(&v_layout, |s| v.iter().any(|c| c[s] != 0.0), 2, 2);
    fine_blocks.extend(point_blocks(units, depth));
    let fine_layout = layout_from(depth, fine_blocks);
    let b_fine = divergence(&v_layout, &v, &fine_layout, &fine_taps, h_fine);
    drop(v);
    drop(v_layout);

    struct Level {
        layout: Layout,
        rhs: Vec<f32>,
        active: Vec<bool>,
    }
    let mut levels: Vec<Level> = Vec::new();
    {
        let mut layout = fine_layout;
        let mut rhs = b_fine;
        let mut active: Vec<bool> = rhs.iter().map(|&b| b != 0.0).collect();
        mark_point_cells(units, &layout, &mut active);
        // As for degree 1: the finest band also holds the cells next to those.
        for b in reach_blocks(&layout, |s| active[s], 1, 1) {
            layout.ensure_block(b);
        }
        active.resize(layout.n_slots(), false);
        rhs.resize(layout.n_slots(), 0.0);
        let mut active = dilate_nodes(&layout, &active);
        mask_domain(&layout, &mut active);
        levels.push(Level { layout, rhs, active });
    }
    for level in (l0..depth).rev() {
        let fine = levels.last().ok_or(PoissonError::Failed("no levels".into()))?;
        let mut blocks = parent_blocks(&fine.layout, |s| fine.active[s]);
        blocks.extend(point_blocks(units, level));
        if level == l0 {
            let last = ((1i32 << level) - 1) / 8;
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
        mark_point_cells(units, &layout, &mut active);
        mask_domain(&layout, &mut active);
        levels.push(Level { layout, rhs, active });
    }
    levels.reverse();

    let iso_band = 0.25f32;
    let mut total: Option<(Layout, Vec<f32>)> = None;
    let mut candidates: Vec<[i32; 3]> = Vec::new();
    let mut stats = PoissonStats::default();
    let mut mesh: Mesh = (Vec::new(), Vec::new());
    let n_levels = levels.len();
    for (li, lev) in levels.into_iter().enumerate() {
        if cancelled() {
            return Err(PoissonError::Cancelled);
        }
        let Level { mut layout, mut rhs, mut active } = lev;
        let level = layout.level;
        // The stiffness reaches two cells: the blocks holding those, and the children
        // (2c−1 ..= 2c+2 per axis) of the coarser level's candidate cells.
        for b in reach_blocks(&layout, |s| active[s], 2, 2) {
            layout.ensure_block(b);
        }
        let mut children = Vec::with_capacity(candidates.len());
        for c in &candidates {
            let lo = c.map(|x| (2 * x - 1).max(0) >> 3);
            let hi = c.map(|x| (2 * x + 2) >> 3);
            for z in lo[2]..=hi[2] {
                for y in lo[1]..=hi[1] {
                    for x in lo[0]..=hi[0] {
                        children.push([x, y, z]);
                    }
                }
            }
        }
        sort_dedup_coords(&mut children);
        for b in children {
            layout.ensure_block(b);
        }
        rhs.resize(layout.n_slots(), 0.0);
        active.resize(layout.n_slots(), false);
        let h = 1.0 / (1u64 << level) as f64;
        let taps = Taps::new(level);
        let points = LevelPoints::new(units, &layout);
        let alpha = settings.point_weight * (1u64 << level) as f64;
        let coef: Vec<f32> = areas.iter().map(|&a| (alpha * a) as f32).collect();

        let mut field = match &total {
            Some((cl, c)) => prolong(cl, c, &layout, f32::NAN),
            None => vec![0.0; layout.n_slots()],
        };
        let coarse_clean: Vec<f32> = field.par_iter().map(|&v| if v.is_finite() { v } else { 0.0 }).collect();
        let max_iters = if li == 0 { 300 } else { settings.iterations as usize };
        let op = Operator::new(&layout, &taps, h, &active, &points, &coef, max_iters + 1);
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
                    let c = layout.node_of_slot(s);
                    let m = |a: usize| taps.mass[c[a] as usize][2];
                    let k = |a: usize| taps.stiffness[c[a] as usize][2];
                    *d = (h as f32) * (k(0) * m(1) * m(2) + m(0) * k(1) * m(2) + m(0) * m(1) * k(2));
                }
            }
        });
        for ((sl, w), &c) in points.slots.iter().zip(&points.weights).zip(&coef) {
            for z in 0..3 {
                for y in 0..3 {
                    for x in 0..3 {
                        let s = sl[x + 3 * y + 9 * z];
                        if s != u32::MAX {
                            let wk = w[0][x] * w[1][y] * w[2][z];
                            diag[s as usize] += c * wk * wk;
                        }
                    }
                }
            }
        }
        conjugate_gradient(&op, diag, rhs, &mut field, max_iters, if li == 0 { 1e-6 } else { 1e-5 });
        drop(op);
        stats.n_unknowns += active.iter().filter(|&&a| a).count();
        let mean_at_samples = |field: &[f32]| -> f32 {
            let sum: f64 = (0..units.len()).map(|i| areas[i] * points.value(i, field)).sum();
            (sum / total_area) as f32
        };
        if li == 0 && settings.point_weight == 0.0 {
            // Unscreened, χ is fixed only up to a constant: put the samples' mean at 0.
            let mean = mean_at_samples(&field);
            for f in field.iter_mut().filter(|f| f.is_finite()) {
                *f -= mean;
            }
        }
        if li + 1 < n_levels {
            candidates = scan_hulls(&layout, &field, |min, max| min <= iso_band && max >= -iso_band);
        } else {
            stats.n_finest_band_nodes = active.iter().filter(|&&a| a).count();
            let iso_value = mean_at_samples(&field);
            stats.iso_value = iso_value;
            if !iso_value.is_finite() || iso_value.abs() > iso_band {
                return Err(PoissonError::Failed(format!(
                    "iso-value {iso_value} outside the tracked band ±{iso_band}: the normals may be inconsistent"
                )));
            }
            let (nodes, values) = node_values(&layout, &field);
            mesh = polygonise(&nodes, &values, iso_value, cube, Some((&layout, &field)));
            let cell = cube.side / layout.n_max as f64;
            mesh = drop_subcell_components(mesh.0, mesh.1, cell * cell * cell);
        }
        total = Some((layout, field));
    }
    Ok((mesh, stats))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The same integrals by the midpoint rule on 4000 points per cell (independent of the
    /// Gauss rule and of the piecewise structure).
    fn midpoint(c: i64, o: i64, n: i64, q: usize) -> f64 {
        let m = 4000;
        let mut s = 0.0;
        for i in 0..(n * m) {
            let x = (i as f64 + 0.5) / m as f64;
            let (v, d) = basis(c, n, x);
            let (vo, dov) = basis(o, n, x);
            let b = spline(x - o as f64 - 0.5);
            s += match q {
                0 => v * vo,
                1 => d * dov,
                2 => d * b,
                _ => v * b,
            };
        }
        s / m as f64
    }

    #[test]
    fn one_d_integrals_match_quadrature_and_the_closed_forms() {
        let n = 16;
        let taps = Taps::new(4);
        // Interior rows: the known B-spline mass and stiffness (unit spacing).
        let mass = [1.0 / 120.0, 26.0 / 120.0, 66.0 / 120.0, 26.0 / 120.0, 1.0 / 120.0];
        let stiff = [-1.0 / 6.0, -1.0 / 3.0, 1.0, -1.0 / 3.0, -1.0 / 6.0];
        for t in 0..5 {
            assert!((taps.mass[7][t] as f64 - mass[t]).abs() < 1e-6, "{:?}", taps.mass[7]);
            assert!((taps.stiffness[7][t] as f64 - stiff[t]).abs() < 1e-6, "{:?}", taps.stiffness[7]);
        }
        // Every row, faces included, against the midpoint rule.
        for c in 0..n {
            for t in 0..5 {
                let o = c + t as i64 - 2;
                if !(0..n).contains(&o) {
                    assert_eq!([taps.mass[c as usize][t], taps.div[c as usize][t]], [0.0, 0.0]);
                    continue;
                }
                let tables = [&taps.mass, &taps.stiffness, &taps.div, &taps.div_mass];
                for (q, table) in tables.iter().enumerate() {
                    let exact = midpoint(c, o, n, q);
                    assert!((table[c as usize][t] as f64 - exact).abs() < 2e-6, "row {c} tap {t} integral {q}: {} vs {exact}", table[c as usize][t]);
                }
            }
        }
        // The folded basis is a partition of unity, so Σ_o ∫ φ_c φ_o = ∫ φ_c, which folding keeps
        // at 1 (the reflected part of a face spline lands inside); stiffness rows sum to 0.
        for c in 0..n as usize {
            assert!((taps.mass[c].iter().sum::<f32>() - 1.0).abs() < 1e-6, "row {c}: {:?}", taps.mass[c]);
            assert!(taps.stiffness[c].iter().sum::<f32>().abs() < 1e-6);
        }
        // Neumann: the folded basis has zero derivative at both faces.
        for c in [0, 1, n - 2, n - 1] {
            assert!(basis(c, n, 1e-9).1.abs() < 1e-6 && basis(c, n, n as f64 - 1e-9).1.abs() < 1e-6);
        }
    }

    #[test]
    fn refinement_reproduces_the_coarse_basis_exactly() {
        // Coarse basis c on n cells equals Σ_j P[j][c] fine basis j on 2n cells (x in coarse units).
        let n = 8i64;
        for c in 0..n {
            // P[j][c]: fine j is ¾ parent j/2 + ¼ its neighbour on j's side, reflected.
            let weight = |j: i64| -> f64 {
                let p = j >> 1;
                let q = fold(if j & 1 == 1 { p + 1 } else { p - 1 }, n);
                (if p == c { 0.75 } else { 0.0 }) + (if q == c { 0.25 } else { 0.0 })
            };
            for i in 0..=800 {
                let x = n as f64 * i as f64 / 800.0;
                let fine: f64 = (0..2 * n).map(|j| weight(j) * basis(j, 2 * n, 2.0 * x.min(n as f64 - 1e-12)).0).sum();
                let coarse = basis(c, n, x.min(n as f64 - 1e-12)).0;
                assert!((fine - coarse).abs() < 1e-12, "cell {c} at {x}: {fine} vs {coarse}");
            }
        }
    }

    #[test]
    fn restriction_is_the_transpose_of_prolongation() {
        // Random coarse u and fine v on complete small grids: <P u, v> = <u, R v>.
        let coarse = layout_from(3, [[0, 0, 0]]);
        let fine = layout_from(4, (0..8).map(|k| [k & 1, (k >> 1) & 1, k >> 2]));
        let mut seed = 1u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 33) as f64 / (1u64 << 31) as f64) as f32 - 0.5
        };
        let u: Vec<f32> = (0..coarse.n_slots()).map(|_| rnd()).collect();
        let v: Vec<f32> = (0..fine.n_slots()).map(|_| rnd()).collect();
        let pu = prolong(&coarse, &u, &fine, 0.0);
        let rv = restrict(&fine, &v, &coarse);
        let lhs: f64 = pu.iter().zip(&v).map(|(&a, &b)| a as f64 * b as f64).sum();
        let rhs: f64 = u.iter().zip(&rv).map(|(&a, &b)| a as f64 * b as f64).sum();
        assert!((lhs - rhs).abs() < 1e-4 * lhs.abs().max(1.0), "{lhs} vs {rhs}");
    }

    #[test]
    fn the_edge_root_is_the_root_of_the_field_along_the_edge() {
        // Coefficients varying along x only: g = c (cell index) ² / 10.
        let mut coef = |c: [i32; 3]| (c[0] * c[0]) as f32 / 10.0;
        // Edge from node 4 along x: field f(t) = ½(1−t)² 0.9 + (¾ − (t−½)²) 1.6 + ½ t² 2.5.
        let f = |t: f64| 0.5 * (1.0 - t).powi(2) * 0.9 + (0.75 - (t - 0.5).powi(2)) * 1.6 + 0.5 * t * t * 2.5;
        let iso = f(0.37) as f32;
        let t = edge_root(&mut coef, [4, 2, 2], 0, 16, iso).unwrap();
        assert!((t - 0.37).abs() < 1e-5, "{t}");
        // No crossing on this edge: none.
        assert!(edge_root(&mut coef, [4, 2, 2], 0, 16, 10.0).is_none());
    }
}
