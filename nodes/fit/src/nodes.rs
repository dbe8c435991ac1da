//! The engine nodes: `body.fit`, `landmarks.load`, `landmarks.from_body`, `metrics.body`, and
//! the `loss_curve` artifact.

use std::path::Path;
use std::time::Instant;

use econ_body::body::{posed_mesh, to_frame, BodyFrame};
use econ_body::{AnnyModel, Body, BodyModel, SmplxModel};
use econ_engine::{
    Artifact, ArtifactType, DecodeError, Decoder, Encoder, ExportError, FilePath, Inputs, Node, NodeContext, NodeError,
    Outputs, ParamProblem, Params, PortSpec,
};
use econ_render::{Camera, DepthMap, Mask, Mesh, NormalMap, View};
use econ_types::Metrics;

use crate::fit::{default_body_joints, fit_body, CurveRow, FitOptions, FreeParams};
use crate::landmarks::{parse_landmarks_json, Landmark, Landmarks, COCO17};
use crate::objective::{LandmarkTarget, ObjectiveOptions, Observations};
use crate::FitError;

fn node_error(e: FitError) -> NodeError {
    match e {
        FitError::Cancelled => NodeError::Cancelled,
        FitError::Input(_) | FitError::Landmarks(_) => NodeError::invalid(e.to_string()),
        other => NodeError::failed(other.to_string()),
    }
}

