//! Anny forward-pass speed at the real size (13,718 vertices, 104 bones), one thread:
//! the full pass (phenotype + pose) and the pose-only pass on a cached rest state.
//! Goals (issue 6): full ≤ 2 ms, pose-only ≤ 0.5 ms on one core (Python anny: 5–17 ms).

use std::collections::BTreeMap;

use econ_body::{AnnyModel, AnnyPhenotype, BodyModel, BodyParams};

fn main() {
    divan::main();
}

fn adult_pose() -> BTreeMap<String, [f64; 3]> {
    BTreeMap::from([
        ("root".to_string(), [0.0, 0.0, 0.52]),
        ("spine03".to_string(), [0.26, 0.0, 0.0]),
        ("upperarm01.L".to_string(), [0.0, -0.7, 0.0]),
        ("lowerarm01.L".to_string(), [-1.05, 0.0, 0.0]),
        ("upperleg01.L".to_string(), [-0.5, 0.0, 0.0]),
        ("lowerleg01.L".to_string(), [1.2, 0.0, 0.0]),
    ])
}

fn adult_shape() -> BTreeMap<String, f64> {
    BTreeMap::from([
        ("gender".to_string(), 0.15),
        ("age".to_string(), 0.8),
        ("muscle".to_string(), 0.7),
        ("weight".to_string(), 0.35),
        ("height".to_string(), 0.8),
        ("proportions".to_string(), 0.3),
    ])
}

#[divan::bench]
fn anny_full_forward_phenotype_and_pose(bencher: divan::Bencher) {
    let model = AnnyModel::embedded().unwrap();
    let params = BodyParams { shape: adult_shape(), pose_rotvecs_rad: adult_pose(), ..Default::default() };
    bencher.bench(|| model.evaluate(divan::black_box(&params)).unwrap());
}

#[divan::bench]
fn anny_pose_only_on_cached_rest_state(bencher: divan::Bencher) {
    let model = AnnyModel::embedded().unwrap();
    let rest = model.rest_state(&AnnyPhenotype::from_map(&adult_shape()).unwrap()).unwrap();
    let pose = model.pose_from_rotvecs(&adult_pose(), [0.1, -0.2, 0.9]).unwrap();
    bencher.bench(|| model.pose_rest_state(divan::black_box(&rest), divan::black_box(&pose)).unwrap());
}

#[divan::bench]
fn anny_rest_state_phenotype_only(bencher: divan::Bencher) {
    let model = AnnyModel::embedded().unwrap();
    let phenotype = AnnyPhenotype::from_map(&adult_shape()).unwrap();
    bencher.bench(|| model.rest_state(divan::black_box(&phenotype)).unwrap());
}
