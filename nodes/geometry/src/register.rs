//! Non-rigid registration of a mesh (the estimated body) onto target surfaces (the d-BiNI
//! front and back), ECON_EX's step before the completion cut (reference §6.1). ECON fits a
//! per-vertex affine field by 100 Adam steps on Chamfer + stiffness; this is the same idea as
//! a few rounds of non-rigid ICP, which needs no optimiser state and is deterministic:
//!
//! 1. every vertex looks for the nearest target point within `max_distance` whose face faces
//!    the same way (normals agreeing by `min_normal_cos`): a correspondence pulls it there;
//! 2. the pulls are spread over the mesh by minimising `Σ wᵢ‖uᵢ − dᵢ‖² + α Σ_edges ‖uᵢ − uⱼ‖²`
//!    (conjugate gradients), so vertices without a target — the sides the cameras do not see —
//!    follow their neighbours and the limb moves as a whole;
//! 3. the vertices move by `u`, and `α` halves (stiff first, finer detail later).

use econ_engine::{Inputs, Node, NodeContext, NodeError, Outputs, ParamProblem, Params, PortSpec};
use econ_types::Mesh;
use rayon::prelude::*;

use crate::bvh::{TriangleBvh, TriangleDistance};
use crate::error::GeometryError;
use crate::normals::{face_normals, vertex_normals, NormalWeighting};
use crate::topology::concat;

/// Settings of [`register_nonrigid`].
#[derive(Debug, Clone, PartialEq)]
pub struct RegistrationOptions {
    pub rounds: usize,
    pub max_distance: f64,
    pub min_normal_cos: f64,
    /// Edge stiffness α of the first round (relative to a correspondence's weight 1).
    pub stiffness: f64,
    /// Most conjugate-gradient steps of the smoothing solve per round.
    pub smoothing_sweeps: usize,
}

impl Default for RegistrationOptions {
    fn default() -> Self {
        RegistrationOptions { rounds: 6, max_distance: 0.1, min_normal_cos: 0.5, stiffness: 8.0, smoothing_sweeps: 200 }
    }
}

/// What a registration did, per round: correspondences found and mean displacement.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RegistrationReport {
    pub n_matched: Vec<usize>,
    pub mean_step: Vec<f64>,
}

/// Moves the vertices of `mesh` onto `targets` (see the module doc); topology, labels and
/// colours are kept, normals dropped.
pub fn register_nonrigid(mesh: &Mesh, targets: &[&Mesh], options: &RegistrationOptions) -> Result<(Mesh, RegistrationReport), GeometryError> {
    crate::error::check_mesh(mesh)?;
    let target = concat(&targets.iter().copied().filter(|t| !t.triangles.is_empty()).collect::<Vec<_>>());
    let mut out = mesh.clone();
    out.normals = None;
    let mut report = RegistrationReport::default();
    if target.triangles.is_empty() || mesh.positions.is_empty() {
        return Ok((out, report));
    }
    let bvh = TriangleBvh::new(&target)?;
    let target_normals = face_normals(&target);
    // Vertex adjacency from the triangles (each edge once per side).
    let n = mesh.positions.len();
    let mut neighbours: Vec<Vec<u32>> = vec![Vec::new(); n];
    for t in &mesh.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            neighbours[a as usize].push(b);
            neighbours[b as usize].push(a);
        }
    }
    for nb in &mut neighbours {
        nb.sort_unstable();
        nb.dedup();
    }
    let mut alpha = options.stiffness;
    for _ in 0..options.rounds {
        let normals = vertex_normals(&out, NormalWeighting::Area);
        let pulls: Vec<Option<[f64; 3]>> = out
            .positions
            .par_iter()
            .zip(&normals)
            .map(|(p, nv)| {
                let p = p.map(|x| x as f64);
                let cp = bvh.closest_point_within(p, TriangleDistance::Exact, u32::MAX, options.max_distance)?;
                let nt = target_normals[cp.face_idx as usize];
                let agree = nv[0] * nt[0] + nv[1] * nt[1] + nv[2] * nt[2];
                (agree as f64 >= options.min_normal_cos).then(|| [0, 1, 2].map(|a| cp.point[a] - p[a]))
            })
            .collect();
        let n_matched = pulls.iter().filter(|d| d.is_some()).count();
        let weight: Vec<f64> = pulls.iter().map(|d| if d.is_some() { 1.0 } else { 0.0 }).collect();
        let rhs: Vec<[f64; 3]> = pulls.iter().map(|d| d.unwrap_or([0.0; 3])).collect();
        let u = solve_smoothed_pulls(&neighbours, &weight, &rhs, alpha, options.smoothing_sweeps);        let mut step_sum = 0.0;
        for (p, d) in out.positions.iter_mut().zip(&u) {
            for a in 0..3 {
                p[a] += d[a] as f32;
            }
            step_sum += (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        }
        report.n_matched.push(n_matched);
        report.mean_step.push(step_sum / n as f64);
        alpha *= 0.5;
    }
    Ok((out, report))
}

