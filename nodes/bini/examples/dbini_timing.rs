//! Times d-BiNI on the 512² synthetic case (ECON settings, multigrid) `ECON_RUNS` times (default 5)
//! and prints the wall time, the process CPU time and the solver counts of each run. For solver
//! work on a shared machine, where CPU time is steadier than wall time; the benchmark
//! (`cargo bench -p econ-bini`) is the number to report.
//! `cargo run --release -p econ-bini --example dbini_timing`

#[path = "../tests/support/mod.rs"]
mod support;

use std::time::Instant;

use econ_bini::{DbiniWeights, IrlsSettings, NormalField, PixelGrid, Preconditioner, Projection, dbini};

/// User + system CPU seconds of this process so far.
fn cpu_secs() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat.rsplit(')').next().unwrap_or("").split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}

fn main() {
    let support::DbiniCase { mask, grid, front, back, prior_front, prior_back } = support::dbini_case();
    let (w, h) = (grid.width, grid.height);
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
