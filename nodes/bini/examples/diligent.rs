//! Runs BiNI on the shared DiLiGenT objects and prints MADE, iterations and wall time
//! (`cargo run --release -p econ-bini --example diligent [jacobi|multigrid] [cg_tol] [f64]`).

#[path = "../tests/support/mod.rs"]
mod support;

use econ_bini::{IrlsSettings, NormalField, PixelGrid, Preconditioner, Projection, bini};

fn main() {
    let preconditioner = match std::env::args().nth(1).as_deref() {
        Some("jacobi") => Preconditioner::Jacobi,
        _ => Preconditioner::Multigrid,
    };
    let cg_tol: f64 = std::env::args().nth(2).map_or(1e-3, |s| s.parse().unwrap());
    // A third argument `f64`: the Jacobi path with the operator stored in f64 (default f32).
    let jacobi_f32_operator = std::env::args().nth(3).as_deref() != Some("f64");
    let mut total_secs = 0.0;
    for object in ["bear", "cat", "cow", "pot2"] {
        let dir = support::data_dir().join("diligent").join(object);
        let (w, h, normals) = support::read_normal_png(&dir.join("normal_map.png"));
        let mask = support::read_mask_png(&dir.join("mask.png"));
        let (fx, fy, cx, cy) = support::read_k(&dir.join("K.txt"));
        let (_, gt) = support::read_npz_member(&dir.join("depth_gt.npz"), "depth_gt");
        let start = std::time::Instant::now();
        let grid = PixelGrid::new(w, h, &mask);
        let field = NormalField::from_world(&grid, &grid.gather(&normals), Projection::Perspective { fx, fy, cx, cy })
            .unwrap();
        let settings = IrlsSettings { preconditioner, cg_tol, jacobi_f32_operator, ..IrlsSettings::default() };
        let result = bini(&grid, &field, None, &settings, &mut |_, _, _| Ok(())).unwrap();
        let secs = start.elapsed().as_secs_f64();
        total_secs += secs;
        let depth: Vec<f64> = result.z.iter().map(|z| z.exp()).collect();
        let est = grid.to_image(&depth);
        let gt_masked: Vec<f64> = gt.iter().zip(&mask).map(|(&g, &m)| if m { g } else { f64::NAN }).collect();
        let made = support::made_median_scaled(&est, &gt_masked);
        println!(
            "{object}: {} px, {} IRLS, {} CG, E = {:.6}, MADE {made:.7} mm, {secs:.3} s",
            grid.n_pixels(),
            result.iterations(),
            result.cg_iterations,
            result.energies.last().unwrap()
        );
    }
    println!("total {total_secs:.3} s");
}