/// A loaded SMPL-X model stays alive for the process (models are large and immutable).
fn leak_smplx(ctx: &NodeContext<'_>, file: &FilePath) -> Result<&'static SmplxModel, NodeError> {
    use std::collections::HashMap;
    use std::sync::{Mutex, OnceLock};
    static LOADED: OnceLock<Mutex<HashMap<String, &'static SmplxModel>>> = OnceLock::new();
    let path = ctx.resolve(file);
    let bytes = std::fs::read(&path).map_err(|e| NodeError::file(&path, e))?;
    let digest = blake3::hash(&bytes).to_hex().to_string();
    let mut loaded = LOADED.get_or_init(Default::default).lock().unwrap_or_else(|p| p.into_inner());
    if let Some(m) = loaded.get(&digest) {
        return Ok(m);
    }
    let model = SmplxModel::from_npz_bytes(&bytes, &path.display().to_string()).map_err(|e| NodeError::invalid(e.to_string()))?;
    let model: &'static SmplxModel = Box::leak(Box::new(model));
    loaded.insert(digest, model);
    Ok(model)
}

/// The model a body artifact was made with: the embedded Anny, or the SMPL-X file given.
fn model_for(ctx: &NodeContext<'_>, body: &Body, smplx_file: &FilePath) -> Result<&'static dyn BodyModel, NodeError> {
    let anny = AnnyModel::embedded().map_err(|e| NodeError::failed(e.to_string()))?;
    if body.model_id == anny.model_id() {
        return Ok(anny);
    }
    if body.model_id.starts_with("smplx:") {
        if smplx_file.is_empty() {
            return Err(NodeError::invalid(format!(
                "the body is SMPL-X (`{}`): give its model file (param `smplx_model_file`, or set ECON_SMPLX)",
                body.model_id
            )));
        }
        let model = leak_smplx(ctx, smplx_file)?;
        if model.model_id() != body.model_id {
            return Err(NodeError::invalid(format!(
                "the body was made with `{}`, the file given is `{}`",
                body.model_id,
                model.model_id()
            )));
        }
        return Ok(model);
    }
    Err(NodeError::invalid(format!("unknown body model `{}` (known: Anny, SMPL-X)", body.model_id)))
}

fn body_of(model: &dyn BodyModel, template: &Body, params: econ_body::BodyParams) -> Result<(Body, Mesh), NodeError> {
    let posed = model.evaluate(&params).map_err(|e| NodeError::invalid(e.to_string()))?;
    let mesh = posed_mesh(model, &posed, template.frame, params.scale);
    let body = Body {
        joints_m: posed.joints_in_model.iter().map(|&j| to_frame(model, j, template.frame, params.scale)).collect(),
        params,
        ..template.clone()
    };
    Ok((body, mesh))
}

// ---------------------------------------------------------------------------------------------
// The loss curve artifact.

/// Per-iteration losses of a fit.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LossCurve {
    pub rows: Vec<CurveRow>,
}

impl Artifact for LossCurve {
    fn type_name(&self) -> &'static str {
        Self::TYPE_NAME
    }
    fn encode(&self, out: &mut Encoder) {
        out.str(&serde_json::to_string(&self.rows).unwrap_or_default());
    }
    fn export(&self, path: &Path, format: &str) -> Result<(), ExportError> {
        let text = match format {
            "json" => serde_json::to_string_pretty(&self.rows).map_err(|e| ExportError::Other(e.to_string()))? + "\n",
            "csv" => {
                let mut s = String::from(
                    "iteration,total,normal,silhouette,landmarks,prior,learning_rate,loose,occluded,cloth_overlap,n_normal_targets,n_outline,n_uncovered\n",
                );
                for r in &self.rows {
                    s += &format!(
                        "{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
                        r.iteration,
                        r.total,
                        r.normal,
                        r.silhouette,
                        r.landmarks,
                        r.prior,
                        r.learning_rate,
                        r.loose,
                        r.occluded,
                        r.cloth_overlap,
                        r.n_normal_targets,
                        r.n_outline,
                        r.n_uncovered
                    );
                }
                s
            }
            _ => return Err(ExportError::unsupported::<Self>(format)),
        };
        std::fs::write(path, text).map_err(|e| ExportError::io(path, e))
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

impl ArtifactType for LossCurve {
    const TYPE_NAME: &'static str = "loss_curve";
    const DOC: &'static str = "per-iteration losses of an optimisation (total, per term, learning rate, rule flags)";
    const EXPORT_FORMATS: &'static [&'static str] = &["json", "csv"];
    fn decode(d: &mut Decoder<'_>) -> Result<Self, DecodeError> {
        let text = d.str()?;
        Ok(LossCurve { rows: serde_json::from_str(&text).map_err(|e| DecodeError::Invalid(e.to_string()))? })
    }
}

// ---------------------------------------------------------------------------------------------
// body.fit

econ_engine::params! {
    /// Params of `body.fit` (ECON's defaults where ECON has the setting).
    pub struct BodyFitParams {
        /// Optimiser iterations, no early stop (ECON: 50; 100 here: over 20 synthetic subjects
        /// the silhouette IoU with the GT body goes 0.966 → 0.972, docs/body_fit.md).
        iterations: u32 = 100,
        /// Adam learning rate of rotation vectors (rad), translation (m) and shape (ECON: 1e-2).
        learning_rate: f64 = 0.01,
        /// Adam learning rate of the crop scale (ECON keeps the scale fixed: put "scale" out of `free`).
        scale_learning_rate: f64 = 0.001,
        /// Weight of the normal term (per vertex, smooth L1 per channel).
        normal_weight: f64 = 80.0,
        /// Weight of the silhouette term (pixels).
        silhouette_weight: f64 = 1.0,
        /// Weight of the landmark term (pixels; ECON: 1, ×10 for loose clothing).
        landmark_weight: f64 = 1.0,
        /// Landmark weight factor when the clothing is loose (ECON: 10).
        loose_landmark_factor: f64 = 10.0,
        /// Scale ε of the smoothed landmark distance √(d² + ε²) − ε, pixels at the mask's size: detections within
        /// about ε pull weakly (quadratically), farther ones with ECON's constant force (ECON: plain distance).
        landmark_smoothing_px: f64 = 1.0,
        /// Loose clothing when Σ|S − G| / Σ G exceeds this (ECON `cloth_overlap_thres`).
        cloth_overlap_thres: f64 = 0.5,
        /// Occluded person when Σ(G·S) / Σ S is below this (ECON `body_overlap_thres`; 0 = never).
        body_overlap_thres: f64 = 0.0,
        /// Weight of the pushes that make the body fill the mask (outline inside it, uncovered mask) relative to the
        /// pull of outline outside it (1 = symmetric, as ECON; lower keeps a body under loose clothes from inflating).
        silhouette_fill_weight: f64 = 0.1,
        /// Weight of Σ‖θ − θ₀‖² over the free joints (not in ECON; 0 = off).
        prior_weight: f64 = 0.0,
        /// Weight of Σ(β − β₀)² over the free shape coordinates, the estimate's shape as a prior (not in ECON; 0 = off):
        /// the clothed cues see the clothes, and without it the shape grows into them.
        shape_prior_weight: f64 = 0.0,
        /// Sample each visible vertex's target normal where it projects (bilinear), so the normal term also moves
        /// the body across the image (as a rendered-image loss does); false = the pixel's normal, fixed per iteration.
        normal_targets_follow_projection: bool = true,
        /// Side of the hard render that decides visibility and the outline each iteration.
        render_px: u32 = 256,
        /// Free parameter groups: any of "pose", "translation", "scale", "shape" (ECON frees the shape too; here it
        /// stays at the estimate by default: the clothed cues grow it into the clothes, see docs/body_fit.md).
        free: Vec<String> = vec!["pose".into(), "translation".into(), "scale".into()],
        /// Free joints by name; empty = the model's body joints (Anny: 20 SMPL-like bones, SMPL-X: joints 0–21).
        free_joints: Vec<String> = Vec::new(),
        /// SMPL-X shape coordinates that move (beta0 … beta{n−1}; Anny moves all six phenotypes).
        smplx_free_betas: u32 = 10,
        /// The SMPL-X model file of SMPL-X bodies (the CLI fills it from ECON_SMPLX).
        smplx_model_file: FilePath = FilePath::default(),
    }
}

impl Params for BodyFitParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut problems = Vec::new();
        if !(1..=10_000).contains(&self.iterations) {
            problems.push(ParamProblem::new("iterations", "must be in 1..=10000"));
        }
        for (name, value) in [
            ("learning_rate", self.learning_rate),
            ("scale_learning_rate", self.scale_learning_rate),
            ("normal_weight", self.normal_weight),
            ("silhouette_weight", self.silhouette_weight),
            ("landmark_weight", self.landmark_weight),
            ("loose_landmark_factor", self.loose_landmark_factor),
            ("landmark_smoothing_px", self.landmark_smoothing_px),
            ("cloth_overlap_thres", self.cloth_overlap_thres),
            ("body_overlap_thres", self.body_overlap_thres),
            ("silhouette_fill_weight", self.silhouette_fill_weight),
            ("prior_weight", self.prior_weight),
            ("shape_prior_weight", self.shape_prior_weight),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                problems.push(ParamProblem::new(name, "must be finite and ≥ 0"));
            }
        }
        if !(16..=4096).contains(&self.render_px) {
            problems.push(ParamProblem::new("render_px", "must be in 16..=4096"));
        }
        for f in &self.free {
            if !["pose", "translation", "scale", "shape"].contains(&f.as_str()) {
                problems.push(ParamProblem::new("free", format!("`{f}` is not one of pose, translation, scale, shape")));
            }
        }
        problems
    }
    fn input_files(&self) -> Vec<(&'static str, &FilePath)> {
        if self.smplx_model_file.is_empty() { Vec::new() } else { vec![("smplx_model_file", &self.smplx_model_file)] }
    }
}

