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
