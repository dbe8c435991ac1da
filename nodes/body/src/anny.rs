//! The Anny body model (NAVER, Apache-2.0, on MakeHuman's CC0 assets) evaluated from the compact
//! model file embedded in this crate: phenotype → rest shape and skeleton → "local-ref" pose →
//! linear blend skinning → COCO-style keypoints.
//!
//! Model frame: metres, +Z up, face toward −Y, +X = the character's left; ECON world = (x, z, −y).
//! The file (`assets/anny_default.npz`, written by `tools/anny/import_anny.py`) stores the
//! rest-shape offsets at the 360 corners of the 6-parameter anchor grid as a rank-135 basis
//! (int16/int32 rows quantised at 1e-7 m) with f64 corner coordinates, so the phenotype → basis
//! coefficient step is done in f64; see `nodes/body/README.md`.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, OnceLock};

use serde::Deserialize;

use crate::body::{labels_by_priority, BodyModel, BodyParams, FitPieces, KeypointSource, ModelKeypoint, PosedBody, Skinning};
use crate::npz::{Dim, Npz};
use crate::rigid::{left_jacobian_so3, mat_mul, mat_vec, nearest_rotation, rotation_from_rotvec, sub, transpose, Mat3, Rigid, IDENTITY3};
use crate::BodyModelError;

/// The compact model file, embedded so that the default needs no path and no network.
pub static EMBEDDED_MODEL_FILE: &[u8] = include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/assets/anny_default.npz"));
pub const MODEL_ID: &str = "anny-0.6.2-default-v1";
const N_PHENOTYPES: usize = 6;
/// Region priority for one-label-per-vertex meshes (first wins).
const LABEL_PRIORITY: &[&str] = &["eyes", "left_hand", "right_hand", "face", "mouth", "tongue", "left_foot", "right_foot", "head"];

/// The six exposed shape parameters, each in [0, 1] (age may go to −1/3 for newborns).
/// 0.5 everywhere is the neutral (about 12-year-old, 1.63 m) body; gender 0 = male, 1 = female.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnnyPhenotype {
    pub gender: f64,
    pub age: f64,
    pub muscle: f64,
    pub weight: f64,
    pub height: f64,
    pub proportions: f64,
}

impl Default for AnnyPhenotype {
    fn default() -> Self {
        AnnyPhenotype { gender: 0.5, age: 0.5, muscle: 0.5, weight: 0.5, height: 0.5, proportions: 0.5 }
    }
}