impl BodyFitParams {
    fn options(&self, model: &dyn BodyModel) -> Result<FitOptions, NodeError> {
        let has = |g: &str| self.free.iter().any(|f| f == g);
        let names = model.joint_names();
        let joint_names = if self.free_joints.is_empty() { default_body_joints(model) } else { self.free_joints.clone() };
        let mut joints = Vec::new();
        if has("pose") {
            for name in &joint_names {
                let j = names.iter().position(|n| n == name).ok_or_else(|| {
                    NodeError::invalid(format!("free_joints: the model has no joint `{name}` (it has: {})", names.join(", ")))
                })?;
                joints.push(j);
            }
        }
        let shape = if has("shape") {
            let all: Vec<String> = model.shape_defaults().into_iter().map(|(n, _)| n).collect();
            if all.iter().any(|n| n.starts_with("beta")) { all.into_iter().take(self.smplx_free_betas as usize).collect() } else { all }
        } else {
            Vec::new()
        };
        Ok(FitOptions {
            iterations: self.iterations,
            learning_rate: self.learning_rate,
            scale_learning_rate: self.scale_learning_rate,
            objective: ObjectiveOptions {
                normal_weight: self.normal_weight,
                silhouette_weight: self.silhouette_weight,
                landmark_weight: self.landmark_weight,
                loose_landmark_factor: self.loose_landmark_factor,
                landmark_smoothing_px: self.landmark_smoothing_px,
                cloth_overlap_thres: self.cloth_overlap_thres,
                body_overlap_thres: self.body_overlap_thres,
                silhouette_fill_weight: self.silhouette_fill_weight,
                prior_weight: self.prior_weight,
                shape_prior_weight: self.shape_prior_weight,
                normal_targets_follow_projection: self.normal_targets_follow_projection,
                render_px: self.render_px,
            },
            free: FreeParams { joints, translation: has("translation"), scale: has("scale"), shape },
            shape_step: 1e-4,
        })
    }
}

