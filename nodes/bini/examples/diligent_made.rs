//! BiNI on the four DiLiGenT objects of ../shared/data/diligent (perspective, k 2, 150
//! iterations, tol 1e-4) with both preconditioners: MADE (median-scale aligned, mm), IRLS and CG
//! iterations and wall seconds per object, for the crate README's tables.
//! `cargo run --release -p econ-bini --example diligent_made`

#[path = "../tests/support/mod.rs"]
mod support;

use std::time::Instant;

use econ_bini::{IrlsSettings, NormalField, PixelGrid, Preconditioner, Projection, bini};

fn main() {
    for preconditioner in [Preconditioner::Jacobi, Preconditioner::Multigrid] {
        let mut total_secs = 0.0;
        for object in ["bear", "cat", "cow", "pot2"] {
            let dir = support::data_dir().join("diligent").join(object);
            let (w, h, normals) = support::read_normal_png(&dir.join("normal_map.png"));
            let mask = support::read_mask_png(&dir.join("mask.png"));
            let (fx, fy, cx, cy) = support::read_k(&dir.join("K.txt"));
            let (_, gt) = support::read_npz_member(&dir.join("depth_gt.npz"), "depth_gt");
            let started = Instant::now();
            let grid = PixelGrid::new(w, h, &mask);
            let field =
                NormalField::from_world(&grid, &grid.gather(&normals), Projection::Perspective { fx, fy, cx, cy }).unwrap();
            let settings = IrlsSettings { preconditioner, ..IrlsSettings::default() };
            let r = bini(&grid, &field, None, &settings, &mut |_, _, _| Ok(())).unwrap();
            let secs = started.elapsed().as_secs_f64();
            total_secs += secs;
            let depth: Vec<f64> = r.z.iter().map(|z| z.exp()).collect();
            let est = grid.to_image(&depth);
            let gt_masked: Vec<f64> = gt.iter().zip(&mask).map(|(&g, &m)| if m { g } else { f64::NAN }).collect();
            let made = support::made_median_scaled(&est, &gt_masked);
            println!(
                "{preconditioner:?} {object}: MADE {made:.4} mm, {} IRLS, {} CG, energy {:.3}, {secs:.3} s",
                r.iterations(),
                r.cg_iterations,
                r.energies.last().unwrap()
            );
        }
        println!("{preconditioner:?} total {total_secs:.3} s");
    }
}
