//! The fitting loop: ECON's optimiser (Adam with AMSGrad, lr 1e-2, ReduceLROnPlateau with
//! factor 0.5, patience 5, min lr 1e-5, a fixed iteration count, no early stop; ECON runs 50,
//! the node 100) over the free body parameters, with the objective of [`crate::objective`].

use econ_body::{BodyModel, BodyParams};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::objective::{backprop, data_terms, BodyState, Topology, ObjectiveOptions, Observations, Targets, Terms, WorldGradient};
use crate::FitError;

/// Anny's bones that play SMPL-X's 22 body joints (pelvis, spine ×3, neck, head, collars,
/// shoulders, elbows, wrists, hips, knees, ankles).
pub const ANNY_BODY_JOINTS: [&str; 20] = [
    "root",
    "spine05",
    "spine03",
    "spine01",
    "neck02",
    "head",
    "clavicle.L",
    "clavicle.R",
    "upperarm01.L",
    "upperarm01.R",
    "lowerarm01.L",
    "lowerarm01.R",
    "wrist.L",
    "wrist.R",
    "upperleg01.L",
    "upperleg01.R",
    "lowerleg01.L",
    "lowerleg01.R",
    "foot.L",
    "foot.R",
];

/// The body joints of a model: Anny's [`ANNY_BODY_JOINTS`], else the first 22 joints
/// (SMPL-X's pelvis … right wrist).
pub fn default_body_joints(model: &dyn BodyModel) -> Vec<String> {
    let names = model.joint_names();
    if ANNY_BODY_JOINTS.iter().all(|j| names.iter().any(|n| n == j)) {
        ANNY_BODY_JOINTS.iter().map(|s| s.to_string()).collect()
    } else {
        names.iter().take(22).cloned().collect()
    }
}

/// Which parameters move.
#[derive(Debug, Clone, PartialEq)]
pub struct FreeParams {
    /// Joints whose rotation vector is optimised (indices into the model's joints).
    pub joints: Vec<usize>,
    pub translation: bool,
    pub scale: bool,
    /// Shape coordinates by name.
    pub shape: Vec<String>,
}

/// Everything the loop needs besides the model and the observations.
#[derive(Debug, Clone, PartialEq)]
pub struct FitOptions {
    pub iterations: u32,
    pub learning_rate: f64,
    pub scale_learning_rate: f64,
    pub objective: ObjectiveOptions,
    pub free: FreeParams,
    /// Forward-difference step of the shape coordinates.
    pub shape_step: f64,
}

/// One row of the loss curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurveRow {
    pub iteration: u32,
    pub total: f64,
    pub normal: f64,
    pub silhouette: f64,
    pub landmarks: f64,
    pub prior: f64,
    pub learning_rate: f64,
    pub loose: bool,
    pub occluded: bool,
    pub cloth_overlap: f64,
    pub n_normal_targets: usize,
    pub n_outline: usize,
    pub n_uncovered: usize,
}

/// The result of a fit.
pub struct FitResult {
    pub params: BodyParams,
    pub curve: Vec<CurveRow>,
}

/// The free parameters as one vector: `[θ_j (3 each) | translation (3) | scale | shape …]`.
pub struct Layout<'a> {
    model: &'a dyn BodyModel,
    base: BodyParams,
    free: FreeParams,
}

