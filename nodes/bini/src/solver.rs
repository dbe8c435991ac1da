//! Weighted pixel-graph Laplacians (the normal equations of BiNI / d-BiNI), a piecewise-constant
//! aggregation hierarchy over the pixel grid, and conjugate gradients preconditioned by either
//! Jacobi (the reference's choice) or a symmetric multigrid V-cycle.
//!
//! The BiNI normal matrix `AᵀWA (+ λM)` is a graph Laplacian on the 4-neighbour pixel grid: an
//! edge between a pixel and its upper neighbour carries `w_up·ñz_i² + (1 − w_up')·ñz_up²`, and so
//! on. The integration code assembles it matrix-free into a [`Laplacian`] (five weights per node:
//! up, down, left, right and the partner in the other layer for d-BiNI's front/back coupling,
//! plus a diagonal shift, the depth-prior weight).
//!
//! The solver works on its own copy of the operator, a [`Level`], with the nodes renumbered
//! *red-black*: colour `(row + col + layer) mod 2`, all red nodes first, then all black ones,
//! each block layer by layer in raster order. Every neighbour of a node (including its partner, which sits in
//! the other layer) has the other colour, so
//! * a Gauss-Seidel half-sweep over one colour has no dependencies between its updates: it
//!   runs on several threads and has no loop-carried latency (the lexicographic
//!   sweep this replaced spent most of its time waiting for the previous pixel's division);
//! * neighbours are stored as indices into the *other* block, so the kernels read one block and
//!   write the other with plain slices.
//!
//! The crate README's solver section says what each step bought on the 512² d-BiNI case
//! (`cargo bench -p econ-bini`, run beside the previous solver).
//!
//! Aggregating 2×2 pixel blocks keeps the grid structure on every coarse level (the directions of
//! the fine edges are kept), and the Galerkin coarse operator `PᵀAP` (P piecewise constant) is
//! just sums of fine weights, so the hierarchy is rebuilt in O(n) per IRLS iteration.
//!
//! Passes over large blocks are split into fixed chunks and run on the rayon pool the engine
//! installs; partial sums are added in chunk order, so results do not depend on the thread count.

use std::ops::Range;

use rayon::prelude::*;

use crate::par::{CHUNK, Sums2, chunked, chunked2, chunked_sum};

/// Neighbour slots of a node in the assembly format: up, down, left, right, partner in the
/// other layer.
pub(crate) const N_SLOTS: usize = 5;
pub(crate) const SLOT_UP: usize = 0;
pub(crate) const SLOT_DOWN: usize = 1;
pub(crate) const SLOT_LEFT: usize = 2;
pub(crate) const SLOT_RIGHT: usize = 3;
pub(crate) const SLOT_PARTNER: usize = 4;

/// Grid neighbours of a node in a [`Level`] (up, down, left, right).
const N_GRID: usize = 4;

/// The assembly format: a symmetric graph Laplacian plus diagonal shift,
/// `(A x)_i = d_i x_i − Σ_s w_is x_{nbr_is}` with `d_i = shift_i + Σ_s w_is` (the solver
/// computes `d`). Missing neighbours point at the node itself with weight 0.
#[derive(Debug, Clone)]
pub(crate) struct Laplacian {
    pub nbr: Vec<[u32; N_SLOTS]>,
    pub weight: Vec<[f64; N_SLOTS]>,
    pub shift: Vec<f64>,
}

impl Laplacian {
    pub fn n(&self) -> usize {
        self.nbr.len()
    }

    /// `y = A x` in the assembly numbering (tests compare the solver's operator against it).
    #[cfg(test)]
    pub fn apply(&self, x: &[f64], y: &mut [f64]) {
        for i in 0..self.n() {
            let d = self.shift[i] + self.weight[i].iter().sum::<f64>();
            let mut acc = d * x[i];
            for s in 0..N_SLOTS {
                acc -= self.weight[i][s] * x[self.nbr[i][s] as usize];
            }
            y[i] = acc;
        }
    }
}

/// Where each node sits: layer (0 front, 1 back), row and column on the pixel grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct NodeCoord {
    pub layer: u8,
    pub row: u32,
    pub col: u32,
}

impl NodeCoord {
    fn colour(&self) -> usize {
        ((self.row + self.col + self.layer as u32) & 1) as usize
    }
}

/// The number type of a [`Level`]: f64 for the CG's operator, f32 for the multigrid hierarchy
/// (the V-cycle only needs to be a good approximate inverse, and half the bytes per node is
/// what its memory-bound sweeps are limited by).
pub(crate) trait Real:
    Copy
    + Send
    + Sync
    + PartialOrd
    + std::fmt::Debug
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
    + std::ops::AddAssign
    + std::ops::SubAssign
    + 'static
{
    const ZERO: Self;
    const ONE: Self;
    fn from_f64(v: f64) -> Self;
    fn to_f64(self) -> f64;
    /// Stands in for an empty other block, so that "missing neighbour = index 0" reads a 0.
    fn empty_block() -> &'static [Self];
}

impl Real for f64 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    fn from_f64(v: f64) -> Self {
        v
    }
    fn to_f64(self) -> f64 {
        self
    }
    fn empty_block() -> &'static [Self] {
        static ZERO: [f64; 1] = [0.0];
        &ZERO
    }
}

impl Real for f32 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    fn from_f64(v: f64) -> Self {
        v as f32
    }
    fn to_f64(self) -> f64 {
        self as f64
    }
    fn empty_block() -> &'static [Self] {
        static ZERO: [f32; 1] = [0.0];
        &ZERO
    }
}

/// A coupling between a node and its partner in the other layer (d-BiNI's silhouette term).
#[derive(Debug, Clone, Copy)]
struct Partner<T> {
    node: u32,
    other: u32,
    weight: T,
}

