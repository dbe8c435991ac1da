//! Bilateral normal integration (BiNI, Cao et al. 2022) and ECON's two-sided d-BiNI, as IRLS
//! loops over the pixel-graph normal equations of `solver`.
//!
//! Frames: everything here is in BiNI's camera frame, pixel units: `nx` is the *up* component,
//! `ny` the *right* component, `nz` points into the scene, and the unknown `z` is depth growing
//! away from the camera (orthographic) or log-depth (perspective).

use std::ops::Range;

use crate::grid::{NO_PIXEL, PixelGrid};
use crate::mesh::MAX_PREDICTED_SLOPE;
use crate::par::{chunked, chunked2, chunked3, chunked_sum};
use crate::solver::{
    CgSolver, Laplacian, N_SLOTS, NodeCoord, Preconditioner, SLOT_DOWN, SLOT_LEFT, SLOT_PARTNER, SLOT_RIGHT,
    SLOT_UP,
};
use crate::stencil::{Coef, StencilCg, threads_for};

/// Errors of the integration algorithms.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum IntegrationError {
    #[error("{0}")]
    InvalidInput(String),
    #[error("cancelled")]
    Cancelled,
}

/// Per-pixel normal data in BiNI's camera frame (mask pixels in the grid's numbering).
#[derive(Debug, Clone)]
pub struct NormalField {
    /// Up component.
    pub nx: Vec<f64>,
    /// Right component.
    pub ny: Vec<f64>,
    /// Effective ñz for the vertical (row) differences; `nz` when orthographic.
    pub nz_vertical: Vec<f64>,
    /// Effective ñz for the horizontal (column) differences; `nz` when orthographic.
    pub nz_horizontal: Vec<f64>,
}

/// How pixels project.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Projection {
    Orthographic,
    /// OpenCV intrinsics in pixels (`cx` is a column, `cy` a row).
    Perspective { fx: f64, fy: f64, cx: f64, cy: f64 },
}

impl NormalField {
    /// Builds the field from world-frame normals (x right, y up, z toward the viewer) at the
    /// mask pixels, checking that each is finite, near unit length and not perpendicular to
    /// the viewing direction of its pixel.
    pub fn from_world(
        grid: &PixelGrid,
        normal_in_world: &[[f64; 3]],
        projection: Projection,
    ) -> Result<Self, IntegrationError> {
        let n = grid.n_pixels();
        let mut field = NormalField {
            nx: Vec::with_capacity(n),
            ny: Vec::with_capacity(n),
            nz_vertical: Vec::with_capacity(n),
            nz_horizontal: Vec::with_capacity(n),
        };
        for (i, (&(row, col), n_w)) in grid.pixels.iter().zip(normal_in_world).enumerate() {
            if !n_w.iter().all(|v| v.is_finite()) {
                return Err(IntegrationError::InvalidInput(format!(
                    "normal at pixel (row {row}, col {col}) is not finite: {n_w:?}"
                )));
            }
            let length = (n_w[0] * n_w[0] + n_w[1] * n_w[1] + n_w[2] * n_w[2]).sqrt();
            // 8-bit PNG quantisation moves |n| by < 1 %; far off unit length means the map is
            // not a normal map (or the mask covers background).
            if (length - 1.0).abs() > MAX_UNIT_LENGTH_DEVIATION {
                return Err(IntegrationError::InvalidInput(format!(
                    "normal at pixel (row {row}, col {col}) has length {length:.4}, expected 1 (±{MAX_UNIT_LENGTH_DEVIATION}); \
                     is the mask covering background?"
                )));
            }
            let (nx, ny, nz) = (n_w[1], n_w[0], -n_w[2]);
            let (nzv, nzh) = match projection {
                Projection::Orthographic => (nz, nz),
                Projection::Perspective { fx, fy, cx, cy } => {
                    let uu = cy - row as f64;
                    let vv = col as f64 - cx;
                    (uu * nx + vv * ny + fy * nz, uu * nx + vv * ny + fx * nz)
                }
            };
            if nzv == 0.0 || nzh == 0.0 {
                return Err(IntegrationError::InvalidInput(format!(
                    "normal at pixel (row {row}, col {col}) is perpendicular to the viewing ray (n_z = 0); \
                     such pixels carry no depth information, leave them out of the mask"
                )));
            }
            let _ = i;
            field.nx.push(nx);
            field.ny.push(ny);
            field.nz_vertical.push(nzv);
            field.nz_horizontal.push(nzh);
        }
        Ok(field)
    }
}

/// Largest accepted `| |n| − 1 |` of an input normal.
pub const MAX_UNIT_LENGTH_DEVIATION: f64 = 0.1;

/// Settings shared by BiNI and d-BiNI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IrlsSettings {
    /// Bilateral sharpness k of `σ_k(x) = 1/(1 + exp(−k x))`.
    pub k: f64,
    pub max_iter: usize,
    /// Stop when `|E − E_old| / E_old < tol`.
    pub tol: f64,
    /// CG stops at `‖r‖ ≤ cg_tol·‖b‖`.
    pub cg_tol: f64,
    pub cg_max_iter: usize,
    pub preconditioner: Preconditioner,
    /// BiNI with [`Preconditioner::Jacobi`] only: store the operator's edge weights and
    /// Jacobi inverse in f32 (the vectors and the arithmetic stay f64, and the diagonal is the
    /// sum of the stored weights, so the rounded operator is still a Laplacian with the same
    /// null space). The passes stream a quarter fewer bytes. On DiLiGenT the IRLS and CG counts
    /// are the official code's exactly and energies and MADE agree to the printed digits with
    /// the f64 operator (`--example diligent jacobi 1e-3 f64`). On by default.
    pub jacobi_f32_operator: bool,
}