impl AnnyPhenotype {
    pub const NAMES: [&'static str; N_PHENOTYPES] = ["gender", "age", "muscle", "weight", "height", "proportions"];

    pub fn as_array(&self) -> [f64; N_PHENOTYPES] {
        [self.gender, self.age, self.muscle, self.weight, self.height, self.proportions]
    }

    /// From a name → value map; missing names stay 0.5, unknown names are an error.
    pub fn from_map(values: &BTreeMap<String, f64>) -> Result<Self, BodyModelError> {
        let mut out = [0.5; N_PHENOTYPES];
        for (name, &value) in values {
            let Some(i) = Self::NAMES.iter().position(|n| n == name) else {
                return Err(BodyModelError::InvalidParams(format!(
                    "unknown Anny phenotype `{name}` (known: {})",
                    Self::NAMES.join(", ")
                )));
            };
            if !value.is_finite() {
                return Err(BodyModelError::InvalidParams(format!("phenotype `{name}` is not finite")));
            }
            out[i] = value;
        }
        Ok(AnnyPhenotype { gender: out[0], age: out[1], muscle: out[2], weight: out[3], height: out[4], proportions: out[5] })
    }
}

/// Per-bone pose deltas in Anny's "local-ref" convention: a rotation about the bone head in
/// world-aligned axes; the root's translation is the world position of the pelvis joint.
#[derive(Debug, Clone, PartialEq)]
pub struct AnnyPose {
    pub bone_deltas: Vec<Rigid>,
}

/// Shape-dependent state: everything pose-independent, computed once per phenotype.
#[derive(Debug, Clone)]
pub struct AnnyRestState {
    pub phenotype: AnnyPhenotype,
    /// Coefficients of the shape basis rows.
    pub basis_coefficients: Vec<f64>,
    pub rest_vertices: Vec<[f32; 3]>,
    pub rest_bone_heads: Vec<[f64; 3]>,
    /// Rest orientation R_j of each bone (nearest rotation of its blended covariance matrix).
    pub rest_bone_orientations: Vec<Mat3>,
}

#[derive(Deserialize)]
struct Meta {
    format_version: u32,
    phenotypes: Vec<MetaPhenotype>,
    bone_labels: Vec<String>,
    bone_parents: Vec<i32>,
    keypoint_names: Vec<String>,
    region_names: Vec<String>,
    basis_step_m: f64,
    shape_rank: usize,
}

#[derive(Deserialize)]
struct MetaPhenotype {
    name: String,
    anchors: Vec<f64>,
}

/// The Anny model data, loaded from the compact file.
pub struct AnnyModel {
    anchors: Vec<Vec<f64>>,
    template_vertices: Vec<[f64; 3]>,
    triangles: Vec<[u32; 3]>,
    /// Corner index for each combination of anchor indices (row-major over the 6 parameters).
    n_corners: usize,
    rank: usize,
    corner_basis_coords: Vec<f64>,
    /// `rank` rows of `3·n_vertices` offsets, metres.
    basis: Vec<f32>,
    template_bone_heads: Vec<[f64; 3]>,
    corner_bone_head_offsets: Vec<f64>,
    bone_template_orientations: Vec<Mat3>,
    corner_bone_orientation_offsets: Vec<f64>,
    reference_orientations: Vec<Mat3>,
    bone_names: Vec<String>,
    bone_parents: Vec<i32>,
    influences: Vec<Vec<(u16, f32)>>,
    keypoint_names: Vec<String>,
    /// Sparse rows of the keypoint regressor: (vertex, weight).
    keypoint_regressor: Vec<Vec<(u32, f64)>>,
    region_names: Vec<String>,
    regions: Vec<Vec<u32>>,
    labels: (Vec<String>, Vec<u16>),
    /// The last few rest states by phenotype bits, newest last: a body fit with the shape
    /// fixed asks for the same phenotype every iteration (5–10 % of its time otherwise).
    rest_memo: Mutex<Vec<([u64; N_PHENOTYPES], Arc<AnnyRestState>)>>,
}

/// How many phenotypes [`AnnyModel`] remembers (a fit with free shape asks for one per
/// shape coordinate and iteration; those miss).
const REST_MEMO_LEN: usize = 4;

fn format_error(message: impl Into<String>) -> BodyModelError {
    BodyModelError::Format { source_name: "anny model file".into(), message: message.into() }
}

impl AnnyModel {
    /// The embedded default model, loaded once per process.
    pub fn embedded() -> Result<&'static AnnyModel, BodyModelError> {
        static MODEL: OnceLock<Result<AnnyModel, String>> = OnceLock::new();
        MODEL
            .get_or_init(|| AnnyModel::from_bytes(EMBEDDED_MODEL_FILE).map_err(|e| e.to_string()))
            .as_ref()
            .map_err(|e| format_error(e.clone()))
    }

