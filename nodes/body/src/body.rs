//! The model-independent body abstraction: parameters in, posed mesh, joints, keypoints and the
//! skinning pieces (for analytic gradients through linear blend skinning) out.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::rigid::{Mat3, Rigid};
use crate::BodyModelError;

/// Which frame outputs are written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BodyFrame {
    /// The model's own frame (Anny: metres, +Z up, face toward −Y, +X = character's left;
    /// SMPL-X: metres, +Y up, face toward +Z).
    Model,
    /// ECON's world frame: x right (as seen by the camera), y up, z toward the camera,
    /// multiplied by the params' `scale`.
    World,
}

impl BodyFrame {
    pub fn parse(text: &str) -> Option<Self> {
        match text {
            "model" => Some(BodyFrame::Model),
            "world" => Some(BodyFrame::World),
            _ => None,
        }
    }
    pub fn as_str(&self) -> &'static str {
        match self {
            BodyFrame::Model => "model",
            BodyFrame::World => "world",
        }
    }
}

/// Parameters of one body, common to all models.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BodyParams {
    /// Shape coordinates by name (Anny: `gender`, `age`, `muscle`, `weight`, `height`,
    /// `proportions` in [0, 1]; SMPL-X: `beta0`, `beta1`, …). Missing names take the model's default.
    #[serde(default)]
    pub shape: BTreeMap<String, f64>,
    /// Expression coordinates (SMPL-X `expr0`, …); empty for Anny.
    #[serde(default)]
    pub expression: BTreeMap<String, f64>,
    /// Per-joint rotation vectors in radians, in the model's pose convention (Anny:
    /// world-aligned axes about the joint, "local-ref"; SMPL-X: relative to the parent).
    #[serde(default)]
    pub pose_rotvecs_rad: BTreeMap<String, [f64; 3]>,
    /// Root translation in the model frame, metres (Anny: the pelvis position).
    #[serde(default)]
    pub root_translation_m: [f64; 3],
    /// Uniform scale applied after the frame change when the output frame is `World`.
    #[serde(default = "one")]
    pub scale: f64,
}

fn one() -> f64 {
    1.0
}

impl Default for BodyParams {
    fn default() -> Self {
        BodyParams {
            shape: BTreeMap::new(),
            expression: BTreeMap::new(),
            pose_rotvecs_rad: BTreeMap::new(),
            root_translation_m: [0.0; 3],
            scale: 1.0,
        }
    }
}

impl BodyParams {
    /// Every non-finite value, named.
    pub fn check_finite(&self) -> Result<(), BodyModelError> {
        let mut bad = Vec::new();
        for (name, v) in self.shape.iter().chain(&self.expression) {
            if !v.is_finite() {
                bad.push(name.clone());
            }
        }
        for (name, v) in &self.pose_rotvecs_rad {
            if !v.iter().all(|x| x.is_finite()) {
                bad.push(format!("pose `{name}`"));
            }
        }
        if !self.root_translation_m.iter().all(|x| x.is_finite()) {
            bad.push("root_translation_m".into());
        }
        if !(self.scale.is_finite() && self.scale > 0.0) {
            bad.push("scale (must be finite and > 0)".into());
        }
        if bad.is_empty() { Ok(()) } else { Err(BodyModelError::InvalidParams(format!("not finite: {}", bad.join(", ")))) }
    }
}

/// A named 3D keypoint in the model frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelKeypoint {
    pub name: String,
    pub position_m: [f64; 3],
}

/// The result of evaluating a model, in the model frame.
#[derive(Debug, Clone)]
pub struct PosedBody {
    /// Posed vertices, metres.
    pub vertices_in_model: Vec<[f32; 3]>,
    /// Posed joint positions (bone heads), one per joint, metres.
    pub joints_in_model: Vec<[f64; 3]>,
    /// Posed world pose of each joint frame.
    pub joint_poses_in_model: Vec<Rigid>,
    /// Skinning transform of each joint: rest-space point ↦ posed point.
    pub skinning_transforms: Vec<Rigid>,
    pub keypoints: Vec<ModelKeypoint>,
}

/// The pieces of linear blend skinning, for analytic derivatives:
/// `v_i = Σ_k weights[i][k] · transforms[joints[i][k]] · rest_vertices[i]`.
#[derive(Debug, Clone, Copy)]
pub struct Skinning<'a> {
    /// Rest (shaped, un-posed) vertices, flattened xyz, metres.
    pub rest_vertices: &'a [[f32; 3]],
    /// Rest joint positions, metres.
    pub rest_joints: &'a [[f64; 3]],
    /// Parent of each joint, −1 for the root; parents precede children.
    pub joint_parents: &'a [i32],
    /// Influences per vertex: (joint, weight) pairs with weights summing to 1.
    pub influences: &'a [Vec<(u16, f32)>],
}

/// Where a keypoint comes from, for derivatives.
#[derive(Debug, Clone, PartialEq)]
pub enum KeypointSource {
    /// A fixed combination of posed vertices: (vertex, weight).
    Vertices(Vec<(u32, f64)>),
    /// The posed head of a joint.
    Joint(usize),
}

