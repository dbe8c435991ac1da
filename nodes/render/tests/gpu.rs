//! The wgpu backend against the CPU rasterizer. Without an adapter these tests check the
//! fallback instead, unless ECON_REQUIRE_GPU=1 (CI with lavapipe) makes that a failure.

mod common;

use std::sync::atomic::AtomicBool;

use econ_engine::{Inputs, NodeContext, NodeError, NodeRegistry, NoProgress};
use econ_render::gpu::GpuRenderer;
use econ_render::{render_view_cpu, Camera, Projection, RenderError, Rendered, Viewpoint};
use econ_types::{FaceIndexMap, NormalMap};

/// The shared renderer, or `None` (after saying why) when no adapter exists and none is required.
fn gpu() -> Option<&'static GpuRenderer> {
    match GpuRenderer::shared() {
        Ok(gpu) => {
            eprintln!("wgpu adapter: {}", gpu.adapter_name());
            Some(gpu)
        }
        Err(e) => {
            let required = std::env::var("ECON_REQUIRE_GPU").is_ok_and(|v| v == "1");
            assert!(!required, "ECON_REQUIRE_GPU=1 but the wgpu backend is unusable: {e}");
            eprintln!("no usable wgpu adapter ({e}); checking the CPU fallback only");
            None
        }
    }
}

/// Agreement of two renders of the same view.
#[derive(Debug)]
struct Agreement {
    n_covered: usize,
    /// Pixels covered by one backend only (silhouette edge pixels whose centre sits within
    /// rounding of an edge).
    n_mask_differs: usize,
    /// Pixels both cover but with different nearest triangles.
    n_face_differs: usize,
    /// Over pixels with the same triangle:
    max_normal_diff: f64,
    mean_normal_diff: f64,
    max_depth_diff: f64,
}

fn compare(a: &Rendered, b: &Rendered) -> Agreement {
    let (mut n_covered, mut n_mask_differs, mut n_face_differs, mut n_same) = (0, 0, 0, 0usize);
    let (mut max_normal_diff, mut sum_normal_diff, mut max_depth_diff) = (0.0f64, 0.0f64, 0.0f64);
    for i in 0..a.mask.data.len() {
        let (ma, mb) = (a.mask.data[i], b.mask.data[i]);
        n_covered += (ma || mb) as usize;
        if ma != mb {
            n_mask_differs += 1;
            continue;
        }
        if !ma {
            assert_eq!(a.face.face[i], FaceIndexMap::BACKGROUND);
            assert_eq!(b.face.face[i], FaceIndexMap::BACKGROUND);
            continue;
        }
        if a.face.face[i] != b.face.face[i] {
            n_face_differs += 1;
            continue;
        }
        let (na, nb) = (a.normal.normal_in_world[i], b.normal.normal_in_world[i]);
        let d = (0..3).map(|k| (na[k] as f64 - nb[k] as f64).abs()).fold(0.0, f64::max);
        max_normal_diff = max_normal_diff.max(d);
        sum_normal_diff += d;
        max_depth_diff = max_depth_diff.max((a.depth.depth[i] as f64 - b.depth.depth[i] as f64).abs());
        n_same += 1;
    }
    Agreement {
        n_covered,
        n_mask_differs,
        n_face_differs,
        max_normal_diff,
        mean_normal_diff: sum_normal_diff / n_same.max(1) as f64,
        max_depth_diff,
    }
}

/// Tolerances for CPU vs wgpu, from where the two legitimately differ:
/// - coverage: both snap to 1/256 px with the top-left rule, but the GPU snaps f32 screen
///   positions, so a centre within ~1e-4 px of an edge may go either way: ≤ 0.2 % of the
///   covered pixels may differ in mask, and ≤ 0.5 % in the nearest triangle (also where two
///   surfaces are within f32 depth rounding of each other);
/// - normals: the GPU interpolates in f32 at its own barycentrics (one f32 ulp of a ~500 px
///   coordinate ≈ 3e-5 px), so normals agree to 1e-3 max (steep normal gradients at creases)
///   and 1e-5 mean; depth to 1e-4, the analytic depth tolerance of issue 3 (the GPU
///   interpolates depth as an f32 varying; measured on lavapipe: ≤ 3.1e-5 orthographic body,
///   ≤ 1.1e-5 perspective; normals ≤ 6.3e-4 max, ≤ 1.3e-6 mean; no mask or triangle differences).
fn assert_agrees(what: &str, agreement: &Agreement) {
    eprintln!("{what}: {agreement:?}");
    let n = agreement.n_covered as f64;
    assert!(agreement.n_covered > 1000, "{what}: nothing rendered");
    assert!(agreement.n_mask_differs as f64 <= 0.002 * n, "{what}: masks differ: {agreement:?}");
    assert!(agreement.n_face_differs as f64 <= 0.005 * n, "{what}: triangles differ: {agreement:?}");
    assert!(agreement.max_normal_diff <= 1e-3, "{what}: normals differ: {agreement:?}");
    assert!(agreement.mean_normal_diff <= 1e-5, "{what}: normals differ on average: {agreement:?}");
    assert!(agreement.max_depth_diff <= 1e-4, "{what}: depths differ: {agreement:?}");
}