/// One level of the operator in red-black numbering: nodes `0..n_red` are red, the rest black.
/// `nbr` of a red node indexes the black block (0-based), of a black node the red block; a
/// missing neighbour is index 0 with weight 0.
#[derive(Debug, Clone)]
pub(crate) struct Level<T> {
    n_red: usize,
    nbr: Vec<[u32; N_GRID]>,
    weight: Vec<[T; N_GRID]>,
    shift: Vec<T>,
    diag: Vec<T>,
    /// `1/diag`, 0 where the diagonal vanishes (an isolated node without a prior).
    inv_diag: Vec<T>,
    /// Partner couplings sorted by `node`, both directions listed.
    partners: Vec<Partner<T>>,
    /// Entries `0..n_red_partners` of `partners` have a red `node`.
    n_red_partners: usize,
}

/// `Σ_s w_s · other[nb_s]`.
#[inline(always)]
fn neighbour_sum<T: Real>(nb: &[u32; N_GRID], w: &[T; N_GRID], other: &[T]) -> T {
    (w[0] * other[nb[0] as usize] + w[1] * other[nb[1] as usize])
        + (w[2] * other[nb[2] as usize] + w[3] * other[nb[3] as usize])
}

impl<T: Real> Level<T> {
    fn n(&self) -> usize {
        self.nbr.len()
    }

    /// Recomputes `diag` and `inv_diag` from `shift`, the grid weights and the partners.
    fn update_diag(&mut self) {
        let (weight, shift) = (&self.weight, &self.shift);
        chunked(&mut self.diag, |range, out| {
            for ((d, w), &s) in out.iter_mut().zip(&weight[range.clone()]).zip(&shift[range]) {
                *d = s + w[0] + w[1] + w[2] + w[3];
            }
            0.0
        });
        for p in &self.partners {
            self.diag[p.node as usize] += p.weight;
        }
        let diag = &self.diag;
        chunked(&mut self.inv_diag, |range, out| {
            for (inv, &d) in out.iter_mut().zip(&diag[range]) {
                *inv = if d > T::ZERO { T::ONE / d } else { T::ZERO };
            }
            0.0
        });
    }

    /// The block of `x` that the neighbours of `colour`'s nodes index.
    fn other_block<'a>(&self, x: &'a [T], colour: usize) -> &'a [T] {
        let block = if colour == 0 { &x[self.n_red..] } else { &x[..self.n_red] };
        if block.is_empty() { T::empty_block() } else { block }
    }

    fn colour_range(&self, colour: usize) -> Range<usize> {
        if colour == 0 { 0..self.n_red } else { self.n_red..self.n() }
    }

    /// The per-node arrays of nodes `range` (global numbering), for kernels that zip them.
    #[allow(clippy::type_complexity)]
    fn rows(&self, range: Range<usize>) -> (&[[u32; N_GRID]], &[[T; N_GRID]], &[T], &[T]) {
        (&self.nbr[range.clone()], &self.weight[range.clone()], &self.diag[range.clone()], &self.inv_diag[range])
    }

    /// `y = A x` and returns `x·y`.
    fn apply_dot(&self, x: &[T], y: &mut [T]) -> f64 {
        let mut dot = 0.0;
        let (y_red, y_black) = y.split_at_mut(self.n_red);
        for (colour, y_block) in [(0, y_red), (1, y_black)] {
            let base = self.colour_range(colour).start;
            let other = self.other_block(x, colour);
            dot += chunked(y_block, |range, out| {
                let range = base + range.start..base + range.end;
                let (nbr, weight, diag, _) = self.rows(range.clone());
                let mut d = 0.0;
                for ((((o, nb), w), &dg), &xi) in out.iter_mut().zip(nbr).zip(weight).zip(diag).zip(&x[range]) {
                    let v = dg * xi - neighbour_sum(nb, w, other);
                    *o = v;
                    d += (xi * v).to_f64();
                }
                d
            });
        }
        for p in &self.partners {
            let c = p.weight * x[p.other as usize];
            y[p.node as usize] -= c;
            dot -= (x[p.node as usize] * c).to_f64();
        }
        dot
    }

    /// `r = b − A x`.
    fn residual(&self, b: &[T], x: &[T], r: &mut [T]) {
        let (r_red, r_black) = r.split_at_mut(self.n_red);
        for (colour, r_block) in [(0, r_red), (1, r_black)] {
            let base = self.colour_range(colour).start;
            let other = self.other_block(x, colour);
            chunked(r_block, |range, out| {
                let range = base + range.start..base + range.end;
                let (nbr, weight, diag, _) = self.rows(range.clone());
                for (((((o, nb), w), &dg), &xi), &bi) in
                    out.iter_mut().zip(nbr).zip(weight).zip(diag).zip(&x[range.clone()]).zip(&b[range])
                {
                    *o = bi - (dg * xi - neighbour_sum(nb, w, other));
                }
                0.0
            });
        }
        for p in &self.partners {
            let v = p.weight * x[p.other as usize];
            r[p.node as usize] += v;
        }
    }

    /// One Gauss-Seidel half-sweep over the nodes of `colour` (their neighbours all have the
    /// other colour, so the order inside the sweep does not matter).
    fn gauss_seidel_half(&self, colour: usize, b: &[T], x: &mut [T]) {
        let range = self.colour_range(colour);
        let (x_red, x_black) = x.split_at_mut(self.n_red);
        let (own, other): (&mut [T], &[T]) = if colour == 0 { (x_red, x_black) } else { (x_black, x_red) };
        let other = if other.is_empty() { T::empty_block() } else { other };
        let base = range.start;
        chunked(own, |range, out| {
            let range = base + range.start..base + range.end;
            let (nbr, weight, _, inv_diag) = self.rows(range.clone());
            for ((((o, nb), w), &inv), &bi) in out.iter_mut().zip(nbr).zip(weight).zip(inv_diag).zip(&b[range]) {
                *o = (bi + neighbour_sum(nb, w, other)) * inv;
            }
            0.0
        });
        let partners = if colour == 0 {
            &self.partners[..self.n_red_partners]
        } else {
            &self.partners[self.n_red_partners..]
        };
        for p in partners {
            let (i, j) = (p.node as usize, p.other as usize);
            let v = p.weight * x[j] * self.inv_diag[i];
            x[i] += v;
        }
    }

    /// `sweeps` forward red-black sweeps from `x = 0` (whatever `x` holds is overwritten: a
    /// half-sweep never reads its own colour, and the first one sees a zero black block, so it
    /// is just `x_red = b_red / d`).
    fn presmooth_from_zero(&self, b: &[T], x: &mut [T], sweeps: usize) {
        let (x_red, _) = x.split_at_mut(self.n_red);
        let (b_red, inv_red) = (&b[..self.n_red], &self.inv_diag[..self.n_red]);
        chunked(x_red, |range, out| {
            for ((o, &b), &d) in out.iter_mut().zip(&b_red[range.clone()]).zip(&inv_red[range]) {
                *o = b * d;
            }
            0.0
        });
        self.gauss_seidel_half(1, b, x);
        for _ in 1..sweeps {
            self.gauss_seidel_half(0, b, x);
            self.gauss_seidel_half(1, b, x);
        }
    }

    /// The adjoint of the forward sweeps: black then red, `sweeps` times.
    fn postsmooth(&self, b: &[T], x: &mut [T], sweeps: usize) {
        for _ in 0..sweeps {
            self.gauss_seidel_half(1, b, x);
            self.gauss_seidel_half(0, b, x);
        }
    }

    /// The coarse right-hand side `Pᵀ(b − A x)` right after a forward sweep, without forming
    /// the residual: the black half-sweep has just solved the black rows (their residual is 0
    /// up to rounding), so each aggregate sums the residuals of its red children.
    fn restrict_residual_after_presmooth(
        &self,
        b: &[T],
        x: &[T],
        children: &[[u32; 4]],
        parent_of_fine: &[u32],
        coarse_b: &mut [T],
    ) {
        let other = self.other_block(x, 0);
        chunked(coarse_b, |range, out| {
            for (o, ch) in out.iter_mut().zip(&children[range]) {
                let mut sum = T::ZERO;
                for &f in &ch[..2] {
                    if f != NO_CHILD {
                        let i = f as usize;
                        sum += b[i] - (self.diag[i] * x[i] - neighbour_sum(&self.nbr[i], &self.weight[i], other));
                    }
                }
                *o = sum;
            }
            0.0
        });
        for p in &self.partners[..self.n_red_partners] {
            let v = p.weight * x[p.other as usize];
            coarse_b[parent_of_fine[p.node as usize] as usize] += v;
        }
    }

    /// The node pairs `(i, j, w)` with `i < j` of the off-diagonal part, global numbering.
    fn edges(&self) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
        let grid = (0..self.n()).flat_map(move |i| {
            let other_base = if i < self.n_red { self.n_red } else { 0 };
            (0..N_GRID).map(move |s| (i, other_base + self.nbr[i][s] as usize, self.weight[i][s].to_f64()))
        });
        let partners = self.partners.iter().map(|p| (p.node as usize, p.other as usize, p.weight.to_f64()));
        grid.chain(partners).filter(|&(i, j, w)| w != 0.0 && i < j)
    }
}

