//! The render nodes through the registry, as the engine runs them.

mod common;

use econ_engine::{Inputs, NodeRegistry};
use econ_types::{Camera, DepthMap, FaceIndexMap, Image, Mask, NormalMap, Projection};

fn registry() -> NodeRegistry {
    let mut registry = NodeRegistry::new();
    econ_render::register(&mut registry).unwrap();
    registry.check().unwrap();
    registry
}

fn run(kind: &str, params: &str, inputs: &Inputs) -> Result<econ_engine::Outputs, econ_engine::NodeError> {
    registry().run_node(kind, params, inputs, 2)
}

#[test]
fn render_mesh_on_the_cpu_gives_the_same_maps_as_render_cpu() {
    let mesh = common::human_in_crop();
    let mut inputs = Inputs::default();
    inputs.insert("mesh", mesh.clone());
    let out = run("render.mesh", "(resolution: 128, backend: \"cpu\")", &inputs).unwrap();
    let camera = Camera::orthographic(128);
    let front = econ_render::render_cpu(&mesh, &camera, econ_types::View::Front);
    let back = econ_render::render_cpu(&mesh, &camera, econ_types::View::Back);
    assert_eq!(out.get::<NormalMap>("normal_front"), Some(&front.normal));
    assert_eq!(out.get::<NormalMap>("normal_back"), Some(&back.normal));
    // Bitwise, so that NaN backgrounds compare equal.
    let bits = |d: &DepthMap| d.depth.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(out.get::<DepthMap>("depth_front").map(bits), Some(bits(&front.depth)));
    assert_eq!(out.get::<FaceIndexMap>("face_back"), Some(&back.face));
    assert_eq!(out.get::<Mask>("mask"), Some(&front.mask));
    assert!(front.mask.n_inside() > 1000);
}

#[test]
fn render_mesh_renders_only_the_requested_view_and_honours_a_camera_input() {
    let mesh = common::human_in_crop();
    let mut inputs = Inputs::default();
    inputs.insert("mesh", mesh);
    inputs.insert(
        "camera",
        Camera { width: 40, height: 30, projection: Projection::Orthographic { half_extent: 1.0 } },
    );
    let out = run("render.mesh", "(views: \"back\", backend: \"cpu\")", &inputs).unwrap();
    assert!(out.get::<NormalMap>("normal_front").is_none());
    let back = out.get::<NormalMap>("normal_back").unwrap();
    assert_eq!((back.width, back.height), (40, 30));
    assert_eq!(out.get::<Mask>("mask").unwrap().data, back.mask);
}

#[test]
fn bad_params_are_reported_with_their_fields() {
    let registry = registry();
    let node = registry.node("render.mesh").unwrap();
    let params = node.parse_params("(resolution: 0, backend: \"vulkan\", views: \"side\", half_extent: -1.0)").unwrap();
    let fields: Vec<String> = params.validate().into_iter().map(|p| p.field).collect();
    assert_eq!(fields, ["resolution", "backend", "half_extent", "views"]);
    assert!(node.parse_params("(resolutoin: 5)").is_err());
}

#[test]
fn a_mesh_with_bad_indices_is_an_invalid_input_not_a_panic() {
    let mut mesh = common::icosphere(1, 0.5, [0.0; 3]);
    mesh.triangles.push([0, 1, 999]);
    let mut inputs = Inputs::default();
    inputs.insert("mesh", mesh);
    let err = run("render.mesh", "(backend: \"cpu\")", &inputs).unwrap_err();
    assert!(matches!(err, econ_engine::NodeError::InvalidInput(_)), "{err}");
}

#[test]
fn the_shader_source_is_part_of_the_cache_key() {
    let registry = registry();
    for kind in ["render.mesh", "render.normal_strip"] {
        let salt = registry.node(kind).unwrap().key_salt();
        assert_eq!(salt, econ_render::SHADER_WGSL.as_bytes(), "{kind}");
    }
}

#[test]
fn both_nodes_render_on_the_cpu_by_default_bit_for_bit() {
    // Regression: with "auto" as the default, a machine with a Vulkan adapter (lavapipe
    // included) rendered the body on wgpu, whose maps differ from the CPU's in the last bits,
    // under the same cache key; seed 0's ECON_EX moved from 0.45 to 0.36 cm Chamfer.
    let mesh = common::human_in_crop();
    let mut inputs = Inputs::default();
    inputs.insert("mesh", mesh.clone());
    let out = run("render.mesh", "(resolution: 96)", &inputs).unwrap();
    let camera = Camera::orthographic(96);
    let back = econ_render::render_cpu(&mesh, &camera, econ_types::View::Back);
    let bits = |d: &DepthMap| d.depth.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(out.get::<DepthMap>("depth_back").map(bits), Some(bits(&back.depth)));
    assert_eq!(out.get::<NormalMap>("normal_back"), Some(&back.normal));
    let strip = run("render.normal_strip", "(resolution: 48)", &inputs).unwrap();
    assert_eq!(strip.get::<Image>("image"), Some(&econ_render::normal_strip_image(&econ_render::render_four_views(&mesh, 48))));
}

#[test]
fn render_normal_strip_gives_four_views_side_by_side() {
    let mut inputs = Inputs::default();
    inputs.insert("mesh", common::human_in_crop());
    let out = run("render.normal_strip", "(resolution: 64, backend: \"cpu\")", &inputs).unwrap();
    let image = out.get::<Image>("image").unwrap();
    assert_eq!((image.width, image.height, image.channels), (256, 64, 3));
    let maps = econ_render::render_four_views(&common::human_in_crop(), 64);
    assert_eq!(image, &econ_render::normal_strip_image(&maps));
}
