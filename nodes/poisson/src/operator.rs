//! The band system `(K + α S)` of one level as a matrix-free operator, and the Jacobi-
//! preconditioned conjugate-gradient solve that uses it.
//!
//! Per block the input is gathered once with a one-node halo through a 27-entry neighbour
//! table (built once per level), the 27-point stiffness stencil runs row by row (8 nodes at a
//! time, so it vectorises), and the screening of the samples whose cells touch the block is
//! added from the same halo buffer: no hash lookups and no scattered writes inside CG, and the
//! blocks are independent, so the apply is parallel and its result does not depend on the
//! thread count. Every reduction is summed per block and then in block order (deterministic).

use rayon::prelude::*;

use crate::grid::{Layout, BLOCK_NODES};

/// Side of the halo box gathered around one block.
const HALO: usize = 10;
const HALO_NODES: usize = HALO * HALO * HALO;
const ABSENT: u32 = u32::MAX;

/// One sample's screening seen from one block: the halo index of its cell's min corner, and
/// the trilinear weights of its 8 corners.
#[derive(Clone, Copy)]
struct BlockSample {
    halo_min: u16,
    /// Local index (in this block) of the min corner; may lie outside the block.
    local_min: i16,
    /// Bit k set: corner k lies inside this block (the block writes only those).
    inside: u8,
    weights: [f32; 8],
    coef: f32,
}

/// The screening of all samples in one cell, seen from one block: `matrix[8k + j] =
/// Σ_samples coef w_k w_j`.
#[derive(Clone, Copy)]
struct BlockCell {
    halo_min: u16,
    local_min: i16,
    inside: u8,
    matrix: [f32; 64],
}

/// Samples per block (CSR, samples in index order within a block), or, where cells hold
/// several samples each (the coarse levels), their per-cell matrices.
enum Screening {
    Samples { start: Vec<u32>, samples: Vec<BlockSample> },
    Cells { start: Vec<u32>, cells: Vec<BlockCell> },
}

/// Halo offsets of the 8 corners of a cell (corner `k` = `x + 2y + 4z`).
const CORNER_OFFSETS: [usize; 8] = [0, 1, HALO, HALO + 1, HALO * HALO, HALO * HALO + 1, HALO * HALO + HALO, HALO * HALO + HALO + 1];
/// Local-index offsets of the 8 corners of a cell within a block.
const LOCAL_OFFSETS: [i16; 8] = [0, 1, 8, 9, 64, 65, 72, 73];

/// A symmetric positive (semi-)definite band system applied matrix-free: `out = A input`,
/// returning `input · out` (summed per block in block order, so deterministic).
pub(crate) trait BandOperator: Sync {
    fn apply(&self, input: &[f32], out: &mut [f32]) -> f64;
}

impl BandOperator for Operator<'_> {
    fn apply(&self, input: &[f32], out: &mut [f32]) -> f64 {
        Operator::apply(self, input, out)
    }
}

pub(crate) struct Operator<'a> {
    layout: &'a Layout,
    neighbours: Vec<[u32; 27]>,
    touches_boundary: Vec<bool>,
    any_active: Vec<bool>,
    stencils: &'a [[f32; 27]; 8],
    active: &'a [bool],
    screening: Screening,
}