/// Resolves landmarks to the model's keypoints by name, on the observation grid.
pub(crate) fn landmark_targets(model_keypoints: &[String], landmarks: &Landmarks, n_px: u32) -> Result<Vec<LandmarkTarget>, FitError> {
    landmarks.check()?;
    let on_grid = landmarks.rescaled(n_px);
    on_grid
        .landmarks
        .iter()
        .map(|l| {
            let keypoint = model_keypoints.iter().position(|n| *n == l.name).ok_or_else(|| {
                FitError::Landmarks(format!("the body model has no keypoint `{}` (it has: {})", l.name, model_keypoints.join(", ")))
            })?;
            Ok(LandmarkTarget { keypoint, pixel: l.pixel, confidence: l.confidence })
        })
        .collect()
}

/// `body.fit`.
pub struct BodyFitNode;

impl Node for BodyFitNode {
    const KIND: &'static str = "body.fit";
    // 2: normal targets follow the projection, normal weight 80, fill weight 0.1, shape fixed.
    const VERSION: u32 = 2;
    const DOC: &'static str = "Refines an estimated body (Anny or SMPL-X) against the clothed normal maps, the person mask and \
        optional 2D landmarks (ECON Eq. 1): Adam/AMSGrad with a plateau schedule over per-joint rotations, translation, \
        scale (and shape, when freed); per-iteration correspondences from a hard render, analytic gradients through skinning. \
        Without landmarks the landmark term is off.";
    type Params = BodyFitParams;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<Body>("body", "estimated body, world frame"),
            PortSpec::required::<NormalMap>("normal_front", "clothed world-frame normals, front"),
            PortSpec::required::<NormalMap>("normal_back", "clothed world-frame normals, back (mirrored onto the front grid)"),
            PortSpec::required::<Mask>("mask", "person silhouette on the same grid"),
            PortSpec::optional::<Landmarks>("landmarks", "2D landmarks with confidences (COCO names)"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<Body>("body", "fitted body, world frame"),
            PortSpec::required::<Mesh>("mesh", "fitted body mesh with region labels, world frame"),
            PortSpec::required::<NormalMap>("normal_front", "fitted body's normals, front"),
            PortSpec::required::<NormalMap>("normal_back", "fitted body's normals, back (mirrored)"),
            PortSpec::required::<DepthMap>("depth_front", "fitted body's world Z, front"),
            PortSpec::required::<DepthMap>("depth_back", "fitted body's world Z, back"),
            PortSpec::required::<Mask>("body_mask", "fitted body's silhouette"),
            PortSpec::required::<LossCurve>("loss_curve", "per-iteration losses"),
            PortSpec::required::<Metrics>("metrics", "first/last loss per term, seconds, loose/occluded flags"),
        ]
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &BodyFitParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        if let Some(p) = params.validate().first() {
            return Err(NodeError::invalid(format!("{}: {}", p.field, p.message)));
        }
        let started = Instant::now();
        let body = inputs.get::<Body>("body")?;
        if body.frame != BodyFrame::World {
            return Err(NodeError::invalid("the body must be in the world frame (ECON's crop frame)"));
        }
        let model = model_for(ctx, body, &params.smplx_model_file)?;
        let options = params.options(model)?;
        let normal_front = inputs.get::<NormalMap>("normal_front")?;
        let normal_back = inputs.get::<NormalMap>("normal_back")?;
        let mask = inputs.get::<Mask>("mask")?;
        let landmarks = match inputs.get_optional::<Landmarks>("landmarks")? {
            Some(l) => {
                let names: Vec<String> = model
                    .evaluate(&body.params)
                    .map_err(|e| NodeError::invalid(e.to_string()))?
                    .keypoints
                    .iter()
                    .map(|k| k.name.clone())
                    .collect();
                landmark_targets(&names, l, mask.width).map_err(node_error)?
            }
            None => {
                ctx.warn("no landmarks connected: fitting to normals and silhouette only");
                Vec::new()
            }
        };
        let observations = Observations::new(normal_front, normal_back, mask, landmarks).map_err(node_error)?;
        let mut progress = |iteration: u32, terms: &crate::objective::Terms| {
            if ctx.check_cancelled().is_err() {
                return Err(FitError::Cancelled);
            }
            ctx.progress(
                iteration as f32 / options.iterations as f32,
                &format!("iteration {}/{}: loss {:.4}", iteration + 1, options.iterations, terms.total()),
            );
            Ok(())
        };
        let result = fit_body(model, &body.params, &observations, &options, &mut progress).map_err(node_error)?;
        let fit_secs = started.elapsed().as_secs_f64();
        let (fitted, mesh) = body_of(model, body, result.params)?;
        let camera = Camera::orthographic(mask.width);
        let (front, back) = rayon::join(
            || econ_render::render_cpu(&mesh, &camera, View::Front),
            || econ_render::render_cpu(&mesh, &camera, View::Back),
        );
        let mut metrics = Metrics::default();
        if let (Some(first), Some(last)) = (result.curve.first(), result.curve.last()) {
            for (name, a, b) in [
                ("total", first.total, last.total),
                ("normal", first.normal, last.normal),
                ("silhouette", first.silhouette, last.silhouette),
                ("landmarks", first.landmarks, last.landmarks),
            ] {
                metrics.insert(&format!("loss_{name}_first"), a);
                metrics.insert(&format!("loss_{name}_last"), b);
            }
            metrics.insert("loose", last.loose as u8 as f64);
            metrics.insert("occluded", last.occluded as u8 as f64);
        }
        metrics.insert("iterations", result.curve.len() as f64);
        metrics.insert("fit_secs", fit_secs);
        ctx.progress(1.0, "fitted");
        Ok(Outputs::new()
            .with("body", fitted)
            .with("mesh", mesh)
            .with("normal_front", front.normal)
            .with("normal_back", back.normal)
            .with("depth_front", front.depth)
            .with("depth_back", back.depth)
            .with("body_mask", front.mask)
            .with("loss_curve", LossCurve { rows: result.curve })
            .with("metrics", metrics))
    }
}

