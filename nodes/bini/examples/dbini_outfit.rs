//! Runs d-BiNI as the ECON_EX graph does (thickness 0, robust prior 0.01 world units, or the
//! scale given as the second argument, 0 = quadratic) on its inputs exported from a graph run
//! as .npy: outputs `in_nf: (from: "oracle.normal_front", format: "npy")`, likewise `in_nb`
//! (`oracle.normal_back`), `in_mask` (`subject.mask`), `in_pf` / `in_pb` / `in_pm`
//! (`body_render.depth_front` / `depth_back` / `mask`). Prints the solver counts and time;
//! `TRACE=1` prints the energy and its relative change after each IRLS iteration. `CG_TOL`,
//! `JACOBI=1`, `MAX_ITER` override the node's solver settings, `SCALE` the px per world unit
//! (default width / 2, which a crop must set to its full image's).
//! `cargo run --release -p econ-bini --example dbini_outfit -- DIR [SCALE]`

#[path = "../tests/support/mod.rs"]
mod support;

use std::time::Instant;

use econ_bini::{DbiniWeights, DepthPrior, IrlsSettings, NormalField, PixelGrid, Preconditioner, Projection, dbini};

fn main() {
    let dir = std::path::PathBuf::from(std::env::args().nth(1).expect("directory of the exported inputs"));
    let robust: f64 = std::env::args().nth(2).map(|v| v.parse().unwrap()).unwrap_or(0.01);
    let read = |name: &str| support::read_npy(&dir.join(format!("{name}.npy")));
    let (shape, mask) = read("in_mask");
    let (h, w) = (shape[0] as u32, shape[1] as u32);
    let mask: Vec<bool> = mask.iter().map(|&v| v != 0.0).collect();
    let (_, pm) = read("in_pm");
    let normals = |name: &str| -> Vec<[f64; 3]> { read(name).1.chunks(3).map(|c| [c[0], c[1], c[2]]).collect() };
    let (nf, nb) = (normals("in_nf"), normals("in_nb"));
    let grid = PixelGrid::new(w, h, &mask);
    let scale = std::env::var("SCALE").ok().map_or(w as f64 / 2.0, |v| v.parse().unwrap());
    let prior = |name: &str| {
        let (_, d) = read(name);
        let valid: Vec<bool> = grid.gather(&d).iter().zip(grid.gather(&pm)).map(|(v, m)| v.is_finite() && m != 0.0).collect();
        let value = grid.gather(&d).iter().zip(&valid).map(|(&v, &ok)| if ok { -v * scale } else { 0.0 }).collect();
        DepthPrior { value, valid }
    };
    let (pf, pb) = (prior("in_pf"), prior("in_pb"));
    let f = NormalField::from_world(&grid, &grid.gather(&nf), Projection::Orthographic).unwrap();
    let b = NormalField::from_world(&grid, &grid.gather(&nb), Projection::Orthographic).unwrap();
    let node = econ_bini::DbiniParams::default();
    let env = |k: &str| std::env::var(k).ok();
    let cg_tol = env("CG_TOL").map_or(node.cg_tol, |v| v.parse().unwrap());
    let preconditioner = if env("JACOBI").is_some() { Preconditioner::Jacobi } else { Preconditioner::Multigrid };
    let max_iter = env("MAX_ITER").map_or(150, |v| v.parse().unwrap());
    let settings = IrlsSettings { k: node.k, cg_tol, preconditioner, max_iter, ..IrlsSettings::default() };
    let weights = DbiniWeights { prior_robust_px: robust * scale, ..DbiniWeights::default() };
    let t = Instant::now();
    let mut last = f64::NAN;
    let r = dbini(&grid, &f, &b, &pf, &pb, &weights, &settings, &mut |it, _, e| {
        if std::env::var("TRACE").is_ok() {
            println!("{it:4} {e:.6} {:+.3e}", (e - last) / last);
        }
        last = e;
        Ok(())
    })
    .unwrap();
    println!("{} px, {:.3} s, {} IRLS, {} CG, energy {:.4}", grid.n_pixels(), t.elapsed().as_secs_f64(), r.iterations(), r.cg_iterations, r.energies.last().unwrap());
}