impl Default for IrlsSettings {
    fn default() -> Self {
        IrlsSettings {
            k: 2.0,
            max_iter: 150,
            tol: 1e-4,
            cg_tol: 1e-3,
            cg_max_iter: 5000,
            preconditioner: Preconditioner::Jacobi,
            jacobi_f32_operator: true,
        }
    }
}

/// A depth prior on a subset of the pixels, in the unknown's space (depth, or log-depth).
#[derive(Debug, Clone)]
pub struct DepthPrior {
    pub value: Vec<f64>,
    pub valid: Vec<bool>,
}

/// What an IRLS run produced.
#[derive(Debug, Clone)]
pub struct IrlsResult {
    /// The unknown per pixel (for d-BiNI: front pixels then back pixels).
    pub z: Vec<f64>,
    /// Energy after each solve.
    pub energies: Vec<f64>,
    /// Total CG iterations over all solves.
    pub cg_iterations: usize,
}

impl IrlsResult {
    pub fn iterations(&self) -> usize {
        self.energies.len()
    }
}

/// Called after each IRLS iteration with (iteration, max_iter, energy); an error stops the run.
pub type Monitor<'a> = &'a mut dyn FnMut(usize, usize, f64) -> Result<(), IntegrationError>;

fn sigmoid(x: f64, k: f64) -> f64 {
    1.0 / (1.0 + (-k * x).exp())
}


/// Per-side bilateral weights (wu for the up row, 1 − wu for the down row, wv for the right
/// row, 1 − wv for the left row).
struct SideWeights {
    wu: Vec<f64>,
    wv: Vec<f64>,
    /// The last change of (wu, wv) per pixel once d-BiNI damps reversing weights (see
    /// [`update_weights`]); empty before.
    last_change: Vec<[f64; 2]>,
}

impl SideWeights {
    fn new(n: usize) -> Self {
        SideWeights { wu: vec![0.5; n], wv: vec![0.5; n], last_change: Vec::new() }
    }
}

/// How weights treat pixels missing one neighbour of a pair.
#[derive(Clone, Copy, PartialEq)]
enum EdgeWeights {
    /// BiNI: the sigmoid of the squared differences, with the missing one taken as 0.
    Bini,
    /// d-BiNI: 0.5 where an up or down (left or right) neighbour is missing.
    HalfAtMaskEdge,
}

/// The factor on a weight's change when it reverses the weight's last change (d-BiNI, once
/// damping is on; see [`update_weights`]).
const REVERSAL_DAMPING: f64 = 0.5;

/// Updates the weights from `z` (this side's unknowns) and returns the bilateral energy
/// `Σ w r²` with the new weights. Pixels are independent: runs in parallel chunks.
///
/// With `weights.last_change` non-empty (d-BiNI after its energy first rose), a weight whose
/// new change has the opposite sign of its last one moves only [`REVERSAL_DAMPING`] of the
/// way. Such reversals are a period-2 (or longer) cycle of the fixed-point map
/// weights → depth → weights, or an oscillating approach to its fixed point; halving the
/// step turns either into a converging one, and weights that move steadily in one direction
/// are left alone.
fn update_weights(grid: &PixelGrid, field: &NormalField, z: &[f64], k: f64, mode: EdgeWeights, weights: &mut SideWeights) -> f64 {
    let damped = !weights.last_change.is_empty();
    let kernel = |range: Range<usize>, wu_out: &mut [f64], wv_out: &mut [f64], last: &mut [[f64; 2]]| {
        let mut energy = 0.0;
        let r = range.clone();
        let own = grid.up[r.clone()]
            .iter()
            .zip(&grid.down[r.clone()])
            .zip(&grid.left[r.clone()])
            .zip(&grid.right[r.clone()])
            .zip(&z[r.clone()])
            .zip(&field.nz_vertical[r.clone()])
            .zip(&field.nz_horizontal[r.clone()])
            .zip(&field.nx[r.clone()])
            .zip(&field.ny[r]);
        for (j, ((wu_o, wv_o), ((((((((&u, &d), &l), &r), &zi), &nzv), &nzh), &nx), &ny))) in
            wu_out.iter_mut().zip(wv_out.iter_mut()).zip(own).enumerate()
        {
            let a1 = if u != NO_PIXEL { nzv * (z[u as usize] - zi) } else { 0.0 };
            let a2 = if d != NO_PIXEL { nzv * (zi - z[d as usize]) } else { 0.0 };
            let a3 = if r != NO_PIXEL { nzh * (z[r as usize] - zi) } else { 0.0 };
            let a4 = if l != NO_PIXEL { nzh * (zi - z[l as usize]) } else { 0.0 };
            let mut wu = sigmoid(a2 * a2 - a1 * a1, k);
            let mut wv = sigmoid(a4 * a4 - a3 * a3, k);
            if mode == EdgeWeights::HalfAtMaskEdge {
                if u == NO_PIXEL || d == NO_PIXEL {
                    wu = 0.5;
                }
                if l == NO_PIXEL || r == NO_PIXEL {
                    wv = 0.5;
                }
            }
            if damped {
                let last = &mut last[j];
                let mut change = [wu - *wu_o, wv - *wv_o];
                for (c, l) in change.iter_mut().zip(last.iter()) {
                    if *c * *l < 0.0 {
                        *c *= REVERSAL_DAMPING;
                    }
                }
                (wu, wv) = (*wu_o + change[0], *wv_o + change[1]);
                *last = change;
            }
            let (r1, r2, r3, r4) = (a1 + nx, a2 + nx, a3 + ny, a4 + ny);
            energy += wu * r1 * r1 + (1.0 - wu) * r2 * r2 + wv * r3 * r3 + (1.0 - wv) * r4 * r4;
            *wu_o = wu;
            *wv_o = wv;
        }
        energy
    };
    if damped {
        chunked3(&mut weights.wu, &mut weights.wv, &mut weights.last_change, kernel)
    } else {
        chunked2(&mut weights.wu, &mut weights.wv, |range, wu_out, wv_out| kernel(range, wu_out, wv_out, &mut []))
    }
}