// ---------------------------------------------------------------------------------------------
// landmarks.load

econ_engine::params! {
    /// Params of `landmarks.load`.
    pub struct LoadLandmarksParams {
        /// The landmark JSON: {"image_px", "landmarks": [{"name", "pixel": [x, y], "confidence"}]}, or COCO's
        /// {"keypoints": [x, y, c, …]} (17 keypoints; a list of people takes the highest `score`).
        file: FilePath = FilePath::default(),
        /// Crop side the file's pixels refer to when the file does not say (0 = the file must say).
        image_px: u32 = 0,
    }
}

impl Params for LoadLandmarksParams {
    fn validate(&self) -> Vec<ParamProblem> {
        if self.file.is_empty() { vec![ParamProblem::new("file", "a landmark JSON file is required")] } else { Vec::new() }
    }
    fn input_files(&self) -> Vec<(&'static str, &FilePath)> {
        if self.file.is_empty() { Vec::new() } else { vec![("file", &self.file)] }
    }
}

/// `landmarks.load`.
pub struct LoadLandmarksNode;

impl Node for LoadLandmarksNode {
    const KIND: &'static str = "landmarks.load";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Reads 2D landmarks (crop pixels + confidences) from a JSON file written by any detector.";
    type Params = LoadLandmarksParams;
    fn inputs() -> Vec<PortSpec> {
        Vec::new()
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Landmarks>("landmarks", "the landmarks")]
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &LoadLandmarksParams, _inputs: &Inputs) -> Result<Outputs, NodeError> {
        let path = ctx.resolve(&params.file);
        let text = std::fs::read_to_string(&path).map_err(|e| NodeError::file(&path, e))?;
        let image_px = (params.image_px > 0).then_some(params.image_px);
        let landmarks = parse_landmarks_json(&text, image_px).map_err(|e| NodeError::file(&path, e))?;
        Ok(Outputs::new().with("landmarks", landmarks))
    }
}

