//! Hole filling on `human_holes` (the human scan with a front-chest patch and the head top
//! removed): one closed component, the chest hole filled close to the true chest, and the open
//! head top capped by a dome below the true crown, without spikes.

mod common;

use std::path::Path;

use econ_poisson::{reconstruct, PoissonSettings};

const PSR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/psr");
/// GT bounding-box diagonal, the error normaliser (data/psr/README.md).
const DIAG: f64 = 1.9848;
/// Removed boxes, metres, from data/psr/meta.json.
const CHEST: [[f64; 3]; 2] = [[-0.10, 0.28, 0.03], [0.10, 0.45, 0.40]];
const HEAD_TOP: [[f64; 3]; 2] = [[-0.20, 0.77, -0.20], [0.20, 0.90, 0.30]];

fn inside(p: [f64; 3], b: [[f64; 3]; 2]) -> bool {
    (0..3).all(|a| p[a] >= b[0][a] && p[a] <= b[1][a])
}

/// What the issue measures on a hole-filled reconstruction.
#[derive(Debug)]
struct HoleReport {
    topology: common::Topology,
    /// Mean / max distance of GT samples inside the chest box to the output, × diag.
    chest_mean: f64,
    chest_max: f64,
    /// Highest output point over the head (m) and the true crown (m).
    cap_top: f64,
    crown: f64,
    /// Largest distance of an output vertex inside the head-top box to the GT (m): the cap's sag.
    cap_max_distance: f64,
    /// Output vertices more than 5 mm outside the GT's bounding box (spikes).
    n_outside_bbox: usize,
}

fn measure(depth: u32, degree: u32) -> HoleReport {
    let cloud = econ_io::read_ply(&Path::new(PSR).join("human_holes.ply")).unwrap();
    let gt = econ_io::read_ply(&Path::new(PSR).join("human_gt.ply")).unwrap();
    // Degree 2 with PoissonRecon's point weight for it (2 × degree).
    let point_weight = 2.0 * degree as f64;
    let settings = PoissonSettings { depth, degree, point_weight, ..PoissonSettings::default() };
    let (v, t, _) = reconstruct(&cloud.positions, cloud.normals.as_ref().unwrap(), None, &settings, &|| false).unwrap();
    let topology = common::topology(v.len(), &t);
    let out_grid = common::TriangleGrid::new(&v, &t);
    let gt_grid = common::TriangleGrid::new(&gt.positions, &gt.triangles);
    // The convention: 100k area-uniform GT samples (seed 2), those inside the box.
    let chest: Vec<f64> = common::sample_surface(&gt.positions, &gt.triangles, 100_000, 2)
        .into_iter()
        .filter(|&p| inside(p, CHEST))
        .map(|p| out_grid.distance(p))
        .collect();
    let chest_mean = chest.iter().sum::<f64>() / chest.len() as f64 / DIAG;
    let chest_max = chest.iter().fold(0.0f64, |m, &d| m.max(d)) / DIAG;
    let in_head = |p: &[f32; 3]| inside(p.map(|x| x as f64), HEAD_TOP);
    let crown = gt.positions.iter().map(|p| p[1] as f64).fold(f64::MIN, f64::max);
    let cap_top = v.iter().filter(|p| in_head(p)).map(|p| p[1] as f64).fold(f64::MIN, f64::max);
    let cap_max_distance = v.iter().filter(|p| in_head(p)).map(|p| gt_grid.distance(p.map(|x| x as f64))).fold(0.0, f64::max);
    let (mut lo, mut hi) = ([f64::MAX; 3], [f64::MIN; 3]);
    for p in &gt.positions {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a] as f64);
            hi[a] = hi[a].max(p[a] as f64);
        }
    }
    let n_outside_bbox = v.iter().filter(|p| (0..3).any(|a| (p[a] as f64) < lo[a] - 5e-3 || (p[a] as f64) > hi[a] + 5e-3)).count();
    HoleReport { topology, chest_mean, chest_max, cap_top, crown, cap_max_distance, n_outside_bbox }
}

fn check(r: &HoleReport) {
    let topo = &r.topology;
    assert_eq!(
        (topo.n_boundary_edges, topo.n_nonmanifold_edges, topo.n_nonmanifold_vertices, topo.n_misoriented_edges),
        (0, 0, 0, 0),
        "closed, manifold, oriented: {r:#?}"
    );
    assert_eq!(topo.n_components, 1, "no extra components: {r:#?}");
    // Issue 5: chest-box GT→output mean ≤ 1.6e-3 × diag (PoissonRecon 1.1–1.6e-3); its max
    // 3.3e-3 (d8) to 5.1e-3 (d10): a fill that bulges or spikes shows here first.
    assert!(r.chest_mean <= 1.6e-3, "chest-box mean {:.3e} × diag: {r:#?}", r.chest_mean);
    assert!(r.chest_max <= 6e-3, "chest-box max {:.3e} × diag: {r:#?}", r.chest_max);
    // A dome below the true crown: PoissonRecon's top sits 3.8 cm below it (0.811 m vs 0.849 m).
    // Not clipped at the crown or the cube's top face (≈ 0.85 m), not sagging into the head.
    let below = r.crown - r.cap_top;
    assert!((0.005..=0.05).contains(&below), "cap top {:.4} m is {below:.4} m below the crown {:.4}: {r:#?}", r.cap_top, r.crown);
    assert!(r.cap_max_distance <= 0.05, "cap sags {:.4} m from the GT: {r:#?}", r.cap_max_distance);
    assert_eq!(r.n_outside_bbox, 0, "no spikes outside the GT's bounding box: {r:#?}");
}

#[test]
fn human_holes_at_depth_8_are_filled_smoothly() {
    let r = measure(8, 1);
    eprintln!("{r:#?}");
    check(&r);
}

/// Depth 9, as the default ECON_EX graph (depth 10 is measured by `examples/evaluate`: too
/// slow for the test suite).
#[test]
fn human_holes_at_depth_9_are_filled_smoothly() {
    let r = measure(9, 1);
    eprintln!("depth 9: {r:#?}");
    check(&r);
}

#[test]
fn human_holes_at_depth_8_are_filled_smoothly_with_degree_2() {
    let r = measure(8, 2);
    eprintln!("degree 2: {r:#?}");
    check(&r);
}