/// Writes this side's `AᵀWA` edge weights into `op` (nodes `offset..offset + n`) and `AᵀWb`
/// into `rhs`; leaves `shift` and the partner slot alone.
///
/// Each pixel `i` owns four weighted finite-difference rows: "up" `nzv_i (z_up − z_i) ≈ −nx_i`
/// with weight `wu_i`, "down" `nzv_i (z_i − z_down) ≈ −nx_i` with `1 − wu_i`, "right"
/// `nzh_i (z_right − z_i) ≈ −ny_i` with `wv_i`, "left" `nzh_i (z_i − z_left) ≈ −ny_i` with
/// `1 − wv_i`. A row `c (z_a − z_b) ≈ −n` of weight `w` adds `w c²` to the edge (a, b), `−w c n`
/// to `rhs_a` and `+w c n` to `rhs_b`. Every edge and right-hand side is gathered from the rows
/// that touch it (the pixel's own and its neighbours'), so pixels are independent and the pass
/// runs in parallel chunks.
fn assemble_side(
    grid: &PixelGrid,
    field: &NormalField,
    weights: &SideWeights,
    offset: usize,
    op: &mut Laplacian,
    rhs: &mut [f64],
) {
    let n = grid.n_pixels();
    let (wu, wv) = (&weights.wu, &weights.wv);
    let (nx, ny, nzv, nzh) = (&field.nx, &field.ny, &field.nz_vertical, &field.nz_horizontal);
    let op_weight = &mut op.weight[offset..offset + n];
    let rhs = &mut rhs[offset..offset + n];
    chunked2(op_weight, rhs, |range, w_out, rhs_out| {
        let rg = range.clone();
        let links = grid.up[rg.clone()].iter().zip(&grid.down[rg.clone()]).zip(&grid.left[rg.clone()]).zip(&grid.right[rg]);
        for (((w, b), i), (((&u, &d), &l), &r)) in w_out.iter_mut().zip(rhs_out.iter_mut()).zip(range).zip(links) {
            let mut acc = 0.0;
            let (mut w_up, mut w_down, mut w_left, mut w_right) = (0.0, 0.0, 0.0, 0.0);
            // An edge gathers one row of each end pixel; `a` are the rows' IRLS weights.
            let edge = |a_i: f64, nz_i: f64, n_i: f64, j: usize, a_j: f64, nz_j: &[f64], n_j: &[f64]| {
                (a_i * nz_i * nz_i + a_j * nz_j[j] * nz_j[j], a_i * nz_i * n_i + a_j * nz_j[j] * n_j[j])
            };
            if u != NO_PIXEL {
                let u = u as usize;
                // Own "up" row and the up pixel's "down" row: both `c (z_up − z_i)`, i is b.
                let (c, t) = edge(wu[i], nzv[i], nx[i], u, 1.0 - wu[u], nzv, nx);
                w_up = c;
                acc += t;
            }
            if d != NO_PIXEL {
                let d = d as usize;
                // Own "down" row and the down pixel's "up" row: both `c (z_i − z_down)`, i is a.
                let (c, t) = edge(1.0 - wu[i], nzv[i], nx[i], d, wu[d], nzv, nx);
                w_down = c;
                acc -= t;
            }
            if r != NO_PIXEL {
                let r = r as usize;
                let (c, t) = edge(wv[i], nzh[i], ny[i], r, 1.0 - wv[r], nzh, ny);
                w_right = c;
                acc += t;
            }
            if l != NO_PIXEL {
                let l = l as usize;
                let (c, t) = edge(1.0 - wv[i], nzh[i], ny[i], l, wv[l], nzh, ny);
                w_left = c;
                acc -= t;
            }
            w[SLOT_UP] = w_up;
            w[SLOT_DOWN] = w_down;
            w[SLOT_LEFT] = w_left;
            w[SLOT_RIGHT] = w_right;
            *b = acc;
        }
        0.0
    });
}

/// The operator's neighbour structure for `n_layers` copies of the grid (layer partners linked
/// where `partner_link` is true), and the node coordinates for the multigrid.
fn structure(grid: &PixelGrid, n_layers: usize, partner_link: Option<&[bool]>) -> (Laplacian, Vec<NodeCoord>) {
    let n = grid.n_pixels();
    let total = n * n_layers;
    let mut nbr = Vec::with_capacity(total);
    let mut coords = Vec::with_capacity(total);
    for layer in 0..n_layers {
        let offset = layer * n;
        for i in 0..n {
            let me = (offset + i) as u32;
            let pick = |j: u32| if j == NO_PIXEL { me } else { offset as u32 + j };
            let mut s = [me; N_SLOTS];
            s[SLOT_UP] = pick(grid.up[i]);
            s[SLOT_DOWN] = pick(grid.down[i]);
            s[SLOT_LEFT] = pick(grid.left[i]);
            s[SLOT_RIGHT] = pick(grid.right[i]);
            if let Some(link) = partner_link
                && link[i]
            {
                s[SLOT_PARTNER] = ((1 - layer) * n + i) as u32;
            }
            nbr.push(s);
            let (row, col) = grid.pixels[i];
            coords.push(NodeCoord { layer: layer as u8, row, col });
        }
    }
    let op = Laplacian { nbr, weight: vec![[0.0; N_SLOTS]; total], shift: vec![0.0; total] };
    (op, coords)
}