    /// Loads a compact model file (the format `tools/anny/import_anny.py` writes).
    pub fn from_bytes(bytes: &[u8]) -> Result<AnnyModel, BodyModelError> {
        let mut npz = Npz::open(bytes, "anny model file")?;
        let meta: Meta = serde_json::from_slice(&npz.raw("meta.json")?)
            .map_err(|e| format_error(format!("meta.json: {e}")))?;
        if meta.format_version != 1 {
            return Err(format_error(format!("unsupported format version {}", meta.format_version)));
        }
        let names: Vec<&str> = meta.phenotypes.iter().map(|p| p.name.as_str()).collect();
        if names != AnnyPhenotype::NAMES {
            return Err(format_error(format!("phenotypes {names:?}, expected {:?}", AnnyPhenotype::NAMES)));
        }
        let anchors: Vec<Vec<f64>> = meta.phenotypes.iter().map(|p| p.anchors.clone()).collect();
        let n_corners: usize = anchors.iter().map(|a| a.len()).product();
        let n_bones = meta.bone_labels.len();
        if meta.bone_parents.len() != n_bones || meta.bone_parents.iter().enumerate().any(|(i, &p)| p >= i as i32 || (p < 0 && i > 0)) {
            return Err(format_error("bone parents must precede their children, with one root first"));
        }
        let rank = meta.shape_rank;

        let template = npz.f64s("template_vertices", &[Dim::Any, Dim::Exactly(3)])?;
        let n_vertices = template.shape[0];
        let template_vertices: Vec<[f64; 3]> = template.values.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let faces = npz.i64s("faces", &[Dim::Any, Dim::Exactly(3)])?;
        if faces.values.iter().any(|&v| v < 0 || v as usize >= n_vertices) {
            return Err(format_error("a face indexes past the vertices"));
        }
        let triangles = faces.values.chunks_exact(3).map(|c| [c[0] as u32, c[1] as u32, c[2] as u32]).collect();

        let corner_anchor_indices = npz.i64s("corner_anchor_indices", &[Dim::Exactly(n_corners), Dim::Exactly(N_PHENOTYPES)])?;
        // The importer enumerates corners row-major; check rather than trust.
        for (c, idx) in corner_anchor_indices.values.chunks_exact(N_PHENOTYPES).enumerate() {
            if corner_index(&anchors, idx.iter().map(|&i| i as usize)) != c {
                return Err(format_error("corners are not in row-major anchor order"));
            }
        }
        let corner_basis_coords = npz.f64s("corner_basis_coords", &[Dim::Exactly(n_corners), Dim::Exactly(rank)])?.values;

        let mut basis = vec![0f32; rank * 3 * n_vertices];
        for (rows_key, values_key) in [("basis_rows_i16", "basis_i16"), ("basis_rows_i32", "basis_i32")] {
            let rows = npz.i64s(rows_key, &[Dim::Any])?.values;
            let values = npz.f64s(values_key, &[Dim::Exactly(rows.len()), Dim::Exactly(3 * n_vertices)])?.values;
            for (k, &row) in rows.iter().enumerate() {
                if row < 0 || row as usize >= rank {
                    return Err(format_error(format!("{rows_key} names row {row} of a rank-{rank} basis")));
                }
                let dst = &mut basis[row as usize * 3 * n_vertices..(row as usize + 1) * 3 * n_vertices];
                for (d, &q) in dst.iter_mut().zip(&values[k * 3 * n_vertices..(k + 1) * 3 * n_vertices]) {
                    *d = (q * meta.basis_step_m) as f32;
                }
            }
        }

        let template_bone_heads = npz.f64s("template_bone_heads", &[Dim::Exactly(n_bones), Dim::Exactly(3)])?.values;
        let template_bone_heads = template_bone_heads.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let corner_bone_head_offsets =
            npz.f64s("corner_bone_head_offsets", &[Dim::Exactly(n_corners), Dim::Exactly(n_bones), Dim::Exactly(3)])?.values;
        let mats = |v: Vec<f64>| -> Vec<Mat3> {
            v.chunks_exact(9).map(|c| [[c[0], c[1], c[2]], [c[3], c[4], c[5]], [c[6], c[7], c[8]]]).collect()
        };
        let bone_template_orientations = mats(
            npz.f64s("bone_template_orientation_matrices", &[Dim::Exactly(n_bones), Dim::Exactly(3), Dim::Exactly(3)])?.values,
        );
        let corner_bone_orientation_offsets = npz
            .f64s(
                "corner_bone_orientation_offsets",
                &[Dim::Exactly(n_corners), Dim::Exactly(n_bones), Dim::Exactly(3), Dim::Exactly(3)],
            )?
            .values;
        let reference_orientations =
            mats(npz.f64s("reference_bone_orientations", &[Dim::Exactly(n_bones), Dim::Exactly(3), Dim::Exactly(3)])?.values);

        let bone_idx = npz.i64s("vertex_bone_indices", &[Dim::Exactly(n_vertices), Dim::Any])?;
        let n_slots = bone_idx.shape[1];
        let bone_w = npz.f64s("vertex_bone_weights", &[Dim::Exactly(n_vertices), Dim::Exactly(n_slots)])?.values;
        let mut influences = Vec::with_capacity(n_vertices);
        for v in 0..n_vertices {
            let mut list = Vec::with_capacity(n_slots);
            for k in 0..n_slots {
                let w = bone_w[v * n_slots + k];
                let j = bone_idx.values[v * n_slots + k];
                if w > 0.0 {
                    if j < 0 || j as usize >= n_bones {
                        return Err(format_error(format!("vertex {v} is skinned to bone {j}")));
                    }
                    list.push((j as u16, w as f32));
                }
            }
            influences.push(list);
        }

        let n_keypoints = meta.keypoint_names.len();
        let regressor = npz.f64s("coco_regressor", &[Dim::Exactly(n_keypoints), Dim::Exactly(n_vertices)])?.values;
        let keypoint_regressor = regressor
            .chunks_exact(n_vertices)
            .map(|row| row.iter().enumerate().filter(|(_, w)| **w != 0.0).map(|(v, &w)| (v as u32, w)).collect())
            .collect();

        let n_regions = meta.region_names.len();
        let masks = npz.i64s("region_masks", &[Dim::Exactly(n_regions), Dim::Exactly(n_vertices)])?.values;
        let regions: Vec<Vec<u32>> = masks
            .chunks_exact(n_vertices)
            .map(|row| row.iter().enumerate().filter(|(_, m)| **m != 0).map(|(v, _)| v as u32).collect())
            .collect();
        let mut priority: Vec<(&str, &[u32])> = Vec::new();
        for name in LABEL_PRIORITY {
            if let Some(i) = meta.region_names.iter().position(|n| n == name) {
                priority.push((*name, regions[i].as_slice()));
            }
        }
        let labels = labels_by_priority(n_vertices, &priority);

        Ok(AnnyModel {
            anchors,
            template_vertices,
            triangles,
            n_corners,
            rank,
            corner_basis_coords,
            basis,
            template_bone_heads,
            corner_bone_head_offsets,
            bone_template_orientations,
            corner_bone_orientation_offsets,
            reference_orientations,
            bone_names: meta.bone_labels,
            bone_parents: meta.bone_parents,
            influences,
            keypoint_names: meta.keypoint_names,
            keypoint_regressor,
            region_names: meta.region_names,
            regions,
            labels,
            rest_memo: Mutex::new(Vec::new()),
        })
    }

