//! `body.fit`, `landmarks.from_body` and `metrics.body` through the registry on synthetic
//! subjects: the fit recovers most of a simulated estimator error, and degenerate input (empty
//! mask, NaN normals, no landmarks, unknown landmark names, SMPL-X without its file) gives a
//! clear error or the documented fallback.

use econ_body::Body;
use econ_engine::{Inputs, NodeError, NodeRegistry, Outputs};
use econ_fit::{Landmark, Landmarks, LossCurve};
use econ_synth::{generate_subject, perturb_body, Family, PerturbOptions, Subject, SubjectSpec};
use econ_types::{Mask, Mesh, Metrics, NormalMap};

fn registry() -> NodeRegistry {
    let mut reg = NodeRegistry::new();
    econ_body::register(&mut reg).unwrap();
    econ_fit::register(&mut reg).unwrap();
    reg
}

fn run(kind: &str, params: &str, inputs: &Inputs) -> Result<Outputs, NodeError> {
    registry().run_node(kind, params, inputs, 2)
}

fn subject(seed: u64, family: Family, resolution: u32) -> Subject {
    let mut spec = SubjectSpec::new(seed, family);
    spec.resolution = resolution;
    generate_subject(&spec, &|| false).unwrap()
}

fn fit_inputs(subject: &Subject, estimate: &Body, landmarks: Option<Landmarks>) -> Inputs {
    let mut inputs = Inputs::default();
    inputs.insert("body", estimate.clone());
    inputs.insert("normal_front", subject.front.normal.clone());
    inputs.insert("normal_back", subject.back.normal.clone());
    inputs.insert("mask", subject.front.mask.clone());
    if let Some(l) = landmarks {
        inputs.insert("landmarks", l);
    }
    inputs
}

fn body_metrics(body: &Body, mesh: &Mesh, subject: &Subject) -> Metrics {
    let mut inputs = Inputs::default();
    inputs.insert("body", body.clone());
    inputs.insert("mesh", mesh.clone());
    inputs.insert("reference", subject.body.clone());
    inputs.insert("reference_mesh", subject.body_mesh.clone());
    run("metrics.body", "()", &inputs).unwrap().get::<Metrics>("metrics").unwrap().clone()
}

fn synthetic_landmarks(subject: &Subject, resolution: u32) -> Landmarks {
    let mut inputs = Inputs::default();
    inputs.insert("body", subject.body.clone());
    let params = format!("(seed: 3, image_px: {resolution})");
    run("landmarks.from_body", &params, &inputs).unwrap().get::<Landmarks>("landmarks").unwrap().clone()
}

#[test]
fn fitting_recovers_most_of_the_estimator_error() {
    let resolution = 256;
    for (seed, family) in [(0, Family::Poses), (1, Family::Outfits)] {
        let subject = subject(seed, family, resolution);
        let (estimate, estimate_mesh) = perturb_body(&subject.body, &PerturbOptions { seed, ..Default::default() }).unwrap();
        let landmarks = synthetic_landmarks(&subject, resolution);
        assert_eq!(landmarks.landmarks.len(), 17);
        let outputs = run("body.fit", "()", &fit_inputs(&subject, &estimate, Some(landmarks))).unwrap();
        let fitted = outputs.get::<Body>("body").unwrap();
        let mesh = outputs.get::<Mesh>("mesh").unwrap();
        let before = body_metrics(&estimate, &estimate_mesh, &subject);
        let after = body_metrics(fitted, mesh, &subject);
        let (e0, e1) = (before.values["joint_error_cm"], after.values["joint_error_cm"]);
        let (i0, i1) = (before.values["silhouette_iou"], after.values["silhouette_iou"]);
        println!(
            "{family:?} {seed}: joints {e0:.2} → {e1:.2} cm (xy {:.2} → {:.2}), IoU {i0:.3} → {i1:.3}",
            before.values["joint_error_xy_cm"], after.values["joint_error_xy_cm"]
        );
        let (xy0, xy1) = (before.values["joint_error_xy_cm"], after.values["joint_error_xy_cm"]);
        // Depth is only seen through the normals (and the root's depth not at all), so the
        // image-plane error falls most.
        assert!(e1 < 0.95 * e0, "{family:?} {seed}: joint error {e0:.2} → {e1:.2} cm");
        assert!(xy1 < 0.7 * xy0, "{family:?} {seed}: image-plane joint error {xy0:.2} → {xy1:.2} cm");
        assert!(i1 > i0 + 0.1, "{family:?} {seed}: IoU {i0:.3} → {i1:.3}");
        let curve = outputs.get::<LossCurve>("loss_curve").unwrap();
        assert_eq!(curve.rows.len(), 100, "the default iteration count");
        let (first, last) = (curve.rows[0].total, curve.rows.last().unwrap().total);
        println!("  loss {first:.3} → {last:.3}");
        assert!(last < 0.8 * first, "the loss must fall: {first} → {last}");
        assert_eq!(outputs.get::<NormalMap>("normal_front").unwrap().width, resolution);
        assert_eq!(fitted.model_id, estimate.model_id);
    }
}

