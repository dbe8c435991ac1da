//! The built-in pose library (Anny "local-ref" rotation vectors, radians, model frame: +x the
//! character's left, +y backward, +z up) and seeded sampling around it.

use std::collections::BTreeMap;

use econ_body::rigid::{mat_mul, rotation_from_rotvec, Mat3};

use crate::rng::SplitMix64;

/// Names of the built-in poses, in a fixed order.
pub const POSE_NAMES: [&str; 5] = ["standing", "walking", "arms_crossed", "sitting", "dance"];

/// Joints that sampled poses perturb, with the per-axis range in radians.
const SAMPLED_JOINTS: [(&str, f64); 14] = [
    ("spine03", 0.12),
    ("neck02", 0.15),
    ("head", 0.2),
    ("upperarm01.L", 0.35),
    ("upperarm01.R", 0.35),
    ("lowerarm01.L", 0.3),
    ("lowerarm01.R", 0.3),
    ("upperleg01.L", 0.15),
    ("upperleg01.R", 0.15),
    ("lowerleg01.L", 0.15),
    ("lowerleg01.R", 0.15),
    ("wrist.L", 0.3),
    ("wrist.R", 0.3),
    ("spine05", 0.08),
];

fn deg(d: f64) -> f64 {
    d.to_radians()
}

/// The rotation vector (axis · angle, radians) of a rotation matrix.
pub fn rotvec_from_rotation(r: &Mat3) -> [f64; 3] {
    let trace = r[0][0] + r[1][1] + r[2][2];
    let cos = ((trace - 1.0) / 2.0).clamp(-1.0, 1.0);
    let angle = cos.acos();
    let v = [r[2][1] - r[1][2], r[0][2] - r[2][0], r[1][0] - r[0][1]];
    if angle < 1e-9 {
        return [v[0] / 2.0, v[1] / 2.0, v[2] / 2.0];
    }
    if angle > std::f64::consts::PI - 1e-6 {
        // Near 180°: the axis is the column of R + I with the largest norm.
        let mut best = [0.0; 3];
        let mut best_norm = -1.0;
        for c in 0..3 {
            let col = [r[0][c] + if c == 0 { 1.0 } else { 0.0 }, r[1][c] + if c == 1 { 1.0 } else { 0.0 }, r[2][c] + if c == 2 { 1.0 } else { 0.0 }];
            let n = (col[0] * col[0] + col[1] * col[1] + col[2] * col[2]).sqrt();
            if n > best_norm {
                best_norm = n;
                best = col;
            }
        }
        return best.map(|x| x / best_norm * angle);
    }
    let s = angle / (2.0 * angle.sin());
    v.map(|x| x * s)
}

/// `rotvec(R(a) · R(b))`: rotation `b` followed by `a`.
pub fn compose_rotvecs(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    rotvec_from_rotation(&mat_mul(&rotation_from_rotvec(&a), &rotation_from_rotvec(&b)))
}

