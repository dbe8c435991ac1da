//! The analytic gradient of every loss term against central differences of the same function
//! (correspondences fixed), on an Anny body fitted to renders of a differently posed one.

use econ_body::body::{posed_mesh, BodyFrame};
use econ_body::{AnnyModel, BodyModel, BodyParams};
use econ_fit::fit::{default_body_joints, FitOptions, FreeParams, Problem};
use econ_fit::objective::{LandmarkTarget, ObjectiveOptions, Observations};
use econ_render::{Camera, View};

fn world_params(scale: f64) -> BodyParams {
    BodyParams { scale, ..Default::default() }
}

/// A target body (the "person") and a start body differing in pose, translation and scale.
fn bodies() -> (BodyParams, BodyParams) {
    let mut target = world_params(1.05);
    target.pose_rotvecs_rad.insert("upperarm01.L".into(), [0.1, -0.6, 0.3]);
    target.pose_rotvecs_rad.insert("upperarm01.R".into(), [0.2, 0.7, -0.2]);
    target.pose_rotvecs_rad.insert("upperleg01.L".into(), [0.15, 0.0, -0.1]);
    target.pose_rotvecs_rad.insert("lowerarm01.R".into(), [0.0, 0.5, 0.2]);
    target.root_translation_m = [0.0, 0.0, -0.05];
    let mut start = target.clone();
    start.pose_rotvecs_rad.insert("upperarm01.L".into(), [0.05, -0.5, 0.35]);
    start.pose_rotvecs_rad.insert("lowerarm01.R".into(), [0.1, 0.4, 0.1]);
    start.pose_rotvecs_rad.insert("spine03".into(), [0.05, 0.02, 0.03]);
    start.root_translation_m = [0.02, -0.01, -0.04];
    start.scale = 1.03;
    (target, start)
}

#[test]
fn every_term_matches_central_differences() {
    let model = AnnyModel::embedded().unwrap();
    let (target, start) = bodies();
    let posed = model.evaluate(&target).unwrap();
    let mesh = posed_mesh(model, &posed, BodyFrame::World, target.scale);
    let n_px = 192;
    let camera = Camera::orthographic(n_px);
    let front = econ_render::render_cpu(&mesh, &camera, View::Front);
    let back = econ_render::render_cpu(&mesh, &camera, View::Back);
    let landmarks: Vec<LandmarkTarget> = posed
        .keypoints
        .iter()
        .enumerate()
        .take(17)
        .map(|(k, kp)| {
            let w = econ_body::body::to_frame(model, kp.position_m, BodyFrame::World, target.scale);
            let px = econ_body::crop_pixel_of_world(w, n_px);
            LandmarkTarget { keypoint: k, pixel: [px[0] + 1.3, px[1] - 0.7], confidence: 0.5 + 0.5 * (k % 2) as f64 }
        })
        .collect();
    let obs = Observations::new(&front.normal, &back.normal, &front.mask, landmarks).unwrap();
    let names = model.joint_names();
    let joints: Vec<usize> = default_body_joints(model).iter().map(|j| names.iter().position(|n| n == j).unwrap()).collect();
    let free = FreeParams { joints, translation: true, scale: true, shape: Vec::new() };
    let terms_to_check: [(&str, fn(&mut ObjectiveOptions)); 7] = [
        ("normal, targets following the projection", |o| {
            o.silhouette_weight = 0.0;
            o.landmark_weight = 0.0;
            o.normal_targets_follow_projection = true;
        }),
        ("normal, targets fixed at the start pixel", |o| {
            o.silhouette_weight = 0.0;
            o.landmark_weight = 0.0;
            o.normal_targets_follow_projection = false;
        }),
        ("silhouette", |o| {
            o.normal_weight = 0.0;
            o.landmark_weight = 0.0;
            o.silhouette_fill_weight = 0.7;
        }),
        ("landmarks", |o| {
            o.normal_weight = 0.0;
            o.silhouette_weight = 0.0;
        }),
        ("landmarks, smoothed over 6 px", |o| {
            o.normal_weight = 0.0;
            o.silhouette_weight = 0.0;
            o.landmark_smoothing_px = 6.0;
        }),
        ("prior", |o| {
            o.normal_weight = 0.0;
            o.silhouette_weight = 0.0;
            o.landmark_weight = 0.0;
            o.prior_weight = 0.3;
        }),
        ("shape prior", |o| {
            o.normal_weight = 0.0;
            o.silhouette_weight = 0.0;
            o.landmark_weight = 0.0;
            o.shape_prior_weight = 50.0;
        }),
    ];
    for (term, configure) in terms_to_check {
        let mut objective = ObjectiveOptions { render_px: 192, ..Default::default() };
        configure(&mut objective);
        // The shape's data gradient is a forward difference by construction; only its prior is
        // analytic, checked with the data terms off.
        let shape = if objective.shape_prior_weight > 0.0 { model.shape_defaults().into_iter().map(|s| s.0).collect() } else { Vec::new() };
        let options = FitOptions {
            iterations: 1,
            learning_rate: 0.01,
            scale_learning_rate: 0.001,
            objective,
            free: FreeParams { shape, ..free.clone() },
            shape_step: 1e-4,
        };
        let problem = Problem::new(model, &start, &obs, &options);
        // Away from the start for the prior to have a gradient.
        let mut x = problem.x0.clone();
        for (k, v) in x.iter_mut().enumerate() {
            *v += 0.01 * ((k * 7 % 5) as f64 - 2.0);
        }
        let eval = problem.evaluate(&x, None).unwrap();
        assert!(eval.terms.total() > 0.0, "{term}: the term is zero here, nothing is checked");
        let h = 1e-6;
        let gnorm = eval.gradient.iter().map(|g| g * g).sum::<f64>().sqrt();
        assert!(gnorm > 0.0, "{term}: zero gradient");
        let mut worst = 0.0f64;
        for k in 0..x.len() {
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[k] += h;
            xm[k] -= h;
            let fp = problem.terms_at(&xp, &eval.targets).unwrap().total();
            let fm = problem.terms_at(&xm, &eval.targets).unwrap().total();
            let numeric = (fp - fm) / (2.0 * h);
            let error = (numeric - eval.gradient[k]).abs() / gnorm;
            worst = worst.max(error);
            assert!(
                error < 1e-4,
                "{term}: coordinate {k}: analytic {} vs numeric {numeric} (|g| = {gnorm})",
                eval.gradient[k]
            );
        }
        println!("{term}: {} coordinates, worst error {worst:.2e} of |g| = {gnorm:.3e}", x.len());
    }
}