    pub fn n_bones(&self) -> usize {
        self.bone_names.len()
    }
    pub fn bone_names(&self) -> &[String] {
        &self.bone_names
    }
    pub fn keypoint_names(&self) -> &[String] {
        &self.keypoint_names
    }
    /// Reference orientations U_j: the bone frames of the zero pose (same for every shape).
    pub fn reference_orientations(&self) -> &[Mat3] {
        &self.reference_orientations
    }
    pub fn n_corners(&self) -> usize {
        self.n_corners
    }

    /// Weights of the anchor-grid corners for a phenotype: (corner, weight) with weight > 0.
    /// Per parameter, a piecewise-linear hat over its anchors (values clamped to the anchor
    /// range); a corner's weight is the product over the 6 parameters.
    pub fn corner_weights(&self, phenotype: &AnnyPhenotype) -> Vec<(usize, f64)> {
        let per_param: Vec<[(usize, f64); 2]> =
            phenotype.as_array().iter().zip(&self.anchors).map(|(&value, anchors)| hat_weights(value, anchors)).collect();
        let mut out = Vec::with_capacity(64);
        for combo in 0..(1usize << N_PHENOTYPES) {
            let mut weight = 1.0;
            let mut idx = [0usize; N_PHENOTYPES];
            for (p, pair) in per_param.iter().enumerate() {
                let (i, w) = pair[(combo >> p) & 1];
                weight *= w;
                idx[p] = i;
            }
            if weight != 0.0 {
                out.push((corner_index(&self.anchors, idx.into_iter()), weight));
            }
        }
        out
    }

    /// [`AnnyModel::rest_state`], remembered for the last few phenotypes (bit-exact keys, so
    /// a remembered state is the one the computation would give).
    pub fn shared_rest_state(&self, phenotype: &AnnyPhenotype) -> Result<Arc<AnnyRestState>, BodyModelError> {
        let key = phenotype.as_array().map(f64::to_bits);
        // A poisoned memo still holds only complete entries.
        let memo = || self.rest_memo.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(state) = memo().iter().find(|(k, _)| *k == key).map(|(_, s)| s.clone()) {
            return Ok(state);
        }
        let state = Arc::new(self.rest_state(phenotype)?);
        let mut entries = memo();
        if entries.len() >= REST_MEMO_LEN {
            entries.remove(0);
        }
        entries.push((key, state.clone()));
        Ok(state)
    }