fn check_domain(grid: &PixelGrid) -> Result<(), IntegrationError> {
    if grid.n_pixels() == 0 {
        return Err(IntegrationError::InvalidInput("the mask is empty: nothing to integrate".into()));
    }
    if grid.n_links() == 0 {
        return Err(IntegrationError::InvalidInput(format!(
            "the mask has {} pixel(s) and no two are 4-neighbours: integration needs connected pixels",
            grid.n_pixels()
        )));
    }
    Ok(())
}

fn check_settings(s: &IrlsSettings) -> Result<(), IntegrationError> {
    let bad = |m: &str| Err(IntegrationError::InvalidInput(m.into()));
    if !(s.k.is_finite() && s.k >= 0.0) {
        return bad("k must be finite and ≥ 0");
    }
    if s.max_iter == 0 {
        return bad("max_iter must be ≥ 1");
    }
    if !(s.tol.is_finite() && s.tol >= 0.0) || !(s.cg_tol.is_finite() && s.cg_tol > 0.0) {
        return bad("tol must be finite and ≥ 0, cg_tol finite and > 0");
    }
    Ok(())
}

/// Mean of `prior − z` over the valid prior pixels (0 when there are none).
fn prior_offset(prior: &DepthPrior, z: &[f64]) -> f64 {
    let count = prior.valid.iter().filter(|&&v| v).count();
    if count == 0 {
        return 0.0;
    }
    let sum = chunked_sum(z.len(), |range| {
        let mut s = 0.0;
        for i in range {
            if prior.valid[i] {
                s += prior.value[i] - z[i];
            }
        }
        s
    });
    sum / count as f64
}

/// `z += offset` in parallel chunks.
fn shift_all(z: &mut [f64], offset: f64) {
    chunked(z, |_, out| {
        out.iter_mut().for_each(|v| *v += offset);
        0.0
    });
}

/// BiNI on one normal map, optionally fused with a depth prior of weight `lambda_prior`
/// (the official code's `depth_map`/`lambda1`): before each solve `z` is shifted to the prior's
/// mean and `λ M` / `λ M z_prior` are added to the system. The energy excludes the prior term,
/// as the reference does.
pub fn bini(
    grid: &PixelGrid,
    field: &NormalField,
    prior: Option<(&DepthPrior, f64)>,
    settings: &IrlsSettings,
    monitor: Monitor<'_>,
) -> Result<IrlsResult, IntegrationError> {
    check_domain(grid)?;
    check_settings(settings)?;
    let n = grid.n_pixels();
    if let Some((p, lambda)) = prior {
        if p.value.len() != n || p.valid.len() != n {
            return Err(IntegrationError::InvalidInput("depth prior does not cover the mask pixels".into()));
        }
        if !(lambda.is_finite() && lambda >= 0.0) {
            return Err(IntegrationError::InvalidInput("prior weight must be finite and ≥ 0".into()));
        }
    }
    let (mut op, coords) = structure(grid, 1, None);
    let mut rhs = vec![0.0; n];
    let mut weights = SideWeights::new(n);
    let mut z = vec![0.0; n];
    let mut energy: f64 = field.nx.iter().zip(&field.ny).map(|(x, y)| x * x + y * y).sum();
    if let Some((p, lambda)) = prior {
        for i in 0..n {
            if p.valid[i] {
                op.shift[i] = lambda;
            }
        }
    }
    let mut solver: Option<CgSolver> = None;
    let mut stencil_f64: Option<StencilCg<f64>> = None;
    let mut stencil_f32: Option<StencilCg<f32>> = None;
    let mut energies = Vec::new();
    let mut cg_iterations = 0;
    for iteration in 0..settings.max_iter {
        assemble_side(grid, field, &weights, 0, &mut op, &mut rhs);
        if let Some((p, lambda)) = prior {
            for i in 0..n {
                if p.valid[i] {
                    rhs[i] += lambda * p.value[i];
                }
            }
            let offset = prior_offset(p, &z);
            shift_all(&mut z, offset);
        }
        cg_iterations += if settings.preconditioner == Preconditioner::Jacobi {
            // The reference's solver, matrix-free on the pixel grid (`stencil`).
            if settings.jacobi_f32_operator {
                stencil_step(&mut stencil_f32, grid, &op, settings, &rhs, &mut z)
            } else {
                stencil_step(&mut stencil_f64, grid, &op, settings, &rhs, &mut z)
            }
        } else {
            solve_irls_step(&mut solver, &op, &coords, settings, &rhs, &mut z)
        };
        let energy_old = energy;
        energy = update_weights(grid, field, &z, settings.k, EdgeWeights::Bini, &mut weights);
        energies.push(energy);
        if irls_converged(monitor, iteration, settings, energy_old, energy)? {
            break;
        }
    }
    Ok(IrlsResult { z, energies, cg_iterations })
}

/// One IRLS step's Jacobi-CG solve on the pixel grid (one layer): lays the grid out on the
/// first iteration and copies the new operator in afterwards. Returns the CG steps taken.
fn stencil_step<C: Coef>(
    slot: &mut Option<StencilCg<C>>,
    grid: &PixelGrid,
    op: &Laplacian,
    settings: &IrlsSettings,
    rhs: &[f64],
    z: &mut [f64],
) -> usize {
    let cg = slot.get_or_insert_with(|| {
        StencilCg::new(&grid.pixels, grid.width, threads_for(grid.n_pixels(), rayon::current_num_threads()))
    });
    cg.update(op);
    cg.solve(rhs, z, settings.cg_tol, settings.cg_max_iter).iterations
}

/// One IRLS step's linear solve: builds the CG solver (and its preconditioner hierarchy) on
/// the first iteration, refreshes it for the new weights afterwards, and solves from the warm
/// start `z`. Returns the CG steps taken.
fn solve_irls_step(
    solver: &mut Option<CgSolver>,
    op: &Laplacian,
    coords: &[NodeCoord],
    settings: &IrlsSettings,
    rhs: &[f64],
    z: &mut [f64],
) -> usize {
    let solver = match solver {
        Some(s) => {
            s.update(op);
            s
        }
        None => solver.insert(CgSolver::new(op, coords, settings.preconditioner)),
    };
    solver.solve(rhs, z, settings.cg_tol, settings.cg_max_iter).iterations
}

