//! The model-independent body abstraction: parameters in, posed mesh, joints, keypoints and the
//! skinning pieces (for analytic gradients through linear blend skinning) out.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::rigid::Rigid;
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
    /// Converts a model-frame point to ECON's world frame (before `scale`).
    fn model_to_world(&self, p: [f64; 3]) -> [f64; 3];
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