#[test]
fn without_landmarks_the_fit_still_runs_on_normals_and_mask() {
    let subject = subject(2, Family::Poses, 128);
    let (estimate, _) = perturb_body(&subject.body, &PerturbOptions { seed: 2, ..Default::default() }).unwrap();
    let outputs = run("body.fit", "(iterations: 10)", &fit_inputs(&subject, &estimate, None)).unwrap();
    let curve = outputs.get::<LossCurve>("loss_curve").unwrap();
    assert!(curve.rows.iter().all(|r| r.landmarks == 0.0));
    assert!(curve.rows.last().unwrap().total < curve.rows[0].total);
}

#[test]
fn degenerate_inputs_are_clear_errors() {
    let subject = subject(0, Family::Poses, 64);
    let (estimate, _) = perturb_body(&subject.body, &PerturbOptions::default()).unwrap();
    let message = |inputs: &Inputs, params: &str| run("body.fit", params, inputs).err().expect("an error").to_string();

    let mut empty = fit_inputs(&subject, &estimate, None);
    empty.insert("mask", Mask::new(64, 64));
    assert!(message(&empty, "()").contains("mask is empty"), "{}", message(&empty, "()"));

    let mut nan = fit_inputs(&subject, &estimate, None);
    let mut normals = subject.front.normal.clone();
    let k = normals.mask.iter().position(|&m| m).unwrap();
    normals.normal_in_world[k] = [f32::NAN, 0.0, 1.0];
    nan.insert("normal_front", normals);
    let m = message(&nan, "()");
    assert!(m.contains("normal_front") && m.contains("non-finite"), "{m}");

    let mut wrong_size = fit_inputs(&subject, &estimate, None);
    wrong_size.insert("mask", Mask::new(32, 32));
    assert!(message(&wrong_size, "()").contains("one pixel grid"));

    let unknown = Landmarks { image_px: 64, landmarks: vec![Landmark { name: "left_pinky".into(), pixel: [1.0, 1.0], confidence: 1.0 }] };
    let m = message(&fit_inputs(&subject, &estimate, Some(unknown)), "()");
    assert!(m.contains("no keypoint `left_pinky`"), "{m}");

    let mut smplx = estimate.clone();
    smplx.model_id = "smplx:0123".into();
    let m = message(&fit_inputs(&subject, &smplx, None), "()");
    assert!(m.contains("SMPL-X") && m.contains("smplx_model_file"), "{m}");

    let m = message(&fit_inputs(&subject, &estimate, None), "(free_joints: [\"tail\"])");
    assert!(m.contains("no joint `tail`"), "{m}");
}

#[test]
fn invalid_params_are_reported_by_field() {
    let reg = registry();
    let node = reg.node("body.fit").unwrap();
    let params = node.parse_params("(iterations: 0, free: [\"pose\", \"wings\"], normal_weight: -1.0)").unwrap();
    let fields: Vec<String> = params.validate().into_iter().map(|p| p.field).collect();
    for f in ["iterations", "free", "normal_weight"] {
        assert!(fields.iter().any(|x| x == f), "{f} in {fields:?}");
    }
}
