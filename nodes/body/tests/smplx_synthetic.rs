//! SMPL-X evaluation on small synthetic `.npz` files with the real key names and layout
//! (no SMPL-X data is ever shipped): a 3-joint chain whose posed vertices, joints and pose
//! correctives are computed by hand below, and files with a missing key or a wrong shape.

mod support;

use std::collections::BTreeMap;

use econ_body::{BodyModelError, SmplxModel, SmplxParams};
use support::npz::{f64_npy, npy, npz};

const N_VERTICES: usize = 4;
const N_JOINTS: usize = 3;

/// A 3-joint chain along +x: joints regressed from vertices 0, 1, 2; vertex 3 is skinned half to
/// joint 1 and half to joint 2. Shape component 0 moves vertices 2 and 3 by +0.5 x, expression
/// component 0 moves vertex 3 by +0.1 y, and one pose corrective moves vertex 3 by 0.3·(R₁ − I)₀₀ in z.
fn chain_members() -> Vec<(&'static str, Vec<u8>)> {
    let v_template = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 2.0, 0.0, 0.0, 2.0, 1.0, 0.0];
    let mut shapedirs = vec![0.0; N_VERTICES * 3 * 2];
    let sd = |v: usize, c: usize, k: usize| (v * 3 + c) * 2 + k;
    shapedirs[sd(2, 0, 0)] = 0.5;
    shapedirs[sd(3, 0, 0)] = 0.5;
    shapedirs[sd(3, 1, 1)] = 0.1;
    let n_pose = 9 * (N_JOINTS - 1);
    let mut posedirs = vec![0.0; N_VERTICES * 3 * n_pose];
    posedirs[(3 * 3 + 2) * n_pose] = 0.3;
    let mut j_regressor = vec![0.0; N_JOINTS * N_VERTICES];
    for j in 0..N_JOINTS {
        j_regressor[j * N_VERTICES + j] = 1.0;
    }
    let weights = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.5, 0.5];
    let kintree: Vec<u8> = [u32::MAX, 0, 1, 0, 1, 2].iter().flat_map(|v| v.to_le_bytes()).collect();
    let faces: Vec<u8> = [0i32, 1, 3, 1, 2, 3].iter().flat_map(|v| v.to_le_bytes()).collect();
    vec![
        ("v_template", f64_npy(&[N_VERTICES, 3], &v_template)),
        ("f", npy("<i4", &[2, 3], faces)),
        ("shapedirs", f64_npy(&[N_VERTICES, 3, 2], &shapedirs)),
        ("posedirs", f64_npy(&[N_VERTICES, 3, n_pose], &posedirs)),
        ("J_regressor", f64_npy(&[N_JOINTS, N_VERTICES], &j_regressor)),
        ("weights", f64_npy(&[N_VERTICES, N_JOINTS], &weights)),
        ("kintree_table", npy("<u4", &[2, N_JOINTS], kintree)),
    ]
}

#[test]
fn a_three_joint_chain_matches_hand_computed_lbs_and_pose_correctives() {
    let model = SmplxModel::from_npz_bytes(&npz(&chain_members()), "chain.npz").unwrap();
    let quarter_turn = std::f64::consts::FRAC_PI_2;
    let mut params = SmplxParams::default();
    params.body.shape = BTreeMap::from([("beta0".to_string(), 1.0)]);
    params.body.expression = BTreeMap::from([("expr0".to_string(), 1.0)]);
    params.body.pose_rotvecs_rad =
        BTreeMap::from([("joint1".to_string(), [0.0, 0.0, quarter_turn]), ("joint2".to_string(), [0.0, 0.0, quarter_turn])]);
    params.body.root_translation_m = [0.0, 0.0, 1.0];
    let posed = model.evaluate_smplx(&params).unwrap();

    // By hand: shaped v = (0,0,0), (1,0,0), (2.5,0,0), (2.5,1.1,0); joints (0,0,0), (1,0,0), (2.5,0,0).
    // Corrective: (R₁ − I)₀₀ = cos 90° − 1 = −1 → v3.z = −0.3.
    // A₁ p = Rz90 p + (1,−1,0); A₂ p = Rz180 p + (3.5,1.5,0); transl (0,0,1).
    let expected_vertices = [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.5, 1.0], [0.45, 0.95, 0.7]];
    let expected_joints = [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.5, 1.0]];
    // SMPL-X's Rodrigues adds 1e-8 to each rotation-vector component before taking the angle,
    // which tilts each rotation by ~1e-8 rad; with lever arms ≤ 3 m and f32 output, 1e-6 m.
    let tolerance_m = 1e-6;
    for (v, (got, want)) in posed.vertices_in_model.iter().zip(&expected_vertices).enumerate() {
        for c in 0..3 {
            assert!((got[c] as f64 - want[c]).abs() < tolerance_m, "vertex {v}: {got:?} vs {want:?}");
        }
    }
    for (j, (got, want)) in posed.joints_in_model.iter().zip(&expected_joints).enumerate() {
        for c in 0..3 {
            assert!((got[c] - want[c]).abs() < tolerance_m, "joint {j}: {got:?} vs {want:?}");
        }
    }
}

