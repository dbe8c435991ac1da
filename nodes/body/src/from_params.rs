//! `body.from_params`: SMPL-X parameters from an external estimator (PIXIE, PyMAF-X, …: axis-
//! angle poses and the weak-perspective camera `s, tx, ty`) placed in ECON's crop frame (§2.7):
//! `V_world = ((V_P + (tx, ty, 0))·s) ⊙ (1, −1, −1)`, with `V_P` the SMPL-X vertices under the
//! estimator's global orientation (x right, y down, z away from the camera).

use std::collections::BTreeMap;

use econ_engine::{FilePath, Inputs, Node, NodeContext, NodeError, Outputs, ParamProblem, Params, PortSpec};
use serde::Deserialize;

use crate::artifacts::{Body, Keypoint, Keypoints};
use crate::body::{BodyFrame, BodyModel, BodyParams, posed_mesh, to_frame};
use crate::nodes::crop_pixel_of_world;
use crate::npz::{Dim, Npz};
use crate::rigid::{Mat3, mat_mul, mat_vec, rotation_from_rotvec};
use crate::smplx::{SmplxModel, SmplxParams};

/// The estimator's parameters, as in its JSON (or the same keys in an `.npz`). Poses are
/// axis-angle in radians, flattened or `[n, 3]`; `cam = [s, tx, ty]`.
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EstimatedSmplx {
    #[serde(default)]
    pub betas: Vec<f64>,
    #[serde(default)]
    pub expression: Vec<f64>,
    /// Root orientation in the estimator's frame (y down, z away).
    pub global_orient: Vec<f64>,
    /// Joints 1…21 of SMPL-X, 3 values each.
    #[serde(default)]
    pub body_pose: Vec<f64>,
    #[serde(default)]
    pub jaw_pose: Vec<f64>,
    #[serde(default)]
    pub leye_pose: Vec<f64>,
    #[serde(default)]
    pub reye_pose: Vec<f64>,
    /// Joints 25…39 (15 × 3 axis-angle, not PCA).
    #[serde(default)]
    pub left_hand_pose: Vec<f64>,
    /// Joints 40…54.
    #[serde(default)]
    pub right_hand_pose: Vec<f64>,
    /// Weak-perspective camera `[s, tx, ty]`: crop coordinates `u = s·(X + tx)`, `v = s·(Y + ty)`.
    pub cam: Vec<f64>,
    /// Whether the hand poses are used as given (PIXIE's convention); false adds SMPL-X's hand mean.
    #[serde(default = "yes")]
    pub flat_hand_mean: bool,
}

fn yes() -> bool {
    true
}

/// Errors reading estimator parameters.
#[derive(Debug, thiserror::Error)]
pub enum FromParamsError {
    #[error("{0}")]
    Format(String),
    #[error("`{key}` has {got} values; {expected}")]
    Length { key: &'static str, got: usize, expected: String },
    #[error(transparent)]
    Model(#[from] crate::BodyModelError),
}

impl EstimatedSmplx {
    /// Reads a JSON file or an `.npz` with the same keys (`source` names it in errors).
    pub fn from_bytes(bytes: &[u8], source: &str) -> Result<Self, FromParamsError> {
        if bytes.starts_with(b"PK") {
            let mut npz = Npz::open(bytes, source)?;
            let mut read = |key: &str, required: bool| -> Result<Vec<f64>, FromParamsError> {
                if !npz.has(key) {
                    return if required {
                        Err(FromParamsError::Format(format!("{source}: missing key `{key}`")))
                    } else {
                        Ok(Vec::new())
                    };
                }
                // Any rank: `[3]`, `[1, 3]`, `[21, 3]`, `[1, 21, 3]` are all flattened.
                (0..=3).find_map(|rank| npz.f64s(key, &vec![Dim::Any; rank]).ok()).map(|array| array.values).ok_or_else(
                    || FromParamsError::Format(format!("{source}: `{key}` is not a numeric array of rank ≤ 3")),
                )
            };
            let flat = read("flat_hand_mean", false)?;
            return Ok(EstimatedSmplx {
                betas: read("betas", false)?,
                expression: read("expression", false)?,
                global_orient: read("global_orient", true)?,
                body_pose: read("body_pose", false)?,
                jaw_pose: read("jaw_pose", false)?,
                leye_pose: read("leye_pose", false)?,
                reye_pose: read("reye_pose", false)?,
                left_hand_pose: read("left_hand_pose", false)?,
                right_hand_pose: read("right_hand_pose", false)?,
                cam: read("cam", true)?,
                flat_hand_mean: flat.first().is_none_or(|&v| v != 0.0),
            });
        }
        let text = std::str::from_utf8(bytes)
            .map_err(|_| FromParamsError::Format(format!("{source}: neither JSON nor .npz")))?;
        serde_json::from_str(text)
            .map_err(|e| FromParamsError::Format(format!("{source}: not a valid parameters JSON: {e}")))
    }

    /// `(s, tx, ty)`, checked.
    pub fn camera(&self) -> Result<(f64, f64, f64), FromParamsError> {
        match self.cam[..] {
            [s, tx, ty] if s.is_finite() && s > 0.0 && tx.is_finite() && ty.is_finite() => Ok((s, tx, ty)),
            _ => Err(FromParamsError::Length {
                key: "cam",
                got: self.cam.len(),
                expected: "3 finite values [s > 0, tx, ty]".into(),
            }),
        }
    }
}

/// `R_x(π)`: the estimator's frame (y down, z away) → ECON's world (y up, z toward the camera).
const FLIP_YZ: Mat3 = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]];

