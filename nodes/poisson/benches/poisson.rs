//! Benchmarks screened Poisson reconstruction of `human_200k` (200k oriented points) at the
//! depths ECON uses (PoissonRecon 18.75, one thread, this VM: 6.5 s at depth 9, 21.0 s at 10).

use std::path::Path;

use econ_poisson::{reconstruct, PoissonSettings};

const HUMAN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/psr/human_200k.ply");

fn main() {
    divan::main();
}

#[divan::bench(args = [9, 10], sample_count = 2, sample_size = 1)]
fn human_200k(bencher: divan::Bencher, depth: u32) {
    let cloud = econ_io::read_ply(Path::new(HUMAN)).expect("human_200k.ply from ../shared/data/psr");
    let normals = cloud.normals.clone().expect("normals");
    let settings = PoissonSettings { depth, ..PoissonSettings::default() };
    bencher.bench_local(|| reconstruct(&cloud.positions, &normals, None, &settings, &|| false).expect("reconstruction"));
}
