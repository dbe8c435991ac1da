//! `body.perturb`'s algorithm: a body estimator's error simulated on a ground-truth Anny body —
//! seeded rotation noise on every major joint, phenotype noise, a translation and a scale offset.

use std::collections::BTreeMap;

use econ_body::body::{posed_mesh, to_frame, BodyModel};
use econ_body::rigid::mat_vec;
use econ_body::{AnnyModel, Body};
use econ_types::Mesh;

use crate::pose::compose_rotvecs;
use crate::rng::SplitMix64;
use crate::SynthError;

/// How much error to simulate (defaults: a good single-image regressor).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerturbOptions {
    pub seed: u64,
    /// Mean rotation error per joint, degrees (each joint's angle is uniform in [0.5, 1.5]×).
    pub joint_noise_deg: f64,
    /// Half-width of the uniform noise added to each phenotype value (values in [0, 1]).
    pub shape_noise: f64,
    /// Length of the random translation in the image plane (world x, y), metres.
    pub translation_m: f64,
    /// Largest depth (world z) translation, metres: the shift is uniform in ±this. 0 by
    /// default: under ECON's orthographic camera an estimator's depth is a gauge, not an error
    /// (regressors output a weak-perspective camera s, tx, ty; ECON's `trans` has z = 0), and
    /// no stage can observe or correct it.
    pub depth_translation_m: f64,
    /// Half-width of the uniform relative scale error.
    pub scale_noise: f64,
}

impl Default for PerturbOptions {
    fn default() -> Self {
        PerturbOptions { seed: 0, joint_noise_deg: 5.0, shape_noise: 0.03, translation_m: 0.015, depth_translation_m: 0.0, scale_noise: 0.01 }
    }
}

/// Bones whose rotation an estimator gets wrong: the SMPL-like main joints (Anny splits limbs
/// and spine into several bones; perturbing every one would compound the error along chains).
fn is_major_bone(name: &str) -> bool {
    [
        "root", "spine03", "neck02", "head", "upperarm01.L", "upperarm01.R", "lowerarm01.L", "lowerarm01.R", "wrist.L",
        "wrist.R", "upperleg01.L", "upperleg01.R", "lowerleg01.L", "lowerleg01.R", "foot.L", "foot.R",
    ]
    .contains(&name)
}

/// The perturbed body, its posed mesh (world frame, region labels).
pub fn perturb_body(gt: &Body, options: &PerturbOptions) -> Result<(Body, Mesh), SynthError> {
    let model = AnnyModel::embedded().map_err(|e| SynthError::Model(e.to_string()))?;
    if gt.model_id != model.model_id() {
        return Err(SynthError::Invalid(format!("body.perturb needs an Anny body, got model `{}`", gt.model_id)));
    }
    for (name, value) in [
        ("joint_noise_deg", options.joint_noise_deg),
        ("shape_noise", options.shape_noise),
        ("translation_m", options.translation_m),
        ("depth_translation_m", options.depth_translation_m),
        ("scale_noise", options.scale_noise),
    ] {
        if !(value.is_finite() && value >= 0.0) {
            return Err(SynthError::Invalid(format!("{name} must be finite and ≥ 0, got {value}")));
        }
    }
    if options.scale_noise >= 0.5 {
        return Err(SynthError::Invalid("scale_noise must be < 0.5".into()));
    }
    let mut params = gt.params.clone();
    let mut rng = SplitMix64::new(options.seed, 0xB0D7);
    // Joints in the model's order (not the map's), so the draw order is fixed.
    let mut pose: BTreeMap<String, [f64; 3]> = params.pose_rotvecs_rad.clone();
    for bone in model.bone_names() {
        let axis = rng.unit_vector();
        let angle_rad = options.joint_noise_deg.to_radians() * rng.range(0.5, 1.5);
        if !is_major_bone(bone) {
            continue;
        }
        let noise = axis.map(|a| a * angle_rad);
        let current = pose.get(bone.as_str()).copied().unwrap_or([0.0; 3]);
        pose.insert(bone.clone(), compose_rotvecs(noise, current));
    }
    params.pose_rotvecs_rad = pose;
    let mut shape = BTreeMap::new();
    for (name, default) in model.shape_defaults() {
        let value = params.shape.get(&name).copied().unwrap_or(default);
        shape.insert(name, (value + rng.signed() * options.shape_noise).clamp(0.0, 1.0));
    }
    params.shape = shape;
    // Translation: a random direction in the image plane (the xy part of a random 3D
    // direction, so the draw order is that of version 1), then a depth shift drawn last.
    let direction = rng.unit_vector();
    let planar_norm = direction[0].hypot(direction[1]);
    let planar = if planar_norm > 1e-12 { [direction[0] / planar_norm, direction[1] / planar_norm] } else { [1.0, 0.0] };
    params.scale *= 1.0 + rng.signed() * options.scale_noise;
    let depth_m = rng.signed() * options.depth_translation_m;
    let shift_world_aligned = [planar[0] * options.translation_m, planar[1] * options.translation_m, depth_m];
    let shift_in_model = [shift_world_aligned[0], -shift_world_aligned[2], shift_world_aligned[1]];
    let u0 = model.reference_orientations()[0];
    let extra = mat_vec(&u0, &shift_in_model);
    for a in 0..3 {
        params.root_translation_m[a] += extra[a];
    }
    let posed = model.evaluate(&params).map_err(|e| SynthError::Invalid(e.to_string()))?;
    let mesh = posed_mesh(model, &posed, gt.frame, params.scale);
    let body = Body {
        model_id: gt.model_id.clone(),
        joints_m: posed.joints_in_model.iter().map(|&j| to_frame(model, j, gt.frame, params.scale)).collect(),
        params,
        left_hand_pca: Vec::new(),
        right_hand_pca: Vec::new(),
        flat_hand_mean: false,
        frame: gt.frame,
        joint_names: model.joint_names().to_vec(),
        joint_parents: model.joint_parents().to_vec(),
    };
    Ok((body, mesh))
}
