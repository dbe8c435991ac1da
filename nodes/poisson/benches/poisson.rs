//! Benchmarks screened Poisson reconstruction of `human_200k` (200k oriented points) at the
//! depths ECON uses, on all threads and on one.
//!
//! Beside PoissonRecon in the same run: build it yourself from its public source in a scratch
//! directory outside this repository and point `POISSONRECON_BIN` at the binary; the bench then
//! also times `PoissonRecon --in human_200k.ply --depth D` with `--parallel 2` (one thread) and
//! with OpenMP on all threads (`OMP_WAIT_POLICY=passive`). Without the variable those benches
//! only say that they were skipped.
//!
//! Beside Open3D (ECON's Poisson) in the same run: point `OPEN3D_PYTHON` at a Python that can
//! `import open3d` (e.g. a venv with the `open3d` wheel; it wants `libusb-1.0-0` and imports
//! plotly and dash). Each sample starts one Python process that reads the points and times
//! `create_from_point_cloud_poisson(depth, n_threads)` itself; that time is printed
//! (`open3d depth D threads T: S s`) and is the one to compare, since divan's figure for these
//! benches also holds the interpreter start and the import of open3d.

use std::path::Path;
use std::process::Command;

use econ_poisson::{reconstruct, PoissonSettings};

const HUMAN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/psr/human_200k.ply");

fn main() {
    divan::main();
}

/// Ours on `threads` rayon threads (0 = all), B-spline degree `degree` (degree 2 with
/// PoissonRecon's point weight for it, 4).
fn ours(bencher: divan::Bencher, depth: u32, threads: usize, degree: u32) {
    let cloud = econ_io::read_ply(Path::new(HUMAN)).expect("human_200k.ply from ../shared/data/psr");
    let normals = cloud.normals.clone().expect("normals");
    let settings = PoissonSettings { depth, degree, point_weight: 2.0 * degree as f64, ..PoissonSettings::default() };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("thread pool");
    bencher.bench_local(|| {
        pool.install(|| reconstruct(&cloud.positions, &normals, None, &settings, &|| false).expect("reconstruction"))
    });
}

#[divan::bench(args = [9, 10], sample_count = 2, sample_size = 1)]
fn human_200k(bencher: divan::Bencher, depth: u32) {
    ours(bencher, depth, 0, 1);
}

#[divan::bench(args = [9, 10], sample_count = 2, sample_size = 1)]
fn human_200k_one_thread(bencher: divan::Bencher, depth: u32) {
    ours(bencher, depth, 1, 1);
}

#[divan::bench(args = [9, 10], sample_count = 2, sample_size = 1)]
fn human_200k_degree_2(bencher: divan::Bencher, depth: u32) {
    ours(bencher, depth, 0, 2);
}

#[divan::bench(args = [9, 10], sample_count = 2, sample_size = 1)]
fn human_200k_degree_2_one_thread(bencher: divan::Bencher, depth: u32) {
    ours(bencher, depth, 1, 2);
}

/// PoissonRecon on the same points and depth; `one_thread` picks `--parallel 2` (none);
/// `degree` 2 runs `--degree 2` with its default point weight for it (`--pointWeight 4`).
fn poissonrecon(bencher: divan::Bencher, depth: u32, one_thread: bool, degree: u32) {
    let Some(binary) = std::env::var_os("POISSONRECON_BIN") else {
        eprintln!("POISSONRECON_BIN is not set: PoissonRecon is not timed");
        return;
    };
    let out = std::env::temp_dir().join(format!("econ-bench-poissonrecon-{}.ply", std::process::id()));
    bencher.bench_local(|| {
        let mut c = Command::new(&binary);
        c.args(["--in", HUMAN, "--out"]).arg(&out).args(["--depth", &depth.to_string()]);
        if degree == 2 {
            c.args(["--degree", "2", "--pointWeight", "4"]);
        }
        if one_thread {
            c.args(["--parallel", "2"]);
        } else {
            c.args(["--parallel", "0"]).env("OMP_WAIT_POLICY", "passive");
        }
        let status = c.output().expect("running PoissonRecon").status;
        assert!(status.success(), "PoissonRecon failed: {status}");
    });
    let _ = std::fs::remove_file(&out);
}

#[divan::bench(args = [9, 10], sample_count = 2, sample_size = 1)]
fn poissonrecon_human_200k(bencher: divan::Bencher, depth: u32) {
    poissonrecon(bencher, depth, false, 1);
}

#[divan::bench(args = [9, 10], sample_count = 2, sample_size = 1)]
fn poissonrecon_human_200k_degree_2(bencher: divan::Bencher, depth: u32) {
    poissonrecon(bencher, depth, false, 2);
}

#[divan::bench(args = [9, 10], sample_count = 2, sample_size = 1)]
fn poissonrecon_human_200k_one_thread(bencher: divan::Bencher, depth: u32) {
    poissonrecon(bencher, depth, true, 1);
}

/// Open3D on the same points and depth (`n_threads` = 1 or −1 = all), timed inside Python.
fn open3d(bencher: divan::Bencher, depth: u32, one_thread: bool) {
    let Some(python) = std::env::var_os("OPEN3D_PYTHON") else {
        eprintln!("OPEN3D_PYTHON is not set: Open3D is not timed");
        return;
    };
    let threads = if one_thread { 1 } else { -1 };
    let script = format!(
        "import sys, time, open3d as o3d\n\
         pcd = o3d.io.read_point_cloud(sys.argv[1])\n\
         t = time.perf_counter()\n\
         mesh, _ = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(pcd, depth={depth}, n_threads={threads})\n\
         print(f'open3d depth {depth} threads {threads}: {{time.perf_counter() - t:.3f}} s, {{len(mesh.triangles)}} triangles', file=sys.stderr)\n"
    );
    bencher.bench_local(|| {
        let output = Command::new(&python).arg("-c").arg(&script).arg(HUMAN).output().expect("running Open3D's Python");
        assert!(output.status.success(), "Open3D failed: {}", String::from_utf8_lossy(&output.stderr));
        eprint!("{}", String::from_utf8_lossy(&output.stderr));
    });
}

#[divan::bench(args = [9, 10], sample_count = 2, sample_size = 1)]
fn open3d_human_200k(bencher: divan::Bencher, depth: u32) {
    open3d(bencher, depth, false);
}

#[divan::bench(args = [9, 10], sample_count = 2, sample_size = 1)]
fn open3d_human_200k_one_thread(bencher: divan::Bencher, depth: u32) {
    open3d(bencher, depth, true);
}
