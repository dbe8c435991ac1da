//! Anny's twist Jacobians (the fitter's analytic pose derivatives): a small change of a bone's
//! rotation vector moves the posed vertices as `FitPieces::vertex_displacements` predicts, and
//! a change of the root translation moves every vertex by `translation_jacobian`.

use std::collections::BTreeMap;

use econ_body::rigid::mat_vec;
use econ_body::{AnnyModel, BodyModel, BodyParams};

#[test]
fn anny_twist_jacobians_predict_vertex_motion() {
    let model = AnnyModel::embedded().unwrap();
    let mut params = BodyParams::default();
    params.pose_rotvecs_rad = BTreeMap::from([
        ("root".to_string(), [0.1, 0.2, -0.3]),
        ("upperarm01.L".to_string(), [0.3, -0.8, 0.2]),
        ("lowerarm01.L".to_string(), [0.0, 0.6, 0.4]),
        ("upperleg01.R".to_string(), [-0.2, 0.1, 0.1]),
    ]);
    params.root_translation_m = [0.05, -0.02, 0.9];
    let pieces = model.fit_pieces(&params).unwrap();
    let names = model.joint_names();
    let h = 1e-4;
    for bone in ["root", "upperarm01.L", "lowerarm01.L", "spine03", "upperleg01.R"] {
        let j = names.iter().position(|n| n == bone).unwrap();
        for axis in 0..3 {
            let mut d_theta = [0.0; 3];
            d_theta[axis] = 1.0;
            let predicted = pieces.vertex_displacements(j, d_theta);
            let (mut plus, mut minus) = (params.clone(), params.clone());
            plus.pose_rotvecs_rad.entry(bone.to_string()).or_insert([0.0; 3])[axis] += h;
            minus.pose_rotvecs_rad.entry(bone.to_string()).or_insert([0.0; 3])[axis] -= h;
            let vp = model.evaluate(&plus).unwrap().vertices_in_model;
            let vm = model.evaluate(&minus).unwrap().vertices_in_model;
            let mut worst = 0.0f64;
            let mut largest = 0.0f64;
            for v in 0..vp.len() {
                for c in 0..3 {
                    let numeric = (vp[v][c] as f64 - vm[v][c] as f64) / (2.0 * h);
                    worst = worst.max((numeric - predicted[v][c]).abs());
                    largest = largest.max(predicted[v][c].abs());
                }
            }
            // f32 vertices: ~1e-7 m of rounding over a 2e-4 step is 5e-4 m/rad.
            assert!(largest > 0.05, "{bone} axis {axis}: nothing moves");
            assert!(worst < 2e-3, "{bone} axis {axis}: worst error {worst} m/rad (largest motion {largest})");
        }
    }
    let posed = model.evaluate(&params).unwrap().vertices_in_model;
    let mut moved = params.clone();
    moved.root_translation_m[1] += 0.01;
    let shifted = model.evaluate(&moved).unwrap().vertices_in_model;
    let expected = mat_vec(&pieces.translation_jacobian, &[0.0, 0.01, 0.0]);
    for (a, b) in posed.iter().zip(&shifted).step_by(97) {
        for c in 0..3 {
            assert!(((b[c] - a[c]) as f64 - expected[c]).abs() < 1e-6);
        }
    }
}