#[test]
fn the_zero_pose_returns_the_shaped_template_plus_translation() {
    let model = SmplxModel::from_npz_bytes(&npz(&chain_members()), "chain.npz").unwrap();
    let mut params = SmplxParams::default();
    params.body.root_translation_m = [0.5, -1.0, 2.0];
    let posed = model.evaluate_smplx(&params).unwrap();
    let template = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [2.0, 1.0, 0.0]];
    for (got, t) in posed.vertices_in_model.iter().zip(&template) {
        for c in 0..3 {
            // Zero rotation vectors give exactly the identity (axis 0/angle = 0); f32 output.
            assert!((got[c] as f64 - (t[c] + params.body.root_translation_m[c])).abs() < 1e-7);
        }
    }
}

#[test]
fn a_file_without_posedirs_is_an_error_naming_the_key() {
    let members: Vec<_> = chain_members().into_iter().filter(|(k, _)| *k != "posedirs").collect();
    let err = SmplxModel::from_npz_bytes(&npz(&members), "chain.npz").err().unwrap();
    assert!(matches!(&err, BodyModelError::MissingKey { key, .. } if key == "posedirs"), "{err}");
    assert!(err.to_string().contains("posedirs"));
}

#[test]
fn a_j_regressor_of_the_wrong_shape_is_an_error_naming_the_key() {
    let mut members = chain_members();
    for (key, bytes) in members.iter_mut() {
        if *key == "J_regressor" {
            *bytes = f64_npy(&[N_JOINTS + 1, N_VERTICES], &vec![0.25; (N_JOINTS + 1) * N_VERTICES]);
        }
    }
    let err = SmplxModel::from_npz_bytes(&npz(&members), "chain.npz").err().unwrap();
    assert!(matches!(&err, BodyModelError::WrongShape { key, .. } if key == "J_regressor"), "{err}");
    assert!(err.to_string().contains("J_regressor"), "{err}");
}

#[test]
fn an_unknown_joint_name_is_an_error() {
    let model = SmplxModel::from_npz_bytes(&npz(&chain_members()), "chain.npz").unwrap();
    let mut params = SmplxParams::default();
    params.body.pose_rotvecs_rad.insert("left_elbow".into(), [0.1, 0.0, 0.0]);
    assert!(matches!(model.evaluate_smplx(&params), Err(BodyModelError::UnknownJoint { .. })));
}

/// The fitter's twist Jacobians: a small change of a joint's rotation vector moves the posed
/// vertices as `FitPieces::vertex_displacements` predicts (central differences of the forward
/// pass). Joint 2 and the root translation only: the chain's pose corrective depends on joint
/// 1, and the fitter leaves the correctives' own derivative out (documented on `FitPieces`).
#[test]
fn smplx_twist_jacobians_predict_vertex_motion() {
    use econ_body::{BodyModel, BodyParams};
    let model = SmplxModel::from_npz_bytes(&npz(&chain_members()), "chain.npz").unwrap();
    let mut params = BodyParams::default();
    params.pose_rotvecs_rad = BTreeMap::from([("joint1".to_string(), [0.2, -0.1, 0.7]), ("joint2".to_string(), [0.3, 0.4, -0.5])]);
    params.root_translation_m = [0.1, 0.2, 0.3];
    let pieces = model.fit_pieces(&params).unwrap();
    let h = 1e-4;
    for axis in 0..3 {
        let mut d_theta = [0.0; 3];
        d_theta[axis] = 1.0;
        let predicted = pieces.vertex_displacements(2, d_theta);
        let (mut plus, mut minus) = (params.clone(), params.clone());
        plus.pose_rotvecs_rad.get_mut("joint2").unwrap()[axis] += h;
        minus.pose_rotvecs_rad.get_mut("joint2").unwrap()[axis] -= h;
        let (vp, vm) = (model.evaluate(&plus).unwrap().vertices_in_model, model.evaluate(&minus).unwrap().vertices_in_model);
        for v in 0..vp.len() {
            for c in 0..3 {
                let numeric = (vp[v][c] as f64 - vm[v][c] as f64) / (2.0 * h);
                // f32 vertices: 1e-7 m of rounding over a 2e-4 step.
                assert!((numeric - predicted[v][c]).abs() < 2e-3, "axis {axis} vertex {v}: {numeric} vs {}", predicted[v][c]);
            }
        }
    }
    assert_eq!(pieces.translation_jacobian, econ_body::rigid::IDENTITY3);
    assert_eq!(pieces.keypoint_sources.len(), pieces.posed.keypoints.len());
}