impl<'a> Layout<'a> {
    pub fn new(model: &'a dyn BodyModel, base: &BodyParams, free: &FreeParams) -> Layout<'a> {
        Layout { model, base: base.clone(), free: free.clone() }
    }

    pub fn len(&self) -> usize {
        3 * self.free.joints.len() + if self.free.translation { 3 } else { 0 } + self.free.scale as usize + self.free.shape.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn translation_at(&self) -> usize {
        3 * self.free.joints.len()
    }

    fn scale_at(&self) -> usize {
        self.translation_at() + if self.free.translation { 3 } else { 0 }
    }

    pub fn shape_at(&self) -> usize {
        self.scale_at() + self.free.scale as usize
    }

    pub fn initial(&self) -> Vec<f64> {
        let mut x = Vec::with_capacity(self.len());
        let names = self.model.joint_names();
        for &j in &self.free.joints {
            x.extend(self.base.pose_rotvecs_rad.get(&names[j]).copied().unwrap_or([0.0; 3]));
        }
        if self.free.translation {
            x.extend(self.base.root_translation_m);
        }
        if self.free.scale {
            x.push(self.base.scale);
        }
        let defaults = self.model.shape_defaults();
        for name in &self.free.shape {
            let default = defaults.iter().find(|(n, _)| n == name).map_or(0.0, |d| d.1);
            x.push(self.base.shape.get(name).copied().unwrap_or(default));
        }
        x
    }

    pub fn params(&self, x: &[f64]) -> BodyParams {
        let mut p = self.base.clone();
        let names = self.model.joint_names();
        for (k, &j) in self.free.joints.iter().enumerate() {
            p.pose_rotvecs_rad.insert(names[j].clone(), [x[3 * k], x[3 * k + 1], x[3 * k + 2]]);
        }
        if self.free.translation {
            let t = self.translation_at();
            p.root_translation_m = [x[t], x[t + 1], x[t + 2]];
        }
        if self.free.scale {
            p.scale = x[self.scale_at()].max(1e-3);
        }
        for (k, name) in self.free.shape.iter().enumerate() {
            p.shape.insert(name.clone(), x[self.shape_at() + k]);
        }
        p
    }

    /// Per-coordinate learning rates (the scale has its own).
    fn rates(&self, options: &FitOptions) -> Vec<f64> {
        let mut r = vec![options.learning_rate; self.len()];
        if self.free.scale {
            r[self.scale_at()] = options.scale_learning_rate;
        }
        r
    }
}

/// The objective's terms and gradient at `x` (the prior over the free joints included), with
/// correspondences built at `x` unless given. Shape derivatives are forward differences.
pub struct Evaluation {
    pub terms: Terms,
    pub gradient: Vec<f64>,
    pub targets: Targets,
}

pub struct Problem<'a> {
    pub model: &'a dyn BodyModel,
    pub layout: Layout<'a>,
    pub observations: &'a Observations<'a>,
    pub options: &'a FitOptions,
    pub topology: Topology,
    pub x0: Vec<f64>,
}

impl<'a> Problem<'a> {
    pub fn new(model: &'a dyn BodyModel, base: &BodyParams, observations: &'a Observations<'a>, options: &'a FitOptions) -> Problem<'a> {
        let layout = Layout::new(model, base, &options.free);
        let x0 = layout.initial();
        Problem { model, layout, observations, options, topology: Topology::new(model.triangles(), model.n_vertices()), x0 }
    }

    pub fn state(&self, x: &[f64]) -> Result<BodyState<'a>, FitError> {
        BodyState::new(self.model, &self.layout.params(x))
    }

    pub fn targets(&self, state: &BodyState<'_>) -> Targets {
        Targets::build(state, self.model.triangles(), &self.topology, self.observations, &self.options.objective)
    }

    fn prior(&self, x: &[f64], gradient: Option<&mut [f64]>) -> f64 {
        let objective = &self.options.objective;
        let n_pose = 3 * self.options.free.joints.len();
        let shape_at = self.layout.shape_at();
        let weighted = (0..n_pose)
            .map(|k| (k, objective.prior_weight))
            .chain((shape_at..self.layout.len()).map(|k| (k, objective.shape_prior_weight)));
        let mut value = 0.0;
        let mut g = gradient;
        for (k, w) in weighted {
            if w == 0.0 {
                continue;
            }
            let d = x[k] - self.x0[k];
            value += w * d * d;
            if let Some(g) = g.as_deref_mut() {
                g[k] += 2.0 * w * d;
            }
        }
        value
    }

    /// Terms at `x` for fixed `targets`, without gradient (the finite-difference path).
    pub fn terms_at(&self, x: &[f64], targets: &Targets) -> Result<Terms, FitError> {
        let state = self.state(x)?;
        let mut terms = data_terms(&state, self.model.triangles(), targets, self.observations, &self.options.objective, None);
        terms.prior = self.prior(x, None);
        Ok(terms)
    }

    /// Terms and gradient at `x` with `targets` (built at `x` when `None`).
    pub fn evaluate(&self, x: &[f64], targets: Option<Targets>) -> Result<Evaluation, FitError> {
        let state = self.state(x)?;
        let targets = targets.unwrap_or_else(|| self.targets(&state));
        let n = state.world_vertices.len();
        let triangles = self.model.triangles();
        let shape_at = self.layout.shape_at();
        let h = self.options.shape_step;
        // The analytic part and the shape differences run side by side.
        let (analytic, shape_terms) = rayon::join(
            || {
                let mut world = WorldGradient { vertices: vec![[0.0; 3]; n], keypoints: vec![[0.0; 3]; state.world_keypoints.len()] };
                let terms = data_terms(&state, triangles, &targets, self.observations, &self.options.objective, Some(&mut world));
                (terms, backprop(&state, &world))
            },
            || {
                (0..self.options.free.shape.len())
                    .into_par_iter()
                    .map(|c| {
                        let mut xs = x.to_vec();
                        xs[shape_at + c] += h;
                        let state = self.state(&xs)?;
                        Ok(data_terms(&state, triangles, &targets, self.observations, &self.options.objective, None).total())
                    })
                    .collect::<Vec<Result<f64, FitError>>>()
            },
        );
        let (mut terms, pg) = analytic;
        let mut gradient = vec![0.0; self.layout.len()];
        for (k, &j) in self.options.free.joints.iter().enumerate() {
            gradient[3 * k..3 * k + 3].copy_from_slice(&pg.rotvecs[j]);
        }
        if self.options.free.translation {
            let t = self.layout.translation_at();
            gradient[t..t + 3].copy_from_slice(&pg.root_translation);
        }
        if self.options.free.scale {
            gradient[self.layout.scale_at()] = pg.scale;
        }
        let data_total = terms.total();
        for (c, shifted) in shape_terms.into_iter().enumerate() {
            gradient[shape_at + c] = (shifted? - data_total) / h;
        }
        terms.prior = self.prior(x, Some(&mut gradient));
        Ok(Evaluation { terms, gradient, targets })
    }
}

