//! Reconstructs a PLY point file and reports time, size, topology, volume and exact P2S
//! distances against a ground-truth mesh: `cargo run --release -p econ-poisson --example
//! evaluate -- POINTS.ply GT.ply DEPTH [DIAG] [OUT.ply] [key=value ...]`; the `key=value`
//! arguments override settings (`degree`, `iterations`, `point_weight`, `samples_per_node`, `scale`,
//! `full_depth`), `mesh=PATH` scores that mesh instead of reconstructing, and `regions=1`
//! splits the GT→output mean by region of the human.

#[path = "../tests/common/mod.rs"]
mod common;

use std::path::Path;
use std::time::Instant;

use econ_poisson::{reconstruct, PoissonSettings};

fn main() {
    let all: Vec<String> = std::env::args().collect();
    let (overrides, args): (Vec<String>, Vec<String>) = all.into_iter().partition(|a| a.contains('='));
    if args.len() < 4 {
        eprintln!("usage: evaluate POINTS.ply GT.ply DEPTH [DIAG] [OUT.ply] [key=value ...]");
        std::process::exit(2);
    }
    let cloud = econ_io::read_ply(Path::new(&args[1])).expect("points");
    let gt = econ_io::read_ply(Path::new(&args[2])).expect("ground truth");
    let depth: u32 = args[3].parse().expect("depth");
    let diag: f64 = args.get(4).map(|s| s.parse().expect("diag")).unwrap_or(1.9848);
    let mut settings = PoissonSettings { depth, ..PoissonSettings::default() };
    let mut given_mesh = None;
    let mut regions = false;
    for o in &overrides {
        let (key, value) = o.split_once('=').expect("key=value");
        match key {
            "degree" => settings.degree = value.parse().expect("degree"),
            "iterations" => settings.iterations = value.parse().expect("iterations"),
            "point_weight" => settings.point_weight = value.parse().expect("point_weight"),
            "samples_per_node" => settings.samples_per_node = value.parse().expect("samples_per_node"),
            "scale" => settings.scale = value.parse().expect("scale"),
            "full_depth" => settings.full_depth = value.parse().expect("full_depth"),
            // GT→output means per body region (feet, hands, head, arms, body) of the human.
            "regions" => regions = value == "1",
            // Evaluate this mesh (e.g. another tool's output) instead of reconstructing.
            "mesh" => given_mesh = Some(econ_io::read_ply(Path::new(value)).expect("mesh")),
            other => panic!("unknown setting {other}"),
        }
    }
    let normals = cloud.normals.clone().expect("normals");
    let (positions, triangles) = match given_mesh {
        Some(mesh) => (mesh.positions, mesh.triangles),
        None => {
            let t0 = Instant::now();
            let (positions, triangles, stats) = reconstruct(&cloud.positions, &normals, None, &settings, &|| false).expect("reconstruct");
            let wall_secs = t0.elapsed().as_secs_f64();
            println!("depth {depth}: {wall_secs:.2} s, {} V, {} F, {stats:?}", positions.len(), triangles.len());
            (positions, triangles)
        }
    };
    if let Some(out) = args.get(5) {
        econ_types::write_ply(Path::new(out), &econ_types::Mesh::new(positions.clone(), triangles.clone()), econ_types::PlyEncoding::BinaryLittleEndian).unwrap();
    }
    let topo = common::topology(positions.len(), &triangles);
    println!("topology {topo:?}, genus-equivalent handles vs GT χ=2: {}", (2 - topo.euler) / 2);
    println!("volume {:.6} (GT {:.6})", common::volume(&positions, &triangles), common::volume(&gt.positions, &gt.triangles));
    let out_samples = common::sample_surface(&positions, &triangles, 100_000, 1);
    let gt_samples = common::sample_surface(&gt.positions, &gt.triangles, 100_000, 2);
    let gt_grid = common::TriangleGrid::new(&gt.positions, &gt.triangles);
    let out_grid = common::TriangleGrid::new(&positions, &triangles);
    let t1 = Instant::now();
    let out_to_gt: f64 = out_samples.iter().map(|&p| gt_grid.distance(p)).sum::<f64>() / out_samples.len() as f64;
    let gt_to_out: f64 = gt_samples.iter().map(|&p| out_grid.distance(p)).sum::<f64>() / gt_samples.len() as f64;
    if regions {
        let region = |p: [f64; 3]| -> usize {
            if p[1] < -0.72 { 0 } else if p[0].abs() > 0.38 { 1 } else if p[1] > 0.62 { 2 } else if p[0].abs() > 0.2 && p[1] > 0.1 { 3 } else { 4 }
        };
        let mut sum = [0f64; 5];
        let mut cnt = [0usize; 5];
        for &p in &gt_samples {
            let r = region(p);
            sum[r] += out_grid.distance(p);
            cnt[r] += 1;
        }
        let names = ["feet", "hands", "head", "arms", "body"];
        for r in 0..5 {
            println!("region {}: n {} GT→out {:.3e}", names[r], cnt[r], sum[r] / cnt[r] as f64 / diag);
        }
    }
    println!(
        "P2S out→GT {:.3e}, GT→out {:.3e}, sym {:.3e} × diag ({:.1} s eval)",
        out_to_gt / diag,
        gt_to_out / diag,
        0.5 * (out_to_gt + gt_to_out) / diag,
        t1.elapsed().as_secs_f64()
    );
}
