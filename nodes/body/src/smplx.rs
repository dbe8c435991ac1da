//! SMPL-X evaluated from the user's own `SMPLX_*.npz` (v1.1 layout; never shipped): shape and
//! expression blendshapes, joint regression, pose correctives, LBS, PCA or full hand pose.
//!
//! Model frame = ECON's world frame: metres, +Y up, face toward +Z, +X = the model's left.
//! Files with other joint counts (e.g. small synthetic test files) load too; the hand PCA,
//! standard joint names, vertex keypoints and regions then need the 55-joint layout.

use std::collections::BTreeMap;

use crate::body::{labels_by_priority, BodyModel, BodyParams, FitPieces, KeypointSource, ModelKeypoint, PosedBody, Skinning};
use crate::npz::{Dim, Npz};
use crate::rigid::{left_jacobian_so3, mat_mul, mat_vec, sub, transpose, Mat3, Rigid, IDENTITY3};
use crate::BodyModelError;

/// SMPL-X joint names (55), in file order.
pub const SMPLX_JOINT_NAMES: [&str; 55] = [
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle", "right_ankle",
    "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "jaw", "left_eye_smplhf",
    "right_eye_smplhf", "left_index1", "left_index2", "left_index3", "left_middle1", "left_middle2", "left_middle3",
    "left_pinky1", "left_pinky2", "left_pinky3", "left_ring1", "left_ring2", "left_ring3", "left_thumb1",
    "left_thumb2", "left_thumb3", "right_index1", "right_index2", "right_index3", "right_middle1", "right_middle2",
    "right_middle3", "right_pinky1", "right_pinky2", "right_pinky3", "right_ring1", "right_ring2", "right_ring3",
    "right_thumb1", "right_thumb2", "right_thumb3",
];
/// Vertex keypoints of the 10,475-vertex SMPL-X mesh (face, feet, fingertips).
const VERTEX_KEYPOINTS: [(&str, u32); 21] = [
    ("nose", 9120), ("right_eye", 9929), ("left_eye", 9448), ("right_ear", 616), ("left_ear", 6),
    ("left_big_toe", 5770), ("left_small_toe", 5780), ("left_heel", 8846), ("right_big_toe", 8463),
    ("right_small_toe", 8474), ("right_heel", 8635), ("left_thumb_tip", 5361), ("left_index_tip", 4933),
    ("left_middle_tip", 5058), ("left_ring_tip", 5169), ("left_pinky_tip", 5286), ("right_thumb_tip", 8079),
    ("right_index_tip", 7669), ("right_middle_tip", 7794), ("right_ring_tip", 7905), ("right_pinky_tip", 8022),
];
const SMPLX_N_VERTICES: usize = 10475;
const FIRST_LEFT_HAND_JOINT: usize = 25;
const FIRST_RIGHT_HAND_JOINT: usize = 40;
const HAND_JOINTS: usize = 15;

/// SMPL-X specific parameters on top of the common ones.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct SmplxParams {
    #[serde(flatten)]
    pub body: BodyParams,
    /// Hand pose PCA coefficients (`hand_pose45 = Σ_k c_k · hands_components[k]`); when empty,
    /// the hand joints' own rotation vectors are used.
    #[serde(default)]
    pub left_hand_pca: Vec<f64>,
    #[serde(default)]
    pub right_hand_pca: Vec<f64>,
    /// When false (SMPL-X's default), `hands_mean` is added to both hands' pose.
    #[serde(default)]
    pub flat_hand_mean: bool,
}

/// An SMPL-X model loaded from an `.npz`.
pub struct SmplxModel {
    model_id: String,
    n_vertices: usize,
    n_joints: usize,
    n_shape: usize,
    n_expression: usize,
    v_template: Vec<f64>,
    /// (3V, S) row-major.
    shapedirs: Vec<f64>,
    /// (3V, 9(J−1)) row-major.
    posedirs: Vec<f64>,
    j_regressor: Vec<Vec<(u32, f64)>>,
    weights: Vec<Vec<(u16, f32)>>,
    parents: Vec<i32>,
    triangles: Vec<[u32; 3]>,
    joint_names: Vec<String>,
    hands: Option<Hands>,
    region_names: Vec<String>,
    regions: Vec<Vec<u32>>,
    labels: (Vec<String>, Vec<u16>),
}

