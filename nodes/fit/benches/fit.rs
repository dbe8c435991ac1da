//! One `body.fit` at 512² on a synthetic subject, both cores, with the node's defaults (100
//! iterations, the shape fixed) and with ECON's 50 iterations. Goal (issue 10): ≤ 2 s per fit
//! on the 2-core dev machine (ECON: 50 iterations at ~1.1 it/s on a GPU). Also one iteration's pieces: the state, the correspondences, the gradient.

use std::sync::OnceLock;

use econ_body::{AnnyModel, BodyModel};
use econ_fit::fit::{default_body_joints, FreeParams, Problem};
use econ_fit::objective::{LandmarkTarget, ObjectiveOptions, Observations};
use econ_fit::{fit_body, FitOptions};
use econ_synth::{generate_subject, perturb_body, Family, PerturbOptions, Subject, SubjectSpec};

fn main() {
    divan::main();
}

struct Case {
    subject: Subject,
    estimate: econ_body::Body,
    landmarks: Vec<LandmarkTarget>,
}

fn case() -> &'static Case {
    static CASE: OnceLock<Case> = OnceLock::new();
    CASE.get_or_init(|| {
        let subject = generate_subject(&SubjectSpec::new(0, Family::Poses), &|| false).unwrap();
        let (estimate, _) = perturb_body(&subject.body, &PerturbOptions::default()).unwrap();
        let model = AnnyModel::embedded().unwrap();
        let posed = model.evaluate(&subject.body.params).unwrap();
        let landmarks = posed
            .keypoints
            .iter()
            .enumerate()
            .take(17)
            .map(|(k, kp)| {
                let w = econ_body::body::to_frame(model, kp.position_m, econ_body::BodyFrame::World, subject.body.params.scale);
                LandmarkTarget { keypoint: k, pixel: econ_body::crop_pixel_of_world(w, 512), confidence: 1.0 }
            })
            .collect();
        Case { subject, estimate, landmarks }
    })
}

fn options(model: &AnnyModel, iterations: u32) -> FitOptions {
    let names = model.joint_names();
    FitOptions {
        iterations,
        learning_rate: 0.01,
        scale_learning_rate: 0.001,
        objective: ObjectiveOptions::default(),
        free: FreeParams {
            joints: default_body_joints(model).iter().map(|j| names.iter().position(|n| n == j).unwrap()).collect(),
            translation: true,
            scale: true,
            shape: vec![],
        },
        shape_step: 1e-4,
    }
}

#[divan::bench(args = [100, 50], sample_count = 3)]
fn body_fit_512(bencher: divan::Bencher, iterations: u32) {
    let c = case();
    let model = AnnyModel::embedded().unwrap();
    let options = options(model, iterations);
    let obs = Observations::new(&c.subject.front.normal, &c.subject.back.normal, &c.subject.front.mask, c.landmarks.clone()).unwrap();
    bencher.bench(|| fit_body(model, &c.estimate.params, &obs, &options, &mut |_, _| Ok(())).unwrap());
}

#[divan::bench(sample_count = 20)]
fn one_iteration_parts(bencher: divan::Bencher) {
    let c = case();
    let model = AnnyModel::embedded().unwrap();
    let options = options(model, 1);
    let obs = Observations::new(&c.subject.front.normal, &c.subject.back.normal, &c.subject.front.mask, c.landmarks.clone()).unwrap();
    let problem = Problem::new(model, &c.estimate.params, &obs, &options);
    bencher.bench(|| problem.evaluate(&problem.x0, None).unwrap());
}