/// The rotation vector of a rotation matrix (the inverse of Rodrigues' formula), robust near
/// 0 and π.
pub fn rotvec_from_rotation(r: &Mat3) -> [f64; 3] {
    let cos = ((r[0][0] + r[1][1] + r[2][2] - 1.0) / 2.0).clamp(-1.0, 1.0);
    let angle = cos.acos();
    let skew = [r[2][1] - r[1][2], r[0][2] - r[2][0], r[1][0] - r[0][1]];
    if angle < 1e-6 {
        return skew.map(|v| v / 2.0);
    }
    if std::f64::consts::PI - angle < 1e-4 {
        // R ≈ 2·a·aᵀ − I: the axis from the largest diagonal entry of (R + I)/2.
        let k = (0..3).max_by(|&a, &b| r[a][a].total_cmp(&r[b][b])).expect("3 axes");
        let mut axis = [0.0; 3];
        axis[k] = ((r[k][k] + 1.0) / 2.0).max(0.0).sqrt();
        for j in 0..3 {
            if j != k {
                axis[j] = (r[k][j] + r[j][k]) / (4.0 * axis[k]);
            }
        }
        let norm = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
        // Pick the sign that agrees with the (small) skew part.
        let sign = if axis[0] * skew[0] + axis[1] * skew[1] + axis[2] * skew[2] < 0.0 { -1.0 } else { 1.0 };
        return axis.map(|a| sign * a / norm * angle);
    }
    let factor = angle / (2.0 * angle.sin());
    skew.map(|v| v * factor)
}

/// The SMPL-X parameters (model frame = world axes, before `scale`) that reproduce the placed
/// body: root orientation `R_x(π)·R_g` and root translation `R_x(π)·(J₀ + t) − J₀` with
/// `t = (tx, ty, 0)`, `scale = s`; every other joint as estimated.
pub fn placed_params(model: &SmplxModel, estimate: &EstimatedSmplx) -> Result<SmplxParams, FromParamsError> {
    let (s, tx, ty) = estimate.camera()?;
    let names = model.joint_names();
    let mut pose = BTreeMap::new();
    let mut put =
        |key: &'static str, values: &[f64], first_joint: usize, max_joints: usize| -> Result<(), FromParamsError> {
            if values.len() % 3 != 0 || values.len() / 3 > max_joints {
                return Err(FromParamsError::Length {
                    key,
                    got: values.len(),
                    expected: format!("a multiple of 3, at most {}", 3 * max_joints),
                });
            }
            for (k, r) in values.chunks_exact(3).enumerate() {
                let joint = first_joint + k;
                let Some(name) = names.get(joint) else {
                    if r.iter().all(|&v| v == 0.0) {
                        continue;
                    }
                    return Err(FromParamsError::Format(format!(
                        "`{key}` poses joint {joint}, the model has {} joints",
                        names.len()
                    )));
                };
                pose.insert(name.clone(), [r[0], r[1], r[2]]);
            }
            Ok(())
        };
    if estimate.global_orient.len() != 3 {
        return Err(FromParamsError::Length {
            key: "global_orient",
            got: estimate.global_orient.len(),
            expected: "3 (axis-angle)".into(),
        });
    }
    put("body_pose", &estimate.body_pose, 1, 21)?;
    put("jaw_pose", &estimate.jaw_pose, 22, 1)?;
    put("leye_pose", &estimate.leye_pose, 23, 1)?;
    put("reye_pose", &estimate.reye_pose, 24, 1)?;
    put("left_hand_pose", &estimate.left_hand_pose, 25, 15)?;
    put("right_hand_pose", &estimate.right_hand_pose, 40, 15)?;
    let g = &estimate.global_orient;
    let root = mat_mul(&FLIP_YZ, &rotation_from_rotvec(&[g[0], g[1], g[2]]));
    pose.insert(names[0].clone(), rotvec_from_rotation(&root));
    let named =
        |prefix: &str, values: &[f64]| values.iter().enumerate().map(|(k, &v)| (format!("{prefix}{k}"), v)).collect();
    let mut params = SmplxParams {
        body: BodyParams {
            shape: named("beta", &estimate.betas),
            expression: named("expr", &estimate.expression),
            pose_rotvecs_rad: pose,
            root_translation_m: [0.0; 3],
            scale: s,
        },
        left_hand_pca: Vec::new(),
        right_hand_pca: Vec::new(),
        flat_hand_mean: estimate.flat_hand_mean,
    };
    // The root joint J₀ does not move under its own rotation: read it from a first evaluation.
    let j0 = model.evaluate_smplx(&params)?.joints_in_model[0];
    let moved = mat_vec(&FLIP_YZ, &[j0[0] + tx, j0[1] + ty, j0[2]]);
    params.body.root_translation_m = [moved[0] - j0[0], moved[1] - j0[1], moved[2] - j0[2]];
    Ok(params)
}

