//! The `body.anny` node run through the registry in its erased form, as the engine runs it.

use std::path::Path;
use std::sync::atomic::AtomicBool;

use econ_body::Keypoints;
use econ_engine::{Inputs, NodeContext, NodeRegistry, NoProgress};
use econ_types::Mesh;

#[test]
fn body_anny_outputs_the_posed_golden_mesh_and_23_keypoints_in_the_world_frame() {
    let mut registry = NodeRegistry::new();
    econ_body::register(&mut registry).unwrap();
    registry.check().unwrap();
    let node = registry.node("body.anny").unwrap();
    let params = node
        .parse_params(r#"(params_file: "nodes/body/tests/data/adult_posed_params.json", frame: "world")"#)
        .unwrap();
    assert!(params.validate().is_empty());
    assert_eq!(params.input_files().len(), 1);
    let repo_root = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."));
    let cancel = AtomicBool::new(false);
    let ctx = NodeContext::new("body", 1, repo_root, &NoProgress, &cancel);
    let outputs = node.run(&ctx, params.as_ref(), &Inputs::default()).unwrap();
    let mesh = outputs.get::<Mesh>("mesh").unwrap();
    assert_eq!((mesh.n_vertices(), mesh.n_triangles()), (13718, 27420));
    mesh.check().unwrap();
    assert!(mesh.label_names.iter().any(|n| n == "left_hand"));
    let keypoints = outputs.get::<Keypoints>("keypoints").unwrap();
    assert_eq!(keypoints.keypoints.len(), 23);
    // World frame is y up: the nose is above the left ankle by more than a metre for an adult.
    let nose = keypoints.get("nose").unwrap().position_m;
    let ankle = keypoints.get("left_ankle").unwrap().position_m;
    assert!(nose[1] - ankle[1] > 1.0, "nose {nose:?} ankle {ankle:?}");
}

#[test]
fn body_anny_rejects_an_unknown_frame() {
    let mut registry = NodeRegistry::new();
    econ_body::register(&mut registry).unwrap();
    let params = registry.node("body.anny").unwrap().parse_params(r#"(frame: "camera")"#).unwrap();
    assert_eq!(params.validate()[0].field, "frame");
}

#[test]
fn world_frame_keypoints_carry_their_pixel_in_the_crop_and_model_frame_ones_do_not() {
    // Pixel centres follow the crop convention: (row i, col j) ↔ X = (j+0.5)/256 − 1, Y = 1 − (i+0.5)/256.
    assert_eq!(econ_body::crop_pixel_of_world([-1.0 + 0.5 / 256.0, 1.0 - 0.5 / 256.0, 0.3], 512), [0.5, 0.5]);
    assert_eq!(econ_body::crop_pixel_of_world([0.0, 0.0, -2.0], 1024), [512.0, 512.0]);

    let mut registry = NodeRegistry::new();
    econ_body::register(&mut registry).unwrap();
    let node = registry.node("body.anny").unwrap();
    let repo_root = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."));
    let cancel = AtomicBool::new(false);
    let ctx = NodeContext::new("body", 1, repo_root, &NoProgress, &cancel);
    let run = |ron: &str| {
        let params = node.parse_params(ron).unwrap();
        assert!(params.validate().is_empty());
        node.run(&ctx, params.as_ref(), &Inputs::default()).unwrap().get::<Keypoints>("keypoints").unwrap().clone()
    };
    let world = run(r#"(params_file: "nodes/body/tests/data/adult_posed_params.json", frame: "world", image_px: 256)"#);
    for k in &world.keypoints {
        let pixel = k.pixel.unwrap_or_else(|| panic!("{} has no pixel", k.name));
        let p = k.position_m;
        assert!((pixel[0] - (p[0] + 1.0) * 128.0).abs() < 1e-12 && (pixel[1] - (1.0 - p[1]) * 128.0).abs() < 1e-12, "{k:?}");
    }
    // Image rows grow downwards: the nose is on a smaller row than the ankle.
    assert!(world.get("nose").unwrap().pixel.unwrap()[1] < world.get("left_ankle").unwrap().pixel.unwrap()[1]);
    let model = run(r#"(params_file: "nodes/body/tests/data/adult_posed_params.json", frame: "model")"#);
    assert!(model.keypoints.iter().all(|k| k.pixel.is_none()));
    let zero = node.parse_params("(image_px: 0)").unwrap();
    assert_eq!(zero.validate()[0].field, "image_px");
}