impl<'a> Operator<'a> {
    /// `corner_slots[i]` / `corner_weights[i]`: sample `i`'s cell corners and weights at this
    /// level (`corner_slots[i][0] == u32::MAX` for samples without a cell here), `coef[i]` its
    /// screening weight.
    pub fn new(
        layout: &'a Layout,
        stencils: &'a [[f32; 27]; 8],
        active: &'a [bool],
        corner_slots: &[[u32; 8]],
        corner_weights: &[[f32; 8]],
        coef: &[f32],
    ) -> Self {
        let n_blocks = layout.n_blocks();
        let neighbours: Vec<[u32; 27]> = layout
            .blocks
            .par_iter()
            .map(|&b| {
                std::array::from_fn(|o| {
                    let d = [(o % 3) as i32 - 1, ((o / 3) % 3) as i32 - 1, (o / 9) as i32 - 1];
                    let nb = [b[0] + d[0], b[1] + d[1], b[2] + d[2]];
                    if nb.iter().any(|&c| c < 0) {
                        ABSENT
                    } else {
                        layout.block_index(nb).unwrap_or(ABSENT)
                    }
                })
            })
            .collect();
        let n_max = layout.n_max;
        let touches_boundary = layout.blocks.iter().map(|b| (0..3).any(|a| b[a] == 0 || b[a] * 8 + 7 >= n_max)).collect();
        let any_active = active.par_chunks(BLOCK_NODES).map(|a| a.iter().any(|&x| x)).collect();

        // (block, sample) pairs: every block that holds a corner of the sample's cell.
        let mut pairs: Vec<(u32, u32)> = Vec::with_capacity(corner_slots.len() * 2);
        for (i, s) in corner_slots.iter().enumerate() {
            if s[0] == ABSENT {
                continue;
            }
            let mut seen = [ABSENT; 8];
            for (k, &slot) in s.iter().enumerate() {
                let b = slot / BLOCK_NODES as u32;
                if !seen[..k].contains(&b) {
                    pairs.push((b, i as u32));
                }
                seen[k] = b;
            }
        }
        pairs.sort_unstable();
        let mut sample_start = vec![0u32; n_blocks + 1];
        // `sample_start` becomes the CSR offsets of `samples` by block.
        for &(b, _) in &pairs {
            sample_start[b as usize + 1] += 1;
        }
        for b in 0..n_blocks {
            sample_start[b + 1] += sample_start[b];
        }
        let samples = pairs
            .par_iter()
            .map(|&(b, i)| {
                let i = i as usize;
                let s = &corner_slots[i];
                let block = layout.blocks[b as usize];
                // The cell's min corner in halo coordinates (the halo starts one node below).
                let min = layout.node_of_slot(s[0] as usize);
                let h: [usize; 3] = std::array::from_fn(|a| (min[a] - (block[a] * 8 - 1)) as usize);
                let mut inside = 0u8;
                for (k, &slot) in s.iter().enumerate() {
                    if slot / BLOCK_NODES as u32 == b {
                        inside |= 1 << k;
                    }
                }
                let local_min = (h[0] as i16 - 1) + 8 * (h[1] as i16 - 1) + 64 * (h[2] as i16 - 1);
                BlockSample { halo_min: (h[0] + HALO * h[1] + HALO * HALO * h[2]) as u16, local_min, inside, weights: corner_weights[i], coef: coef[i] }
            })
            .collect();
        let screening = aggregate_cells(sample_start, samples);
        Operator { layout, neighbours, touches_boundary, any_active, stencils, active, screening }
    }

    /// Copies block `bi`'s nodes and their one-node halo (0 where unallocated) into `buf`.
    fn gather_halo(&self, input: &[f32], bi: usize, buf: &mut [f32; HALO_NODES]) {
        let nb = &self.neighbours[bi];
        // Halo coordinate → (neighbour offset + 1, local coordinate).
        let seg = |h: usize| -> (usize, usize) {
            match h {
                0 => (0, 7),
                9 => (2, 0),
                _ => (1, h - 1),
            }
        };
        for hz in 0..HALO {
            let (dz, lz) = seg(hz);
            for hy in 0..HALO {
                let (dy, ly) = seg(hy);
                let row = &mut buf[hz * HALO * HALO + hy * HALO..][..HALO];
                let base = lz * 64 + ly * 8;
                let at = |dx: usize| nb[dx + 3 * dy + 9 * dz];
                let (b0, b1, b2) = (at(0), at(1), at(2));
                row[0] = if b0 == ABSENT { 0.0 } else { input[b0 as usize * BLOCK_NODES + base + 7] };
                if b1 == ABSENT {
                    row[1..9].fill(0.0);
                } else {
                    let src = b1 as usize * BLOCK_NODES + base;
                    row[1..9].copy_from_slice(&input[src..src + 8]);
                }
                row[9] = if b2 == ABSENT { 0.0 } else { input[b2 as usize * BLOCK_NODES + base] };
            }
        }
    }

