//! Reconstruction checks on analytic fixtures (sphere, torus), the real human scan data, bad
//! input, and the node through the registry.

mod common;

use std::path::Path;
use std::sync::atomic::AtomicBool;

use econ_engine::{Inputs, NoProgress, NodeContext, NodeRegistry};
use econ_poisson::{reconstruct, PoissonError, PoissonSettings};
use econ_types::{Mesh, PointCloud};

const PSR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/psr");

fn sphere_points(n: usize, seed: u64) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let mut rng = common::Rng(seed);
    let mut pts = Vec::with_capacity(n);
    while pts.len() < n {
        let p = [2.0 * rng.next_f64() - 1.0, 2.0 * rng.next_f64() - 1.0, 2.0 * rng.next_f64() - 1.0];
        let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        if r > 1e-3 && r <= 1.0 {
            pts.push([(p[0] / r) as f32, (p[1] / r) as f32, (p[2] / r) as f32]);
        }
    }
    (pts.clone(), pts)
}

/// Area-uniform torus samples (R = 1, r = 0.4, axis z) by rejection on the minor angle.
fn torus_points(n: usize, seed: u64) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let (big_r, small_r) = (1.0f64, 0.4f64);
    let mut rng = common::Rng(seed);
    let (mut pts, mut nrm) = (Vec::new(), Vec::new());
    while pts.len() < n {
        let u = rng.next_f64() * std::f64::consts::TAU;
        let v = rng.next_f64() * std::f64::consts::TAU;
        if rng.next_f64() * (big_r + small_r) > big_r + small_r * v.cos() {
            continue;
        }
        let nn = [v.cos() * u.cos(), v.cos() * u.sin(), v.sin()];
        pts.push([((big_r + small_r * v.cos()) * u.cos()) as f32, ((big_r + small_r * v.cos()) * u.sin()) as f32, (small_r * v.sin()) as f32]);
        nrm.push(nn.map(|x| x as f32));
    }
    (pts, nrm)
}

fn assert_closed_manifold_oriented(topo: &common::Topology) {
    assert_eq!(topo.n_boundary_edges, 0, "closed: {topo:?}");
    assert_eq!(topo.n_nonmanifold_edges, 0, "edge-manifold: {topo:?}");
    assert_eq!(topo.n_nonmanifold_vertices, 0, "vertex-manifold: {topo:?}");
    assert_eq!(topo.n_misoriented_edges, 0, "consistently oriented: {topo:?}");
    assert_eq!(topo.n_unreferenced_vertices, 0, "{topo:?}");
}



/// Reconstructs `settings` from the points and checks the mesh is closed, manifold,
/// consistently oriented, one component, with Euler characteristic `euler`.
fn closed_surface(p: &[[f32; 3]], n: &[[f32; 3]], settings: &PoissonSettings, euler: i64) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let (v, t, _) = reconstruct(p, n, None, settings, &|| false).unwrap();
    let topo = common::topology(v.len(), &t);
    assert_closed_manifold_oriented(&topo);
    assert_eq!((topo.n_components, topo.euler), (1, euler));
    (v, t)
}

/// 100k exact samples of the unit sphere at depth 9 with B-splines of `degree`.
fn sphere_at_depth_9(degree: u32, point_weight: f64) {
    let (p, n) = sphere_points(100_000, 7);
    let settings = PoissonSettings { depth: 9, degree, point_weight, ..PoissonSettings::default() };
    let (v, t) = closed_surface(&p, &n, &settings, 2);
    // Acceptance (issue 5): volume within 0.1 % of 4π/3.
    let vol = common::volume(&v, &t);
    let exact = 4.0 / 3.0 * std::f64::consts::PI;
    assert!((vol / exact - 1.0).abs() < 1e-3, "volume {vol} vs {exact}");
    // Vertices on the unit sphere: PoissonRecon d9 reaches 6.7e-5 mean |r − 1| (sym-P2S abs);
    // allow 2× that for the mean radial error of the vertices.
    let mean_err = v.iter().map(|q| ((q[0] as f64).hypot(q[1] as f64).hypot(q[2] as f64) - 1.0).abs()).sum::<f64>() / v.len() as f64;
    eprintln!("degree {degree} sphere: volume / exact − 1 = {:.2e}, mean radial error {mean_err:.3e}", vol / exact - 1.0);
    assert!(mean_err < 1.4e-4, "mean radial error {mean_err}");
}

