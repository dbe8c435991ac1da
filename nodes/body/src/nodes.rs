//! The `body.anny` and `body.smplx` nodes: a params JSON in, posed mesh (with region labels),
//! keypoints and the `body` artifact out.

use std::collections::BTreeMap;

use econ_engine::{FilePath, Inputs, Node, NodeContext, NodeError, Outputs, ParamProblem, Params, PortSpec};
use econ_types::Mesh;
use serde::Deserialize;

use crate::anny::AnnyModel;
use crate::artifacts::{Body, Keypoint, Keypoints};
use crate::body::{posed_mesh, to_frame, BodyFrame, BodyModel, BodyParams, PosedBody};
use crate::smplx::{SmplxModel, SmplxParams};

/// The params file of `body.anny`: one case of `anny_golden/golden_params.json`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnnyParamsFile {
    #[serde(default)]
    pub phenotype: BTreeMap<String, f64>,
    #[serde(default)]
    pub pose_rotvecs_rad: BTreeMap<String, [f64; 3]>,
    #[serde(default)]
    pub root_translation: [f64; 3],
}

/// The params file of `body.smplx`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SmplxParamsFile {
    /// `beta0`, `beta1`, … (missing = 0).
    #[serde(default)]
    pub betas: BTreeMap<String, f64>,
    /// `expr0`, … (missing = 0).
    #[serde(default)]
    pub expression: BTreeMap<String, f64>,
    #[serde(default)]
    pub pose_rotvecs_rad: BTreeMap<String, [f64; 3]>,
    #[serde(default)]
    pub root_translation: [f64; 3],
    #[serde(default)]
    pub left_hand_pca: Vec<f64>,
    #[serde(default)]
    pub right_hand_pca: Vec<f64>,
    #[serde(default)]
    pub flat_hand_mean: bool,
}

fn frame_problem(frame: &str) -> Option<ParamProblem> {
    BodyFrame::parse(frame).is_none().then(|| ParamProblem::new("frame", format!("`{frame}` is not `model` or `world`")))
}

fn image_px_problem(image_px: u32) -> Option<ParamProblem> {
    (image_px == 0).then(|| ParamProblem::new("image_px", "must be at least 1 pixel"))
}

fn scale_problem(scale: f64) -> Option<ParamProblem> {
    (!(scale.is_finite() && scale > 0.0)).then(|| ParamProblem::new("scale", "must be finite and > 0"))
}

fn read_json<T: for<'de> Deserialize<'de> + Default>(ctx: &NodeContext<'_>, file: &FilePath) -> Result<T, NodeError> {
    if file.is_empty() {
        return Ok(T::default());
    }
    let path = ctx.resolve(file);
    let text = std::fs::read_to_string(&path).map_err(|e| NodeError::file(&path, e))?;
    serde_json::from_str(&text).map_err(|e| NodeError::file(&path, format!("not a valid params JSON: {e}")))
}

/// Continuous image coordinates (column, row) of a world-frame point in ECON's orthographic
/// crop of `image_px` pixels per side: world [−1, 1]² covers the image, (0, 0) is the image's
/// top-left corner and pixel (row i, col j) has its centre at (j + 0.5, i + 0.5).
pub fn crop_pixel_of_world(position_in_world: [f64; 3], image_px: u32) -> [f64; 2] {
    let half = image_px as f64 / 2.0;
    [(position_in_world[0] + 1.0) * half, (1.0 - position_in_world[1]) * half]
}

fn outputs(model: &dyn BodyModel, posed: &PosedBody, body: Body, image_px: u32) -> Outputs {
    let mesh: Mesh = posed_mesh(model, posed, body.frame, body.params.scale);
    let keypoints = Keypoints {
        frame: body.frame.as_str().into(),
        keypoints: posed
            .keypoints
            .iter()
            .map(|k| {
                let position_m = to_frame(model, k.position_m, body.frame, body.params.scale);
                Keypoint {
                    name: k.name.clone(),
                    position_m,
                    // Only the world frame has an image: the crop camera looks along −z.
                    pixel: (body.frame == BodyFrame::World).then(|| crop_pixel_of_world(position_m, image_px)),
                    confidence: 1.0,
                }
            })
            .collect(),
    };
    Outputs::new().with("mesh", mesh).with("keypoints", keypoints).with("body", body)
}

