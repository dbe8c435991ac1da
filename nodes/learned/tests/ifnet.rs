//! `complete.ifnet` (ECON_IF, §6.2): the voxelisations, the tiny IF-Nets+ fixture against
//! Python onnxruntime + tools/onnx/make_ifnet_fixtures.py's numpy coarse-to-fine loop, an
//! analytic sphere field through the query-point layout, and the real Anny body voxelised at
//! 256³ against an independent inside/outside test.

mod support;

use econ_engine::Inputs;
use econ_learned::complete::{model_voxel_resolution, occupancy_with_model};
use econ_learned::ifnet::{body_voxels, coarse_to_fine, depth_voxels, field_to_mesh};
use econ_learned::runtime::{ExecutionProvider, OnnxModel, TensorF32};
use econ_types::{DepthKind, DepthMap, Mesh, Metrics};
use support::*;

fn ifnet_fixture(name: &str) -> String {
    fixture(&format!("ifnet/{name}"))
}

fn read_npy_u8(path: &str) -> Vec<u8> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    npyz::NpyFile::new(&bytes[..]).unwrap().into_vec::<u8>().unwrap()
}

fn read_npy_u32(path: &str) -> Vec<u32> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    npyz::NpyFile::new(&bytes[..]).unwrap().into_vec::<u32>().unwrap()
}

struct Scene {
    body: Mesh,
    front: DepthMap,
    back: DepthMap,
}

fn scene() -> Scene {
    let (_, positions) = read_npy_f32(&ifnet_fixture("body_positions.npy"));
    let triangles = read_npy_u32(&ifnet_fixture("body_triangles.npy"));
    let body = Mesh::new(
        positions.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect(),
        triangles.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect(),
    );
    let depth = |name: &str| {
        let (shape, depth) = read_npy_f32(&ifnet_fixture(name));
        assert_eq!(shape, vec![64, 64]);
        DepthMap { width: 64, height: 64, kind: DepthKind::WorldZ, depth }
    };
    Scene { body, front: depth("depth_front.npy"), back: depth("depth_back.npy") }
}

fn expected() -> serde_json_lite::Summary {
    serde_json_lite::read(&ifnet_fixture("expected.json"))
}

/// The few fields of expected.json, read without a JSON dependency.
mod serde_json_lite {
    pub struct Summary {
        pub n_queried_per_level: Vec<usize>,
        pub n_body_voxels: usize,
        pub n_field_above_half: usize,
    }
    fn field<'a>(text: &'a str, key: &str) -> &'a str {
        let start =
            text.find(&format!("\"{key}\"")).unwrap_or_else(|| panic!("{key} in expected.json")) + key.len() + 3;
        let rest = text[start..].trim_start();
        let end =
            if rest.starts_with('[') { rest.find(']').unwrap() + 1 } else { rest.find([',', '}', '\n']).unwrap() };
        &rest[..end]
    }
    pub fn read(path: &str) -> Summary {
        let text = std::fs::read_to_string(path).unwrap();
        let list = field(&text, "n_queried_per_level");
        Summary {
            n_queried_per_level: list.trim_matches(['[', ']']).split(',').map(|v| v.trim().parse().unwrap()).collect(),
            n_body_voxels: field(&text, "n_body_voxels").trim().parse().unwrap(),
            n_field_above_half: field(&text, "n_field_above_half").trim().parse().unwrap(),
        }
    }
}

fn load(path: &str) -> OnnxModel {
    init_runtime();
    OnnxModel::load(std::path::Path::new(path), ExecutionProvider::Cpu, 2).unwrap()
}

#[test]
fn depth_and_body_voxels_match_the_numpy_reference_of_the_fixture_scene() {
    let scene = scene();
    let depth = depth_voxels(&scene.front, &scene.back, 32).unwrap();
    let (shape, expected_depth) = read_npy_f32(&ifnet_fixture("expected_depth_voxels.npy"));
    assert_eq!(shape, vec![32, 32, 32]);
    let worst = depth.iter().zip(&expected_depth).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(worst <= 1e-6, "depth voxels: max |Δ| = {worst}");
    assert!(depth.iter().sum::<f32>() > 100.0, "the clothed ellipsoid leaves depth voxels");

    let body = body_voxels(&scene.body, 32).unwrap();
    let expected_body = read_npy_u8(&ifnet_fixture("expected_body_voxels.npy"));
    let mismatches: Vec<usize> = (0..body.len()).filter(|&i| (body[i] == 1.0) != (expected_body[i] == 1)).collect();
    assert!(
        mismatches.is_empty(),
        "{} body voxels differ, first at {:?}",
        mismatches.len(),
        &mismatches[..mismatches.len().min(5)]
    );
    assert_eq!(body.iter().filter(|&&v| v == 1.0).count(), expected().n_body_voxels);
}