/// The red-black numbering of `coords`: `order[k]` is the original index of solver node `k`,
/// and the number of red nodes.
fn red_black_order(coords: &[NodeCoord]) -> (Vec<u32>, usize) {
    let mut order: Vec<u32> = (0..coords.len() as u32).filter(|&i| coords[i as usize].colour() == 0).collect();
    let n_red = order.len();
    order.extend((0..coords.len() as u32).filter(|&i| coords[i as usize].colour() == 1));
    (order, n_red)
}

/// An empty level (all weights 0) over `coords` (already in red-black order, `n_red` red) with
/// the grid neighbours found through their coordinates and partner slots where `has_partner`.
fn level_structure<T: Real>(coords: &[NodeCoord], n_red: usize, has_partner: &[bool]) -> Level<T> {
    let n = coords.len();
    let n_layers = coords.iter().map(|c| c.layer as usize + 1).max().unwrap_or(1);
    let rows = coords.iter().map(|c| c.row as usize + 1).max().unwrap_or(1);
    let cols = coords.iter().map(|c| c.col as usize + 1).max().unwrap_or(1);
    const NONE: u32 = u32::MAX;
    let cell = |l: usize, r: usize, c: usize| (l * rows + r) * cols + c;
    let mut index = vec![NONE; n_layers * rows * cols];
    for (k, c) in coords.iter().enumerate() {
        index[cell(c.layer as usize, c.row as usize, c.col as usize)] = k as u32;
    }
    let at = |l: usize, r: isize, c: isize| -> Option<usize> {
        if r < 0 || c < 0 || r as usize >= rows || c as usize >= cols || l >= n_layers {
            return None;
        }
        let v = index[cell(l, r as usize, c as usize)];
        (v != NONE).then_some(v as usize)
    };
    let mut nbr = Vec::with_capacity(n);
    let mut partners = Vec::new();
    for (k, c) in coords.iter().enumerate() {
        let other_base = if k < n_red { n_red } else { 0 };
        let (l, r, col) = (c.layer as usize, c.row as isize, c.col as isize);
        let mut s = [0u32; N_GRID];
        for (slot, (dr, dc)) in [(-1, 0), (1, 0), (0, -1), (0, 1)].into_iter().enumerate() {
            if let Some(j) = at(l, r + dr, col + dc) {
                s[slot] = (j - other_base) as u32;
            }
        }
        nbr.push(s);
        if has_partner[k]
            && n_layers == 2
            && let Some(j) = at(1 - l, r, col)
        {
            partners.push(Partner { node: k as u32, other: j as u32, weight: T::ZERO });
        }
    }
    let n_red_partners = partners.iter().filter(|p| (p.node as usize) < n_red).count();
    Level {
        n_red,
        nbr,
        weight: vec![[T::ZERO; N_GRID]; n],
        shift: vec![T::ZERO; n],
        diag: vec![T::ZERO; n],
        inv_diag: vec![T::ZERO; n],
        partners,
        n_red_partners,
    }
}

