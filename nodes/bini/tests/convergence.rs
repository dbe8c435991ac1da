//! d-BiNI's IRLS where it used to cycle: a 32×32 crop of an ECON_EX loose-outfit subject
//! (synth.subject family `outfits`, seed 9, rows 41–72, cols 224–255: the GT normal maps, the
//! subject's mask and the fitted body's depth renders, exported from `graphs/econ_ex.ron`).

mod support;

use econ_bini::{DbiniWeights, DepthPrior, IrlsSettings, NormalField, PixelGrid, Preconditioner, Projection, dbini};

#[test]
fn dbini_converges_on_a_loose_outfit_crop_where_the_bilateral_weights_cycled() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/outfit_hem_32.npz");
    let member = |name: &str| support::read_npz_member(&path, name);
    let (shape, mask) = member("mask");
    let (height, width) = (shape[0] as u32, shape[1] as u32);
    let mask: Vec<bool> = mask.iter().map(|&v| v != 0.0).collect();
    let grid = PixelGrid::new(width, height, &mask);
    let normals = |name: &str| -> Vec<[f64; 3]> {
        let (_, v) = member(name);
        grid.gather(&v.chunks(3).map(|c| [c[0], c[1], c[2]]).collect::<Vec<_>>())
    };
    let front = NormalField::from_world(&grid, &normals("normal_front"), Projection::Orthographic).unwrap();
    let back = NormalField::from_world(&grid, &normals("normal_back"), Projection::Orthographic).unwrap();
    let (_, prior_mask) = member("prior_mask");
    // World Z of the 512² render, 256 px per unit, to axial px (the dbini node's conversion).
    let prior = |name: &str| {
        let (_, world_z) = member(name);
        let valid: Vec<bool> =
            grid.gather(&world_z).iter().zip(grid.gather(&prior_mask)).map(|(v, m)| v.is_finite() && m != 0.0).collect();
        let value = grid.gather(&world_z).iter().zip(&valid).map(|(&v, &ok)| if ok { -256.0 * v } else { 0.0 }).collect();
        DepthPrior { value, valid }
    };
    let node = econ_bini::DbiniParams::default();
    let settings =
        IrlsSettings { k: node.k, cg_tol: node.cg_tol, preconditioner: Preconditioner::Multigrid, ..IrlsSettings::default() };
    let mut energies = Vec::new();
    let r = dbini(&grid, &front, &back, &prior("prior_front"), &prior("prior_back"), &DbiniWeights::default(), &settings, &mut |_, _, e| {
        energies.push(e);
        Ok(())
    })
    .unwrap();
    // Without damping the weights of a few pixels cycled from iteration 29 on (the energy
    // rose in 34 of the next 68 iterations, swinging between 70.3 and 71.2) until a swing
    // happened to land within tol at iteration 97 (energy 69.87); with the reversal damping
    // the energy rises once and IRLS converges at iteration 36 (energy 70.41).
    let rises = energies.windows(2).filter(|e| e[1] > e[0]).count();
    assert!(r.iterations() <= 45, "{} IRLS iterations", r.iterations());
    assert!(rises <= 2, "the energy rose in {rises} iterations: {energies:?}");
    // Within 1 % of the energy the cycling run reached after 97 iterations.
    assert!(*energies.last().unwrap() < 1.01 * 69.87, "final energy {}", energies.last().unwrap());
}
