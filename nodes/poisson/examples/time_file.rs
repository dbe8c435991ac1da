//! Times only the reconstruction of a PLY point file (no scoring): `cargo run --release -p
//! econ-poisson --example time_file -- POINTS.ply DEPTH [THREADS] [OUT.ply] [degree=D]
//! [point_weight=A]`; prints the wall time, the run counters and a digest of the output mesh
//! (to compare runs bit for bit).

use std::hash::{Hash, Hasher};
use std::path::Path;
use std::time::Instant;

use econ_poisson::{reconstruct, PoissonSettings};

fn main() {
    let (overrides, args): (Vec<String>, Vec<String>) = std::env::args().partition(|a| a.contains('='));
    if args.len() < 3 {
        eprintln!("usage: time_file POINTS.ply DEPTH [THREADS] [OUT.ply] [degree=D] [point_weight=A]");
        std::process::exit(2);
    }
    let cloud = econ_io::read_ply(Path::new(&args[1])).expect("points");
    let depth: u32 = args[2].parse().expect("depth");
    let threads: usize = args.get(3).map(|s| s.parse().expect("threads")).unwrap_or(0);
    let normals = cloud.normals.clone().expect("normals");
    let mut settings = PoissonSettings { depth, ..PoissonSettings::default() };
    for o in &overrides {
        match o.split_once('=') {
            Some(("degree", v)) => settings.degree = v.parse().expect("degree"),
            Some(("point_weight", v)) => settings.point_weight = v.parse().expect("point_weight"),
            _ => panic!("unknown setting {o}"),
        }
    }
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("thread pool");
    let t0 = Instant::now();
    let (positions, triangles, stats) =
        pool.install(|| reconstruct(&cloud.positions, &normals, None, &settings, &|| false)).expect("reconstruct");
    let wall_secs = t0.elapsed().as_secs_f64();
    let mut hasher = std::collections::hash_map::DefaultHasher::new();
    for p in &positions {
        p.map(f32::to_bits).hash(&mut hasher);
    }
    triangles.hash(&mut hasher);
    println!(
        "depth {depth}, {} threads: {wall_secs:.2} s, {} V, {} F, digest {:016x}, {stats:?}",
        pool.current_num_threads(),
        positions.len(),
        triangles.len(),
        hasher.finish()
    );
    if let Some(out) = args.get(4) {
        let mesh = econ_types::Mesh::new(positions, triangles);
        econ_types::write_ply(Path::new(out), &mesh, econ_types::PlyEncoding::BinaryLittleEndian).expect("writing the mesh");
    }
}