/// Solves `(W + αL) u = W d` (L the graph Laplacian, one system per coordinate) by conjugate
/// gradients from `u = d` (Jacobi-preconditioned, at most `max_iter` steps, relative residual
/// 1e-6). Vertices in components without any pull stay put (their rows are `αL`, singular,
/// with zero right-hand side: CG leaves them at 0).
fn solve_smoothed_pulls(neighbours: &[Vec<u32>], weight: &[f64], rhs_d: &[[f64; 3]], alpha: f64, max_iter: usize) -> Vec<[f64; 3]> {
    let n = weight.len();
    let diag: Vec<f64> = (0..n).map(|i| weight[i] + alpha * neighbours[i].len() as f64).collect();
    let apply = |x: &[[f64; 3]]| -> Vec<[f64; 3]> {
        (0..n)
            .into_par_iter()
            .map(|i| {
                let mut y = x[i].map(|v| diag[i] * v);
                for &j in &neighbours[i] {
                    for a in 0..3 {
                        y[a] -= alpha * x[j as usize][a];
                    }
                }
                y
            })
            .collect()
    };
    let b: Vec<[f64; 3]> = (0..n).map(|i| rhs_d[i].map(|v| weight[i] * v)).collect();
    let mut x: Vec<[f64; 3]> = rhs_d.to_vec();
    let ax = apply(&x);
    let mut r: Vec<[f64; 3]> = (0..n).map(|i| [0, 1, 2].map(|a| b[i][a] - ax[i][a])).collect();
    let precondition = |r: &[[f64; 3]]| -> Vec<[f64; 3]> {
        (0..n).map(|i| if diag[i] > 0.0 { r[i].map(|v| v / diag[i]) } else { [0.0; 3] }).collect()
    };
    let dot3 = |a: &[[f64; 3]], b: &[[f64; 3]]| -> [f64; 3] {
        let mut s = [0.0; 3];
        for (p, q) in a.iter().zip(b) {
            for k in 0..3 {
                s[k] += p[k] * q[k];
            }
        }
        s
    };
    let b_norm = dot3(&b, &b).map(f64::sqrt);
    let mut z = precondition(&r);
    let mut p = z.clone();
    let mut rz = dot3(&r, &z);
    for _ in 0..max_iter {
        let q = apply(&p);
        let pq = dot3(&p, &q);
        let alpha_step = [0, 1, 2].map(|a| if pq[a] > 0.0 { rz[a] / pq[a] } else { 0.0 });
        for i in 0..n {
            for a in 0..3 {
                x[i][a] += alpha_step[a] * p[i][a];
                r[i][a] -= alpha_step[a] * q[i][a];
            }
        }
        let r_norm = dot3(&r, &r).map(f64::sqrt);
        if (0..3).all(|a| r_norm[a] <= 1e-6 * b_norm[a].max(f64::MIN_POSITIVE)) {
            break;
        }
        z = precondition(&r);
        let rz_new = dot3(&r, &z);
        let beta = [0, 1, 2].map(|a| if rz[a] > 0.0 { rz_new[a] / rz[a] } else { 0.0 });
        rz = rz_new;
        for i in 0..n {
            for a in 0..3 {
                p[i][a] = z[i][a] + beta[a] * p[i][a];
            }
        }
    }
    x
}

econ_engine::params! {
    /// Params of `mesh.register_nonrigid`.
    pub struct RegisterParams {
        /// Rounds of matching and smoothing (0 passes the mesh through).
        rounds: u64 = 6,
        /// Farthest a vertex looks for its target point (world units).
        max_distance: f64 = 0.1,
        /// A correspondence needs the vertex and target normals to agree at least this much (cosine).
        min_normal_cos: f64 = 0.5,
        /// Edge stiffness of the first round (halved every round).
        stiffness: f64 = 8.0,
        /// Most conjugate-gradient steps spreading the pulls over the mesh per round.
        smoothing_sweeps: u64 = 200,
    }
}

impl Params for RegisterParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut problems = Vec::new();
        if !(self.max_distance.is_finite() && self.max_distance > 0.0) {
            problems.push(ParamProblem::new("max_distance", "must be positive"));
        }
        if !(self.min_normal_cos.is_finite() && (-1.0..=1.0).contains(&self.min_normal_cos)) {
            problems.push(ParamProblem::new("min_normal_cos", "must be in [-1, 1]"));
        }
        if !(self.stiffness.is_finite() && self.stiffness > 0.0) {
            problems.push(ParamProblem::new("stiffness", "must be positive"));
        }
        problems
    }
}