/// The named built-in pose, or `None` for an unknown name (`kneeling` is an alias of `sitting`).
pub fn library_pose(name: &str) -> Option<BTreeMap<String, [f64; 3]>> {
    let mut p: BTreeMap<String, [f64; 3]> = BTreeMap::new();
    let mut set = |bone: &str, v: [f64; 3]| {
        p.insert(bone.to_string(), v);
    };
    match name {
        "standing" => {
            set("upperarm01.L", [0.0, deg(22.0), 0.0]);
            set("upperarm01.R", [0.0, deg(-22.0), 0.0]);
            set("lowerarm01.L", [deg(-12.0), 0.0, 0.0]);
            set("lowerarm01.R", [deg(-12.0), 0.0, 0.0]);
        }
        "walking" => {
            set("upperleg01.L", [deg(-25.0), 0.0, 0.0]);
            set("lowerleg01.L", [deg(10.0), 0.0, 0.0]);
            set("upperleg01.R", [deg(18.0), 0.0, 0.0]);
            set("lowerleg01.R", [deg(35.0), 0.0, 0.0]);
            set("upperarm01.L", [deg(22.0), deg(25.0), 0.0]);
            set("upperarm01.R", [deg(-25.0), deg(-25.0), 0.0]);
            set("lowerarm01.L", [deg(-15.0), 0.0, 0.0]);
            set("lowerarm01.R", [deg(-35.0), 0.0, 0.0]);
            set("root", [0.0, 0.0, deg(-8.0)]);
        }
        "arms_crossed" => {
            // Upper arms down and forward, forearms yawed across the chest, the left one over
            // the right (wrists just past the midline; checked on the rendered body).
            set("upperarm01.L", compose_rotvecs([deg(-35.0), 0.0, 0.0], [0.0, deg(22.0), 0.0]));
            set("upperarm01.R", compose_rotvecs([deg(-35.0), 0.0, 0.0], [0.0, deg(-22.0), 0.0]));
            set("lowerarm01.L", compose_rotvecs([0.0, 0.0, deg(-105.0)], [deg(-30.0), 0.0, 0.0]));
            set("lowerarm01.R", compose_rotvecs([0.0, 0.0, deg(105.0)], [deg(-12.0), 0.0, 0.0]));
        }
        "sitting" | "kneeling" => {
            set("upperleg01.L", [deg(-80.0), 0.0, deg(-6.0)]);
            set("upperleg01.R", [deg(-80.0), 0.0, deg(6.0)]);
            set("lowerleg01.L", [deg(85.0), 0.0, 0.0]);
            set("lowerleg01.R", [deg(85.0), 0.0, 0.0]);
            set("upperarm01.L", [deg(-25.0), deg(25.0), 0.0]);
            set("upperarm01.R", [deg(-25.0), deg(-25.0), 0.0]);
            set("lowerarm01.L", [deg(-45.0), 0.0, 0.0]);
            set("lowerarm01.R", [deg(-45.0), 0.0, 0.0]);
            set("spine03", [deg(-8.0), 0.0, 0.0]);
        }
        "dance" => {
            set("upperarm01.L", [0.0, deg(-95.0), 0.0]);
            set("lowerarm01.L", [0.0, deg(-25.0), 0.0]);
            set("upperarm01.R", [deg(-20.0), deg(-20.0), 0.0]);
            set("lowerarm01.R", [deg(-70.0), 0.0, 0.0]);
            set("upperleg01.R", [deg(-10.0), deg(20.0), 0.0]);
            set("lowerleg01.R", [deg(30.0), 0.0, 0.0]);
            set("spine03", [0.0, deg(6.0), deg(8.0)]);
            set("root", [0.0, 0.0, deg(15.0)]);
        }
        _ => return None,
    }
    Some(p)
}

/// A pose: the library pose `base` (sampled from the seed when `None`), each major joint
/// perturbed by up to `jitter` (1 = the per-joint ranges above), and a root yaw in
/// ±`max_yaw_rad`.
pub fn sampled_pose(rng: &mut SplitMix64, base: &str, jitter: f64, max_yaw_rad: f64) -> BTreeMap<String, [f64; 3]> {
    let mut pose = library_pose(base).unwrap_or_default();
    for (bone, range) in SAMPLED_JOINTS {
        let noise = [rng.signed() * range * jitter, rng.signed() * range * jitter, rng.signed() * range * jitter];
        let current = pose.get(bone).copied().unwrap_or([0.0; 3]);
        pose.insert(bone.to_string(), compose_rotvecs(noise, current));
    }
    let yaw = [0.0, 0.0, rng.signed() * max_yaw_rad];
    let root = pose.get("root").copied().unwrap_or([0.0; 3]);
    pose.insert("root".to_string(), compose_rotvecs(yaw, root));
    pose
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotvec_round_trips_through_the_matrix() {
        for v in [[0.3, -0.2, 0.5], [0.0, 0.0, 0.0], [1e-12, 0.0, 0.0], [0.0, 3.0, 0.1]] {
            let back = rotvec_from_rotation(&rotation_from_rotvec(&v));
            for a in 0..3 {
                // f64 round trip of well-conditioned rotations: 1e-9 rad.
                assert!((back[a] - v[a]).abs() < 1e-9, "{v:?} -> {back:?}");
            }
        }
    }

    #[test]
    fn every_library_pose_name_is_known() {
        for name in POSE_NAMES {
            assert!(library_pose(name).is_some(), "{name}");
        }
        assert!(library_pose("flying").is_none());
    }
}
