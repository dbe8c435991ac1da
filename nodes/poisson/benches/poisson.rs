//! Benchmarks screened Poisson reconstruction of `human_200k` (200k oriented points) at the
//! depths ECON uses, on all threads and on one.
//!
//! Beside PoissonRecon in the same run: build it yourself from its public source in a scratch
//! directory outside this repository and point `POISSONRECON_BIN` at the binary; the bench then
//! also times `PoissonRecon --in human_200k.ply --depth D` with `--parallel 2` (one thread) and
//! with OpenMP on all threads (`OMP_WAIT_POLICY=passive`). Without the variable those benches
//! only say that they were skipped.

use std::path::Path;
use std::process::Command;

use econ_poisson::{reconstruct, PoissonSettings};

const HUMAN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/psr/human_200k.ply");

fn main() {
    divan::main();
}

/// Ours on `threads` rayon threads (0 = all).
fn ours(bencher: divan::Bencher, depth: u32, threads: usize) {
    let cloud = econ_io::read_ply(Path::new(HUMAN)).expect("human_200k.ply from ../shared/data/psr");
    let normals = cloud.normals.clone().expect("normals");
    let settings = PoissonSettings { depth, ..PoissonSettings::default() };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("thread pool");
    bencher.bench_local(|| {
        pool.install(|| reconstruct(&cloud.positions, &normals, None, &settings, &|| false).expect("reconstruction"))
    });
}

#[divan::bench(args = [9, 10], sample_count = 2, sample_size = 1)]
fn human_200k(bencher: divan::Bencher, depth: u32) {
    ours(bencher, depth, 0);
}

#[divan::bench(args = [9, 10], sample_count = 2, sample_size = 1)]
fn human_200k_one_thread(bencher: divan::Bencher, depth: u32) {
    ours(bencher, depth, 1);
}

/// PoissonRecon on the same points and depth; `one_thread` picks `--parallel 2` (none).
fn poissonrecon(bencher: divan::Bencher, depth: u32, one_thread: bool) {
    let Some(binary) = std::env::var_os("POISSONRECON_BIN") else {
        eprintln!("POISSONRECON_BIN is not set: PoissonRecon is not timed");
        return;
    };
    let out = std::env::temp_dir().join(format!("econ-bench-poissonrecon-{}.ply", std::process::id()));
    bencher.bench_local(|| {
        let mut c = Command::new(&binary);
        c.args(["--in", HUMAN, "--out"]).arg(&out).args(["--depth", &depth.to_string()]);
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
    poissonrecon(bencher, depth, false);
}

#[divan::bench(args = [9, 10], sample_count = 2, sample_size = 1)]
fn poissonrecon_human_200k_one_thread(bencher: divan::Bencher, depth: u32) {
    poissonrecon(bencher, depth, true);
}
