//! normal.econ and normal.single on the committed tiny models: the Rust pre/post-processing
//! plus ONNX Runtime must reproduce tools/onnx/make_fixtures.py's numpy + Python-onnxruntime
//! outputs. Tolerance 1e-4 (the acceptance number); both sides run the same ONNX
//! Runtime build on identical f32 inputs, so differences are float summation-order noise (~1e-6).

mod support;

use econ_engine::Inputs;
use econ_types::{Mask, NormalMap};
use support::*;

fn max_abs_diff(map: &NormalMap, expected: &[f32]) -> f32 {
    map.normal_in_world.iter().flatten().zip(expected).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max)
}

struct Case {
    width: u32,
    height: u32,
    mask: Vec<bool>,
    image_rgb: Vec<u8>,
    body_front: Vec<[f64; 3]>,
    body_back: Vec<[f64; 3]>,
}

fn case_128() -> Case {
    let (w, h, mask) = read_mask_png(&format!("{DATA}/mask.png"));
    let (_, _, clothed) = read_normals_png(&format!("{DATA}/normal_front.png"));
    let (_, _, body_front) = read_normals_png(&format!("{DATA}/noisy/normal_front.png"));
    let (_, _, body_back) = read_normals_png(&format!("{DATA}/noisy/normal_back.png"));
    let (sw, sh, mask) = subsample(&mask, w, h, 4, 2);
    let (_, _, clothed) = subsample(&clothed, w, h, 4, 2);
    let (_, _, body_front) = subsample(&body_front, w, h, 4, 2);
    let (_, _, body_back) = subsample(&body_back, w, h, 4, 2);
    let image_rgb = normal_colour_u8(&clothed, &mask);
    Case { width: sw, height: sh, mask, image_rgb, body_front, body_back }
}

#[test]
fn econ_normal_node_matches_python_onnxruntime_on_the_tiny_generators() {
    init_runtime();
    let case = case_128();
    let mut inputs = Inputs::default();
    inputs.insert("image", image_from_u8(case.width, case.height, &case.image_rgb));
    inputs.insert("mask", Mask { width: case.width, height: case.height, data: case.mask.clone() });
    inputs.insert("body_normal_front", normal_map(case.width, case.height, &case.body_front, &case.mask));
    inputs.insert("body_normal_back", normal_map(case.width, case.height, &case.body_back, &case.mask));
    let params = format!(
        "(model_front: \"{}\", model_back: \"{}\", onnxruntime: \"{LIBRARY}\")",
        fixture("tiny_normal_front.onnx"),
        fixture("tiny_normal_back.onnx")
    );
    let outputs = run_node("normal.econ", &params, &inputs).unwrap();
    for side in ["front", "back"] {
        let map = outputs.get::<NormalMap>(&format!("normal_{side}")).unwrap();
        let (shape, expected) = read_npy_f32(&fixture(&format!("expected_normal_{side}.npy")));
        assert_eq!(shape, vec![case.height as u64, case.width as u64, 3]);
        let diff = max_abs_diff(map, &expected);
        assert!(diff <= 1e-4, "{side}: max |Δ| = {diff}");
        // ECON's convention: unit normals inside the image silhouette, exactly 0 outside.
        for (i, (n, &m)) in map.normal_in_world.iter().zip(&map.mask).enumerate() {
            assert_eq!(m, case.mask[i], "{side} mask at {i}");
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            assert!(if m { (len - 1.0).abs() < 1e-5 } else { len == 0.0 }, "{side} |n| = {len} at {i}");
        }
    }
}

#[test]
fn single_normal_node_matches_python_resize_normalise_and_upsampling() {
    init_runtime();
    let case = case_128();
    let mut inputs = Inputs::default();
    inputs.insert("image", image_from_u8(case.width, case.height, &case.image_rgb));
    inputs.insert("mask", Mask { width: case.width, height: case.height, data: case.mask.clone() });
    let params = format!("(model: \"{}\", onnxruntime: \"{LIBRARY}\")", fixture("tiny_front_normal.onnx"));
    let outputs = run_node("normal.single", &params, &inputs).unwrap();
    let map = outputs.get::<NormalMap>("normal_front").unwrap();
    let (_, expected) = read_npy_f32(&fixture("expected_single_normal.npy"));
    let diff = max_abs_diff(map, &expected);
    assert!(diff <= 1e-4, "max |Δ| = {diff}");
    assert_eq!(map.mask, case.mask);
}

#[test]
fn a_generator_whose_input_size_differs_from_the_crop_is_rejected_with_its_shape() {
    init_runtime();
    let case = case_128();
    // A 64² crop for a 128² model.
    let (w, h, mask) = subsample(&case.mask, case.width, case.height, 2, 0);
    let (_, _, body) = subsample(&case.body_front, case.width, case.height, 2, 0);
    let (_, _, rgb) = subsample(
        &case.image_rgb.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect::<Vec<_>>(),
        case.width,
        case.height,
        2,
        0,
    );
    let rgb: Vec<u8> = rgb.into_iter().flatten().collect();
    let mut inputs = Inputs::default();
    inputs.insert("image", image_from_u8(w, h, &rgb));
    inputs.insert("body_normal_front", normal_map(w, h, &body, &mask));
    inputs.insert("body_normal_back", normal_map(w, h, &body, &mask));
    let params = format!(
        "(model_front: \"{}\", model_back: \"{}\", onnxruntime: \"{LIBRARY}\")",
        fixture("tiny_normal_front.onnx"),
        fixture("tiny_normal_back.onnx")
    );
    let err = run_node("normal.econ", &params, &inputs).unwrap_err().to_string();
    assert!(err.contains("[1, 6, 128, 128]") && err.contains("64×64"), "{err}");
}

#[test]
fn validation_without_the_weights_names_the_file_and_the_conversion_command() {
    let registry = registry();
    let node = registry.node("normal.econ").unwrap();
    let params = node.parse_params("(model_front: \"no/such/netF.onnx\")").unwrap();
    let problems = params.validate();
    let front = problems.iter().find(|p| p.field == "model_front").expect("model_front problem");
    assert!(front.message.contains("no/such/netF.onnx"), "{}", front.message);
    assert!(front.message.contains("tools/onnx/convert_econ.py normal"), "{}", front.message);
    let single = registry.node("normal.single").unwrap().parse_params("(model: \"\")").unwrap();
    let problems = single.validate();
    assert!(problems.iter().any(|p| p.field == "model" && p.message.contains("torch.onnx.export")), "{problems:?}");
}