/// What a body fitter differentiates through at one parameter set ([`BodyModel::fit_pieces`]).
///
/// Posed vertex `i` is `v_i = Σ_k w_ik · T_k · r_i` (T_k = `posed.skinning_transforms[k]`,
/// r_i = `skinned_rest_vertices[i]`, (k, w_ik) = `influences[i]`). A change `dθ_j` of joint `j`'s
/// rotation vector rotates joint `j` and everything below it by the model-frame rotation vector
/// `ω = twist_jacobians[j] · dθ_j` about the joint's posed head; a change `dt` of
/// `root_translation_m` moves every point by `translation_jacobian · dt`.
#[derive(Debug, Clone)]
pub struct FitPieces<'a> {
    pub posed: PosedBody,
    /// The points skinning moves: Anny's shaped rest vertices; SMPL-X's shaped and
    /// pose-corrected vertices (the pose correctives' own derivative is not included).
    pub skinned_rest_vertices: Vec<[f32; 3]>,
    /// Rest joint heads, metres.
    pub rest_joints: Vec<[f64; 3]>,
    pub influences: &'a [Vec<(u16, f32)>],
    /// Parent of each joint, −1 for the root; parents precede children.
    pub joint_parents: &'a [i32],
    pub twist_jacobians: Vec<Mat3>,
    pub translation_jacobian: Mat3,
    /// One per entry of `posed.keypoints`.
    pub keypoint_sources: Vec<KeypointSource>,
}

impl FitPieces<'_> {
    /// Whether joint `k` is `joint` or below it.
    pub fn in_subtree(&self, joint: usize) -> Vec<bool> {
        let mut inside = vec![false; self.joint_parents.len()];
        inside[joint] = true;
        for k in joint + 1..inside.len() {
            let p = self.joint_parents[k];
            inside[k] = p >= 0 && inside[p as usize];
        }
        inside
    }

    /// First-order change of every posed vertex (model frame) for a change `d_theta` of joint
    /// `joint`'s rotation vector: `Σ_{k below joint} w_ik · ω × (T_k·r_i − head)`.
    pub fn vertex_displacements(&self, joint: usize, d_theta: [f64; 3]) -> Vec<[f64; 3]> {
        let omega = crate::rigid::mat_vec(&self.twist_jacobians[joint], &d_theta);
        let head = self.posed.joints_in_model[joint];
        let inside = self.in_subtree(joint);
        self.skinned_rest_vertices
            .iter()
            .zip(self.influences)
            .map(|(r, infl)| {
                let r = r.map(|x| x as f64);
                let mut d = [0.0; 3];
                for &(k, w) in infl {
                    if inside[k as usize] {
                        let u = crate::rigid::sub(&self.posed.skinning_transforms[k as usize].apply(&r), &head);
                        let c = crate::rigid::cross(&omega, &u);
                        for a in 0..3 {
                            d[a] += w as f64 * c[a];
                        }
                    }
                }
                d
            })
            .collect()
    }
}

/// What every body model offers to the rest of the pipeline.
pub trait BodyModel: Send + Sync {
    /// Stable identifier, e.g. `anny-default-v1` or `smplx:<blake3 of the file>`.
    fn model_id(&self) -> &str;
    fn joint_names(&self) -> &[String];
    fn joint_parents(&self) -> &[i32];
    fn triangles(&self) -> &[[u32; 3]];
    fn n_vertices(&self) -> usize;
    /// Region names, sorted as the model defines them.
    fn region_names(&self) -> &[String];
    /// Vertices of a region (sorted), or `None` for an unknown region. Regions may overlap.
    fn region_vertices(&self, region: &str) -> Option<Vec<u32>>;
    /// One label per vertex for a `Mesh` (`label_names`, labels): overlapping regions are
    /// resolved by the model's priority order; unlabelled vertices get `body`.
    fn vertex_labels(&self) -> (Vec<String>, Vec<u16>);
    /// The model's shape coordinate names and defaults.
    fn shape_defaults(&self) -> Vec<(String, f64)>;
    fn evaluate(&self, params: &BodyParams) -> Result<PosedBody, BodyModelError>;
    /// Converts a model-frame point to ECON's world frame (before `scale`). Linear and
    /// orthonormal for every model (a change of axes).
    fn model_to_world(&self, p: [f64; 3]) -> [f64; 3];
    /// The forward pass with the pieces analytic pose derivatives need (see [`FitPieces`]).
    fn fit_pieces(&self, params: &BodyParams) -> Result<FitPieces<'_>, BodyModelError>;
}

/// Converts a point to the requested frame.
pub fn to_frame(model: &dyn BodyModel, p: [f64; 3], frame: BodyFrame, scale: f64) -> [f64; 3] {
    match frame {
        BodyFrame::Model => p,
        BodyFrame::World => {
            let w = model.model_to_world(p);
            [w[0] * scale, w[1] * scale, w[2] * scale]
        }
    }
}

/// The posed mesh in `frame`, with per-vertex region labels.
pub fn posed_mesh(model: &dyn BodyModel, posed: &PosedBody, frame: BodyFrame, scale: f64) -> econ_types::Mesh {
    let positions = posed
        .vertices_in_model
        .iter()
        .map(|v| {
            let p = to_frame(model, [v[0] as f64, v[1] as f64, v[2] as f64], frame, scale);
            [p[0] as f32, p[1] as f32, p[2] as f32]
        })
        .collect();
    let (label_names, labels) = model.vertex_labels();
    econ_types::Mesh {
        positions,
        triangles: model.triangles().to_vec(),
        labels: Some(labels),
        label_names,
        ..Default::default()
    }
}

/// Pairs of a region priority list into one label per vertex (first listed region wins).
pub(crate) fn labels_by_priority(
    n_vertices: usize,
    priority: &[(&str, &[u32])],
) -> (Vec<String>, Vec<u16>) {
    let mut names = vec!["body".to_string()];
    let mut labels = vec![0u16; n_vertices];
    let mut assigned = vec![false; n_vertices];
    for (name, vertices) in priority {
        let label = names.len() as u16;
        names.push(name.to_string());
        for &v in vertices.iter() {
            if !assigned[v as usize] {
                assigned[v as usize] = true;
                labels[v as usize] = label;
            }
        }
    }
    (names, labels)
}