    /// `out = mask ⊙ (K input) + S input`; returns `input · out` (f64, summed per block in
    /// block order).
    pub fn apply(&self, input: &[f32], out: &mut [f32]) -> f64 {
        let n_max = self.layout.n_max;
        let partial: Vec<f64> = out
            .par_chunks_mut(BLOCK_NODES)
            .enumerate()
            .map_init(
                || Box::new([0.0f32; HALO_NODES]),
                |buf, (bi, out)| {
                    if !self.any_active[bi] {
                        out.fill(0.0);
                        return 0.0;
                    }
                    let act = &self.active[bi * BLOCK_NODES..(bi + 1) * BLOCK_NODES];
                    self.gather_halo(input, bi, buf);
                    if self.touches_boundary[bi] {
                        let b = self.layout.blocks[bi];
                        for l in 0..BLOCK_NODES {
                            if !act[l] {
                                out[l] = 0.0;
                                continue;
                            }
                            let c = [l & 7, (l >> 3) & 7, l >> 6];
                            let g = [b[0] * 8 + c[0] as i32, b[1] * 8 + c[1] as i32, b[2] * 8 + c[2] as i32];
                            let class: usize = (0..3).map(|a| ((g[a] == 0 || g[a] == n_max) as usize) << a).sum();
                            let st = &self.stencils[class];
                            let mut acc = 0.0f32;
                            let mut o = 0;
                            for dz in 0..3 {
                                for dy in 0..3 {
                                    let row = c[0] + HALO * (c[1] + dy) + HALO * HALO * (c[2] + dz);
                                    acc += st[o] * buf[row] + st[o + 1] * buf[row + 1] + st[o + 2] * buf[row + 2];
                                    o += 3;
                                }
                            }
                            out[l] = acc;
                        }
                    } else {
                        let st = &self.stencils[0];
                        for z in 0..8 {
                            for y in 0..8 {
                                let mut acc = [0.0f32; 8];
                                let mut o = 0;
                                for dz in 0..3 {
                                    for dy in 0..3 {
                                        let row = &buf[HALO * (y + dy) + HALO * HALO * (z + dz)..][..HALO];
                                        let (s0, s1, s2) = (st[o], st[o + 1], st[o + 2]);
                                        for x in 0..8 {
                                            acc[x] += s0 * row[x] + s1 * row[x + 1] + s2 * row[x + 2];
                                        }
                                        o += 3;
                                    }
                                }
                                let l0 = 8 * y + 64 * z;
                                for x in 0..8 {
                                    out[l0 + x] = if act[l0 + x] { acc[x] } else { 0.0 };
                                }
                            }
                        }
                    }
                    match &self.screening {
                        Screening::Samples { start, samples } => {
                            for smp in &samples[start[bi] as usize..start[bi + 1] as usize] {
                                let h = smp.halo_min as usize;
                                let v: f32 = (0..8).map(|k| smp.weights[k] * buf[h + CORNER_OFFSETS[k]]).sum();
                                for k in 0..8 {
                                    if smp.inside & (1 << k) != 0 {
                                        out[(smp.local_min + LOCAL_OFFSETS[k]) as usize] += smp.coef * smp.weights[k] * v;
                                    }
                                }
                            }
                        }
                        Screening::Cells { start, cells } => {
                            for cell in &cells[start[bi] as usize..start[bi + 1] as usize] {
                                let h = cell.halo_min as usize;
                                let p: [f32; 8] = std::array::from_fn(|j| buf[h + CORNER_OFFSETS[j]]);
                                for k in 0..8 {
                                    if cell.inside & (1 << k) != 0 {
                                        let row = &cell.matrix[8 * k..8 * k + 8];
                                        let v: f32 = (0..8).map(|j| row[j] * p[j]).sum();
                                        out[(cell.local_min + LOCAL_OFFSETS[k]) as usize] += v;
                                    }
                                }
                            }
                        }
                    }
                    let centre = |l: usize| buf[(l & 7) + 1 + HALO * (((l >> 3) & 7) + 1) + HALO * HALO * ((l >> 6) + 1)];
                    (0..BLOCK_NODES).map(|l| centre(l) as f64 * out[l] as f64).sum::<f64>()
                },
            )
            .collect();
        partial.iter().sum()
    }
}