/// Dense LDLᵀ of the coarsest operator; pivots that vanish (the constant null space of each
/// connected component without a prior) are dropped, which gives a consistent pseudo-solve.
#[derive(Debug, Clone, Default)]
struct DenseFactor {
    n: usize,
    l: Vec<f64>,
    d_inv: Vec<f64>,
}

impl DenseFactor {
    fn factor<T: Real>(op: &Level<T>) -> Self {
        let n = op.n();
        let mut a = vec![0.0; n * n];
        for i in 0..n {
            a[i * n + i] = op.diag[i].to_f64();
        }
        for (i, j, w) in op.edges() {
            a[i * n + j] -= w;
            a[j * n + i] -= w;
        }
        let scale = op.diag.iter().fold(0.0f64, |m, &d| m.max(d.to_f64().abs())).max(f64::MIN_POSITIVE);
        let pivot_floor = 1e-10 * scale;
        // Column-oriented LDLᵀ: `l` holds L row-major (unit diagonal implicit).
        let mut l = vec![0.0; n * n];
        let mut d = vec![0.0; n];
        let mut d_inv = vec![0.0; n];
        let mut ld = vec![0.0; n];
        for j in 0..n {
            let row_j = &l[j * n..j * n + j];
            for k in 0..j {
                ld[k] = row_j[k] * d[k];
            }
            let dj = a[j * n + j] - (0..j).map(|k| row_j[k] * ld[k]).sum::<f64>();
            d[j] = dj;
            let keep = dj > pivot_floor;
            d_inv[j] = if keep { 1.0 / dj } else { 0.0 };
            if !keep {
                continue;
            }
            for i in j + 1..n {
                let row_i = &l[i * n..i * n + j];
                let v = a[i * n + j] - row_i.iter().zip(&ld[..j]).map(|(x, y)| x * y).sum::<f64>();
                l[i * n + j] = v / dj;
            }
        }
        DenseFactor { n, l, d_inv }
    }

    fn solve<T: Real>(&self, b: &[T], x: &mut [T]) {
        let n = self.n;
        let mut v: Vec<f64> = b[..n].iter().map(|b| b.to_f64()).collect();
        self.solve_f64(&mut v);
        for (x, v) in x.iter_mut().zip(v) {
            *x = T::from_f64(v);
        }
    }

    fn solve_f64(&self, x: &mut [f64]) {
        let n = self.n;
        for i in 0..n {
            let row = &self.l[i * n..i * n + i];
            x[i] -= row.iter().zip(&x[..i]).map(|(l, x)| l * x).sum::<f64>();
        }
        for i in 0..n {
            x[i] *= self.d_inv[i];
        }
        for i in (0..n).rev() {
            let xi = x[i];
            let row = &self.l[i * n..i * n + i];
            for (xk, l) in x[..i].iter_mut().zip(row) {
                *xk -= l * xi;
            }
        }
    }
}

/// One coarse level: its operator and how it is tied to the next finer level.
#[derive(Debug, Clone)]
struct CoarseLevel {
    op: Level<f32>,
    /// Fine node → its aggregate here.
    parent_of_fine: Vec<u32>,
    /// The (up to four) fine nodes of each aggregate: red ones in slots 0–1, black ones in
    /// 2–3, `u32::MAX` in unused slots.
    children: Vec<[u32; 4]>,
    /// For each fine partner entry: the index of the coarse partner entry it adds to.
    partner_of_fine_partner: Vec<u32>,
    /// Per fine node and grid slot: 1 where the edge leaves the node's aggregate (its weight
    /// goes into the coarse edge), 0 where it stays inside (it cancels in `PᵀAP`).
    crossing: Vec<[f32; N_GRID]>,
}

const NO_CHILD: u32 = u32::MAX;

/// Groups the nodes of a level by (layer, row/2, col/2) into the next coarser level.
fn coarsen(fine: &Level<f32>, coords: &[NodeCoord]) -> (CoarseLevel, Vec<NodeCoord>) {
    // Aggregates in raster order, then red-black reordered.
    let mut keys: Vec<(NodeCoord, u32)> = coords
        .iter()
        .enumerate()
        .map(|(i, c)| (NodeCoord { layer: c.layer, row: c.row / 2, col: c.col / 2 }, i as u32))
        .collect();
    keys.sort_unstable_by_key(|(c, _)| (c.layer, c.row, c.col));
    let mut raster: Vec<NodeCoord> = Vec::new();
    let mut raster_children: Vec<[u32; 4]> = Vec::new();
    for (c, i) in keys {
        if raster.last() != Some(&c) {
            raster.push(c);
            raster_children.push([NO_CHILD; 4]);
        }
        // Red children in slots 0-1, black in 2-3 (a 2x2 block has two of each colour).
        let slot = raster_children.last_mut().unwrap();
        let first = if (i as usize) < fine.n_red { 0 } else { 2 };
        let free = (first..first + 2).find(|&k| slot[k] == NO_CHILD).expect("a 2x2 block has two nodes of each colour");
        slot[free] = i;
    }
    let (order, n_red) = red_black_order(&raster);
    let coarse_coords: Vec<NodeCoord> = order.iter().map(|&k| raster[k as usize]).collect();
    let children: Vec<[u32; 4]> = order.iter().map(|&k| raster_children[k as usize]).collect();
    let mut parent_of_fine = vec![0u32; coords.len()];
    for (ci, ch) in children.iter().enumerate() {
        for &f in ch.iter().filter(|&&f| f != NO_CHILD) {
            parent_of_fine[f as usize] = ci as u32;
        }
    }
    let mut has_partner = vec![false; coarse_coords.len()];
    for p in &fine.partners {
        has_partner[parent_of_fine[p.node as usize] as usize] = true;
    }
    let op = level_structure(&coarse_coords, n_red, &has_partner);
    let mut entry_of_node = vec![u32::MAX; coarse_coords.len()];
    for (e, p) in op.partners.iter().enumerate() {
        entry_of_node[p.node as usize] = e as u32;
    }
    let partner_of_fine_partner =
        fine.partners.iter().map(|p| entry_of_node[parent_of_fine[p.node as usize] as usize]).collect();
    let crossing = (0..fine.n())
        .map(|i| {
            let base = if i < fine.n_red { fine.n_red } else { 0 };
            let mut m = [0.0; N_GRID];
            for (slot, v) in m.iter_mut().enumerate() {
                let j = base + fine.nbr[i][slot] as usize;
                *v = if j < fine.n() && parent_of_fine[j] != parent_of_fine[i] { 1.0 } else { 0.0 };
            }
            m
        })
        .collect();
    (CoarseLevel { op, parent_of_fine, children, partner_of_fine_partner, crossing }, coarse_coords)
}