/// 100k exact samples of a torus (R 1, r 0.4) at depth 9 with B-splines of `degree`.
fn torus_at_depth_9(degree: u32, point_weight: f64) {
    let (p, n) = torus_points(100_000, 11);
    let settings = PoissonSettings { depth: 9, degree, point_weight, ..PoissonSettings::default() };
    let (v, t) = closed_surface(&p, &n, &settings, 0);
    // Acceptance (issue 5): volume within 0.1 % of 2π² R r².
    let vol = common::volume(&v, &t);
    let exact = 2.0 * std::f64::consts::PI.powi(2) * 1.0 * 0.4f64.powi(2);
    eprintln!("degree {degree} torus: volume / exact − 1 = {:.2e}", vol / exact - 1.0);
    assert!((vol / exact - 1.0).abs() < 1e-3, "volume {vol} vs {exact}");
}

/// point_weight 0: the Neumann system leaves χ's constant free; the surface must still be
/// found. (In a tight cube the unscreened field also crosses the iso-value near the cube's
/// faces, so the cube is made roomy here.)
fn unscreened_finds_its_iso_surface(degree: u32) {
    let (p, n) = sphere_points(20_000, 13);
    let settings = PoissonSettings { depth: 7, degree, point_weight: 0.0, scale: 2.0, ..PoissonSettings::default() };
    let (v, t) = closed_surface(&p, &n, &settings, 2);
    let vol = common::volume(&v, &t);
    assert!((vol / (4.0 / 3.0 * std::f64::consts::PI) - 1.0).abs() < 0.02, "volume {vol}");
}

#[test]
fn sphere_at_depth_9_is_a_closed_sphere_with_the_analytic_volume() {
    sphere_at_depth_9(1, 2.0);
}

#[test]
fn torus_at_depth_9_has_euler_characteristic_zero_and_the_analytic_volume() {
    torus_at_depth_9(1, 2.0);
}

#[test]
fn unscreened_reconstruction_finds_its_iso_surface() {
    unscreened_finds_its_iso_surface(1);
}

#[test]
fn degree_2_sphere_at_depth_9_is_a_closed_sphere_with_the_analytic_volume() {
    sphere_at_depth_9(2, 4.0);
}

#[test]
fn degree_2_torus_at_depth_9_has_euler_characteristic_zero_and_the_analytic_volume() {
    torus_at_depth_9(2, 4.0);
}

#[test]
fn degree_2_unscreened_finds_its_iso_surface() {
    unscreened_finds_its_iso_surface(2);
}

#[test]
fn human_scan_at_depth_8_is_closed_and_close_to_the_ground_truth() {
    let cloud = econ_io::read_ply(&Path::new(PSR).join("human_200k.ply")).unwrap();
    let gt = econ_io::read_ply(&Path::new(PSR).join("human_gt.ply")).unwrap();
    let settings = PoissonSettings { depth: 8, ..PoissonSettings::default() };
    let (v, t, _) = reconstruct(&cloud.positions, cloud.normals.as_ref().unwrap(), None, &settings, &|| false).unwrap();
    let topo = common::topology(v.len(), &t);
    assert_closed_manifold_oriented(&topo);
    assert_eq!(topo.n_components, 1, "{topo:?}");
    let diag = 1.9848; // GT bbox diagonal, data/psr/README.md
    let gt_grid = common::TriangleGrid::new(&gt.positions, &gt.triangles);
    let out_grid = common::TriangleGrid::new(&v, &t);
    let n = 20_000;
    let out_to_gt = common::sample_surface(&v, &t, n, 1).iter().map(|&p| gt_grid.distance(p)).sum::<f64>() / n as f64 / diag;
    let gt_to_out = common::sample_surface(&gt.positions, &gt.triangles, n, 2).iter().map(|&p| out_grid.distance(p)).sum::<f64>() / n as f64 / diag;
    // PoissonRecon 18.75 at depth 8: 1.12e-4 out→GT, 1.29e-4 GT→out (reference/poisson-and-mc.md §3.3);
    // 20k samples give a mean within a few % of the 100k one, so gate at PoissonRecon + 10 %.
    assert!(out_to_gt < 1.23e-4, "out→GT {out_to_gt:.3e}");
    assert!(gt_to_out < 1.42e-4, "GT→out {gt_to_out:.3e}");
}