/// PyTorch's Adam with `amsgrad=True` (β = 0.9, 0.999, ε = 1e-8), per-coordinate learning rates.
struct Adam {
    step: i32,
    m: Vec<f64>,
    v: Vec<f64>,
    v_max: Vec<f64>,
}

impl Adam {
    fn new(n: usize) -> Adam {
        Adam { step: 0, m: vec![0.0; n], v: vec![0.0; n], v_max: vec![0.0; n] }
    }

    fn update(&mut self, x: &mut [f64], gradient: &[f64], rates: &[f64], lr_factor: f64) {
        const B1: f64 = 0.9;
        const B2: f64 = 0.999;
        const EPS: f64 = 1e-8;
        self.step += 1;
        let bc1 = 1.0 - B1.powi(self.step);
        let bc2 = 1.0 - B2.powi(self.step);
        for k in 0..x.len() {
            let g = gradient[k];
            self.m[k] = B1 * self.m[k] + (1.0 - B1) * g;
            self.v[k] = B2 * self.v[k] + (1.0 - B2) * g * g;
            self.v_max[k] = self.v_max[k].max(self.v[k]);
            let denom = (self.v_max[k] / bc2).sqrt() + EPS;
            x[k] -= rates[k] * lr_factor / bc1 * self.m[k] / denom;
        }
    }
}

/// PyTorch's `ReduceLROnPlateau(mode="min", factor=0.5, patience=5, threshold=1e-4 (rel),
/// min_lr=1e-5)` as a factor on the base learning rates.
struct Plateau {
    best: f64,
    bad: u32,
    factor: f64,
    min_factor: f64,
}

impl Plateau {
    fn step(&mut self, loss: f64) {
        if loss < self.best * (1.0 - 1e-4) {
            self.best = loss;
            self.bad = 0;
        } else {
            self.bad += 1;
        }
        if self.bad > 5 {
            self.factor = (self.factor * 0.5).max(self.min_factor);
            self.bad = 0;
        }
    }
}

/// Runs the fit. `progress(iteration, total)` is called once per iteration and may cancel by
/// returning an error.
pub fn fit_body(
    model: &dyn BodyModel,
    initial: &BodyParams,
    observations: &Observations<'_>,
    options: &FitOptions,
    progress: &mut dyn FnMut(u32, &Terms) -> Result<(), FitError>,
) -> Result<FitResult, FitError> {
    let problem = Problem::new(model, initial, observations, options);
    let rates = problem.layout.rates(options);
    let mut x = problem.x0.clone();
    let mut adam = Adam::new(x.len());
    let mut plateau = Plateau { best: f64::INFINITY, bad: 0, factor: 1.0, min_factor: 1e-5 / options.learning_rate.max(1e-12) };
    let mut curve = Vec::with_capacity(options.iterations as usize);
    for iteration in 0..options.iterations {
        let eval = problem.evaluate(&x, None)?;
        let total = eval.terms.total();
        if !total.is_finite() || eval.gradient.iter().any(|g| !g.is_finite()) {
            return Err(FitError::Diverged { iteration, total });
        }
        let t = &eval.targets;
        curve.push(CurveRow {
            iteration,
            total,
            normal: eval.terms.normal,
            silhouette: eval.terms.silhouette,
            landmarks: eval.terms.landmarks,
            prior: eval.terms.prior,
            learning_rate: options.learning_rate * plateau.factor,
            loose: t.loose,
            occluded: t.occluded,
            cloth_overlap: t.cloth_overlap,
            n_normal_targets: t.normals.len(),
            n_outline: t.outline.len(),
            n_uncovered: t.cover.len(),
        });
        progress(iteration, &eval.terms)?;
        // ECON keeps the body of the last iteration, evaluated before its optimiser step.
        if iteration + 1 == options.iterations {
            break;
        }
        adam.update(&mut x, &eval.gradient, &rates, plateau.factor);
        plateau.step(total);
    }
    Ok(FitResult { params: problem.layout.params(&x), curve })
}