struct Hands {
    components_left: Option<Vec<f64>>,
    components_right: Option<Vec<f64>>,
    mean_left: Option<Vec<f64>>,
    mean_right: Option<Vec<f64>>,
}

/// Rodrigues exactly as the `smplx` package computes it: angle = ‖θ + 1e-8‖, axis = θ / angle.
pub fn smplx_rodrigues(theta: &[f64; 3]) -> Mat3 {
    let eps = 1e-8;
    let angle = ((theta[0] + eps).powi(2) + (theta[1] + eps).powi(2) + (theta[2] + eps).powi(2)).sqrt();
    let k = [theta[0] / angle, theta[1] / angle, theta[2] / angle];
    let (s, c) = angle.sin_cos();
    let kx = [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]];
    let kx2 = mat_mul(&kx, &kx);
    let mut r = IDENTITY3;
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] += s * kx[i][j] + (1.0 - c) * kx2[i][j];
        }
    }
    r
}

impl SmplxModel {
    /// Loads an SMPL-X `.npz`; `source_name` (e.g. the path) names the file in errors.
    /// Missing keys and wrong shapes are errors naming the key.
    pub fn from_npz_bytes(bytes: &[u8], source_name: &str) -> Result<SmplxModel, BodyModelError> {
        let mut npz = Npz::open(bytes, source_name)?;
        let v_template = npz.f64s("v_template", &[Dim::Any, Dim::Exactly(3)])?;
        let n_vertices = v_template.shape[0];
        let kintree = npz.f64s("kintree_table", &[Dim::Exactly(2), Dim::Any])?;
        let n_joints = kintree.shape[1];
        if n_joints == 0 {
            return Err(BodyModelError::WrongShape {
                source_name: source_name.into(),
                key: "kintree_table".into(),
                expected: "(2, J) with J ≥ 1".into(),
                found: format!("{:?}", kintree.shape),
            });
        }
        let mut parents = Vec::with_capacity(n_joints);
        for (i, &p) in kintree.values[..n_joints].iter().enumerate() {
            // Entry 0 is −1 or its uint32 image 4294967295.
            let parent = if i == 0 { -1 } else { p as i64 };
            if i > 0 && (parent < 0 || parent as usize >= i) {
                return Err(BodyModelError::BadArray {
                    source_name: source_name.into(),
                    key: "kintree_table".into(),
                    message: format!("joint {i} has parent {p}; parents must precede children"),
                });
            }
            parents.push(parent as i32);
        }
        let faces = npz.i64s("f", &[Dim::Any, Dim::Exactly(3)])?;
        if faces.values.iter().any(|&v| v < 0 || v as usize >= n_vertices) {
            return Err(BodyModelError::BadArray { source_name: source_name.into(), key: "f".into(), message: "indexes past v_template".into() });
        }
        let triangles = faces.values.chunks_exact(3).map(|c| [c[0] as u32, c[1] as u32, c[2] as u32]).collect();
        let shapedirs = npz.f64s("shapedirs", &[Dim::Exactly(n_vertices), Dim::Exactly(3), Dim::Any])?;
        let n_components = shapedirs.shape[2];
        let n_expression = match n_components {
            400 => 100,
            20 => 10,
            n => n / 2,
        };
        let n_shape = n_components - n_expression;
        let posedirs = npz.f64s("posedirs", &[Dim::Exactly(n_vertices), Dim::Exactly(3), Dim::Exactly(9 * (n_joints - 1))])?;
        let j_regressor = npz.f64s("J_regressor", &[Dim::Exactly(n_joints), Dim::Exactly(n_vertices)])?;
        let j_regressor = j_regressor
            .values
            .chunks_exact(n_vertices)
            .map(|row| row.iter().enumerate().filter(|(_, w)| **w != 0.0).map(|(v, &w)| (v as u32, w)).collect())
            .collect();
        let weights_dense = npz.f64s("weights", &[Dim::Exactly(n_vertices), Dim::Exactly(n_joints)])?;
        let weights: Vec<Vec<(u16, f32)>> = weights_dense
            .values
            .chunks_exact(n_joints)
            .map(|row| row.iter().enumerate().filter(|(_, w)| **w != 0.0).map(|(j, &w)| (j as u16, w as f32)).collect())
            .collect();

        let standard = n_joints == SMPLX_JOINT_NAMES.len();
        let joint_names: Vec<String> = if standard {
            SMPLX_JOINT_NAMES.iter().map(|s| s.to_string()).collect()
        } else {
            (0..n_joints).map(|i| format!("joint{i}")).collect()
        };
        let hands = if standard {
            let mut read = |key: &str, dims: &[Dim]| -> Result<Option<Vec<f64>>, BodyModelError> {
                if npz.has(key) { Ok(Some(npz.f64s(key, dims)?.values)) } else { Ok(None) }
            };
            let full = [Dim::Any, Dim::Exactly(3 * HAND_JOINTS)];
            let mean = [Dim::Exactly(3 * HAND_JOINTS)];
            Some(Hands {
                components_left: read("hands_componentsl", &full)?,
                components_right: read("hands_componentsr", &full)?,
                mean_left: read("hands_meanl", &mean)?,
                mean_right: read("hands_meanr", &mean)?,
            })
        } else {
            None
        };

        // Regions from skinning weights (argmax joint) and joint geometry.
        let (region_names, regions) = if standard {
            smplx_regions(&v_template.values, &weights_dense.values, n_joints)
        } else {
            (Vec::new(), Vec::new())
        };
        let priority: Vec<(&str, &[u32])> = region_names
            .iter()
            .map(|n| n.as_str())
            .zip(regions.iter().map(|r| r.as_slice()))
            .filter(|(n, _)| *n != "head")
            .chain(region_names.iter().position(|n| n == "head").map(|i| ("head", regions[i].as_slice())))
            .collect();
        let labels = labels_by_priority(n_vertices, &priority);

        Ok(SmplxModel {
            model_id: format!("smplx:{}", blake3::hash(bytes).to_hex()),
            n_vertices,
            n_joints,
            n_shape,
            n_expression,
            v_template: v_template.values,
            shapedirs: shapedirs.values,
            posedirs: posedirs.values,
            j_regressor,
            weights,
            parents,
            triangles,
            joint_names,
            hands,
            region_names,
            regions,
            labels,
        })
    }