// ---------------------------------------------------------------------------------------------
// landmarks.from_body

econ_engine::params! {
    /// Params of `landmarks.from_body`.
    pub struct LandmarksFromBodyParams {
        /// Seed of the pixel noise.
        seed: u64 = 0,
        /// Standard deviation of the Gaussian noise on each coordinate, pixels at `image_px`.
        noise_px: f64 = 2.0,
        /// Crop side.
        image_px: u32 = 512,
        /// Keypoints to emit (the body model's names; default COCO's 17).
        names: Vec<String> = COCO17.iter().map(|s| s.to_string()).collect(),
        /// The SMPL-X model file of SMPL-X bodies.
        smplx_model_file: FilePath = FilePath::default(),
    }
}

impl Params for LandmarksFromBodyParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut problems = Vec::new();
        if !(self.noise_px.is_finite() && self.noise_px >= 0.0) {
            problems.push(ParamProblem::new("noise_px", "must be finite and ≥ 0"));
        }
        if self.image_px == 0 {
            problems.push(ParamProblem::new("image_px", "must be at least 1"));
        }
        problems
    }
    fn input_files(&self) -> Vec<(&'static str, &FilePath)> {
        if self.smplx_model_file.is_empty() { Vec::new() } else { vec![("smplx_model_file", &self.smplx_model_file)] }
    }
}

/// Seeded standard normals (SplitMix64 + Box–Muller).
struct Gaussian(u64);

impl Gaussian {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// `landmarks.from_body`.
pub struct LandmarksFromBodyNode;

impl Node for LandmarksFromBodyNode {
    const KIND: &'static str = "landmarks.from_body";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Synthetic 2D landmarks: a (ground-truth) body's keypoints projected into ECON's crop with \
        seeded Gaussian pixel noise, confidence 1 — what a 2D detector gives on synthetic subjects.";
    type Params = LandmarksFromBodyParams;
    fn inputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Body>("body", "body, world frame")]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Landmarks>("landmarks", "projected keypoints with noise")]
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &LandmarksFromBodyParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        if let Some(p) = params.validate().first() {
            return Err(NodeError::invalid(format!("{}: {}", p.field, p.message)));
        }
        let body = inputs.get::<Body>("body")?;
        if body.frame != BodyFrame::World {
            return Err(NodeError::invalid("the body must be in the world frame"));
        }
        let model = model_for(ctx, body, &params.smplx_model_file)?;
        let posed = model.evaluate(&body.params).map_err(|e| NodeError::invalid(e.to_string()))?;
        let mut rng = Gaussian(params.seed ^ 0x1A4D_3A2C);
        let mut landmarks = Vec::with_capacity(params.names.len());
        for name in &params.names {
            let k = posed.keypoints.iter().find(|k| &k.name == name).ok_or_else(|| {
                let known: Vec<&str> = posed.keypoints.iter().map(|k| k.name.as_str()).collect();
                NodeError::invalid(format!("names: the body model has no keypoint `{name}` (it has: {})", known.join(", ")))
            })?;
            let world = to_frame(model, k.position_m, BodyFrame::World, body.params.scale);
            let px = econ_body::crop_pixel_of_world(world, params.image_px);
            let noise = [rng.normal() * params.noise_px, rng.normal() * params.noise_px];
            landmarks.push(Landmark { name: name.clone(), pixel: [px[0] + noise[0], px[1] + noise[1]], confidence: 1.0 });
        }
        Ok(Outputs::new().with("landmarks", Landmarks { image_px: params.image_px, landmarks }))
    }
}