fn body_artifact(model: &dyn BodyModel, posed: &PosedBody, params: BodyParams, frame: BodyFrame) -> Body {
    Body {
        model_id: model.model_id().to_string(),
        joints_m: posed.joints_in_model.iter().map(|&j| to_frame(model, j, frame, params.scale)).collect(),
        params,
        left_hand_pca: Vec::new(),
        right_hand_pca: Vec::new(),
        flat_hand_mean: false,
        frame,
        joint_names: model.joint_names().to_vec(),
        joint_parents: model.joint_parents().to_vec(),
    }
}

fn output_ports() -> Vec<PortSpec> {
    vec![
        PortSpec::required::<Mesh>("mesh", "posed body mesh with per-vertex region labels (face, head, left_hand, …)"),
        PortSpec::required::<Keypoints>("keypoints", "model keypoints (Anny: 23 COCO-style; SMPL-X: joints + vertex picks)"),
        PortSpec::required::<Body>("body", "model id, params and posed joints, enough to re-evaluate"),
    ]
}

econ_engine::params! {
    /// Params of `body.anny`.
    pub struct AnnyNodeParams {
        /// JSON with `phenotype` (gender, age, muscle, weight, height, proportions in [0, 1]),
        /// `pose_rotvecs_rad` (bone → rotation vector, world-aligned axes) and `root_translation`
        /// (pelvis position, model frame, metres). Empty: the neutral body in the reference pose.
        params_file: FilePath = FilePath::default(),
        /// `model` (Anny's frame: +Z up, face toward −Y) or `world` (ECON: y up, z toward the camera).
        frame: String = "world".to_string(),
        /// Uniform scale applied in the `world` frame.
        scale: f64 = 1.0,
        /// Side of the square crop image the keypoints' 2D pixels refer to (`world` frame only;
        /// world [−1, 1]² covers the image, as in ECON's 512² crop).
        image_px: u32 = 512,
    }
}

impl Params for AnnyNodeParams {
    fn validate(&self) -> Vec<ParamProblem> {
        frame_problem(&self.frame).into_iter().chain(scale_problem(self.scale)).chain(image_px_problem(self.image_px)).collect()
    }
    fn input_files(&self) -> Vec<(&'static str, &FilePath)> {
        if self.params_file.is_empty() { vec![] } else { vec![("params_file", &self.params_file)] }
    }
}

/// `body.anny`: the embedded Anny model.
pub struct AnnyNode;

impl Node for AnnyNode {
    const KIND: &'static str = "body.anny";
    const VERSION: u32 = 2;
    const DOC: &'static str = "Evaluates the embedded Anny body model (NAVER, Apache-2.0; MakeHuman CC0 assets) for a \
        phenotype and pose: posed mesh with region labels, 23 COCO-style keypoints and the body parameters.";
    type Params = AnnyNodeParams;
    fn inputs() -> Vec<PortSpec> {
        Vec::new()
    }
    fn outputs() -> Vec<PortSpec> {
        output_ports()
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &AnnyNodeParams, _inputs: &Inputs) -> Result<Outputs, NodeError> {
        let frame = BodyFrame::parse(&params.frame).ok_or_else(|| NodeError::invalid(format!("frame `{}`", params.frame)))?;
        let file: AnnyParamsFile = read_json(ctx, &params.params_file)?;
        let model = AnnyModel::embedded().map_err(|e| NodeError::failed(e.to_string()))?;
        let body_params = BodyParams {
            shape: file.phenotype,
            expression: BTreeMap::new(),
            pose_rotvecs_rad: file.pose_rotvecs_rad,
            root_translation_m: file.root_translation,
            scale: params.scale,
        };
        let posed = model.evaluate(&body_params).map_err(|e| NodeError::invalid(e.to_string()))?;
        let body = body_artifact(model, &posed, body_params, frame);
        Ok(outputs(model, &posed, body, params.image_px))
    }
}