/// `mesh.register_nonrigid`.
pub struct RegisterNode;

impl Node for RegisterNode {
    const KIND: &'static str = "mesh.register_nonrigid";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Non-rigid registration (ECON_EX §6.1's step before the cut): rounds of normal-compatible nearest-point pulls onto the targets, spread over the mesh by an edge-stiffness smoother, so a misplaced body limb moves onto the integrated surfaces.";
    type Params = RegisterParams;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<Mesh>("mesh", "mesh to move (e.g. the estimated body, labels kept)"),
            PortSpec::required::<Mesh>("target_a", "first target surface"),
            PortSpec::optional::<Mesh>("target_b", "second target surface"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Mesh>("mesh", "the registered mesh, same topology")]
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &RegisterParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        let mesh = inputs.get::<Mesh>("mesh")?;
        let mut targets = vec![inputs.get::<Mesh>("target_a")?];
        if let Some(b) = inputs.get_optional::<Mesh>("target_b")? {
            targets.push(b);
        }
        for m in std::iter::once(mesh).chain(targets.iter().copied()) {
            m.check().map_err(NodeError::invalid)?;
        }
        ctx.progress(0.0, "registering");
        let options = RegistrationOptions {
            rounds: params.rounds as usize,
            max_distance: params.max_distance,
            min_normal_cos: params.min_normal_cos,
            stiffness: params.stiffness,
            smoothing_sweeps: params.smoothing_sweeps as usize,
        };
        let (registered, _) = register_nonrigid(mesh, &targets, &options).map_err(|e| NodeError::invalid(e.to_string()))?;
        Ok(Outputs::new().with("mesh", registered))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A unit square grid in the plane z = `z`, `n`×`n` cells, normals toward +z.
    fn sheet(n: usize, z: f32, x0: f32) -> Mesh {
        let mut positions = Vec::new();
        let mut triangles = Vec::new();
        for j in 0..=n {
            for i in 0..=n {
                positions.push([x0 + i as f32 / n as f32, j as f32 / n as f32, z]);
            }
        }
        let at = |i: usize, j: usize| (j * (n + 1) + i) as u32;
        for j in 0..n {
            for i in 0..n {
                triangles.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
                triangles.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
            }
        }
        Mesh::new(positions, triangles)
    }

    #[test]
    fn a_sheet_offset_from_its_target_moves_onto_it_and_vertices_beyond_it_follow() {
        // Target covers x ∈ [0, 1]; the mesh spans x ∈ [0, 1.5] at z = 0.05: its part over the
        // target has correspondences, the overhang none — it must come along by stiffness.
        let target = sheet(20, 0.0, 0.0);
        let mut mesh = sheet(30, 0.05, 0.0);
        for p in &mut mesh.positions {
            p[0] *= 1.5;
        }
        let (moved, report) = register_nonrigid(&mesh, &[&target], &RegistrationOptions::default()).unwrap();
        assert!(report.n_matched[0] > 0 && report.mean_step[0] > 0.0, "{report:?}");
        let over = moved.positions.iter().filter(|p| p[0] <= 0.95);
        let worst_over = over.map(|p| p[2].abs()).fold(0.0f32, f32::max);
        assert!(worst_over < 2e-3, "vertices over the target end within 2 mm of it: {worst_over}");
        let beyond = moved.positions.iter().filter(|p| p[0] >= 1.2).map(|p| p[2]).fold(0.0f32, f32::max);
        assert!(beyond < 0.03, "the overhang follows (started at 0.05): {beyond}");
        assert_eq!(moved.triangles, mesh.triangles);
    }

    #[test]
    fn surfaces_facing_away_or_too_far_are_not_matched() {
        let target = sheet(10, 0.0, 0.0);
        let mut flipped = sheet(10, 0.05, 0.0);
        for t in &mut flipped.triangles {
            t.swap(1, 2);
        }
        let (same, report) = register_nonrigid(&flipped, &[&target], &RegistrationOptions::default()).unwrap();
        assert!(report.n_matched.iter().all(|&m| m == 0), "{report:?}");
        assert_eq!(same.positions, flipped.positions);
        let far = sheet(10, 0.5, 0.0);
        let (_, report) = register_nonrigid(&far, &[&target], &RegistrationOptions::default()).unwrap();
        assert!(report.n_matched.iter().all(|&m| m == 0));
    }
}