    /// The pose-independent state of a phenotype: rest vertices, bone heads and orientations.
    pub fn rest_state(&self, phenotype: &AnnyPhenotype) -> Result<AnnyRestState, BodyModelError> {
        let corners = self.corner_weights(phenotype);
        let n_bones = self.n_bones();
        let mut coefficients = vec![0.0f64; self.rank];
        let mut heads = self.template_bone_heads.clone();
        let mut orientation_matrices = self.bone_template_orientations.clone();
        for &(corner, w) in &corners {
            let coords = &self.corner_basis_coords[corner * self.rank..(corner + 1) * self.rank];
            for (c, &k) in coefficients.iter_mut().zip(coords) {
                *c += w * k;
            }
            let head_offsets = &self.corner_bone_head_offsets[corner * n_bones * 3..(corner + 1) * n_bones * 3];
            for (h, o) in heads.iter_mut().zip(head_offsets.chunks_exact(3)) {
                h[0] += w * o[0];
                h[1] += w * o[1];
                h[2] += w * o[2];
            }
            let orient_offsets = &self.corner_bone_orientation_offsets[corner * n_bones * 9..(corner + 1) * n_bones * 9];
            for (m, o) in orientation_matrices.iter_mut().zip(orient_offsets.chunks_exact(9)) {
                for r in 0..3 {
                    for c in 0..3 {
                        m[r][c] += w * o[3 * r + c];
                    }
                }
            }
        }
        let n_values = 3 * self.template_vertices.len();
        let mut offsets = vec![0f32; n_values];
        // Four basis rows per pass over `offsets`: a quarter of the accumulator traffic.
        let rows: Vec<&[f32]> = self.basis.chunks_exact(n_values).collect();
        let mut r = 0;
        while r + 4 <= rows.len() {
            let c: [f32; 4] = std::array::from_fn(|k| coefficients[r + k] as f32);
            let (b0, b1, b2, b3) = (rows[r], rows[r + 1], rows[r + 2], rows[r + 3]);
            for (i, o) in offsets.iter_mut().enumerate() {
                *o += c[0] * b0[i] + c[1] * b1[i] + c[2] * b2[i] + c[3] * b3[i];
            }
            r += 4;
        }
        for (row, &c) in rows[r..].iter().zip(&coefficients[r..]) {
            let c = c as f32;
            for (o, &b) in offsets.iter_mut().zip(row.iter()) {
                *o += c * b;
            }
        }
        let rest_vertices = self
            .template_vertices
            .iter()
            .zip(offsets.chunks_exact(3))
            .map(|(t, o)| [(t[0] + o[0] as f64) as f32, (t[1] + o[1] as f64) as f32, (t[2] + o[2] as f64) as f32])
            .collect();
        let mut rest_bone_orientations = Vec::with_capacity(n_bones);
        for (j, m) in orientation_matrices.iter().enumerate() {
            rest_bone_orientations.push(nearest_rotation(m).ok_or_else(|| {
                BodyModelError::InvalidParams(format!("bone `{}` has a degenerate rest orientation for this phenotype", self.bone_names[j]))
            })?);
        }
        Ok(AnnyRestState {
            phenotype: *phenotype,
            basis_coefficients: coefficients,
            rest_vertices,
            rest_bone_heads: heads,
            rest_bone_orientations,
        })
    }

    /// A pose from per-bone rotation vectors (radians, world-aligned axes) and the root
    /// (pelvis) translation; unlisted bones keep the identity.
    pub fn pose_from_rotvecs(
        &self,
        rotvecs_rad: &BTreeMap<String, [f64; 3]>,
        root_translation_m: [f64; 3],
    ) -> Result<AnnyPose, BodyModelError> {
        let mut bone_deltas = vec![Rigid::IDENTITY; self.n_bones()];
        for (name, rotvec) in rotvecs_rad {
            let Some(j) = self.bone_names.iter().position(|b| b == name) else {
                return Err(BodyModelError::UnknownJoint { name: name.clone(), known: self.bone_names.join(", ") });
            };
            bone_deltas[j].rotation = rotation_from_rotvec(rotvec);
        }
        bone_deltas[0].translation = root_translation_m;
        Ok(AnnyPose { bone_deltas })
    }