// ---------------------------------------------------------------------------------------------
// metrics.body

econ_engine::params! {
    /// Params of `metrics.body`.
    pub struct BodyMetricsParams {
        /// Joints compared by name; empty = the model's body joints (Anny: 20 SMPL-like bones, else the first 22).
        joints: Vec<String> = Vec::new(),
        /// Side of the front silhouettes compared for the IoU.
        resolution: u32 = 512,
    }
}

impl Params for BodyMetricsParams {
    fn validate(&self) -> Vec<ParamProblem> {
        if (16..=4096).contains(&self.resolution) { Vec::new() } else { vec![ParamProblem::new("resolution", "must be in 16..=4096")] }
    }
}

/// `metrics.body`.
pub struct BodyMetricsNode;

impl Node for BodyMetricsNode {
    const KIND: &'static str = "metrics.body";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Compares a body with a reference body: mean and max 3D joint error and the mean error in the \
        image plane (cm = world units × 100, as metrics.mesh) over the body joints, and the IoU of their front silhouettes.";
    type Params = BodyMetricsParams;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<Body>("body", "body to score, world frame"),
            PortSpec::required::<Mesh>("mesh", "its mesh, world frame"),
            PortSpec::required::<Body>("reference", "reference (GT) body, same model and frame"),
            PortSpec::required::<Mesh>("reference_mesh", "its mesh"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Metrics>("metrics", "joint_error_cm (3D), joint_error_xy_cm (in the image plane), joint_error_max_cm, silhouette_iou, n_joints")]
    }
    fn run(&self, _ctx: &NodeContext<'_>, params: &BodyMetricsParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        if let Some(p) = params.validate().first() {
            return Err(NodeError::invalid(format!("{}: {}", p.field, p.message)));
        }
        let body = inputs.get::<Body>("body")?;
        let reference = inputs.get::<Body>("reference")?;
        if body.frame != reference.frame {
            return Err(NodeError::invalid("the body and the reference are in different frames"));
        }
        let names: Vec<String> = if !params.joints.is_empty() {
            params.joints.clone()
        } else if crate::fit::ANNY_BODY_JOINTS.iter().all(|j| body.joint_names.iter().any(|n| n == j)) {
            crate::fit::ANNY_BODY_JOINTS.iter().map(|s| s.to_string()).collect()
        } else {
            body.joint_names.iter().take(22).cloned().collect()
        };
        let position = |b: &Body, name: &str| -> Result<[f64; 3], NodeError> {
            b.joint_names
                .iter()
                .position(|n| n == name)
                .and_then(|j| b.joints_m.get(j).copied())
                .ok_or_else(|| NodeError::invalid(format!("joints: `{name}` is missing from one of the bodies")))
        };
        let mut errors = Vec::with_capacity(names.len());
        let mut errors_xy = Vec::with_capacity(names.len());
        for name in &names {
            let (a, b) = (position(body, name)?, position(reference, name)?);
            errors.push(((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt() * 100.0);
            errors_xy.push(((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt() * 100.0);
        }
        let camera = Camera::orthographic(params.resolution);
        let mask_a = econ_render::render_cpu(inputs.get::<Mesh>("mesh")?, &camera, View::Front).mask;
        let mask_b = econ_render::render_cpu(inputs.get::<Mesh>("reference_mesh")?, &camera, View::Front).mask;
        let inter = mask_a.data.iter().zip(&mask_b.data).filter(|(a, b)| **a && **b).count();
        let union = mask_a.data.iter().zip(&mask_b.data).filter(|(a, b)| **a || **b).count();
        let mut metrics = Metrics::default();
        metrics.insert("joint_error_cm", errors.iter().sum::<f64>() / errors.len().max(1) as f64);
        metrics.insert("joint_error_max_cm", errors.iter().cloned().fold(0.0, f64::max));
        metrics.insert("joint_error_xy_cm", errors_xy.iter().sum::<f64>() / errors_xy.len().max(1) as f64);
        metrics.insert("silhouette_iou", if union == 0 { 1.0 } else { inter as f64 / union as f64 });
        metrics.insert("n_joints", errors.len() as f64);
        Ok(Outputs::new().with("metrics", metrics))
    }
}