    pub fn n_shape_components(&self) -> usize {
        self.n_shape
    }
    pub fn n_expression_components(&self) -> usize {
        self.n_expression
    }

    fn coefficient_vector(&self, values: &BTreeMap<String, f64>, prefix: &str, n: usize) -> Result<Vec<f64>, BodyModelError> {
        let mut out = vec![0.0; n];
        for (name, &v) in values {
            let index = name.strip_prefix(prefix).and_then(|s| s.parse::<usize>().ok());
            match index {
                Some(i) if i < n => out[i] = v,
                _ => {
                    return Err(BodyModelError::InvalidParams(format!(
                        "`{name}`: expected {prefix}0 … {prefix}{} for this file",
                        n.saturating_sub(1)
                    )));
                }
            }
        }
        Ok(out)
    }

    /// Rest (shaped) vertices and regressed joints for shape and expression coefficients.
    pub fn shaped(&self, betas: &[f64], expression: &[f64]) -> (Vec<f64>, Vec<[f64; 3]>) {
        let s_total = self.n_shape + self.n_expression;
        let mut coeffs = vec![0.0; s_total];
        coeffs[..betas.len().min(self.n_shape)].copy_from_slice(&betas[..betas.len().min(self.n_shape)]);
        let ne = expression.len().min(self.n_expression);
        coeffs[self.n_shape..self.n_shape + ne].copy_from_slice(&expression[..ne]);
        let mut v = self.v_template.clone();
        for (i, value) in v.iter_mut().enumerate() {
            let row = &self.shapedirs[i * s_total..(i + 1) * s_total];
            *value += row.iter().zip(&coeffs).map(|(a, b)| a * b).sum::<f64>();
        }
        let joints = self
            .j_regressor
            .iter()
            .map(|row| {
                let mut p = [0.0; 3];
                for &(vi, w) in row {
                    for c in 0..3 {
                        p[c] += w * v[3 * vi as usize + c];
                    }
                }
                p
            })
            .collect();
        (v, joints)
    }

