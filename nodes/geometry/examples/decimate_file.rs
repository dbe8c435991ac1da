//! Times `decimate` on a mesh file: `cargo run --release -p econ-geometry --example
//! decimate_file -- MESH.obj [TARGET_FACES]` (e.g. ECON_EX's depth-10 Poisson output).
use std::time::Instant;

fn main() {
    let mut args = std::env::args().skip(1);
    let path = args.next().expect("usage: decimate_file MESH [TARGET_FACES]");
    let target: usize = args.next().map(|s| s.parse().expect("TARGET_FACES is a number")).unwrap_or(50_000);
    let mesh = econ_io::read_mesh(std::path::Path::new(&path)).expect("readable mesh");
    println!("{} vertices, {} faces", mesh.positions.len(), mesh.triangles.len());
    for _ in 0..2 {
        let t0 = Instant::now();
        let out = econ_geometry::decimate(&mesh, target).expect("decimation");
        println!("decimated to {} faces in {:.2} s", out.triangles.len(), t0.elapsed().as_secs_f64());
    }
}