/// After IRLS iteration `iteration` (0-based): reports progress, rejects a non-finite energy
/// and says whether the relative energy change fell below the tolerance.
fn irls_converged(monitor: Monitor<'_>, iteration: usize, settings: &IrlsSettings, energy_old: f64, energy: f64) -> Result<bool, IntegrationError> {
    monitor(iteration + 1, settings.max_iter, energy)?;
    if !energy.is_finite() {
        return Err(IntegrationError::InvalidInput("the energy became non-finite; check the normals".into()));
    }
    Ok(((energy - energy_old) / energy_old).abs() < settings.tol)
}

/// Weights of ECON's d-BiNI energy terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DbiniWeights {
    /// λ_d: depth prior (front and back alike, as ECON passes it).
    pub lambda_depth: f64,
    /// λ_s (ECON's `boundary_consist`): front/back agreement on the silhouette ∂Ω.
    pub lambda_silhouette: f64,
    /// λ_nB: back normal term, in the energy only (as the reference).
    pub lambda_back_normal: f64,
    /// Scale σ (pixels) of a robust (Cauchy) depth prior, 0 = ECON's quadratic prior. With
    /// σ > 0 the prior term is `λ_d σ² ln(1 + r²/σ²)` of the residual `r = z − prior`, solved
    /// by IRLS like the normal terms: each iteration weights pixel i's prior by
    /// `λ_d / (1 + r_i²/σ²)`, so the body stops pulling where the integrated surface lies far
    /// from it (loose garments) and pulls as before where it is close (tight clothes).
    pub prior_robust_px: f64,
    /// The silhouette term holds only on the boundary pixels where both normals have
    /// |n_z| ≤ this: occluding contours, where a smooth surface turns away from the view and
    /// its front and back meet. 1 = every boundary pixel (ECON), also a skirt's hem or a
    /// sleeve's cuff, whose front and back are apart by the garment's opening.
    pub silhouette_max_normal_z: f64,
    /// How the silhouette term ties a boundary pixel's two depths: [`SilhouetteRule::Meet`]
    /// (ECON) or [`SilhouetteRule::Bound`].
    pub silhouette_rule: SilhouetteRule,
    /// With a robust prior: pixels of a side that depth jumps larger than this (pixels) cut
    /// off from the side's largest piece keep the quadratic prior in the robust stage
    /// ([`detached_pixels`], found once, on the converged quadratic surface). Nothing but the
    /// prior and the silhouette term places such a piece in depth (a shin seen between the
    /// other leg and the silhouette): once the Cauchy weight lets go it drifts. 0 = off.
    pub detached_jump_px: f64,
    /// Links touching a pixel whose normal has |n_z| below this do not join pieces in
    /// [`detached_pixels`]: along a silhouette both surfaces turn steep and their depths meet,
    /// so a one-pixel band there would join a leg to the skirt beside it. 0 = every link counts.
    pub detached_min_normal_z: f64,
}

impl Default for DbiniWeights {
    fn default() -> Self {
        DbiniWeights {
            lambda_depth: 1e-4,
            lambda_silhouette: 1e-6,
            lambda_back_normal: 1.0,
            prior_robust_px: 0.0,
            silhouette_max_normal_z: 1.0,
            silhouette_rule: SilhouetteRule::Meet,
            detached_jump_px: 0.0,
            detached_min_normal_z: 0.0,
        }
    }
}

/// How d-BiNI's silhouette term ties the front and back depths of a boundary pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SilhouetteRule {
    /// `λ_s (z_back − z_front)²`: the two depths meet (ECON).
    Meet,
    /// `λ_s d²`, d the distance of `z_back − z_front` from the band `[0, g]`: they lie at most
    /// `g` apart, the thickness a smooth contour can have at a pixel whose centre is up to one
    /// pixel inside the silhouette, and do not cross (with an upper bound alone the whole back
    /// surface drifted forward in the robust stage, where nothing else fixes its offset). A
    /// surface turning away from the view lies `2 d / |n_z|` in front of (behind) its contour
    /// at a distance d inside it (a circular section of radius R: |n_z|² ≈ 2d/R, depth ≈
    /// |n_z| R), so `g = 2 (1/|n_z,front| + 1/|n_z,back|)` px, each |n_z| floored at
    /// [`CONTOUR_MIN_NORMAL_Z`]. A true contour is never pinched shut (on a 15 px shin its
    /// boundary pixels' front and back are ~8 px apart), and a surface that integration carried
    /// away from its contour (a leg below a skirt's hem, pulled toward the hem's depth) is
    /// pulled back to within `g`. Solved as an active set: the term holds, toward the band's
    /// nearer end, at the pixels whose gap left the band at the last iterate.
    Bound,
}

/// The smallest |n_z| the [`SilhouetteRule::Bound`] gap uses: at 0.1 one side may lie up to
/// 20 px from the contour.
pub const CONTOUR_MIN_NORMAL_Z: f64 = 0.1;

/// The [`SilhouetteRule::Bound`] gap (pixels) of a boundary pixel with these normal
/// z-components.
pub fn contour_max_gap_px(nz_front: f64, nz_back: f64) -> f64 {
    let side = |nz: f64| 2.0 / nz.abs().max(CONTOUR_MIN_NORMAL_Z);
    side(nz_front) + side(nz_back)
}