#[test]
fn tiny_ifnet_matches_python_at_query_points_and_over_the_coarse_to_fine_field() {
    let model = load(&ifnet_fixture("tiny_ifnet.onnx"));
    assert_eq!(model_voxel_resolution(&model).unwrap(), 32);
    let scene = scene();
    let depth = depth_voxels(&scene.front, &scene.back, 32).unwrap();
    let body = body_voxels(&scene.body, 32).unwrap();

    let (_, points) = read_npy_f32(&ifnet_fixture("query_points.npy"));
    let (_, expected_points) = read_npy_f32(&ifnet_fixture("expected_query_occupancy.npy"));
    let grid = vec![1, 32, 32, 32];
    let out = model
        .run(vec![
            ("depth_voxels", TensorF32::new(grid.clone(), depth.clone())),
            ("body_voxels", TensorF32::new(grid, body.clone())),
            ("points", TensorF32::new(vec![1, points.len() / 3, 3], points)),
        ])
        .unwrap();
    let worst = out[0].values.iter().zip(&expected_points).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    println!("occupancy at 500 query points vs Python onnxruntime: max |Δ| = {worst:e}");
    assert!(worst <= 1e-4, "occupancy at the query points: max |Δ| = {worst}");

    let field = occupancy_with_model(&model, &depth, &body, 32, 128).unwrap();
    let summary = expected();
    assert_eq!(field.n_queried_per_level, summary.n_queried_per_level);
    assert_eq!(field.n_per_axis, 129);
    assert_eq!(field.values.iter().filter(|&&v| v > 0.5).count(), summary.n_field_above_half);
    let (shape, sampled) = read_npy_f32(&ifnet_fixture("expected_field_sampled.npy"));
    assert_eq!(shape, vec![43, 43, 43]);
    let mut worst = 0.0f32;
    for (s, expected) in sampled.iter().enumerate() {
        let (x, y, z) = (3 * (s % 43), 3 * (s / 43 % 43), 3 * (s / (43 * 43)));
        worst = worst.max((field.values[(z * 129 + y) * 129 + x] - expected).abs());
    }
    println!("coarse-to-fine field vs numpy: max |Δ| = {worst:e}");
    assert!(worst <= 1e-4, "coarse-to-fine field: max |Δ| = {worst}");
}

#[test]
fn complete_ifnet_node_meshes_the_tiny_models_field_into_one_side_mesh() {
    init_runtime();
    let scene = scene();
    let mut inputs = Inputs::default();
    inputs.insert("depth_front", scene.front);
    inputs.insert("depth_back", scene.back);
    inputs.insert("body", scene.body);
    let params =
        format!("(model: \"{}\", mcube_resolution: 128, onnxruntime: \"{LIBRARY}\")", ifnet_fixture("tiny_ifnet.onnx"));
    let outputs = run_node("complete.ifnet", &params, &inputs).unwrap();
    let mesh = outputs.get::<Mesh>("mesh").unwrap();
    let stats = outputs.get::<Metrics>("stats").unwrap();
    let summary = expected();
    for (level, n) in summary.n_queried_per_level.iter().enumerate() {
        assert_eq!(stats.values[&format!("n_queried_level{level}")], *n as f64);
    }
    assert!(mesh.triangles.len() > 100, "{} faces", mesh.triangles.len());
    assert_eq!(econ_geometry::face_components(mesh).1, 1, "largest component only");
    // The field fills the grid up to its border in places; smoothing moves vertices by a fraction of a cell.
    assert!(mesh.positions.iter().flatten().all(|c| c.abs() <= 1.02));
}

#[test]
fn an_analytic_sphere_field_comes_back_as_that_sphere_in_the_world_frame() {
    // The model: occupancy = sigmoid((0.45 − ‖p − (0.2, 0.3, −0.1)‖)/0.02) in grid_sample's
    // frame. §6.2's layout puts it at world (0.2, −0.3, −0.1) (p.y = −Y), stretched by ECON's
    // export (index 0 dropped, 2·idx/255 − 1): world = (256·p − 1)/255 per axis, y negated.
    let model = load(&ifnet_fixture("sphere_occupancy.onnx"));
    let zeros = vec![0.0f32; 8 * 8 * 8];
    let field = occupancy_with_model(&model, &zeros, &zeros, 8, 256).unwrap();
    assert_eq!(field.n_per_axis, 257);
    assert_eq!(field.n_queried_per_level.len(), 4);
    assert_eq!(field.n_queried_per_level[0], 33 * 33 * 33);
    assert_eq!(field.n_queried_per_level[3], 0, "the last level is only interpolated");
    let queried: usize = field.n_queried_per_level.iter().sum();
    assert!(queried < 129 * 129 * 129 / 5, "coarse to fine queries {queried} points");

    let mesh = field_to_mesh(&field).unwrap();
    let world_x = |p: f64| (256.0 * p - 1.0) / 255.0;
    let world_y = |p_y: f64| (-256.0 * p_y - 1.0) / 255.0;
    let centre = [world_x(0.2), world_y(0.3), world_x(-0.1)];
    let radius = 0.45 * 256.0 / 255.0;
    let distances: Vec<f64> =
        mesh.positions.iter().map(|p| (0..3).map(|a| (p[a] as f64 - centre[a]).powi(2)).sum::<f64>().sqrt()).collect();
    let worst = distances.iter().map(|d| (d - radius).abs()).fold(0.0, f64::max);
    println!("sphere: max |‖v − c‖ − r| = {worst:e} over {} vertices, {queried} points queried", mesh.positions.len());
    // Tolerance: the last level linearly interpolates a sigmoid of width 0.02 sampled every
    // 2/128, and marching cubes interpolates linearly again; measured 2.1e-4.
    assert!(worst < 1e-3, "max |‖v − c‖ − r| = {worst} over {} vertices", mesh.positions.len());
    assert!(mesh.positions.len() > 10_000);
    // Outward faces: positive enclosed volume.
    assert!(econ_geometry::signed_volume(&mesh) > 0.0);
}