#[test]
fn bad_inputs_are_rejected_with_clear_errors() {
    let s = PoissonSettings { depth: 6, ..PoissonSettings::default() };
    let never = || false;
    assert!(matches!(reconstruct(&[], &[], None, &s, &never), Err(PoissonError::NoPoints)));
    let (mut p, mut n) = sphere_points(1000, 3);
    p[5][1] = f32::NAN;
    assert!(matches!(reconstruct(&p, &n, None, &s, &never), Err(PoissonError::NonFinitePosition { index: 5 })));
    p[5][1] = 0.0;
    n[9] = [0.0; 3];
    assert!(matches!(reconstruct(&p, &n, None, &s, &never), Err(PoissonError::ZeroNormal { index: 9 })));
    let same = vec![[0.3f32, 0.2, 0.1]; 50];
    assert!(matches!(reconstruct(&same, &same, None, &s, &never), Err(PoissonError::Coincident)));
    let (p, n) = sphere_points(100_000, 3);
    // At depth 16 nearly every sample has its own 8³ block: ≈5 GiB by the estimate, over 1 GiB.
    let deep = PoissonSettings { depth: 16, max_memory_bytes: 1 << 30, ..PoissonSettings::default() };
    let err = reconstruct(&p, &n, None, &deep, &never).unwrap_err();
    assert!(matches!(err, PoissonError::Memory { .. }), "{err}");
    assert!(err.to_string().contains("GiB"), "says how much it needs: {err}");
}

#[test]
fn poisson_node_runs_through_the_registry() {
    let mut reg = NodeRegistry::new();
    econ_poisson::register(&mut reg).unwrap();
    let node = reg.node("poisson").unwrap();
    let params = node.parse_params("(depth: 6, threads: 1)").unwrap();
    let (p, n) = sphere_points(20_000, 5);
    let mut inputs = Inputs::default();
    inputs.insert("points", PointCloud { positions: p, normals: Some(n), weights: None });
    let cancel = AtomicBool::new(false);
    let ctx = NodeContext::new("poisson", 1, Path::new("."), &NoProgress, &cancel);
    let out = node.run(&ctx, params.as_ref(), &inputs).unwrap();
    let mesh = out.get::<Mesh>("mesh").unwrap();
    assert_eq!(common::topology(mesh.n_vertices(), &mesh.triangles).euler, 2);
    // Points without normals are refused.
    let mut no_normals = Inputs::default();
    no_normals.insert("points", PointCloud { positions: vec![[0.0; 3]; 3], normals: None, weights: None });
    let err = node.run(&ctx, params.as_ref(), &no_normals).err().unwrap();
    assert!(err.to_string().contains("normals"), "{err}");
}




#[test]
fn degree_2_runs_through_the_node_and_bad_degrees_are_refused() {
    let mut reg = NodeRegistry::new();
    econ_poisson::register(&mut reg).unwrap();
    let node = reg.node("poisson").unwrap();
    let params = node.parse_params("(depth: 6, degree: 2, threads: 1)").unwrap();
    let (p, n) = sphere_points(20_000, 5);
    let mut inputs = Inputs::default();
    inputs.insert("points", PointCloud { positions: p.clone(), normals: Some(n.clone()), weights: None });
    let cancel = AtomicBool::new(false);
    let ctx = NodeContext::new("poisson", 1, Path::new("."), &NoProgress, &cancel);
    let out = node.run(&ctx, params.as_ref(), &inputs).unwrap();
    let mesh = out.get::<Mesh>("mesh").unwrap();
    let topo = common::topology(mesh.n_vertices(), &mesh.triangles);
    assert_closed_manifold_oriented(&topo);
    assert_eq!(topo.euler, 2);
    let bad = node.parse_params("(degree: 3)").unwrap();
    let err = node.run(&ctx, bad.as_ref(), &inputs).err().unwrap();
    assert!(err.to_string().contains("degree"), "{err}");
    let s = PoissonSettings { depth: 6, degree: 0, ..PoissonSettings::default() };
    assert!(matches!(reconstruct(&p, &n, None, &s, &|| false), Err(PoissonError::Degree { degree: 0 })));
    let s = PoissonSettings { depth: 1, degree: 2, ..PoissonSettings::default() };
    assert!(matches!(reconstruct(&p, &n, None, &s, &|| false), Err(PoissonError::Depth { depth: 1 })));
}


#[test]
fn degree_2_at_shallow_depths_gives_closed_spheres() {
    // Depths 3–5: the coarsest level is the finest (8–32 cells per axis) and the folded face
    // functions matter. (At depth 2, 4 cells of 0.55 per axis, the smooth field reaches the
    // cube's faces and the surface is cut open there, as an unscreened field in a tight cube.)
    let (p, n) = sphere_points(5_000, 17);
    for depth in 3..=5 {
        let settings = PoissonSettings { depth, degree: 2, point_weight: 4.0, ..PoissonSettings::default() };
        let (v, t, _) = reconstruct(&p, &n, None, &settings, &|| false).unwrap();
        let topo = common::topology(v.len(), &t);
        assert_closed_manifold_oriented(&topo);
        assert!(!t.is_empty(), "depth {depth}: a surface");
        if depth <= 4 {
            assert_eq!((topo.n_components, topo.euler), (1, 2), "depth {depth}");
        }
    }
}