    /// Per-joint rotation matrices from the params (hand PCA and hand mean applied).
    pub fn joint_rotations(&self, params: &SmplxParams) -> Result<Vec<Mat3>, BodyModelError> {
        let mut rotvecs = vec![[0.0f64; 3]; self.n_joints];
        for (name, r) in &params.body.pose_rotvecs_rad {
            let Some(j) = self.joint_names.iter().position(|n| n == name) else {
                return Err(BodyModelError::UnknownJoint { name: name.clone(), known: self.joint_names.join(", ") });
            };
            rotvecs[j] = *r;
        }
        let wants_hands = !params.left_hand_pca.is_empty() || !params.right_hand_pca.is_empty() || !params.flat_hand_mean;
        if let Some(hands) = &self.hands {
            for (first, pca, components, mean, side) in [
                (FIRST_LEFT_HAND_JOINT, &params.left_hand_pca, &hands.components_left, &hands.mean_left, "l"),
                (FIRST_RIGHT_HAND_JOINT, &params.right_hand_pca, &hands.components_right, &hands.mean_right, "r"),
            ] {
                let mut hand = vec![0.0; 3 * HAND_JOINTS];
                if !pca.is_empty() {
                    let comps = components.as_ref().ok_or_else(|| BodyModelError::MissingKey {
                        source_name: self.model_id.clone(),
                        key: format!("hands_components{side}"),
                    })?;
                    let n_available = comps.len() / (3 * HAND_JOINTS);
                    if pca.len() > n_available {
                        return Err(BodyModelError::InvalidParams(format!(
                            "{} hand PCA coefficients given, the file has {n_available}",
                            pca.len()
                        )));
                    }
                    for (k, &c) in pca.iter().enumerate() {
                        for (h, &b) in hand.iter_mut().zip(&comps[k * 3 * HAND_JOINTS..(k + 1) * 3 * HAND_JOINTS]) {
                            *h += c * b;
                        }
                    }
                } else {
                    for j in 0..HAND_JOINTS {
                        hand[3 * j..3 * j + 3].copy_from_slice(&rotvecs[first + j]);
                    }
                }
                if !params.flat_hand_mean {
                    let m = mean.as_ref().ok_or_else(|| BodyModelError::MissingKey {
                        source_name: self.model_id.clone(),
                        key: format!("hands_mean{side}"),
                    })?;
                    for (h, &mv) in hand.iter_mut().zip(m) {
                        *h += mv;
                    }
                }
                for j in 0..HAND_JOINTS {
                    rotvecs[first + j] = [hand[3 * j], hand[3 * j + 1], hand[3 * j + 2]];
                }
            }
        } else if wants_hands && (!params.left_hand_pca.is_empty() || !params.right_hand_pca.is_empty()) {
            return Err(BodyModelError::InvalidParams("hand PCA needs the 55-joint SMPL-X layout".into()));
        }
        Ok(rotvecs.iter().map(smplx_rodrigues).collect())
    }

    /// Full SMPL-X forward pass.
    pub fn evaluate_smplx(&self, params: &SmplxParams) -> Result<PosedBody, BodyModelError> {
        self.evaluate_smplx_parts(params).map(|parts| parts.0)
    }