#[test]
fn coarse_to_fine_refuses_a_model_that_sees_nothing() {
    let err = coarse_to_fine(64, |p: &[[f32; 3]]| -> Result<Vec<f32>, econ_learned::ifnet::IfnetError> {
        Ok(vec![0.1; p.len()])
    })
    .unwrap_err();
    assert_eq!(err, econ_learned::ifnet::IfnetError::Empty(33));
}

/// Reads the vertices and triangles of an OBJ (`v x y z`, `f a b c` with 1-based indices).
fn read_obj(path: &str) -> Mesh {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let (mut positions, mut triangles) = (Vec::new(), Vec::new());
    for line in text.lines() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let v: Vec<f32> = it.take(3).map(|x| x.parse().unwrap()).collect();
                positions.push([v[0], v[1], v[2]]);
            }
            Some("f") => {
                let f: Vec<u32> = it.map(|x| x.split('/').next().unwrap().parse::<u32>().unwrap() - 1).collect();
                for k in 1..f.len() - 1 {
                    triangles.push([f[0], f[k], f[k + 1]]);
                }
            }
            _ => {}
        }
    }
    Mesh::new(positions, triangles)
}

#[test]
fn the_anny_body_voxelised_at_256_agrees_with_an_independent_inside_outside_test() {
    // Anny's posed body (metres, +Z up, facing −Y) in the crop's world frame: x right, y up,
    // z toward the camera, height scaled to 1.8 units (the 90 % box of ECON's crop).
    let mut body = read_obj(&format!("{}/../anny_golden/anny_posed.obj", DATA));
    let (lo, hi) = body.positions.iter().fold(([f32::MAX; 3], [f32::MIN; 3]), |(lo, hi), p| {
        (std::array::from_fn(|a| lo[a].min(p[a])), std::array::from_fn(|a| hi[a].max(p[a])))
    });
    let centre: [f32; 3] = std::array::from_fn(|a| 0.5 * (lo[a] + hi[a]));
    let scale = 1.8 / (hi[2] - lo[2]);
    for p in &mut body.positions {
        let q = [p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]];
        *p = [q[0] * scale, q[2] * scale, -q[1] * scale];
    }
    let r = 256;
    let ours = body_voxels(&body, r).unwrap();
    // Independent: econ-geometry's voxeliser (ray parity along all three axes with a majority
    // vote, surface cells by dense sampling of each triangle), stored x fastest with y up.
    let options = econ_geometry::VoxelizeOptions { dims: [r as u32; 3], min: [-1.0; 3], max: [1.0; 3] };
    let theirs = econ_geometry::voxelize(&body, &options).unwrap();
    let (mut agree, mut ours_occupied, mut both_occupied, mut either_occupied) = (0usize, 0usize, 0usize, 0usize);
    for k in 0..r {
        for i in 0..r {
            for j in 0..r {
                let a = ours[(k * r + i) * r + j] == 1.0;
                let b = theirs.values[(k * r + (r - 1 - i)) * r + j] == 1.0;
                agree += (a == b) as usize;
                ours_occupied += a as usize;
                both_occupied += (a && b) as usize;
                either_occupied += (a || b) as usize;
            }
        }
    }
    let agreement = agree as f64 / (r * r * r) as f64;
    let iou = both_occupied as f64 / either_occupied as f64;
    println!("agreement {agreement:.6}, IoU of the occupied voxels {iou:.5}, {ours_occupied} occupied");
    assert!(agreement >= 0.999, "agreement {agreement}");
    assert!(iou >= 0.98, "IoU {iou}");
    assert!(ours_occupied > 100_000, "the body fills {ours_occupied} voxels");
}