econ_engine::params! {
    /// Params of `body.smplx`.
    pub struct SmplxNodeParams {
        /// The user's SMPL-X `.npz` (v1.1 layout). Empty here; the CLI fills it from `ECON_SMPLX`.
        model_file: FilePath = FilePath::default(),
        /// JSON with `betas` (`beta0` …), `expression` (`expr0` …), `pose_rotvecs_rad` (joint →
        /// axis-angle relative to the parent), `root_translation`, `left_hand_pca`,
        /// `right_hand_pca`, `flat_hand_mean`. Empty: mean shape, zero pose.
        params_file: FilePath = FilePath::default(),
        /// `model` or `world` (identical axes for SMPL-X; `world` applies `scale`).
        frame: String = "world".to_string(),
        /// Uniform scale applied in the `world` frame.
        scale: f64 = 1.0,
        /// Side of the square crop image the keypoints' 2D pixels refer to (`world` frame only).
        image_px: u32 = 512,
    }
}

impl Params for SmplxNodeParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut problems: Vec<ParamProblem> =
            frame_problem(&self.frame).into_iter().chain(scale_problem(self.scale)).chain(image_px_problem(self.image_px)).collect();
        if self.model_file.is_empty() {
            problems.push(ParamProblem::new(
                "model_file",
                "no SMPL-X file: set it (or ECON_SMPLX for the CLI) to your own SMPLX_NEUTRAL.npz",
            ));
        }
        problems
    }
    fn input_files(&self) -> Vec<(&'static str, &FilePath)> {
        let mut files = Vec::new();
        if !self.model_file.is_empty() {
            files.push(("model_file", &self.model_file));
        }
        if !self.params_file.is_empty() {
            files.push(("params_file", &self.params_file));
        }
        files
    }
}

/// `body.smplx`: a user-supplied SMPL-X model.
pub struct SmplxNode;

impl Node for SmplxNode {
    const KIND: &'static str = "body.smplx";
    const VERSION: u32 = 2;
    const DOC: &'static str = "Evaluates a user-supplied SMPL-X .npz (shape + expression blendshapes, joint regression, \
        pose correctives, LBS, PCA or full hand pose): posed mesh with regions derived from skinning weights, \
        joints + vertex keypoints and the body parameters.";
    type Params = SmplxNodeParams;
    fn inputs() -> Vec<PortSpec> {
        Vec::new()
    }
    fn outputs() -> Vec<PortSpec> {
        output_ports()
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &SmplxNodeParams, _inputs: &Inputs) -> Result<Outputs, NodeError> {
        let frame = BodyFrame::parse(&params.frame).ok_or_else(|| NodeError::invalid(format!("frame `{}`", params.frame)))?;
        if params.model_file.is_empty() {
            return Err(NodeError::invalid("no SMPL-X model file given (param `model_file`)"));
        }
        let path = ctx.resolve(&params.model_file);
        let bytes = std::fs::read(&path).map_err(|e| NodeError::file(&path, e))?;
        ctx.progress(0.2, "loading SMPL-X");
        let model = SmplxModel::from_npz_bytes(&bytes, &path.display().to_string()).map_err(|e| NodeError::invalid(e.to_string()))?;
        ctx.check_cancelled()?;
        let file: SmplxParamsFile = read_json(ctx, &params.params_file)?;
        let smplx_params = SmplxParams {
            body: BodyParams {
                shape: file.betas,
                expression: file.expression,
                pose_rotvecs_rad: file.pose_rotvecs_rad,
                root_translation_m: file.root_translation,
                scale: params.scale,
            },
            left_hand_pca: file.left_hand_pca,
            right_hand_pca: file.right_hand_pca,
            flat_hand_mean: file.flat_hand_mean,
        };
        let posed = model.evaluate_smplx(&smplx_params).map_err(|e| NodeError::invalid(e.to_string()))?;
        let mut body = body_artifact(&model, &posed, smplx_params.body.clone(), frame);
        body.left_hand_pca = smplx_params.left_hand_pca;
        body.right_hand_pca = smplx_params.right_hand_pca;
        body.flat_hand_mean = smplx_params.flat_hand_mean;
        Ok(outputs(&model, &posed, body, params.image_px))
    }
}
