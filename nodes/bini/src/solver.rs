//! Weighted pixel-graph Laplacians (the normal equations of BiNI / d-BiNI), a piecewise-constant
//! aggregation hierarchy over the pixel grid, and conjugate gradients preconditioned by either
//! Jacobi (the reference's choice) or a symmetric multigrid V-cycle.
//!
//! The BiNI normal matrix `AᵀWA (+ λM)` is a graph Laplacian on the 4-neighbour pixel grid: an
//! edge between a pixel and its upper neighbour carries `w_up·ñz_i² + (1 − w_up')·ñz_up²`, and so
//! on. So the operator is stored matrix-free as five weights per node (up, down, left, right and
//! the partner in the other layer for d-BiNI's front/back coupling) plus a diagonal shift (the
//! depth-prior weight). Aggregating 2×2 pixel blocks keeps that structure on every coarse level,
//! and the Galerkin coarse operator `PᵀAP` (P piecewise constant) is just sums of fine weights.

/// Neighbour slots of a node: up, down, left, right, partner in the other layer.
pub(crate) const N_SLOTS: usize = 5;
pub(crate) const SLOT_UP: usize = 0;
pub(crate) const SLOT_DOWN: usize = 1;
pub(crate) const SLOT_LEFT: usize = 2;
pub(crate) const SLOT_RIGHT: usize = 3;
pub(crate) const SLOT_PARTNER: usize = 4;

/// A symmetric graph Laplacian plus diagonal shift: `(A x)_i = d_i x_i − Σ_s w_is x_{nbr_is}`
/// with `d_i = shift_i + Σ_s w_is`. Missing neighbours point at the node itself with weight 0.
#[derive(Debug, Clone)]
pub(crate) struct Laplacian {
    pub nbr: Vec<[u32; N_SLOTS]>,
    pub weight: Vec<[f64; N_SLOTS]>,
    pub shift: Vec<f64>,
    pub diag: Vec<f64>,
}

impl Laplacian {
    pub fn n(&self) -> usize {
        self.nbr.len()
    }

    /// Recomputes `diag` from `shift` and the edge weights.
    pub fn update_diag(&mut self) {
        for ((d, w), s) in self.diag.iter_mut().zip(&self.weight).zip(&self.shift) {
            *d = s + w.iter().sum::<f64>();
        }
    }

    pub fn apply(&self, x: &[f64], y: &mut [f64]) {
        for i in 0..self.n() {
            let nb = &self.nbr[i];
            let w = &self.weight[i];
            let mut acc = self.diag[i] * x[i];
            for s in 0..N_SLOTS {
                acc -= w[s] * x[nb[s] as usize];
            }
            y[i] = acc;
        }
    }

    /// `r = b − A x`.
    fn residual(&self, b: &[f64], x: &[f64], r: &mut [f64]) {
        for i in 0..self.n() {
            let nb = &self.nbr[i];
            let w = &self.weight[i];
            let mut acc = self.diag[i] * x[i];
            for s in 0..N_SLOTS {
                acc -= w[s] * x[nb[s] as usize];
            }
            r[i] = b[i] - acc;
        }
    }

    fn gauss_seidel_forward(&self, b: &[f64], x: &mut [f64]) {
        for i in 0..self.n() {
            self.gauss_seidel_update(i, b, x);
        }
    }

    fn gauss_seidel_backward(&self, b: &[f64], x: &mut [f64]) {
        for i in (0..self.n()).rev() {
            self.gauss_seidel_update(i, b, x);
        }
    }

    #[inline]
    fn gauss_seidel_update(&self, i: usize, b: &[f64], x: &mut [f64]) {
        let d = self.diag[i];
        if d <= 0.0 {
            return;
        }
        let nb = &self.nbr[i];
        let w = &self.weight[i];
        let mut acc = b[i];
        for s in 0..N_SLOTS {
            acc += w[s] * x[nb[s] as usize];
        }
        x[i] = acc / d;
    }
}