econ_engine::params! {
    /// Params of `body.from_params`.
    pub struct FromParamsParams {
        /// The user's SMPL-X `.npz` (v1.1 layout; never shipped). Empty: validation fails.
        model_file: FilePath = FilePath::default(),
        /// The estimator's parameters: JSON or `.npz` with `betas`, `expression`, `global_orient`,
        /// `body_pose`, `jaw_pose`, `leye_pose`, `reye_pose`, `left_hand_pose`, `right_hand_pose`
        /// (axis-angle, radians), `cam` = [s, tx, ty], optional `flat_hand_mean` (default true).
        params_file: FilePath = FilePath::default(),
        /// Side of the crop the keypoints' pixels refer to (ECON: 512).
        image_px: u32 = 512,
    }
}

impl Params for FromParamsParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut problems = Vec::new();
        if self.model_file.is_empty() {
            problems.push(ParamProblem::new("model_file", "no SMPL-X file: set it (or ECON_SMPLX for the CLI) to your own SMPLX_NEUTRAL.npz"));
        }
        if self.params_file.is_empty() {
            problems.push(ParamProblem::new(
                "params_file",
                "no parameters file: give the estimator's SMPL-X parameters (JSON or .npz with global_orient, body_pose, betas, cam = [s, tx, ty], …)",
            ));
        }
        if self.image_px == 0 {
            problems.push(ParamProblem::new("image_px", "must be at least 1 pixel"));
        }
        problems
    }
    fn input_files(&self) -> Vec<(&'static str, &FilePath)> {
        [("model_file", &self.model_file), ("params_file", &self.params_file)]
            .into_iter()
            .filter(|(_, f)| !f.is_empty())
            .collect()
    }
}

/// `body.from_params`: an estimated SMPL-X body placed in the crop frame.
pub struct FromParamsNode;