#[test]
fn wgpu_and_cpu_agree_on_the_body_mesh_front_back_and_around() {
    let Some(gpu) = gpu() else { return };
    let mesh = common::human_in_crop();
    let camera = Camera::orthographic(512);
    for viewpoint in [Viewpoint::Front, Viewpoint::Back, Viewpoint::Orbit { yaw_rad: std::f64::consts::FRAC_PI_2 }, Viewpoint::Orbit { yaw_rad: 4.0 }] {
        let cpu = render_view_cpu(&mesh, &camera, viewpoint);
        let wgpu = gpu.render(&mesh, &camera, viewpoint).unwrap();
        assert_eq!(cpu.depth.kind, wgpu.depth.kind);
        assert_agrees(&format!("{viewpoint:?}"), &compare(&cpu, &wgpu));
    }
}

#[test]
fn wgpu_and_cpu_agree_with_a_perspective_camera() {
    let Some(gpu) = gpu() else { return };
    let mut mesh = common::human_in_crop();
    for p in &mut mesh.positions {
        p[2] -= 3.0;
    }
    let camera = Camera { width: 300, height: 400, projection: Projection::Perspective { fx: 450.0, fy: 455.0, cx: 149.0, cy: 201.5 } };
    for viewpoint in [Viewpoint::Front, Viewpoint::Back] {
        if viewpoint == Viewpoint::Back {
            // Camera at the origin looking along +z: put the body behind it.
            for p in &mut mesh.positions {
                p[2] += 6.0;
            }
        }
        let cpu = render_view_cpu(&mesh, &camera, viewpoint);
        let wgpu = gpu.render(&mesh, &camera, viewpoint).unwrap();
        assert_agrees(&format!("perspective {viewpoint:?}"), &compare(&cpu, &wgpu));
    }
}

#[test]
fn wgpu_sphere_normals_match_the_analytic_sphere() {
    // As the CPU test: icosphere subdivision 7, inside 0.9 r, acceptance tolerance 1e-3.
    let Some(gpu) = gpu() else { return };
    let radius = 0.8f64;
    let mesh = common::icosphere(7, radius as f32, [0.0; 3]);
    let n = 512u32;
    let back = gpu.render(&mesh, &Camera::orthographic(n), Viewpoint::Back).unwrap();
    let mut max_err = 0.0f64;
    for row in 0..n {
        for col in 0..n {
            let x = (col as f64 + 0.5) * 2.0 / n as f64 - 1.0;
            let y = 1.0 - (row as f64 + 0.5) * 2.0 / n as f64;
            if x * x + y * y > (0.9 * radius).powi(2) {
                continue;
            }
            let z = -(radius * radius - x * x - y * y).sqrt();
            let got = back.normal.normal_in_world[(row * n + col) as usize];
            let expected = [x / radius, y / radius, z / radius];
            max_err = max_err.max((0..3).map(|k| (got[k] as f64 - expected[k]).abs()).fold(0.0, f64::max));
            assert!((back.depth.depth[(row * n + col) as usize] as f64 - z).abs() < 1e-4);
        }
    }
    assert!(max_err < 1e-3, "normal error {max_err}");
}

#[test]
fn the_auto_backend_renders_what_the_cpu_renders_within_tolerance_and_wgpu_says_why_it_cannot() {
    let mesh = common::human_in_crop();
    let mut registry = NodeRegistry::new();
    econ_render::register(&mut registry).unwrap();
    let node = registry.node("render.mesh").unwrap();
    let mut inputs = Inputs::default();
    inputs.insert("mesh", mesh.clone());
    let cancel = AtomicBool::new(false);
    let ctx = NodeContext::new("render", 2, std::path::Path::new("."), &NoProgress, &cancel);
    let run = |backend: &str| node.run(&ctx, node.parse_params(&format!("(resolution: 256, backend: \"{backend}\")")).unwrap().as_ref(), &inputs);
    let auto = run("auto").unwrap();
    let cpu = econ_render::render_cpu(&mesh, &Camera::orthographic(256), econ_types::View::Front);
    let auto_front = auto.get::<NormalMap>("normal_front").unwrap();
    match gpu() {
        None => {
            // Fell back to the CPU: identical maps.
            assert_eq!(auto_front, &cpu.normal);
            let err = run("wgpu").unwrap_err();
            assert!(matches!(err, NodeError::Failed(ref m) if m.contains("wgpu")), "{err}");
            assert!(matches!(GpuRenderer::shared(), Err(RenderError::NoAdapter | RenderError::Gpu(_))));
        }
        Some(_) => {
            let n_differs = auto_front.mask.iter().zip(&cpu.normal.mask).filter(|(a, b)| a != b).count();
            assert!(n_differs as f64 <= 0.002 * cpu.mask.n_inside() as f64, "{n_differs} mask pixels differ");
            assert!(run("wgpu").is_ok());
        }
    }
}