/// One coarse level: its operator and the map from the finer level's nodes to its nodes.
#[derive(Debug, Clone)]
struct CoarseLevel {
    op: Laplacian,
    parent_of_fine: Vec<u32>,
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
    fn factor(op: &Laplacian) -> Self {
        let n = op.n();
        let mut a = vec![0.0; n * n];
        for i in 0..n {
            a[i * n + i] += op.diag[i];
            for s in 0..N_SLOTS {
                let j = op.nbr[i][s] as usize;
                a[i * n + j] -= op.weight[i][s];
            }
        }
        let scale = op.diag.iter().fold(0.0f64, |m, &d| m.max(d.abs())).max(f64::MIN_POSITIVE);
        let pivot_floor = 1e-10 * scale;
        let mut l = vec![0.0; n * n];
        let mut d = vec![0.0; n];
        let mut d_inv = vec![0.0; n];
        for j in 0..n {
            let mut dj = a[j * n + j];
            for k in 0..j {
                dj -= l[j * n + k] * l[j * n + k] * d[k];
            }
            d[j] = dj;
            let keep = dj > pivot_floor;
            d_inv[j] = if keep { 1.0 / dj } else { 0.0 };
            l[j * n + j] = 1.0;
            for i in j + 1..n {
                if !keep {
                    l[i * n + j] = 0.0;
                    continue;
                }
                let mut v = a[i * n + j];
                for k in 0..j {
                    v -= l[i * n + k] * l[j * n + k] * d[k];
                }
                l[i * n + j] = v / dj;
            }
        }
        DenseFactor { n, l, d_inv }
    }