/// A multigrid hierarchy over a fixed pixel-graph structure. The aggregation is built once;
/// [`Multigrid::update`] recomputes the coarse weights after the IRLS weights change, which
/// costs about one fine matrix-vector product.
#[derive(Debug, Clone)]
pub(crate) struct Multigrid {
    /// The fine operator in f32 (same numbering as the CG's).
    fine: Level<f32>,
    levels: Vec<CoarseLevel>,
    coarsest: DenseFactor,
    /// Scratch per level (index 0 = finest): right-hand side, solution.
    scratch: Vec<[Vec<f32>; 2]>,
    pub smoothing_sweeps: usize,
}

/// Coarsening stops at or below this many nodes; the rest is solved densely (the dense
/// factorisation is redone every IRLS iteration, so this stays small).
const COARSEST_MAX_NODES: usize = 160;

/// Over-correction of the coarse-grid correction. Piecewise-constant aggregation underestimates
/// smooth errors (the coarse functions are blocky), and scaling the correction is the classic
/// remedy (Braess 1995; Vaněk's over-correction). The V-cycle stays symmetric positive definite
/// for any positive weight. Measured on the 512² d-BiNI case (CG steps over all IRLS iterations
/// at cg_tol 3e-3): with one sweep 1.0 → 127, 1.3 → 100, 1.5 → 88, 1.6 → 88, 1.7 → 84,
/// 1.8 → 90, 2.0 → 110, 2.5 → 181; with two sweeps 1.3 → 66, 1.6 → 56, 1.9 → 62.
const COARSE_CORRECTION_WEIGHT: f32 = 1.6;

/// Red-black sweeps before and after the coarse correction on every level. Measured on the 512²
/// d-BiNI case (cg_tol 3e-3, the correction weight above): 1 → 87 CG steps, 2 → 56, 3 → 49;
/// with the IRLS work around the solves, 2 and 3 run equally fast and 25–35 % faster than 1.
const SMOOTHING_SWEEPS: usize = 2;
const MAX_LEVELS: usize = 24;

impl Multigrid {
    fn new(fine64: &Level<f64>, coords: &[NodeCoord]) -> Self {
        let fine = Level::<f32> {
            n_red: fine64.n_red,
            nbr: fine64.nbr.clone(),
            weight: vec![[0.0; N_GRID]; fine64.n()],
            shift: vec![0.0; fine64.n()],
            diag: vec![0.0; fine64.n()],
            inv_diag: vec![0.0; fine64.n()],
            partners: fine64.partners.iter().map(|p| Partner { node: p.node, other: p.other, weight: 0.0 }).collect(),
            n_red_partners: fine64.n_red_partners,
        };
        let mut levels: Vec<CoarseLevel> = Vec::new();
        let mut coords = coords.to_vec();
        while coords.len() > COARSEST_MAX_NODES && levels.len() < MAX_LEVELS {
            let finer = levels.last().map_or(&fine, |l| &l.op);
            let (level, coarse_coords) = coarsen(finer, &coords);
            if coarse_coords.len() == coords.len() {
                break;
            }
            levels.push(level);
            coords = coarse_coords;
        }
        let n = fine.n();
        let mut scratch = vec![[vec![0.0; n], vec![0.0; n]]];
        for l in &levels {
            let n = l.op.n();
            scratch.push([vec![0.0; n], vec![0.0; n]]);
        }
        Multigrid { fine, levels, coarsest: DenseFactor::default(), scratch, smoothing_sweeps: SMOOTHING_SWEEPS }
    }

    /// Copies the fine operator in and recomputes every coarse one (Galerkin `PᵀAP`).
    /// Recomputes every coarse operator (Galerkin `PᵀAP`) after the fine one (`self.fine`,
    /// filled by [`CgSolver::copy_weights`]) changed.
    fn update_coarse(&mut self) {
        for li in 0..self.levels.len() {
            let (finer_levels, rest) = self.levels.split_at_mut(li);
            let finer: &Level<f32> = if li == 0 { &self.fine } else { &finer_levels[li - 1].op };
            let level = &mut rest[0];
            let coarse = &mut level.op;
            let (children, crossing) = (&level.children, &level.crossing);
            chunked2(&mut coarse.shift, &mut coarse.weight, |range, s_out, w_out| {
                for ((s, w), ch) in s_out.iter_mut().zip(w_out.iter_mut()).zip(&children[range]) {
                    let (mut sum_s, mut sum_w) = (0.0f32, [0.0f32; N_GRID]);
                    for &f in ch.iter().filter(|&&f| f != NO_CHILD) {
                        let f = f as usize;
                        sum_s += finer.shift[f];
                        let (fw, m) = (&finer.weight[f], &crossing[f]);
                        for slot in 0..N_GRID {
                            sum_w[slot] += fw[slot] * m[slot];
                        }
                    }
                    *s = sum_s;
                    *w = sum_w;
                }
                0.0
            });
            for p in coarse.partners.iter_mut() {
                p.weight = 0.0;
            }
            for (p, &e) in finer.partners.iter().zip(&level.partner_of_fine_partner) {
                coarse.partners[e as usize].weight += p.weight;
            }
            coarse.update_diag();
        }
        let coarsest = self.levels.last().map_or(&self.fine, |l| &l.op);
        self.coarsest = DenseFactor::factor(coarsest);
    }