    /// The forward pass plus what derivatives need: the shaped and pose-corrected vertices
    /// that skinning moves, and the shaped rest joints.
    fn evaluate_smplx_parts(&self, params: &SmplxParams) -> Result<(PosedBody, Vec<[f32; 3]>, Vec<[f64; 3]>), BodyModelError> {
        params.body.check_finite()?;
        let betas = self.coefficient_vector(&params.body.shape, "beta", self.n_shape)?;
        let expression = self.coefficient_vector(&params.body.expression, "expr", self.n_expression)?;
        let (v_shaped, joints) = self.shaped(&betas, &expression);
        let rotations = self.joint_rotations(params)?;
        // Pose correctives from (R_i − I), i ≥ 1, row-major.
        let mut feature = Vec::with_capacity(9 * (self.n_joints - 1));
        for r in &rotations[1..] {
            for (i, row) in r.iter().enumerate() {
                for (j, &x) in row.iter().enumerate() {
                    feature.push(x - if i == j { 1.0 } else { 0.0 });
                }
            }
        }
        let n_pose = feature.len();
        let mut v_posed = v_shaped.clone();
        if n_pose > 0 {
            for (i, value) in v_posed.iter_mut().enumerate() {
                let row = &self.posedirs[i * n_pose..(i + 1) * n_pose];
                *value += row.iter().zip(&feature).map(|(a, b)| a * b).sum::<f64>();
            }
        }
        // Kinematic chain.
        let mut global: Vec<Rigid> = Vec::with_capacity(self.n_joints);
        for j in 0..self.n_joints {
            let g = if self.parents[j] < 0 {
                Rigid::new(rotations[j], joints[j])
            } else {
                let p = self.parents[j] as usize;
                global[p].compose(&Rigid::new(rotations[j], sub(&joints[j], &joints[p])))
            };
            global.push(g);
        }
        let transl = params.body.root_translation_m;
        let skinning: Vec<Rigid> = global
            .iter()
            .zip(&joints)
            .map(|(g, jr)| {
                let t = sub(&g.translation, &mat_vec(&g.rotation, jr));
                Rigid::new(g.rotation, [t[0] + transl[0], t[1] + transl[1], t[2] + transl[2]])
            })
            .collect();
        let vertices: Vec<[f32; 3]> = (0..self.n_vertices)
            .map(|v| {
                let mut m = [[0.0f64; 4]; 3];
                for &(j, w) in &self.weights[v] {
                    let a = skinning[j as usize].to_3x4();
                    for r in 0..3 {
                        for c in 0..4 {
                            m[r][c] += w as f64 * a[r][c];
                        }
                    }
                }
                let p = [v_posed[3 * v], v_posed[3 * v + 1], v_posed[3 * v + 2]];
                let mut out = [0f32; 3];
                for r in 0..3 {
                    out[r] = (m[r][0] * p[0] + m[r][1] * p[1] + m[r][2] * p[2] + m[r][3]) as f32;
                }
                out
            })
            .collect();
        let joint_poses: Vec<Rigid> = global
            .iter()
            .map(|g| Rigid::new(g.rotation, [g.translation[0] + transl[0], g.translation[1] + transl[1], g.translation[2] + transl[2]]))
            .collect();
        let mut keypoints: Vec<ModelKeypoint> = self
            .joint_names
            .iter()
            .zip(&joint_poses)
            .map(|(n, g)| ModelKeypoint { name: n.clone(), position_m: g.translation })
            .collect();
        if self.n_vertices == SMPLX_N_VERTICES {
            for (name, v) in VERTEX_KEYPOINTS {
                let p = vertices[v as usize];
                keypoints.push(ModelKeypoint { name: name.into(), position_m: [p[0] as f64, p[1] as f64, p[2] as f64] });
            }
        }
        let posed = PosedBody {
            vertices_in_model: vertices,
            joints_in_model: joint_poses.iter().map(|g| g.translation).collect(),
            joint_poses_in_model: joint_poses,
            skinning_transforms: skinning,
            keypoints,
        };
        let skinned_rest = v_posed.chunks_exact(3).map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]).collect();
        Ok((posed, skinned_rest, joints))
    }

    /// Skinning pieces for derivatives: note that SMPL-X skins the pose-corrected vertices, so
    /// `rest_vertices` here are shaped only (add the pose correctives for a given pose).
    pub fn skinning_weights(&self) -> &[Vec<(u16, f32)>] {
        &self.weights
    }

    /// Borrowed skinning pieces for given shaped vertices and joints.
    pub fn skinning<'a>(&'a self, rest_vertices: &'a [[f32; 3]], rest_joints: &'a [[f64; 3]]) -> Skinning<'a> {
        Skinning { rest_vertices, rest_joints, joint_parents: &self.parents, influences: &self.weights }
    }
}

