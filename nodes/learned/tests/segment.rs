//! segment.onnx on the committed U²-Net-signature model against tools/onnx/make_fixtures.py
//! (Pillow LANCZOS, numpy, Python onnxruntime, OpenCV morphology/blur/contours).

mod support;

use econ_engine::Inputs;
use econ_learned::segment::{SegmentSettings, segment_person};
use econ_types::Mask;
use support::*;

fn input_image() -> econ_types::Image {
    let img = image::open(fixture("segment_input.png")).unwrap().into_rgb8();
    let (w, h) = img.dimensions();
    image_from_u8(w, h, img.as_raw())
}

#[test]
fn segmentation_intermediates_match_pillow_numpy_and_python_onnxruntime() {
    init_runtime();
    let model = econ_learned::runtime::OnnxModel::load(
        std::path::Path::new(&fixture("tiny_u2net.onnx")),
        econ_learned::runtime::ExecutionProvider::Cpu,
        2,
    )
    .unwrap();
    let result =
        segment_person(&model, &input_image(), SegmentSettings { post_process: true, keep_largest_blob: true }).unwrap();
    // The raw 320² prediction: ≤ 1e-4 (issue acceptance). Equal inputs require the LANCZOS
    // downsizing to be Pillow's bit for bit, so this also checks the resampler.
    let (_, expected) = read_npy_f32(&fixture("expected_segment_pred320.npy"));
    let diff = result.prediction.iter().zip(&expected).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
    assert!(diff <= 1e-4, "prediction max |Δ| = {diff}");
    // rembg's u8 mask after LANCZOS back to 512²: Pillow's fixed-point arithmetic reproduced
    // exactly, so at most one grey level from the truncating ×255 of a ≤1e-4 prediction change.
    let soft = image::open(fixture("expected_segment_soft.png")).unwrap().into_luma8();
    let worst = result.soft_u8.iter().zip(soft.as_raw()).map(|(&a, &b)| (a as i32 - b as i32).abs()).max().unwrap();
    assert!(worst <= 1, "soft mask differs by {worst} grey levels");
    // Final mask: our Gaussian is f64 where OpenCV's is fixed point (±1 grey level), which can
    // flip pixels whose blurred value sits at the 127 threshold: allow 0.1 % of the pixels.
    let final_mask = image::open(fixture("expected_segment_mask.png")).unwrap().into_luma8();
    let n_diff = result.mask.data.iter().zip(final_mask.as_raw()).filter(|&(&a, &b)| a != (b > 127)).count();
    assert!(n_diff as f64 <= 1e-3 * result.mask.data.len() as f64, "{n_diff} mask pixels differ");
}

#[test]
fn segment_node_finds_the_synthetic_person() {
    init_runtime();
    let mut inputs = Inputs::default();
    inputs.insert("image", input_image());
    let params = format!("(model: \"{}\", onnxruntime: \"{LIBRARY}\")", fixture("tiny_u2net.onnx"));
    let outputs = run_node("segment.onnx", &params, &inputs).unwrap();
    let mask = outputs.get::<Mask>("mask").unwrap();
    let (_, _, truth) = read_mask_png(&format!("{DATA}/mask.png"));
    let both = mask.data.iter().zip(&truth).filter(|&(&a, &b)| a && b).count();
    let either = mask.data.iter().zip(&truth).filter(|&(&a, &b)| a || b).count();
    // The fixture model is a brightness detector on a black background: Python's pipeline gives
    // IoU 0.972 against the true silhouette (blur widens it by ~1 px); require ≥ 0.95.
    let iou = both as f64 / either as f64;
    assert!(iou >= 0.95, "IoU {iou}");
}

#[test]
fn validation_without_the_model_names_the_file_and_where_to_get_it() {
    let registry = registry();
    let params = registry.node("segment.onnx").unwrap().parse_params("(model: \"missing/u2net.onnx\")").unwrap();
    let problems = params.validate();
    assert!(problems.iter().any(|p| p.field == "model" && p.message.contains("missing/u2net.onnx") && p.message.contains("rembg")), "{problems:?}");
}