/// Marks the pixels of one side outside its largest piece. Pieces are the connected sets of
/// pixels under the 4-neighbour links whose depth change differs from the change the normals
/// at the link's two ends predict (each end's own row of the energy, `n_z Δz ≈ −n_⟂`) by at most
/// `max_jump_px`, the slopes clamped as in the 2.5D meshes' depth-jump rule
/// ([`MAX_PREDICTED_SLOPE`]). Ties between equally large pieces go to the one with the lowest
/// pixel. Links with an end whose |n_z| (of either axis) is below `min_normal_z` join nothing.
pub fn detached_pixels(grid: &PixelGrid, field: &NormalField, z: &[f64], max_jump_px: f64, min_normal_z: f64) -> Vec<bool> {
    let n = grid.n_pixels();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn root(parent: &mut [u32], mut i: u32) -> u32 {
        while parent[i as usize] != i {
            let up = parent[parent[i as usize] as usize];
            parent[i as usize] = up;
            i = up;
        }
        i
    }
    // The depth change to a neighbour that one end's row predicts: `n_z (z_nb − z_i) ≈ −n_⟂`.
    let predicted = |tangential: f64, nz: f64| {
        let nz = if nz >= 0.0 { nz.max(1.0 / MAX_PREDICTED_SLOPE) } else { nz.min(-1.0 / MAX_PREDICTED_SLOPE) };
        (-tangential / nz).clamp(-MAX_PREDICTED_SLOPE, MAX_PREDICTED_SLOPE)
    };
    let grazing = |k: usize| field.nz_vertical[k].abs().min(field.nz_horizontal[k].abs()) < min_normal_z;
    for i in (0..n).filter(|&i| !grazing(i)) {
        for (nb, tangential, nz) in [(grid.up[i], &field.nx, &field.nz_vertical), (grid.right[i], &field.ny, &field.nz_horizontal)] {
            if nb == NO_PIXEL || grazing(nb as usize) {
                continue;
            }
            let j = nb as usize;
            let dz_predicted = 0.5 * (predicted(tangential[i], nz[i]) + predicted(tangential[j], nz[j]));
            if ((z[j] - z[i]) - dz_predicted).abs() <= max_jump_px {
                let (a, b) = (root(&mut parent, i as u32), root(&mut parent, nb));
                if a != b {
                    parent[a.max(b) as usize] = a.min(b);
                }
            }
        }
    }
    let roots: Vec<u32> = (0..n as u32).map(|i| root(&mut parent, i)).collect();
    let mut size = vec![0u32; n];
    for &r in &roots {
        size[r as usize] += 1;
    }
    let largest = (0..n).max_by_key(|&r| (size[r], std::cmp::Reverse(r))).unwrap_or(0) as u32;
    roots.iter().map(|&r| r != largest).collect()
}