    /// `z = M⁻¹ r` with one symmetric V-cycle (red-black Gauss-Seidel down, its adjoint up);
    /// returns `r·z`.
    fn apply(&mut self, r: &[f64], z: &mut [f64]) -> f64 {
        chunked(&mut self.scratch[0][0], |range, out| {
            for (o, &v) in out.iter_mut().zip(&r[range]) {
                *o = v as f32;
            }
            0.0
        });
        let n_levels = self.levels.len();
        // Down: smooth, restrict the residual.
        for li in 0..n_levels {
            let op: &Level<f32> = if li == 0 { &self.fine } else { &self.levels[li - 1].op };
            let (lo, hi) = self.scratch.split_at_mut(li + 1);
            let [b, x] = &mut lo[li];
            op.presmooth_from_zero(b, x, self.smoothing_sweeps);
            let level = &self.levels[li];
            op.restrict_residual_after_presmooth(b, x, &level.children, &level.parent_of_fine, &mut hi[0][0]);
        }
        {
            let [b, x] = &mut self.scratch[n_levels];
            self.coarsest.solve(b, x);
        }
        // Up: prolong the correction, smooth with the adjoint sweep.
        for li in (0..n_levels).rev() {
            let op: &Level<f32> = if li == 0 { &self.fine } else { &self.levels[li - 1].op };
            let (lo, hi) = self.scratch.split_at_mut(li + 1);
            let xc: &[f32] = &hi[0][1];
            let [b, x] = &mut lo[li];
            // Only the red nodes take the correction: the post-smoothing starts with a black
            // half-sweep, which overwrites every black value from its red neighbours.
            let parent = &self.levels[li].parent_of_fine[..op.n_red];
            chunked(&mut x[..op.n_red], |range, out| {
                for (o, &p) in out.iter_mut().zip(&parent[range]) {
                    *o += COARSE_CORRECTION_WEIGHT * xc[p as usize];
                }
                0.0
            });
            op.postsmooth(b, x, self.smoothing_sweeps);
        }
        let x0 = &self.scratch[0][1];
        chunked(z, |range, out| {
            let mut rz = 0.0;
            for ((o, &v), &r) in out.iter_mut().zip(&x0[range.clone()]).zip(&r[range]) {
                *o = v as f64;
                rz += r * *o;
            }
            rz
        })
    }
}

/// Which preconditioner the CG uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preconditioner {
    /// `diag(1 / max(diag(A), 1e-5))`, as the official BiNI and ECON's d-BiNI.
    Jacobi,
    /// One symmetric V-cycle of 2×2-aggregation multigrid with red-black Gauss-Seidel smoothing.
    Multigrid,
}

/// What one CG solve did.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct CgReport {
    pub iterations: usize,
}

/// Reusable CG state: the operator in red-black numbering, vectors, the preconditioner.
pub(crate) struct CgSolver {
    preconditioner: Preconditioner,
    /// `order[k]` = assembly index of solver node `k`.
    order: Vec<u32>,
    /// Assembly index → solver index (the inverse of `order`).
    position: Vec<u32>,
    /// Assembly partner slot → solver partner entry, for copying the weights in.
    partner_entry: Vec<(u32, u32)>,
    fine: Level<f64>,
    /// `1 / max(diag, 1e-5)`: the reference's Jacobi preconditioner.
    jacobi_inv: Vec<f64>,
    multigrid: Option<Multigrid>,
    b: Vec<f64>,
    x: Vec<f64>,
    r: Vec<f64>,
    z: Vec<f64>,
    p: Vec<f64>,
    q: Vec<f64>,
}

impl CgSolver {
    pub fn new(op: &Laplacian, coords: &[NodeCoord], preconditioner: Preconditioner) -> Self {
        let n = op.n();
        let (order, n_red) = red_black_order(coords);
        let mut position = vec![0u32; n];
        for (k, &i) in order.iter().enumerate() {
            position[i as usize] = k as u32;
        }
        let solver_coords: Vec<NodeCoord> = order.iter().map(|&i| coords[i as usize]).collect();
        let has_partner: Vec<bool> = order
            .iter()
            .map(|&i| op.nbr[i as usize][SLOT_PARTNER] as usize != i as usize)
            .collect();
        let fine = level_structure(&solver_coords, n_red, &has_partner);
        let partner_entry =
            fine.partners.iter().enumerate().map(|(e, p)| (order[p.node as usize], e as u32)).collect();
        let mut solver = CgSolver {
            preconditioner,
            order,
            position,
            partner_entry,
            fine,
            jacobi_inv: vec![0.0; n],
            multigrid: None,
            b: vec![0.0; n],
            x: vec![0.0; n],
            r: vec![0.0; n],
            z: vec![0.0; n],
            p: vec![0.0; n],
            q: vec![0.0; n],
        };
        if preconditioner == Preconditioner::Multigrid {
            solver.multigrid = Some(Multigrid::new(&solver.fine, &solver_coords));
        }
        solver.update(op);
        solver
    }