/// Per-cell screening matrices where the samples share cells (at least 4 samples per cell
/// on average, i.e. the coarse levels), else the samples themselves.
fn aggregate_cells(start: Vec<u32>, samples: Vec<BlockSample>) -> Screening {
    let n_blocks = start.len() - 1;
    let mut order: Vec<u32> = (0..samples.len() as u32).collect();
    // Within a block: by cell, then by sample index (deterministic sums).
    for b in 0..n_blocks {
        order[start[b] as usize..start[b + 1] as usize].sort_by_key(|&i| (samples[i as usize].halo_min, i));
    }
    let mut n_cells = 0usize;
    for b in 0..n_blocks {
        let range = &order[start[b] as usize..start[b + 1] as usize];
        n_cells += range.iter().enumerate().filter(|&(k, &i)| k == 0 || samples[range[k - 1] as usize].halo_min != samples[i as usize].halo_min).count();
    }
    if samples.len() < 4 * n_cells {
        return Screening::Samples { start, samples };
    }
    let mut cell_start = vec![0u32; n_blocks + 1];
    let mut cells: Vec<BlockCell> = Vec::with_capacity(n_cells);
    for b in 0..n_blocks {
        let range = &order[start[b] as usize..start[b + 1] as usize];
        let mut k = 0;
        while k < range.len() {
            let first = &samples[range[k] as usize];
            let mut matrix = [0.0f64; 64];
            while k < range.len() && samples[range[k] as usize].halo_min == first.halo_min {
                let smp = &samples[range[k] as usize];
                for r in 0..8 {
                    for c in 0..8 {
                        matrix[8 * r + c] += smp.coef as f64 * smp.weights[r] as f64 * smp.weights[c] as f64;
                    }
                }
                k += 1;
            }
            cells.push(BlockCell { halo_min: first.halo_min, local_min: first.local_min, inside: first.inside, matrix: matrix.map(|m| m as f32) });
        }
        cell_start[b + 1] = cells.len() as u32;
    }
    Screening::Cells { start: cell_start, cells }
}

/// Jacobi-preconditioned CG on `op` for `op y = rhs` from `y = 0`, accumulated straight into
/// `x` (`x += y`); stops after `max_iters` or when the residual has dropped by `rel_tol`.
/// Consumes the right-hand side (it becomes the residual) and the diagonal (it becomes its
/// inverse), so that the finest level holds no extra vectors.
pub(crate) fn conjugate_gradient(op: &impl BandOperator, mut diag: Vec<f32>, rhs: Vec<f32>, x: &mut [f32], max_iters: usize, rel_tol: f64) {
    let n = rhs.len();
    let mut r = rhs;
    // Jacobi: z = r / diag (0 where the diagonal vanishes), as a multiplication.
    diag.par_iter_mut().for_each(|d| *d = if *d > 0.0 { 1.0 / *d } else { 0.0 });
    let diag = &diag[..];
    let precondition = |r: f32, inv_d: f32| r * inv_d;
    let mut p: Vec<f32> = r.par_iter().zip(diag).map(|(&r, &d)| precondition(r, d)).collect();
    let block_sums = |f: &(dyn Fn(usize) -> f64 + Sync)| -> f64 { (0..n / BLOCK_NODES).into_par_iter().map(f).collect::<Vec<f64>>().iter().sum() };
    let dot_block = |bi: usize, a: &[f32], b: &[f32]| -> f64 {
        let range = bi * BLOCK_NODES..(bi + 1) * BLOCK_NODES;
        a[range.clone()].iter().zip(&b[range]).map(|(&u, &v)| u as f64 * v as f64).sum()
    };
    let mut rz = block_sums(&|bi| dot_block(bi, &r, &p));
    let r0 = block_sums(&|bi| dot_block(bi, &r, &r)).sqrt();
    if r0 == 0.0 {
        return;
    }
    let mut q = vec![0.0f32; n];
    for _ in 0..max_iters {
        let pq = op.apply(&p, &mut q);
        if pq <= 0.0 {
            break;
        }
        let step = (rz / pq) as f32;
        // x += step p, r -= step q, and the new r·r and r·z, in one pass.
        let sums: Vec<(f64, f64)> = x
            .par_chunks_mut(BLOCK_NODES)
            .zip(r.par_chunks_mut(BLOCK_NODES))
            .zip(p.par_chunks(BLOCK_NODES))
            .zip(q.par_chunks(BLOCK_NODES))
            .zip(diag.par_chunks(BLOCK_NODES))
            .map(|((((x, r), p), q), d)| {
                let (mut rr, mut rz) = (0.0f64, 0.0f64);
                for l in 0..x.len() {
                    x[l] += step * p[l];
                    r[l] -= step * q[l];
                    rr += r[l] as f64 * r[l] as f64;
                    rz += r[l] as f64 * precondition(r[l], d[l]) as f64;
                }
                (rr, rz)
            })
            .collect();
        let rr: f64 = sums.iter().map(|s| s.0).sum();
        if rr.sqrt() < rel_tol * r0 {
            break;
        }
        let rz_next: f64 = sums.iter().map(|s| s.1).sum();
        let beta = (rz_next / rz) as f32;
        rz = rz_next;
        p.par_iter_mut().zip(&r).zip(diag).for_each(|((p, &r), &d)| *p = precondition(r, d) + beta * *p);
    }
}