impl Node for FromParamsNode {
    const KIND: &'static str = "body.from_params";
    const VERSION: u32 = 1;
    const DOC: &'static str = "SMPL-X parameters from an external estimator (PIXIE, PyMAF-X, …; JSON or .npz, axis-angle, \
weak-perspective cam [s, tx, ty]) evaluated with the user's SMPL-X file and placed in ECON's crop frame (§2.7): \
V = ((V_P + (tx, ty, 0))·s)⊙(1, −1, −1). Outputs the posed mesh with region labels, keypoints (with crop pixels) and \
the body, whose params reproduce the placement.";
    type Params = FromParamsParams;
    fn inputs() -> Vec<PortSpec> {
        Vec::new()
    }
    fn outputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<econ_types::Mesh>(
                "mesh",
                "posed body mesh in the crop's world frame, with region labels",
            ),
            PortSpec::required::<Keypoints>(
                "keypoints",
                "SMPL-X joints and vertex keypoints, world frame, with crop pixels",
            ),
            PortSpec::required::<Body>("body", "model id and params (world frame, scale = s) that reproduce the mesh"),
        ]
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &FromParamsParams, _inputs: &Inputs) -> Result<Outputs, NodeError> {
        let read = |file: &FilePath| {
            let path = ctx.resolve(file);
            std::fs::read(&path).map(|b| (b, path.display().to_string())).map_err(|e| NodeError::file(&path, e))
        };
        let (model_bytes, model_name) = read(&params.model_file)?;
        let model =
            SmplxModel::from_npz_bytes(&model_bytes, &model_name).map_err(|e| NodeError::invalid(e.to_string()))?;
        let (params_bytes, params_name) = read(&params.params_file)?;
        let estimate =
            EstimatedSmplx::from_bytes(&params_bytes, &params_name).map_err(|e| NodeError::invalid(e.to_string()))?;
        let smplx_params = placed_params(&model, &estimate).map_err(|e| NodeError::invalid(e.to_string()))?;
        let posed = model.evaluate_smplx(&smplx_params).map_err(|e| NodeError::invalid(e.to_string()))?;
        let frame = BodyFrame::World;
        let scale = smplx_params.body.scale;
        let mesh = posed_mesh(&model, &posed, frame, scale);
        let keypoints = Keypoints {
            frame: frame.as_str().into(),
            keypoints: posed
                .keypoints
                .iter()
                .map(|k| {
                    let position_m = to_frame(&model, k.position_m, frame, scale);
                    Keypoint {
                        name: k.name.clone(),
                        position_m,
                        pixel: Some(crop_pixel_of_world(position_m, params.image_px)),
                        confidence: 1.0,
                    }
                })
                .collect(),
        };
        let body = Body {
            model_id: model.model_id().to_string(),
            joints_m: posed.joints_in_model.iter().map(|&j| to_frame(&model, j, frame, scale)).collect(),
            params: smplx_params.body.clone(),
            left_hand_pca: Vec::new(),
            right_hand_pca: Vec::new(),
            flat_hand_mean: smplx_params.flat_hand_mean,
            frame,
            joint_names: model.joint_names().to_vec(),
            joint_parents: model.joint_parents().to_vec(),
        };
        Ok(Outputs::new().with("mesh", mesh).with("keypoints", keypoints).with("body", body))
    }
}

#[cfg(test)]
#[path = "../tests/support/npz.rs"]
mod test_npz;

#[cfg(test)]
mod tests {
    use super::test_npz::{f64_npy, npy, npz};
    use super::*;

    #[test]
    fn rotvec_inverts_rodrigues_near_zero_in_between_and_near_pi() {
        for rotvec in [[1e-8, -2e-8, 0.5e-8], [0.3, -0.2, 0.9], [0.0, 3.14159, 0.0], [2.2, 0.1, -2.3]] {
            let back = rotvec_from_rotation(&rotation_from_rotvec(&rotvec));
            let (r1, r2) = (rotation_from_rotvec(&rotvec), rotation_from_rotvec(&back));
            for a in 0..3 {
                for b in 0..3 {
                    assert!((r1[a][b] - r2[a][b]).abs() < 1e-9, "{rotvec:?} → {back:?}");
                }
            }
        }
    }

    #[test]
    fn a_params_json_needs_the_orientation_and_the_camera() {
        let ok = EstimatedSmplx::from_bytes(
            br#"{"global_orient": [3.14, 0, 0], "cam": [1.1, 0.01, 0.35], "betas": [0.5]}"#,
            "p.json",
        )
        .unwrap();
        assert_eq!(ok.camera().unwrap(), (1.1, 0.01, 0.35));
        assert!(ok.flat_hand_mean);
        let err = EstimatedSmplx::from_bytes(br#"{"global_orient": [0, 0, 0]}"#, "p.json").unwrap_err();
        assert!(err.to_string().contains("cam"), "{err}");
        let bad_cam = EstimatedSmplx { cam: vec![-1.0, 0.0, 0.0], ..ok };
        assert!(bad_cam.camera().is_err());
    }

    /// `.npz` bytes of a 3-joint SMPL-X-layout chain (the keys `SmplxModel` reads).
    fn chain_npz() -> Vec<u8> {
        let (n_v, n_j) = (4, 3);
        let mut shapedirs = vec![0.0; n_v * 3];
        shapedirs[2 * 3] = 0.5; // beta0 moves vertex 2 along x
        let mut j_regressor = vec![0.0; n_j * n_v];
        for j in 0..n_j {
            j_regressor[j * n_v + j] = 1.0;
        }
        npz(&[
            ("v_template", f64_npy(&[n_v, 3], &[0.1, 0.2, 0.0, 0.3, -0.2, 0.1, 0.5, -0.4, 0.0, 0.2, -0.6, 0.2])),
            ("f", npy("<i4", &[2, 3], [0i32, 1, 3, 1, 2, 3].iter().flat_map(|v| v.to_le_bytes()).collect())),
            ("shapedirs", f64_npy(&[n_v, 3, 1], &shapedirs)),
            ("posedirs", f64_npy(&[n_v, 3, 9 * (n_j - 1)], &vec![0.0; n_v * 3 * 9 * (n_j - 1)])),
            ("J_regressor", f64_npy(&[n_j, n_v], &j_regressor)),
            ("weights", f64_npy(&[n_v, n_j], &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.5, 0.5])),
            (
                "kintree_table",
                npy("<u4", &[2, n_j], [u32::MAX, 0, 1, 0, 1, 2].iter().flat_map(|v| v.to_le_bytes()).collect()),
            ),
        ])
    }