    /// Copies the assembly operator's weights into the solver's numbering, with the diagonal,
    /// in one pass: into the f64 operator and, for the multigrid, its f32 fine level (else the
    /// Jacobi inverse diagonal).
    fn copy_weights(&mut self, op: &Laplacian) {
        let order = &self.order;
        let fine = &mut self.fine;
        // One node: its grid weights, shift and diagonal (the partner weight counts in it).
        let row = |k: usize| {
            let i = order[k] as usize;
            let a = &op.weight[i];
            let shift = op.shift[i];
            let diag = shift + a[SLOT_UP] + a[SLOT_DOWN] + a[SLOT_LEFT] + a[SLOT_RIGHT] + a[SLOT_PARTNER];
            ([a[SLOT_UP], a[SLOT_DOWN], a[SLOT_LEFT], a[SLOT_RIGHT]], shift, diag)
        };
        let chunks64 = (fine.weight.par_chunks_mut(CHUNK), fine.shift.par_chunks_mut(CHUNK), fine.diag.par_chunks_mut(CHUNK));
        match &mut self.multigrid {
            Some(mg) => {
                let f = &mut mg.fine;
                let chunks32 = (
                    f.weight.par_chunks_mut(CHUNK),
                    f.shift.par_chunks_mut(CHUNK),
                    f.diag.par_chunks_mut(CHUNK),
                    f.inv_diag.par_chunks_mut(CHUNK),
                );
                (chunks64.0, chunks64.1, chunks64.2, chunks32.0, chunks32.1, chunks32.2, chunks32.3)
                    .into_par_iter()
                    .enumerate()
                    .for_each(|(c, (w, s, d, w32, s32, d32, inv32))| {
                        for j in 0..w.len() {
                            let (weights, shift, diag) = row(c * CHUNK + j);
                            (w[j], s[j], d[j]) = (weights, shift, diag);
                            (w32[j], s32[j], d32[j]) = (weights.map(|v| v as f32), shift as f32, diag as f32);
                            inv32[j] = if diag > 0.0 { (1.0 / diag) as f32 } else { 0.0 };
                        }
                    });
                for &(i, e) in &self.partner_entry {
                    f.partners[e as usize].weight = op.weight[i as usize][SLOT_PARTNER] as f32;
                }
            }
            None => {
                (chunks64.0, chunks64.1, chunks64.2, self.jacobi_inv.par_chunks_mut(CHUNK)).into_par_iter().enumerate().for_each(
                    |(c, (w, s, d, jinv))| {
                        for j in 0..w.len() {
                            let (weights, shift, diag) = row(c * CHUNK + j);
                            (w[j], s[j], d[j]) = (weights, shift, diag);
                            jinv[j] = 1.0 / diag.max(1e-5);
                        }
                    },
                );
            }
        }
        for &(i, e) in &self.partner_entry {
            fine.partners[e as usize].weight = op.weight[i as usize][SLOT_PARTNER];
        }
    }

    /// Call after the operator's weights changed.
    pub fn update(&mut self, op: &Laplacian) {
        self.copy_weights(op);
        if let Some(mg) = &mut self.multigrid {
            mg.update_coarse();
        }
    }

    /// `z = M⁻¹ r`; returns `r·z`.
    fn precondition(&mut self) -> f64 {
        match self.preconditioner {
            Preconditioner::Jacobi => {
                let (r, jacobi_inv) = (&self.r, &self.jacobi_inv);
                chunked(&mut self.z, |range, out| {
                    let mut rz = 0.0;
                    for (o, k) in out.iter_mut().zip(range) {
                        *o = r[k] * jacobi_inv[k];
                        rz += r[k] * *o;
                    }
                    rz
                })
            }
            Preconditioner::Multigrid => {
                let mg = self.multigrid.as_mut().expect("multigrid built for this preconditioner");
                mg.apply(&self.r, &mut self.z)
            }
        }
    }

    /// Solves `A x = b` (assembly numbering, the operator of the last [`CgSolver::update`])
    /// from the warm start in `x`, stopping after the first step with `‖b − A x‖ ≤
    /// rel_tol·‖b‖` (the reference's test, done after each step) or `max_iter`.
    pub fn solve(&mut self, b: &[f64], x: &mut [f64], rel_tol: f64, max_iter: usize) -> CgReport {
        let order = &self.order;
        chunked2(&mut self.b, &mut self.x, |range, b_out, x_out| {
            for ((bo, xo), &i) in b_out.iter_mut().zip(x_out.iter_mut()).zip(&order[range]) {
                *bo = b[i as usize];
                *xo = x[i as usize];
            }
            0.0
        });
        let report = self.solve_in_place(rel_tol, max_iter);
        let (position, x_solver) = (&self.position, &self.x);
        chunked(x, |range, out| {
            for (o, &k) in out.iter_mut().zip(&position[range]) {
                *o = x_solver[k as usize];
            }
            0.0
        });
        report
    }