    fn solve(&self, b: &[f64], x: &mut [f64]) {
        let n = self.n;
        x[..n].copy_from_slice(&b[..n]);
        for i in 0..n {
            let mut v = x[i];
            for k in 0..i {
                v -= self.l[i * n + k] * x[k];
            }
            x[i] = v;
        }
        for i in 0..n {
            x[i] *= self.d_inv[i];
        }
        for i in (0..n).rev() {
            let mut v = x[i];
            for k in i + 1..n {
                v -= self.l[k * n + i] * x[k];
            }
            x[i] = v;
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

/// A multigrid hierarchy over a fixed pixel-graph structure. The aggregation (which pixels
/// form which coarse node) is built once; [`Multigrid::update`] recomputes the coarse weights
/// after the IRLS weights change, which costs about one fine matrix-vector product.
#[derive(Debug, Clone)]
pub(crate) struct Multigrid {
    levels: Vec<CoarseLevel>,
    coarsest: DenseFactor,
    /// Scratch per level (index 0 = finest): right-hand side, solution, residual.
    scratch: Vec<[Vec<f64>; 3]>,
    pub smoothing_sweeps: usize,
}

/// Coarsening stops at or below this many nodes; the rest is solved densely.
const COARSEST_MAX_NODES: usize = 300;
const MAX_LEVELS: usize = 24;

impl Multigrid {
    pub fn new(fine: &Laplacian, coords: &[NodeCoord]) -> Self {
        let mut levels: Vec<CoarseLevel> = Vec::new();
        let mut coords = coords.to_vec();
        let mut nbr_fine = fine.nbr.clone();
        while nbr_fine.len() > COARSEST_MAX_NODES && levels.len() < MAX_LEVELS {
            let (parent, coarse_coords, coarse_nbr) = aggregate(&nbr_fine, &coords);
            let n_coarse = coarse_coords.len();
            levels.push(CoarseLevel {
                op: Laplacian {
                    nbr: coarse_nbr.clone(),
                    weight: vec![[0.0; N_SLOTS]; n_coarse],
                    shift: vec![0.0; n_coarse],
                    diag: vec![0.0; n_coarse],
                },
                parent_of_fine: parent,
            });
            coords = coarse_coords;
            nbr_fine = coarse_nbr;
        }
        let mut scratch = vec![[vec![0.0; fine.n()], vec![0.0; fine.n()], vec![0.0; fine.n()]]];
        for l in &levels {
            let n = l.op.n();
            scratch.push([vec![0.0; n], vec![0.0; n], vec![0.0; n]]);
        }
        let mut mg = Multigrid { levels, coarsest: DenseFactor::default(), scratch, smoothing_sweeps: 1 };
        mg.update(fine);
        mg
    }

    /// Recomputes every coarse operator from the fine one (Galerkin `PᵀAP`).
    pub fn update(&mut self, fine: &Laplacian) {
        for li in 0..self.levels.len() {
            let (finer_levels, rest) = self.levels.split_at_mut(li);
            let finer: &Laplacian = if li == 0 { fine } else { &finer_levels[li - 1].op };
            let level = &mut rest[0];
            let coarse = &mut level.op;
            for w in coarse.weight.iter_mut() {
                *w = [0.0; N_SLOTS];
            }
            coarse.shift.iter_mut().for_each(|s| *s = 0.0);
            for i in 0..finer.n() {
                let ci = level.parent_of_fine[i] as usize;
                coarse.shift[ci] += finer.shift[i];
                for s in 0..N_SLOTS {
                    let w = finer.weight[i][s];
                    if w == 0.0 {
                        continue;
                    }
                    let cj = level.parent_of_fine[finer.nbr[i][s] as usize] as usize;
                    if cj != ci {
                        coarse.weight[ci][s] += w;
                    }
                }
            }
            coarse.update_diag();
        }
        let coarsest = self.levels.last().map_or(fine, |l| &l.op);
        self.coarsest = DenseFactor::factor(coarsest);
    }

    /// `z = M⁻¹ r` with one symmetric V-cycle (forward Gauss-Seidel down, backward up).
    pub fn apply(&mut self, fine: &Laplacian, r: &[f64], z: &mut [f64]) {
        self.scratch[0][0].copy_from_slice(r);
        self.cycle(fine, 0);
        z.copy_from_slice(&self.scratch[0][1]);
    }

    fn cycle(&mut self, fine: &Laplacian, li: usize) {
        let n_levels = self.levels.len();
        let op: &Laplacian = if li == 0 { fine } else { &self.levels[li - 1].op };
        let [b, x, r] = &mut self.scratch[li];
        if li == n_levels {
            self.coarsest.solve(b, x);
            return;
        }
        x.iter_mut().for_each(|v| *v = 0.0);
        for _ in 0..self.smoothing_sweeps {
            op.gauss_seidel_forward(b, x);
        }
        op.residual(b, x, r);
        let parent = &self.levels[li].parent_of_fine;
        {
            let (lo, hi) = self.scratch.split_at_mut(li + 1);
            let r = &lo[li][2];
            let bc = &mut hi[0][0];
            bc.iter_mut().for_each(|v| *v = 0.0);
            for (i, &p) in parent.iter().enumerate() {
                bc[p as usize] += r[i];
            }
        }
        self.cycle(fine, li + 1);
        let op: &Laplacian = if li == 0 { fine } else { &self.levels[li - 1].op };
        let (lo, hi) = self.scratch.split_at_mut(li + 1);
        let xc = &hi[0][1];
        let [b, x, _] = &mut lo[li];
        for (i, &p) in self.levels[li].parent_of_fine.iter().enumerate() {
            x[i] += xc[p as usize];
        }
        for _ in 0..self.smoothing_sweeps {
            op.gauss_seidel_backward(b, x);
        }
    }
}

/// Groups nodes by (layer, row/2, col/2); returns parent map, coarse coords (raster order per
/// layer) and the coarse neighbour slots.
fn aggregate(nbr: &[[u32; N_SLOTS]], coords: &[NodeCoord]) -> (Vec<u32>, Vec<NodeCoord>, Vec<[u32; N_SLOTS]>) {
    let _ = nbr;
    let n_layers = coords.iter().map(|c| c.layer as usize + 1).max().unwrap_or(1);
    let rows = coords.iter().map(|c| c.row / 2 + 1).max().unwrap_or(1) as usize;
    let cols = coords.iter().map(|c| c.col / 2 + 1).max().unwrap_or(1) as usize;
    const NONE: u32 = u32::MAX;
    let cell = |l: usize, r: usize, c: usize| (l * rows + r) * cols + c;
    let mut index = vec![NONE; n_layers * rows * cols];
    for c in coords {
        index[cell(c.layer as usize, c.row as usize / 2, c.col as usize / 2)] = 0;
    }
    let mut coarse_coords = Vec::new();
    for l in 0..n_layers {
        for r in 0..rows {
            for c in 0..cols {
                let k = cell(l, r, c);
                if index[k] != NONE {
                    index[k] = coarse_coords.len() as u32;
                    coarse_coords.push(NodeCoord { layer: l as u8, row: r as u32, col: c as u32 });
                }
            }
        }
    }
    let parent: Vec<u32> =
        coords.iter().map(|c| index[cell(c.layer as usize, c.row as usize / 2, c.col as usize / 2)]).collect();
    let coarse_nbr = coarse_coords
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let (l, r, col) = (c.layer as usize, c.row as usize, c.col as usize);
            let at = |l: usize, r: isize, c: isize| -> u32 {
                if r < 0 || c < 0 || r as usize >= rows || c as usize >= cols || l >= n_layers {
                    return i as u32;
                }
                let v = index[cell(l, r as usize, c as usize)];
                if v == NONE { i as u32 } else { v }
            };
            let mut s = [i as u32; N_SLOTS];
            s[SLOT_UP] = at(l, r as isize - 1, col as isize);
            s[SLOT_DOWN] = at(l, r as isize + 1, col as isize);
            s[SLOT_LEFT] = at(l, r as isize, col as isize - 1);
            s[SLOT_RIGHT] = at(l, r as isize, col as isize + 1);
            s[SLOT_PARTNER] = if n_layers == 2 { at(1 - l, r as isize, col as isize) } else { i as u32 };
            s
        })
        .collect();
    (parent, coarse_coords, coarse_nbr)
}

/// Which preconditioner the CG uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preconditioner {
    /// `diag(1 / max(diag(A), 1e-5))`, as the official BiNI and ECON's d-BiNI.
    Jacobi,
    /// One symmetric V-cycle of 2×2-aggregation multigrid with Gauss-Seidel smoothing.
    Multigrid,
}