    #[test]
    fn an_npz_of_estimator_arrays_reads_like_the_json_whatever_their_rank() {
        let bytes = npz(&[
            ("global_orient", f64_npy(&[1, 3], &[3.1, 0.0, 0.1])),
            ("body_pose", f64_npy(&[1, 2, 3], &[0.0, 0.0, 0.5, 0.2, 0.0, 0.0])),
            ("betas", f64_npy(&[2], &[0.8, -0.1])),
            ("cam", f64_npy(&[3], &[1.15, 0.02, 0.3])),
            ("flat_hand_mean", f64_npy(&[], &[0.0])),
        ]);
        let estimate = EstimatedSmplx::from_bytes(&bytes, "p.npz").unwrap();
        assert_eq!(estimate.global_orient, vec![3.1, 0.0, 0.1]);
        assert_eq!(estimate.body_pose, vec![0.0, 0.0, 0.5, 0.2, 0.0, 0.0]);
        assert_eq!(estimate.betas, vec![0.8, -0.1]);
        assert_eq!(estimate.camera().unwrap(), (1.15, 0.02, 0.3));
        assert!(!estimate.flat_hand_mean);
        assert!(estimate.left_hand_pose.is_empty());
        let without_cam = npz(&[("global_orient", f64_npy(&[3], &[0.0, 0.0, 0.0]))]);
        let err = EstimatedSmplx::from_bytes(&without_cam, "p.npz").unwrap_err();
        assert!(err.to_string().contains("`cam`"), "{err}");
    }

    #[test]
    fn the_placed_body_is_the_estimate_shifted_scaled_and_turned_into_the_world_frame() {
        let model = SmplxModel::from_npz_bytes(&chain_npz(), "chain.npz").unwrap();
        let estimate = EstimatedSmplx {
            betas: vec![0.8],
            global_orient: vec![2.9, 0.1, -0.2],
            body_pose: vec![0.0, 0.0, 0.5, 0.2, 0.0, 0.0],
            cam: vec![1.15, 0.02, 0.3],
            flat_hand_mean: true,
            ..Default::default()
        };
        // V_P: the estimate's own frame (root rotation as estimated, no translation, no scale).
        let names = model.joint_names();
        let mut own = SmplxParams { flat_hand_mean: true, ..Default::default() };
        own.body.shape = BTreeMap::from([("beta0".to_string(), 0.8)]);
        own.body.pose_rotvecs_rad = BTreeMap::from([
            (names[0].clone(), [2.9, 0.1, -0.2]),
            (names[1].clone(), [0.0, 0.0, 0.5]),
            (names[2].clone(), [0.2, 0.0, 0.0]),
        ]);
        let v_p = model.evaluate_smplx(&own).unwrap().vertices_in_model;
        let placed = placed_params(&model, &estimate).unwrap();
        let posed = model.evaluate_smplx(&placed).unwrap();
        let mesh = posed_mesh(&model, &posed, BodyFrame::World, placed.body.scale);
        let (s, tx, ty) = (1.15, 0.02, 0.3);
        for (got, v) in mesh.positions.iter().zip(&v_p) {
            let want = [(v[0] as f64 + tx) * s, -(v[1] as f64 + ty) * s, -(v[2] as f64) * s];
            for c in 0..3 {
                assert!((got[c] as f64 - want[c]).abs() < 1e-5, "{got:?} vs {want:?}");
            }
        }
        let too_many = EstimatedSmplx { body_pose: vec![0.1; 9], ..estimate };
        assert!(placed_params(&model, &too_many).is_err(), "a third posed body joint does not exist in the chain");
    }
}