    fn solve_in_place(&mut self, rel_tol: f64, max_iter: usize) -> CgReport {
        let b_norm_sq = chunked_sum(self.b.len(), |range| self.b[range].iter().map(|v| v * v).sum());
        let tol_sq = rel_tol * rel_tol * b_norm_sq;
        self.fine.residual(&self.b, &self.x, &mut self.r);
        let mut rz = self.precondition();
        self.p.copy_from_slice(&self.z);
        let mut iterations = 0;
        while iterations < max_iter {
            let pq = self.fine.apply_dot(&self.p, &mut self.q);
            if !(pq > 0.0) {
                break;
            }
            let alpha = rz / pq;
            let (p, q) = (&self.p, &self.q);
            let jacobi = self.preconditioner == Preconditioner::Jacobi;
            let jacobi_inv = &self.jacobi_inv;
            // x and r advance in one pass; with Jacobi, r·M⁻¹r comes out of it too (z is
            // never stored: p = M⁻¹r + βp recomputes it).
            let Sums2(r_norm_sq, rz_jacobi) = chunked2(&mut self.x, &mut self.r, |range, x_out, r_out| {
                let (mut rr, mut rz) = (0.0, 0.0);
                for ((xo, ro), k) in x_out.iter_mut().zip(r_out.iter_mut()).zip(range) {
                    *xo += alpha * p[k];
                    *ro -= alpha * q[k];
                    rr += *ro * *ro;
                    if jacobi {
                        rz += *ro * (*ro * jacobi_inv[k]);
                    }
                }
                Sums2(rr, rz)
            });
            iterations += 1;
            if r_norm_sq <= tol_sq {
                break;
            }
            let rz_new = if jacobi { rz_jacobi } else { self.precondition() };
            let beta = rz_new / rz;
            rz = rz_new;
            if jacobi {
                let (r, jacobi_inv) = (&self.r, &self.jacobi_inv);
                chunked(&mut self.p, |range, out| {
                    for ((o, &r), &j) in out.iter_mut().zip(&r[range.clone()]).zip(&jacobi_inv[range]) {
                        *o = r * j + beta * *o;
                    }
                    0.0
                });
            } else {
                let z = &self.z;
                chunked(&mut self.p, |range, out| {
                    for (o, k) in out.iter_mut().zip(range) {
                        *o = z[k] + beta * *o;
                    }
                    0.0
                });
            }
        }
        CgReport { iterations }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Uniform numbers in [0, 1) from an xorshift generator seeded with `seed` (test data).
    pub(crate) fn uniform(seed: u64) -> impl FnMut() -> f64 {
        let mut state = seed;
        move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// A two-layer test operator on an irregular mask with random weights, partners on some
    /// nodes, and a prior shift on a few.
    fn test_operator(rows: u32, cols: u32) -> (Laplacian, Vec<NodeCoord>) {
        let mut rand = uniform(0x9e3779b97f4a7c15);
        let inside = |r: u32, c: u32| (r * 7 + c * 3) % 11 != 0;
        let mut coords = Vec::new();
        for layer in 0..2u8 {
            for r in 0..rows {
                for c in 0..cols {
                    if inside(r, c) {
                        coords.push(NodeCoord { layer, row: r, col: c });
                    }
                }
            }
        }
        let n = coords.len();
        let find = |l: u8, r: i64, c: i64| coords.iter().position(|x| x.layer == l && x.row as i64 == r && x.col as i64 == c);
        let mut op = Laplacian {
            nbr: vec![[0; N_SLOTS]; n],
            weight: vec![[0.0; N_SLOTS]; n],
            shift: vec![0.0; n],
        };
        for (i, c) in coords.iter().enumerate() {
            let (r, col) = (c.row as i64, c.col as i64);
            for (slot, (dr, dc)) in [(-1, 0), (1, 0), (0, -1), (0, 1)].into_iter().enumerate() {
                op.nbr[i][slot] = find(c.layer, r + dr, col + dc).map_or(i as u32, |j| j as u32);
            }
            op.nbr[i][SLOT_PARTNER] = if (c.row + c.col) % 5 == 0 {
                find(1 - c.layer, r, col).map_or(i as u32, |j| j as u32)
            } else {
                i as u32
            };
        }
        // Symmetric weights: set each edge once from the lower index.
        for i in 0..n {
            for slot in 0..N_SLOTS {
                let j = op.nbr[i][slot] as usize;
                if j > i {
                    let w = 0.1 + rand();
                    op.weight[i][slot] = w;
                    let back = (0..N_SLOTS).find(|&s| op.nbr[j][s] as usize == i).unwrap();
                    op.weight[j][back] = w;
                }
            }
            if i % 17 == 0 {
                op.shift[i] = 1e-3;
            }
        }
        (op, coords)
    }

    #[test]
    fn the_red_black_operator_equals_the_assembled_one() {
        let (op, coords) = test_operator(37, 29);
        let n = op.n();
        let solver = CgSolver::new(&op, &coords, Preconditioner::Jacobi);
        let x: Vec<f64> = (0..n).map(|i| ((i * 31 % 97) as f64 - 48.0) / 10.0).collect();
        let mut y_ref = vec![0.0; n];
        op.apply(&x, &mut y_ref);
        let x_solver: Vec<f64> = solver.order.iter().map(|&i| x[i as usize]).collect();
        let mut y = vec![0.0; n];
        let dot = solver.fine.apply_dot(&x_solver, &mut y);
        let mut dot_ref = 0.0;
        for (k, &i) in solver.order.iter().enumerate() {
            assert!((y[k] - y_ref[i as usize]).abs() < 1e-12, "node {i}: {} vs {}", y[k], y_ref[i as usize]);
            dot_ref += x[i as usize] * y_ref[i as usize];
        }
        assert!((dot - dot_ref).abs() < 1e-9 * dot_ref.abs());
    }

    #[test]
    fn both_preconditioners_solve_a_shifted_system_to_the_tolerance() {
        let (op, coords) = test_operator(61, 53);
        let n = op.n();
        let x_true: Vec<f64> = (0..n).map(|i| ((i * 13 % 41) as f64).sin()).collect();
        let mut b = vec![0.0; n];
        op.apply(&x_true, &mut b);
        let mut steps = Vec::new();
        for pc in [Preconditioner::Jacobi, Preconditioner::Multigrid] {
            let mut solver = CgSolver::new(&op, &coords, pc);
            let mut x = vec![0.0; n];
            let report = solver.solve(&b, &mut x, 1e-10, 5000);
            let mut r = vec![0.0; n];
            op.apply(&x, &mut r);
            let res: f64 = r.iter().zip(&b).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
            let b_norm: f64 = b.iter().map(|v| v * v).sum::<f64>().sqrt();
            assert!(res <= 1e-10 * b_norm * 1.0001, "{pc:?}: residual {res:e} of {b_norm:e}");
            steps.push(report.iterations);
        }
        // The V-cycle is a far stronger preconditioner than the diagonal.
        assert!(steps[1] * 5 < steps[0], "CG steps jacobi {} multigrid {}", steps[0], steps[1]);
    }

    #[test]
    fn the_v_cycle_is_symmetric() {
        // CG needs a symmetric preconditioner: vᵀ M⁻¹ u = uᵀ M⁻¹ v.
        let (op, coords) = test_operator(45, 40);
        let n = op.n();
        let mut solver = CgSolver::new(&op, &coords, Preconditioner::Multigrid);
        let u: Vec<f64> = (0..n).map(|i| ((i * 7 % 23) as f64 - 11.0) / 5.0).collect();
        let v: Vec<f64> = (0..n).map(|i| ((i * 5 % 19) as f64 - 9.0) / 3.0).collect();
        let mut apply = |input: &[f64]| {
            solver.r.copy_from_slice(input);
            solver.precondition();
            solver.z.clone()
        };
        let mu = apply(&u);
        let mv = apply(&v);
        let a: f64 = v.iter().zip(&mu).map(|(x, y)| x * y).sum();
        let b: f64 = u.iter().zip(&mv).map(|(x, y)| x * y).sum();
        // Exact in exact arithmetic; the hierarchy runs in f32, so equal to f32 rounding.
        assert!((a - b).abs() <= 1e-5 * a.abs().max(b.abs()), "{a} vs {b}");
        assert!(a.abs() > 1e-3, "the cycle must not be trivial: {a}");
    }
}