/// ECON's d-BiNI: front and back depths solved jointly with a depth prior on `prior_front`/
/// `prior_back` and the silhouette term on ∂Ω. Both normal fields share `grid` and must be
/// orthographic (pixel units, depth growing away from the front camera). Returns `z` as front
/// pixels followed by back pixels.
pub fn dbini(
    grid: &PixelGrid,
    front: &NormalField,
    back: &NormalField,
    prior_front: &DepthPrior,
    prior_back: &DepthPrior,
    lambdas: &DbiniWeights,
    settings: &IrlsSettings,
    monitor: Monitor<'_>,
) -> Result<IrlsResult, IntegrationError> {
    check_domain(grid)?;
    check_settings(settings)?;
    let n = grid.n_pixels();
    for p in [prior_front, prior_back] {
        if p.value.len() != n || p.valid.len() != n {
            return Err(IntegrationError::InvalidInput("depth prior does not cover the mask pixels".into()));
        }
    }
    let DbiniWeights {
        lambda_depth,
        lambda_silhouette,
        lambda_back_normal,
        prior_robust_px,
        silhouette_max_normal_z,
        silhouette_rule,
        detached_jump_px,
        detached_min_normal_z,
    } = *lambdas;
    for (name, v) in [
        ("λ_d", lambda_depth),
        ("λ_s", lambda_silhouette),
        ("λ_nB", lambda_back_normal),
        ("σ_prior", prior_robust_px),
        ("silhouette_max_normal_z", silhouette_max_normal_z),
        ("detached_jump_px", detached_jump_px),
        ("detached_min_normal_z", detached_min_normal_z),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(IntegrationError::InvalidInput(format!("{name} must be finite and ≥ 0")));
        }
    }
    // Orthographic: the fields' ñz is the normal's z (unit normals).
    let boundary: Vec<bool> = grid
        .boundary()
        .into_iter()
        .enumerate()
        .map(|(i, b)| {
            let grazing = silhouette_max_normal_z >= 1.0
                || (front.nz_vertical[i].abs() <= silhouette_max_normal_z && back.nz_vertical[i].abs() <= silhouette_max_normal_z);
            b && grazing
        })
        .collect();
    let (mut op, coords) = structure(grid, 2, Some(&boundary));
    for i in 0..n {
        if boundary[i] {
            op.weight[i][SLOT_PARTNER] = lambda_silhouette;
            op.weight[n + i][SLOT_PARTNER] = lambda_silhouette;
        }
    }
    // The largest `z_back − z_front` the silhouette term leaves alone, per pixel: 0 (meet) or
    // the contour's gap (bound; the term is then active where the gap is exceeded).
    let bound = silhouette_rule == SilhouetteRule::Bound;
    let max_gap: Vec<f64> = (0..n)
        .map(|i| if bound && boundary[i] { contour_max_gap_px(front.nz_vertical[i], back.nz_vertical[i]) } else { 0.0 })
        .collect();
    let silhouette_energy = |gap: f64, i: usize| {
        let excess = if gap > max_gap[i] { gap - max_gap[i] } else if gap < 0.0 { gap } else { 0.0 };
        excess * excess
    };
    let mut target_gap = vec![0.0; n];
    // Per-pixel prior weights, front pixels then back (0 where there is no prior).
    let mut prior_weight: Vec<f64> = (0..2 * n)
        .map(|j| {
            let valid = if j < n { prior_front.valid[j] } else { prior_back.valid[j - n] };
            if valid { lambda_depth } else { 0.0 }
        })
        .collect();
    let prior_value = |j: usize| if j < n { prior_front.value[j] } else { prior_back.value[j - n] };
    // The prior's energy at residual r: quadratic, or (once `robust`) Cauchy with scale σ.
    let prior_energy = |r: f64, robust: bool| {
        if robust {
            prior_robust_px * prior_robust_px * (r * r / (prior_robust_px * prior_robust_px)).ln_1p()
        } else {
            r * r
        }
    };
    let mut rhs = vec![0.0; 2 * n];
    let mut w_front = SideWeights::new(n);
    let mut w_back = SideWeights::new(n);
    let mut z = vec![0.0; 2 * n];
    // Pixels (front then back) that keep the quadratic prior in the robust stage: empty, or
    // the detached pieces found at the hand-over.
    let mut quadratic_prior: Vec<bool> = Vec::new();
    let keeps_quadratic = |quadratic_prior: &[bool], j: usize| quadratic_prior.get(j).copied().unwrap_or(false);
    let extra_energy = |z: &[f64], robust: bool, quadratic_prior: &[bool]| {
        let robust_at = |j: usize| robust && !keeps_quadratic(quadratic_prior, j);
        chunked_sum(n, |range| {
            let mut e = 0.0;
            for i in range {
                if prior_front.valid[i] {
                    e += lambda_depth * prior_energy(z[i] - prior_front.value[i], robust_at(i));
                }
                if prior_back.valid[i] {
                    e += lambda_depth * prior_energy(z[n + i] - prior_back.value[i], robust_at(n + i));
                }
                if boundary[i] {
                    e += lambda_silhouette * silhouette_energy(z[n + i] - z[i], i);
                }
            }
            e
        })
    };
    let half_b = |f: &NormalField| 0.5 * f.nx.iter().zip(&f.ny).map(|(x, y)| 2.0 * (x * x + y * y)).sum::<f64>();
    let mut energy = half_b(front) + lambda_back_normal * half_b(back) + extra_energy(&z, false, &quadratic_prior);
    // With a robust prior, ECON's quadratic problem is solved first and the Cauchy weights
    // start from its converged surface (graduated non-convexity): started cold, pieces that the
    // first smooth iterates misplace (a leg behind the other) lose their prior and stay put
    // (measured on ECON_EX seed 0: Chamfer 1.24 cm cold vs 0.80 cm started from the quadratic).
    let mut robust = false;
    let mut solver: Option<CgSolver> = None;
    let mut energies = Vec::new();
    let mut cg_iterations = 0;
    for iteration in 0..settings.max_iter {
        op.shift.copy_from_slice(&prior_weight);
        if bound {
            // Active set: the term holds where the last iterate's gap left the band [0, bound].
            for i in (0..n).filter(|&i| boundary[i]) {
                let gap = z[n + i] - z[i];
                let w = if gap > max_gap[i] || gap < 0.0 { lambda_silhouette } else { 0.0 };
                target_gap[i] = if gap > max_gap[i] { max_gap[i] } else { 0.0 };
                op.weight[i][SLOT_PARTNER] = w;
                op.weight[n + i][SLOT_PARTNER] = w;
            }
        }
        assemble_side(grid, front, &w_front, 0, &mut op, &mut rhs);
        assemble_side(grid, back, &w_back, n, &mut op, &mut rhs);
        let (rhs_front, rhs_back) = rhs.split_at_mut(n);
        let (weight_front, weight_back) = prior_weight.split_at(n);
        chunked2(rhs_front, rhs_back, |range, front_out, back_out| {
            for ((f, b), i) in front_out.iter_mut().zip(back_out.iter_mut()).zip(range) {
                *f += weight_front[i] * prior_front.value[i];
                *b += weight_back[i] * prior_back.value[i];
            }
            0.0
        });
        if bound {
            // λ_s (z_b − z_f − g)² where active: the back row's right side gains λ_s g, the front's loses it.
            for i in (0..n).filter(|&i| boundary[i]) {
                let pull = op.weight[i][SLOT_PARTNER] * target_gap[i];
                rhs[i] -= pull;
                rhs[n + i] += pull;
            }
        }
        let (z_front, z_back) = z.split_at_mut(n);
        // ECON's plain mean offset, in the robust stage too. (A Cauchy-weighted mean helped only
        // while the robust stage started early, VERSION 3; from the converged quadratic stage it
        // took the loose synthetic case's absolute MAE from 10.2 to 21.2 px.)
        shift_all(z_front, prior_offset(prior_front, z_front));
        shift_all(z_back, prior_offset(prior_back, z_back));
        cg_iterations += solve_irls_step(&mut solver, &op, &coords, settings, &rhs, &mut z);
        let energy_old = energy;
        let e_front = update_weights(grid, front, &z[..n], settings.k, EdgeWeights::HalfAtMaskEdge, &mut w_front);
        let e_back = update_weights(grid, back, &z[n..], settings.k, EdgeWeights::HalfAtMaskEdge, &mut w_back);
        energy = e_front + lambda_back_normal * e_back + extra_energy(&z, robust, &quadratic_prior);
        energies.push(energy);
        // The first rise of the energy turns on the damping of reversing weights.
        if energy > energy_old && w_front.last_change.is_empty() {
            w_front.last_change = vec![[0.0; 2]; n];
            w_back.last_change = vec![[0.0; 2]; n];
        }
        let converged = irls_converged(monitor, iteration, settings, energy_old, energy)?;
        if converged && (robust || prior_robust_px == 0.0) {
            break;
        }
        // The robust stage starts once the quadratic one has converged (relative energy change
        // below tol), or after half the iteration budget if it does not. Handing over earlier
        // (10·tol, VERSION 3) cut the quadratic stage's slow creep on loose garments, but on the
        // tight-clothed ECON_EX poses seed 6 the robust weights then started from a surface not
        // yet settled and kept it there (Chamfer / P2S 0.765 / 0.795 → 0.939 / 1.115 cm).
        let warm_enough = ((energy - energy_old) / energy_old).abs() < settings.tol;
        if prior_robust_px > 0.0 && !robust && (warm_enough || 2 * (iteration + 1) >= settings.max_iter) {
            robust = true;
            if detached_jump_px > 0.0 {
                quadratic_prior = detached_pixels(grid, front, &z[..n], detached_jump_px, detached_min_normal_z);
                quadratic_prior.extend(detached_pixels(grid, back, &z[n..], detached_jump_px, detached_min_normal_z));
            }
            energy = e_front + lambda_back_normal * e_back + extra_energy(&z, true, &quadratic_prior);
        }
        if robust {
            let inv_sigma2 = 1.0 / (prior_robust_px * prior_robust_px);
            for (j, w) in prior_weight.iter_mut().enumerate() {
                if *w > 0.0 && !keeps_quadratic(&quadratic_prior, j) {
                    let r = z[j] - prior_value(j);
                    *w = lambda_depth / (1.0 + r * r * inv_sigma2);
                }
            }
        }
    }
    Ok(IrlsResult { z, energies, cg_iterations })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A `width × height` all-mask grid whose world normals tilt about the image's vertical
    /// axis so that depth (growing away from the camera) rises by `slope` px per column.
    fn tilted(width: u32, height: u32, slope: f64) -> (PixelGrid, NormalField) {
        let grid = PixelGrid::new(width, height, &vec![true; (width * height) as usize]);
        let length = (slope * slope + 1.0).sqrt();
        let normal = [slope / length, 0.0, 1.0 / length];
        let field = NormalField::from_world(&grid, &vec![normal; grid.n_pixels()], Projection::Orthographic).unwrap();
        (grid, field)
    }

    fn depths(grid: &PixelGrid, depth_at: impl Fn(u32, u32) -> f64) -> Vec<f64> {
        grid.pixels.iter().map(|&(row, col)| depth_at(row, col)).collect()
    }

    #[test]
    fn a_piece_behind_a_depth_step_is_detached_and_a_steep_slope_the_normals_predict_is_not() {
        let (grid, field) = tilted(10, 6, 3.0);
        // The slope the normals predict, even at 3 px per column: one piece.
        let ramp = depths(&grid, |_, col| 3.0 * col as f64);
        assert!(detached_pixels(&grid, &field, &ramp, 1.0, 0.0).iter().all(|&d| !d));
        // Columns 7–9 stepped 30 px back: detached at a 20 px threshold, not at 40 px.
        let stepped = depths(&grid, |_, col| 3.0 * col as f64 + if col >= 7 { 30.0 } else { 0.0 });
        let detached = detached_pixels(&grid, &field, &stepped, 20.0, 0.0);
        for (&(_, col), &d) in grid.pixels.iter().zip(&detached) {
            assert_eq!(d, col >= 7, "column {col}");
        }
        assert!(detached_pixels(&grid, &field, &stepped, 40.0, 0.0).iter().all(|&d| !d));
        // Two equal pieces: the one holding the first pixel is the main one.
        let halves = depths(&grid, |_, col| 3.0 * col as f64 + if col >= 5 { 30.0 } else { 0.0 });
        let detached = detached_pixels(&grid, &field, &halves, 20.0, 0.0);
        for (&(_, col), &d) in grid.pixels.iter().zip(&detached) {
            assert_eq!(d, col >= 5, "column {col}");
        }
    }

    #[test]
    fn a_band_of_grazing_pixels_joins_no_pieces_when_asked() {
        // Columns 0–4 and 6–9 face the camera, column 5 is grazing (|n_z| 0.045) and steps
        // 15 px twice: within a 25 px jump of what the normals predict (half the clamped slope).
        let grid = PixelGrid::new(10, 6, &vec![true; 60]);
        let grazing = [0.999f64, 0.0, (1.0f64 - 0.999 * 0.999).sqrt()];
        let normals: Vec<[f64; 3]> = grid.pixels.iter().map(|&(_, col)| if col == 5 { grazing } else { [0.0, 0.0, 1.0] }).collect();
        let field = NormalField::from_world(&grid, &normals, Projection::Orthographic).unwrap();
        let z = depths(&grid, |_, col| match col {
            0..=4 => 0.0,
            5 => 15.0,
            _ => 30.0,
        });
        assert!(detached_pixels(&grid, &field, &z, 25.0, 0.0).iter().all(|&d| !d), "every link counts: one piece");
        let detached = detached_pixels(&grid, &field, &z, 25.0, 0.1);
        for (&(_, col), &d) in grid.pixels.iter().zip(&detached) {
            assert_eq!(d, col >= 5, "column {col}: the band and the piece beyond it are cut off");
        }
    }

    #[test]
    fn grazing_normals_predict_at_most_the_clamped_slope() {
        // |n_z| 0.02 alone would predict a 50 px step per column; the clamp allows 10 px, so a
        // 50 px step is a jump of 40 px beyond the prediction.
        let (grid, field) = tilted(4, 3, 50.0);
        let ramp = depths(&grid, |_, col| if col >= 2 { 50.0 } else { 0.0 });
        assert!(detached_pixels(&grid, &field, &ramp, 30.0, 0.0).iter().any(|&d| d));
        assert!(detached_pixels(&grid, &field, &ramp, 41.0, 0.0).iter().all(|&d| !d));
    }
}