    /// Posed world pose W_j of every bone ("local-ref" forward kinematics) and the skinning
    /// transforms T_j = W_j · P_j⁻¹ with P_j = [R_j | h_j] the rest pose.
    pub fn forward_kinematics(&self, rest: &AnnyRestState, pose: &AnnyPose) -> Result<(Vec<Rigid>, Vec<Rigid>), BodyModelError> {
        let n_bones = self.n_bones();
        if pose.bone_deltas.len() != n_bones {
            return Err(BodyModelError::InvalidParams(format!("pose has {} bones, the model {n_bones}", pose.bone_deltas.len())));
        }
        let u = &self.reference_orientations;
        let r = &rest.rest_bone_orientations;
        let h = &rest.rest_bone_heads;
        let mut world: Vec<Rigid> = Vec::with_capacity(n_bones);
        for j in 0..n_bones {
            let delta = &pose.bone_deltas[j];
            let m_j = mat_mul(&delta.rotation, &u[j]);
            let parent = self.bone_parents[j];
            let w_j = if parent < 0 {
                let ut = transpose(&u[j]);
                Rigid::new(mat_mul(&ut, &m_j), mat_vec(&ut, &delta.translation))
            } else {
                let p = parent as usize;
                let a_p = if self.bone_parents[p] < 0 { IDENTITY3 } else { mat_mul(&u[p], &transpose(&r[p])) };
                let dq = mat_vec(&a_p, &sub(&h[j], &h[p]));
                let upt = transpose(&u[p]);
                let local = Rigid::new(mat_mul(&upt, &m_j), mat_vec(&upt, &crate::rigid::add(&delta.translation, &dq)));
                world[p].compose(&local)
            };
            world.push(w_j);
        }
        let skinning = world
            .iter()
            .enumerate()
            .map(|(j, w)| {
                let rot = mat_mul(&w.rotation, &transpose(&r[j]));
                let t = sub(&w.translation, &mat_vec(&rot, &h[j]));
                Rigid::new(rot, t)
            })
            .collect();
        Ok((world, skinning))
    }

    /// Linear blend skinning of the rest vertices with per-bone transforms.
    pub fn skin(&self, rest_vertices: &[[f32; 3]], transforms: &[Rigid]) -> Vec<[f32; 3]> {
        let t32: Vec<[f32; 12]> = transforms
            .iter()
            .map(|t| {
                let m = t.to_3x4();
                let mut out = [0f32; 12];
                for r in 0..3 {
                    for c in 0..4 {
                        out[4 * r + c] = m[r][c] as f32;
                    }
                }
                out
            })
            .collect();
        rest_vertices
            .iter()
            .zip(&self.influences)
            .map(|(v, infl)| {
                let mut blend = [0f32; 12];
                for &(j, w) in infl {
                    let t = &t32[j as usize];
                    for k in 0..12 {
                        blend[k] += w * t[k];
                    }
                }
                [
                    blend[0] * v[0] + blend[1] * v[1] + blend[2] * v[2] + blend[3],
                    blend[4] * v[0] + blend[5] * v[1] + blend[6] * v[2] + blend[7],
                    blend[8] * v[0] + blend[9] * v[1] + blend[10] * v[2] + blend[11],
                ]
            })
            .collect()
    }

    /// COCO-style keypoints (see [`AnnyModel::keypoint_names`]) regressed from posed vertices.
    pub fn keypoints(&self, posed_vertices: &[[f32; 3]]) -> Vec<ModelKeypoint> {
        self.keypoint_regressor
            .iter()
            .zip(&self.keypoint_names)
            .map(|(row, name)| {
                let mut p = [0f64; 3];
                for &(v, w) in row {
                    let q = posed_vertices[v as usize];
                    p[0] += w * q[0] as f64;
                    p[1] += w * q[1] as f64;
                    p[2] += w * q[2] as f64;
                }
                ModelKeypoint { name: name.clone(), position_m: p }
            })
            .collect()
    }

    /// The pose-dependent part of the forward pass, for a cached rest state.
    pub fn pose_rest_state(&self, rest: &AnnyRestState, pose: &AnnyPose) -> Result<PosedBody, BodyModelError> {
        let (world, skinning) = self.forward_kinematics(rest, pose)?;
        let vertices = self.skin(&rest.rest_vertices, &skinning);
        let keypoints = self.keypoints(&vertices);
        Ok(PosedBody {
            vertices_in_model: vertices,
            joints_in_model: world.iter().map(|w| w.translation).collect(),
            joint_poses_in_model: world,
            skinning_transforms: skinning,
            keypoints,
        })
    }

