//! Times `decimate` on a mesh file: `cargo run --release -p econ-geometry --example
//! decimate_file -- MESH.obj [TARGET_FACES] [--quality] [--save OUT.obj]` (e.g. ECON_EX's
//! depth-10 Poisson output). `--quality` adds the topology of the result and its distance to
//! the input (mean both ways over 200k seeded samples each); `--save` writes the result.
use std::time::Instant;

fn main() {
    let mut positional = Vec::new();
    let (mut quality, mut save) = (false, None);
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--quality" => quality = true,
            "--save" => save = Some(args.next().expect("--save needs a path")),
            _ => positional.push(arg),
        }
    }
    let path = positional.first().expect("usage: decimate_file MESH [TARGET_FACES] [--quality] [--save OUT.obj]");
    let target: usize = positional.get(1).map(|s| s.parse().expect("TARGET_FACES is a number")).unwrap_or(50_000);
    let mesh = econ_io::read_mesh(std::path::Path::new(path)).expect("readable mesh");
    println!("{} vertices, {} faces", mesh.positions.len(), mesh.triangles.len());
    let mut out = None;
    for _ in 0..2 {
        let (t0, cpu0) = (Instant::now(), cpu_secs());
        let decimated = econ_geometry::decimate(&mesh, target).expect("decimation");
        let cpu = match (cpu0, cpu_secs()) {
            (Some(a), Some(b)) => format!(" ({:.2} s of CPU)", b - a),
            _ => String::new(),
        };
        println!("decimated to {} faces in {:.2} s{cpu}", decimated.triangles.len(), t0.elapsed().as_secs_f64());
        out = Some(decimated);
    }
    let out = out.unwrap();
    if quality {
        let before = econ_geometry::topology(&mesh);
        let after = econ_geometry::topology(&out);
        println!(
            "topology: closed manifold {} (input {}), euler {} (input {}), components {} (input {})",
            after.is_closed_manifold(),
            before.is_closed_manifold(),
            after.euler_characteristic,
            before.euler_characteristic,
            after.n_components,
            before.n_components
        );
        let options = econ_geometry::DistanceMetricOptions { n_samples: 200_000, ..Default::default() };
        let m = econ_geometry::distance_metrics(&out, &mesh, &options).expect("metrics");
        println!(
            "distance to input (units x 100): symmetric mean {:.5}, input->decimated {:.5}, decimated->input {:.5}, max {:.4}",
            m.chamfer_cm, m.p2s_cm, m.prediction_to_reference_cm, m.hausdorff_cm
        );
    }
    if let Some(save) = save {
        let mut text = String::new();
        use std::fmt::Write;
        for p in &out.positions {
            writeln!(text, "v {} {} {}", p[0], p[1], p[2]).unwrap();
        }
        for t in &out.triangles {
            writeln!(text, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1).unwrap();
        }
        std::fs::write(save, text).expect("writable output");
    }
}

/// User + system CPU seconds of this process so far (Linux `/proc/self/stat`, 100 ticks/s),
/// which a busy host inflates far less than wall time.
fn cpu_secs() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let after_name = &stat[stat.rfind(')')? + 2..];
    let fields: Vec<&str> = after_name.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}
