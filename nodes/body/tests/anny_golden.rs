//! The Anny forward pass against the golden outputs of the official Python package
//! (../shared/data/anny_golden: anny 0.6.2, float64, three cases).

use std::collections::BTreeMap;

use econ_body::npz::{Dim, Npz};
use econ_body::{AnnyModel, AnnyPhenotype, BodyModel, BodyParams};
use serde::Deserialize;

const GOLDEN_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/anny_golden");
/// Acceptance tolerance of issue 6 for posed vertices and keypoints, metres.
const TOLERANCE_M: f64 = 1e-5;

#[derive(Deserialize)]
struct GoldenParams {
    cases: BTreeMap<String, Case>,
}

#[derive(Deserialize)]
struct Case {
    phenotype: BTreeMap<String, f64>,
    pose_rotvecs_rad: BTreeMap<String, [f64; 3]>,
    root_translation: [f64; 3],
}

fn golden() -> (BTreeMap<String, Case>, Vec<u8>) {
    let params: GoldenParams =
        serde_json::from_str(&std::fs::read_to_string(format!("{GOLDEN_DIR}/golden_params.json")).unwrap()).unwrap();
    (params.cases, std::fs::read(format!("{GOLDEN_DIR}/golden.npz")).unwrap())
}

fn max_abs_diff_f32(a: &[[f32; 3]], b: &[f64]) -> f64 {
    assert_eq!(a.len() * 3, b.len());
    a.iter().flatten().zip(b).map(|(&x, &y)| (x as f64 - y).abs()).fold(0.0, f64::max)
}

#[test]
fn posed_vertices_and_keypoints_match_the_python_goldens_within_1e_5_m() {
    let model = AnnyModel::embedded().unwrap();
    let (cases, bytes) = golden();
    assert_eq!(cases.len(), 3);
    let mut npz = Npz::open(&bytes, "golden.npz").unwrap();
    for (name, case) in &cases {
        let params = BodyParams {
            shape: case.phenotype.clone(),
            pose_rotvecs_rad: case.pose_rotvecs_rad.clone(),
            root_translation_m: case.root_translation,
            ..Default::default()
        };
        let posed = model.evaluate(&params).unwrap();

        let rest = model.rest_state(&AnnyPhenotype::from_map(&case.phenotype).unwrap()).unwrap();
        let rest_golden = npz.f64s(&format!("{name}/rest_vertices"), &[Dim::Any, Dim::Exactly(3)]).unwrap().values;
        let rest_err = max_abs_diff_f32(&rest.rest_vertices, &rest_golden);
        let heads_golden = npz.f64s(&format!("{name}/rest_bone_heads"), &[Dim::Any, Dim::Exactly(3)]).unwrap().values;
        let heads_err =
            rest.rest_bone_heads.iter().flatten().zip(&heads_golden).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        let vertices_golden = npz.f64s(&format!("{name}/vertices"), &[Dim::Any, Dim::Exactly(3)]).unwrap().values;
        let vertex_err = max_abs_diff_f32(&posed.vertices_in_model, &vertices_golden);
        let keypoints_golden = npz.f64s(&format!("{name}/coco_keypoints"), &[Dim::Exactly(23), Dim::Exactly(3)]).unwrap().values;
        let keypoint_err = posed
            .keypoints
            .iter()
            .flat_map(|k| k.position_m)
            .zip(&keypoints_golden)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        eprintln!("{name}: rest {rest_err:.2e} m, heads {heads_err:.2e} m, posed {vertex_err:.2e} m, keypoints {keypoint_err:.2e} m");
        assert!(vertex_err < TOLERANCE_M, "{name}: posed vertices off by {vertex_err} m");
        assert!(keypoint_err < TOLERANCE_M, "{name}: keypoints off by {keypoint_err} m");
    }
}

#[test]
fn faces_are_identical_to_the_python_model() {
    let model = AnnyModel::embedded().unwrap();
    let (_, bytes) = golden();
    let mut npz = Npz::open(&bytes, "golden.npz").unwrap();
    let faces = npz.i64s("faces", &[Dim::Exactly(27420), Dim::Exactly(3)]).unwrap().values;
    let ours: Vec<i64> = model.triangles().iter().flatten().map(|&v| v as i64).collect();
    assert_eq!(ours, faces);
    assert_eq!(model.n_vertices(), 13718);
}

#[test]
fn identity_pose_skinning_transforms_match_the_python_goldens() {
    // Bone transforms carry the whole skeleton; 1e-6 is the f32 storage of the corner offsets.
    let model = AnnyModel::embedded().unwrap();
    let (cases, bytes) = golden();
    let mut npz = Npz::open(&bytes, "golden.npz").unwrap();
    for (name, case) in &cases {
        let rest = model.rest_state(&AnnyPhenotype::from_map(&case.phenotype).unwrap()).unwrap();
        let pose = model.pose_from_rotvecs(&case.pose_rotvecs_rad, case.root_translation).unwrap();
        let (_, transforms) = model.forward_kinematics(&rest, &pose).unwrap();
        let golden = npz.f64s(&format!("{name}/bone_transforms"), &[Dim::Exactly(104), Dim::Exactly(4), Dim::Exactly(4)]).unwrap().values;
        for (j, t) in transforms.iter().enumerate() {
            let m = t.to_3x4();
            for r in 0..3 {
                for c in 0..4 {
                    let g = golden[j * 16 + r * 4 + c];
                    assert!((m[r][c] - g).abs() < 1e-6, "{name}: bone {j} [{r}][{c}] = {} vs {g}", m[r][c]);
                }
            }
        }
    }
}

#[test]
fn remembered_rest_states_are_the_computed_ones_through_evictions() {
    // The memo keeps a few phenotypes; asking for more than it holds, in an order that evicts
    // and re-enters each, must give exactly what a fresh computation gives.
    let model = AnnyModel::embedded().unwrap();
    let phenotypes: Vec<AnnyPhenotype> = (0..7)
        .map(|k| {
            let mut shape = BTreeMap::new();
            shape.insert("weight".to_string(), 0.3 + 0.05 * k as f64);
            shape.insert("age".to_string(), 0.5 + 0.01 * (k % 3) as f64);
            AnnyPhenotype::from_map(&shape).unwrap()
        })
        .collect();
    for round in 0..3 {
        for (k, phenotype) in phenotypes.iter().enumerate() {
            let shared = model.shared_rest_state(phenotype).unwrap();
            let fresh = model.rest_state(phenotype).unwrap();
            assert_eq!(shared.rest_vertices, fresh.rest_vertices, "round {round}, phenotype {k}");
            assert_eq!(shared.rest_bone_heads, fresh.rest_bone_heads);
            assert_eq!(shared.rest_bone_orientations, fresh.rest_bone_orientations);
            assert_eq!(shared.phenotype, *phenotype);
        }
    }
}
