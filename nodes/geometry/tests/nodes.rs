//! The registered nodes, run through the registry's erased interface as the engine does.

mod fixtures;

use std::sync::atomic::AtomicBool;

use econ_engine::{Inputs, NodeContext, NodeRegistry, NoProgress};
use econ_types::{Mesh, Metrics, PointCloud, VoxelGrid};
use fixtures::{cube, icosphere};

fn registry() -> NodeRegistry {
    let mut registry = NodeRegistry::new();
    econ_geometry::register(&mut registry).unwrap();
    registry
}

fn run(registry: &NodeRegistry, kind: &str, params: &str, inputs: Inputs) -> Result<econ_engine::Outputs, econ_engine::NodeError> {
    let node = registry.node(kind).unwrap();
    let params = node.parse_params(params).unwrap();
    assert!(params.validate().is_empty(), "{:?}", params.validate());
    let cancel = AtomicBool::new(false);
    let ctx = NodeContext::new(kind, 1, std::path::Path::new("."), &NoProgress, &cancel);
    node.run(&ctx, params.as_ref(), &inputs)
}

#[test]
fn every_geometry_node_is_registered_with_documented_ports() {
    let registry = registry();
    for kind in [
        "mesh.normals",
        "mesh.largest_component",
        "mesh.remove_small_components",
        "mesh.decimate",
        "mesh.smooth",
        "mesh.concat",
        "mesh.marching_cubes",
        "mesh.voxelize",
        "mesh.sample",
        "metrics.mesh",
        "mesh.swap_parts",
        "mesh.cut_near",
        "mesh.register_nonrigid",
    ] {
        let node = registry.node(kind).unwrap_or_else(|| panic!("{kind} is not registered"));
        assert!(!node.doc().is_empty());
        assert!(node.outputs().iter().all(|p| !p.doc.is_empty()));
    }
    assert!(registry.check().is_ok());
}

#[test]
fn voxelize_then_marching_cubes_nodes_round_trip_a_box() {
    let registry = registry();
    let mut inputs = Inputs::default();
    inputs.insert("mesh", cube(-0.5, 0.5));
    let out = run(&registry, "mesh.voxelize", "(resolution: 32)", inputs).unwrap();
    let grid = out.get::<VoxelGrid>("voxel_grid").unwrap().clone();
    let mut inputs = Inputs::default();
    inputs.insert("voxel_grid", grid);
    let out = run(&registry, "mesh.marching_cubes", "(iso: 0.5, inside: \"above\")", inputs).unwrap();
    let mesh = out.get::<Mesh>("mesh").unwrap();
    let report = econ_geometry::topology(mesh);
    assert!(report.is_closed_manifold() && report.euler_characteristic == 2, "{report:?}");
}

#[test]
fn metrics_node_reports_centimetres_under_both_protocols() {
    let registry = registry();
    let mut inputs = Inputs::default();
    inputs.insert("mesh", cube(-1.01, 1.01));
    inputs.insert("reference", cube(-1.0, 1.0));
    let out = run(&registry, "metrics.mesh", "(n_samples: 5000)", inputs).unwrap();
    let metrics = out.get::<Metrics>("metrics").unwrap();
    assert!((metrics.values["p2s_cm"] - 1.0).abs() < 1e-4);
    for key in ["chamfer_cm", "chamfer_cm_econ", "p2s_cm_econ", "hausdorff_cm", "normal_l2"] {
        assert!(metrics.values.contains_key(key), "{key}");
    }
}

fn scaled(mesh: &Mesh, scale: f32, shift: [f32; 3]) -> Mesh {
    let mut out = mesh.clone();
    for p in &mut out.positions {
        *p = [0, 1, 2].map(|a| p[a] * scale + shift[a]);
    }
    out
}