/// Regions of the standard SMPL-X mesh from the argmax skinning joint and joint geometry:
/// hands = wrist + finger joints, head = head/jaw/eyes, eyes = eye joints, feet = ankle + foot,
/// face = head vertices in front of the head joint (z above it by 2 cm or more) and below the
/// eyes' height + 6 cm.
fn smplx_regions(v_template: &[f64], weights: &[f64], n_joints: usize) -> (Vec<String>, Vec<Vec<u32>>) {
    let n_vertices = v_template.len() / 3;
    let argmax: Vec<usize> = weights
        .chunks_exact(n_joints)
        .map(|row| row.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(|(j, _)| j).unwrap_or(0))
        .collect();
    let by_joints = |joints: &[usize]| -> Vec<u32> {
        (0..n_vertices).filter(|&v| joints.contains(&argmax[v])).map(|v| v as u32).collect()
    };
    let left_hand: Vec<usize> = std::iter::once(20).chain(FIRST_LEFT_HAND_JOINT..FIRST_LEFT_HAND_JOINT + HAND_JOINTS).collect();
    let right_hand: Vec<usize> = std::iter::once(21).chain(FIRST_RIGHT_HAND_JOINT..FIRST_RIGHT_HAND_JOINT + HAND_JOINTS).collect();
    let head = by_joints(&[15, 22, 23, 24]);
    let eyes = by_joints(&[23, 24]);
    // Head joint and eye height from the regressed-free template: use the mean of eye vertices.
    let mean = |vs: &[u32], axis: usize| vs.iter().map(|&v| v_template[3 * v as usize + axis]).sum::<f64>() / vs.len().max(1) as f64;
    let head_z = mean(&head, 2);
    let eye_y = if eyes.is_empty() { f64::INFINITY } else { mean(&eyes, 1) };
    let face: Vec<u32> = head
        .iter()
        .copied()
        .filter(|&v| v_template[3 * v as usize + 2] > head_z + 0.02 && v_template[3 * v as usize + 1] < eye_y + 0.06)
        .collect();
    let names = ["eyes", "left_hand", "right_hand", "face", "left_foot", "right_foot", "head"];
    let regions = vec![eyes, by_joints(&left_hand), by_joints(&right_hand), face, by_joints(&[7, 10]), by_joints(&[8, 11]), head];
    (names.iter().map(|s| s.to_string()).collect(), regions)
}

impl BodyModel for SmplxModel {
    fn model_id(&self) -> &str {
        &self.model_id
    }
    fn joint_names(&self) -> &[String] {
        &self.joint_names
    }
    fn joint_parents(&self) -> &[i32] {
        &self.parents
    }
    fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }
    fn n_vertices(&self) -> usize {
        self.n_vertices
    }
    fn region_names(&self) -> &[String] {
        &self.region_names
    }
    fn region_vertices(&self, region: &str) -> Option<Vec<u32>> {
        self.region_names.iter().position(|n| n == region).map(|i| self.regions[i].clone())
    }
    fn vertex_labels(&self) -> (Vec<String>, Vec<u16>) {
        self.labels.clone()
    }
    fn shape_defaults(&self) -> Vec<(String, f64)> {
        (0..self.n_shape).map(|i| (format!("beta{i}"), 0.0)).collect()
    }
    fn evaluate(&self, params: &BodyParams) -> Result<PosedBody, BodyModelError> {
        self.evaluate_smplx(&SmplxParams { body: params.clone(), flat_hand_mean: self.hands.is_none(), ..Default::default() })
    }
    fn model_to_world(&self, p: [f64; 3]) -> [f64; 3] {
        p
    }
    fn fit_pieces(&self, params: &BodyParams) -> Result<FitPieces<'_>, BodyModelError> {
        let smplx_params = SmplxParams { body: params.clone(), flat_hand_mean: self.hands.is_none(), ..Default::default() };
        let (posed, skinned_rest_vertices, rest_joints) = self.evaluate_smplx_parts(&smplx_params)?;
        // R_j = G_p · R(θ_j): a change dθ_j rotates the subtree by ω = G_j · J_r(θ_j) · dθ_j
        // (J_r(θ) = J_l(θ)ᵀ), about the joint's posed position.
        let mut rotvecs = vec![[0.0f64; 3]; self.n_joints];
        for (name, r) in &params.pose_rotvecs_rad {
            if let Some(j) = self.joint_names.iter().position(|n| n == name) {
                rotvecs[j] = *r;
            }
        }
        let twist_jacobians = posed
            .joint_poses_in_model
            .iter()
            .zip(&rotvecs)
            .map(|(g, theta)| mat_mul(&g.rotation, &transpose(&left_jacobian_so3(theta))))
            .collect();
        let mut keypoint_sources: Vec<KeypointSource> = (0..self.n_joints).map(KeypointSource::Joint).collect();
        if self.n_vertices == SMPLX_N_VERTICES {
            keypoint_sources.extend(VERTEX_KEYPOINTS.iter().map(|&(_, v)| KeypointSource::Vertices(vec![(v, 1.0)])));
        }
        Ok(FitPieces {
            posed,
            skinned_rest_vertices,
            rest_joints,
            influences: &self.weights,
            joint_parents: &self.parents,
            twist_jacobians,
            translation_jacobian: IDENTITY3,
            keypoint_sources,
        })
    }
}