/// What one CG solve did.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct CgReport {
    pub iterations: usize,
}

/// Reusable CG state: vectors and the preconditioner hierarchy.
pub(crate) struct CgSolver {
    preconditioner: Preconditioner,
    multigrid: Option<Multigrid>,
    r: Vec<f64>,
    z: Vec<f64>,
    p: Vec<f64>,
    q: Vec<f64>,
}

impl CgSolver {
    pub fn new(op: &Laplacian, coords: &[NodeCoord], preconditioner: Preconditioner) -> Self {
        let n = op.n();
        let multigrid = match preconditioner {
            Preconditioner::Multigrid => Some(Multigrid::new(op, coords)),
            Preconditioner::Jacobi => None,
        };
        CgSolver { preconditioner, multigrid, r: vec![0.0; n], z: vec![0.0; n], p: vec![0.0; n], q: vec![0.0; n] }
    }

    /// Call after the operator's weights changed.
    pub fn update(&mut self, op: &Laplacian) {
        if let Some(mg) = &mut self.multigrid {
            mg.update(op);
        }
    }

    fn precondition(&mut self, op: &Laplacian) {
        match self.preconditioner {
            Preconditioner::Jacobi => {
                for ((z, r), d) in self.z.iter_mut().zip(&self.r).zip(&op.diag) {
                    *z = r / d.max(1e-5);
                }
            }
            Preconditioner::Multigrid => {
                let mg = self.multigrid.as_mut().expect("multigrid built for this preconditioner");
                mg.apply(op, &self.r, &mut self.z);
            }
        }
    }

    /// Solves `op x = b` from the warm start in `x`, stopping after the first step with
    /// `‖b − op x‖ ≤ rel_tol·‖b‖` (the reference's test, done after each step) or `max_iter`.
    pub fn solve(&mut self, op: &Laplacian, b: &[f64], x: &mut [f64], rel_tol: f64, max_iter: usize) -> CgReport {
        let b_norm_sq = dot(b, b);
        let tol_sq = rel_tol * rel_tol * b_norm_sq;
        op.residual(b, x, &mut self.r);
        self.precondition(op);
        self.p.copy_from_slice(&self.z);
        let mut rz = dot(&self.r, &self.z);
        let mut iterations = 0;
        while iterations < max_iter {
            op.apply(&self.p, &mut self.q);
            let pq = dot(&self.p, &self.q);
            if !(pq > 0.0) {
                break;
            }
            let alpha = rz / pq;
            let mut r_norm_sq = 0.0;
            for i in 0..x.len() {
                x[i] += alpha * self.p[i];
                self.r[i] -= alpha * self.q[i];
                r_norm_sq += self.r[i] * self.r[i];
            }
            iterations += 1;
            if r_norm_sq <= tol_sq {
                break;
            }
            self.precondition(op);
            let rz_new = dot(&self.r, &self.z);
            let beta = rz_new / rz;
            rz = rz_new;
            for (p, z) in self.p.iter_mut().zip(&self.z) {
                *p = z + beta * *p;
            }
        }
        CgReport { iterations }
    }
}

pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
