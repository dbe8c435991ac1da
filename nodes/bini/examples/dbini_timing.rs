//! Times d-BiNI on the 512² synthetic case (ECON settings, multigrid) `ECON_RUNS` times (default 5)
//! and prints the wall time, the process CPU time and the solver counts of each run. For solver
//! work on a shared machine, where CPU time is steadier than wall time; the benchmark
//! (`cargo bench -p econ-bini`) is the number to report.
//! `cargo run --release -p econ-bini --example dbini_timing`

#[path = "../tests/support/mod.rs"]
mod support;

use std::time::Instant;

use econ_bini::{DbiniWeights, DepthPrior, IrlsSettings, NormalField, PixelGrid, Preconditioner, Projection, dbini};

/// User + system CPU seconds of this process so far.
fn cpu_secs() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat.rsplit(')').next().unwrap_or("").split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}

fn main() {
    let dir = support::data_dir().join("dbini_synthetic");
    let mask = support::read_mask_png(&dir.join("mask.png"));
    let depth_mask = support::read_mask_png(&dir.join("depth_mask.png"));
    let (w, h, nf) = support::read_normal_png(&dir.join("normal_front.png"));
    let (_, _, nb) = support::read_normal_png(&dir.join("normal_back.png"));
    let grid = PixelGrid::new(w, h, &mask);
    let prior = |name: &str| {
        let (_, d) = support::read_npy(&dir.join(name));
        let valid = grid.gather(&depth_mask);
        let value = grid.gather(&d).iter().zip(&valid).map(|(&v, &ok)| if ok { v } else { 0.0 }).collect();
        DepthPrior { value, valid }
    };
    let (prior_front, prior_back) = (prior("depth_front_prior.npy"), prior("depth_back_prior.npy"));
    let (front, back) = (grid.gather(&nf), grid.gather(&nb));
    let runs: usize = std::env::var("ECON_RUNS").ok().and_then(|v| v.parse().ok()).unwrap_or(5);
    for _ in 0..runs {
        let (t, c) = (Instant::now(), cpu_secs());
        let fg = PixelGrid::new(w, h, &mask);
        let f = NormalField::from_world(&fg, &front, Projection::Orthographic).unwrap();
        let b = NormalField::from_world(&fg, &back, Projection::Orthographic).unwrap();
        let setup_secs = t.elapsed().as_secs_f64();
        let node = econ_bini::DbiniParams::default();
        let settings = IrlsSettings { k: node.k, cg_tol: node.cg_tol, preconditioner: Preconditioner::Multigrid, ..IrlsSettings::default() };
        let r = dbini(&fg, &f, &b, &prior_front, &prior_back, &DbiniWeights::default(), &settings, &mut |_, _, _| Ok(()))
            .unwrap();
        println!(
            "wall {:.3} s (grid and normals {setup_secs:.3} s), cpu {:.2} s, {} IRLS, {} CG",
            t.elapsed().as_secs_f64(),
            cpu_secs() - c,
            r.iterations(),
            r.cg_iterations
        );
    }
}