    /// The skinning pieces of a rest state, for derivatives through LBS.
    pub fn skinning<'a>(&'a self, rest: &'a AnnyRestState) -> Skinning<'a> {
        Skinning {
            rest_vertices: &rest.rest_vertices,
            rest_joints: &rest.rest_bone_heads,
            joint_parents: &self.bone_parents,
            influences: &self.influences,
        }
    }
}

impl BodyModel for AnnyModel {
    fn model_id(&self) -> &str {
        MODEL_ID
    }
    fn joint_names(&self) -> &[String] {
        &self.bone_names
    }
    fn joint_parents(&self) -> &[i32] {
        &self.bone_parents
    }
    fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }
    fn n_vertices(&self) -> usize {
        self.template_vertices.len()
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
        AnnyPhenotype::NAMES.iter().map(|n| (n.to_string(), 0.5)).collect()
    }
    fn evaluate(&self, params: &BodyParams) -> Result<PosedBody, BodyModelError> {
        params.check_finite()?;
        if !params.expression.is_empty() {
            return Err(BodyModelError::InvalidParams("Anny has no expression coefficients".into()));
        }
        let phenotype = AnnyPhenotype::from_map(&params.shape)?;
        let rest = self.shared_rest_state(&phenotype)?;
        let pose = self.pose_from_rotvecs(&params.pose_rotvecs_rad, params.root_translation_m)?;
        self.pose_rest_state(&rest, &pose)
    }
    fn model_to_world(&self, p: [f64; 3]) -> [f64; 3] {
        [p[0], p[2], -p[1]]
    }
    fn fit_pieces(&self, params: &BodyParams) -> Result<FitPieces<'_>, BodyModelError> {
        params.check_finite()?;
        let phenotype = AnnyPhenotype::from_map(&params.shape)?;
        let rest = self.shared_rest_state(&phenotype)?;
        let pose = self.pose_from_rotvecs(&params.pose_rotvecs_rad, params.root_translation_m)?;
        let posed = self.pose_rest_state(&rest, &pose)?;
        // W_j = W_p · U_pᵀ · [Δ_j·U_j | …] ("local-ref"): Δ_j → Exp(δ)·Δ_j rotates the subtree by
        // W_p.R·U_pᵀ·δ about W_j's origin (U_0ᵀ·δ for the root), and Exp(θ + dθ) =
        // Exp(J_l(θ)·dθ)·Exp(θ).
        let u = &self.reference_orientations;
        let twist_jacobians = (0..self.n_bones())
            .map(|j| {
                let theta = params.pose_rotvecs_rad.get(&self.bone_names[j]).copied().unwrap_or([0.0; 3]);
                let frame = match self.bone_parents[j] {
                    p if p < 0 => transpose(&u[j]),
                    p => mat_mul(&posed.joint_poses_in_model[p as usize].rotation, &transpose(&u[p as usize])),
                };
                mat_mul(&frame, &left_jacobian_so3(&theta))
            })
            .collect();
        let keypoint_sources =
            self.keypoint_regressor.iter().map(|row| KeypointSource::Vertices(row.clone())).collect();
        Ok(FitPieces {
            posed,
            skinned_rest_vertices: rest.rest_vertices.clone(),
            rest_joints: rest.rest_bone_heads.clone(),
            influences: &self.influences,
            joint_parents: &self.bone_parents,
            twist_jacobians,
            translation_jacobian: transpose(&u[0]),
            keypoint_sources,
        })
    }
}

/// Index of a corner from its per-parameter anchor indices (row-major, first parameter slowest).
fn corner_index(anchors: &[Vec<f64>], idx: impl Iterator<Item = usize>) -> usize {
    let mut index = 0;
    for (a, i) in anchors.iter().zip(idx) {
        index = index * a.len() + i;
    }
    index
}

/// Hat weights of `value` over sorted anchors: two (anchor index, weight) pairs.
/// k = clamp(searchsorted_left(anchors, value), 1, n−1), α = (value − a[k−1]) / (a[k] − a[k−1]).
fn hat_weights(value: f64, anchors: &[f64]) -> [(usize, f64); 2] {
    let n = anchors.len();
    let value = value.clamp(anchors[0], anchors[n - 1]);
    let left = anchors.iter().position(|&a| a >= value).unwrap_or(n);
    let k = left.clamp(1, n - 1);
    let alpha = (value - anchors[k - 1]) / (anchors[k] - anchors[k - 1]);
    [(k - 1, 1.0 - alpha), (k, alpha)]
}