#[test]
fn normal_l2_is_zero_for_equal_meshes_and_pi_over_8_for_a_sphere_against_empty_views() {
    let registry = registry();
    let sphere = scaled(&icosphere(5), 0.5, [0.0; 3]);
    let mut inputs = Inputs::default();
    inputs.insert("mesh", sphere.clone());
    inputs.insert("reference", sphere.clone());
    let same = run(&registry, "metrics.mesh", "(n_samples: 2000, normal_resolution_px: 256)", inputs).unwrap();
    assert_eq!(same.get::<Metrics>("metrics").unwrap().values["normal_l2"], 0.0);

    // Against a reference outside every view, each disk pixel errs by ‖n − b‖² = 2 − 2 n·b with
    // b = −(1,1,1)/√3. Over a view's disk, mean n along the view axis is ±2/3 (toward the
    // camera), so the four views average 2; the disk covers π·0.5²/4 of each view: π/8.
    let mut inputs = Inputs::default();
    inputs.insert("mesh", sphere.clone());
    inputs.insert("reference", scaled(&sphere, 1.0, [0.0, 10.0, 0.0]));
    let out = run(&registry, "metrics.mesh", "(n_samples: 2000, normal_resolution_px: 256)", inputs).unwrap();
    let normal_l2 = out.get::<Metrics>("metrics").unwrap().values["normal_l2"];
    let expected = std::f64::consts::PI / 8.0;
    assert!((normal_l2 / expected - 1.0).abs() < 0.01, "normal_l2 {normal_l2} vs π/8 {expected}");

    // 0 switches the renders off.
    let mut inputs = Inputs::default();
    inputs.insert("mesh", sphere.clone());
    inputs.insert("reference", sphere);
    let off = run(&registry, "metrics.mesh", "(n_samples: 2000, normal_resolution_px: 0)", inputs).unwrap();
    assert!(!off.get::<Metrics>("metrics").unwrap().values.contains_key("normal_l2"));
}

#[test]
fn sample_normals_smooth_and_decimate_nodes_produce_their_outputs() {
    let registry = registry();
    let sphere = icosphere(4);
    let mut inputs = Inputs::default();
    inputs.insert("mesh", sphere.clone());
    let cloud = run(&registry, "mesh.sample", "(n_samples: 1000, seed: 3)", inputs.clone()).unwrap();
    assert_eq!(cloud.get::<PointCloud>("point_cloud").unwrap().positions.len(), 1000);
    let with_normals = run(&registry, "mesh.normals", "(weighting: \"area\")", inputs.clone()).unwrap();
    assert!(with_normals.get::<Mesh>("mesh").unwrap().normals.is_some());
    let smooth = run(&registry, "mesh.smooth", "(iterations: 2)", inputs.clone()).unwrap();
    assert_eq!(smooth.get::<Mesh>("mesh").unwrap().triangles.len(), sphere.triangles.len());
    let coarse = run(&registry, "mesh.decimate", "(target_faces: 1000)", inputs).unwrap();
    assert!(coarse.get::<Mesh>("mesh").unwrap().triangles.len() <= 1000);
}

#[test]
fn bad_params_are_reported_with_their_field() {
    let registry = registry();
    let node = registry.node("mesh.smooth").unwrap();
    let problems = node.parse_params("(method: \"gaussian\", lambda: 2.0)").unwrap().validate();
    let fields: Vec<_> = problems.iter().map(|p| p.field.as_str()).collect();
    assert!(fields.contains(&"method") && fields.contains(&"lambda"), "{problems:?}");
    assert!(node.parse_params("(lamda: 0.5)").is_err(), "unknown fields are rejected");
}

#[test]
fn swap_parts_passes_the_surfaces_through_without_parts_and_rejects_unknown_ones() {
    let registry = registry();
    let mut inputs = Inputs::default();
    let sphere = icosphere(2);
    inputs.insert("front", sphere.clone());
    inputs.insert("back", sphere.clone());
    inputs.insert("body", cube(-1.0, 1.0));
    let out = run(&registry, "mesh.swap_parts", "(parts: [])", inputs.clone()).unwrap();
    assert_eq!(out.get::<Mesh>("front").unwrap(), &sphere);
    assert_eq!(out.get::<Mesh>("back").unwrap(), &sphere);
    assert!(out.get::<Mesh>("parts").unwrap().triangles.is_empty());
    // Hands asked for but the body has no labels: a clear input error, not a panic.
    let err = run(&registry, "mesh.swap_parts", "(parts: [\"hand\"])", inputs).err().unwrap();
    assert!(err.to_string().contains("region labels"), "{err}");
    let node = registry.node("mesh.swap_parts").unwrap();
    let bad = node.parse_params("(parts: [\"feet\"], hand_distance: -1.0)").unwrap();
    let fields: Vec<String> = bad.validate().into_iter().map(|p| p.field).collect();
    assert_eq!(fields, ["parts[0]", "hand_distance"]);
}
