//! Marching cubes against analytic level sets: sphere and torus SDFs at 256³, random fields.

use econ_geometry::sample::Rng;
use econ_geometry::{marching_cubes, marching_cubes_voxel_grid, signed_volume, topology, InsideIs, ScalarGridView};
use econ_types::VoxelGrid;

/// A cell-centred grid over `[-1, 1]³` with `n` samples per axis filled from `f`.
fn grid_over_unit_cube(n: u32, f: impl Fn([f32; 3]) -> f32) -> VoxelGrid {
    let spacing = 2.0 / n as f32;
    let mut values = Vec::with_capacity((n * n * n) as usize);
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let p = [i, j, k].map(|c| -1.0 + (c as f32 + 0.5) * spacing);
                values.push(f(p));
            }
        }
    }
    VoxelGrid { dims: [n; 3], min: [-1.0; 3], max: [1.0; 3], values }
}

fn length(p: [f64; 3]) -> f64 {
    (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt()
}

#[test]
fn sphere_sdf_at_256_cubed_gives_a_closed_welded_outward_sphere_within_a_thousandth_of_a_voxel() {
    let radius = 0.98f64;
    let grid = grid_over_unit_cube(256, |p| (length(p.map(|v| v as f64)) - radius) as f32);
    let mesh = marching_cubes_voxel_grid(&grid, 0.0, InsideIs::Below).unwrap();
    let report = topology(&mesh);
    assert!(report.is_closed_manifold(), "{report:?}");
    assert_eq!(report.euler_characteristic, 2);
    assert_eq!(report.n_components, 1);
    assert_eq!(report.n_vertices_used, mesh.positions.len());

    // Linear interpolation of an exact sphere SDF along a grid edge is off by at most
    // h²/(8r) = voxel/(8·R) with R = r/h = 125.4 voxels, i.e. 0.997e-3 voxel: the bound the
    // acceptance asks for (1e-3 × voxel). f32 positions add ~1e-7 (1e-5 voxel).
    let voxel = 2.0 / 256.0;
    let max_error_voxels = mesh
        .positions
        .iter()
        .map(|p| (length(p.map(|v| v as f64)) - radius).abs() / voxel)
        .fold(0.0, f64::max);
    assert!(max_error_voxels < 1e-3, "max |SDF| at vertices = {max_error_voxels} voxels");

    // Welded: no two vertices share a position.
    let mut sorted: Vec<[u32; 3]> = mesh.positions.iter().map(|p| p.map(f32::to_bits)).collect();
    sorted.sort_unstable();
    let n_unique = {
        sorted.dedup();
        sorted.len()
    };
    assert_eq!(n_unique, mesh.positions.len());

    // Outward orientation: positive enclosed volume, within 0.1 % of 4/3·π·r³ (the inscribed
    // polyhedron with 125-voxel radius loses ~1e-4 relative).
    let volume = signed_volume(&mesh);
    let analytic = 4.0 / 3.0 * std::f64::consts::PI * radius.powi(3);
    assert!((volume / analytic - 1.0).abs() < 1e-3, "volume {volume} vs {analytic}");
}

#[test]
fn torus_sdf_gives_a_closed_surface_with_euler_characteristic_zero() {
    let (major, minor) = (0.6f64, 0.25f64);
    let grid = grid_over_unit_cube(128, |p| {
        let [x, y, z] = p.map(|v| v as f64);
        (((x * x + y * y).sqrt() - major).hypot(z) - minor) as f32
    });
    let mesh = marching_cubes_voxel_grid(&grid, 0.0, InsideIs::Below).unwrap();
    let report = topology(&mesh);
    assert!(report.is_closed_manifold(), "{report:?}");
    assert_eq!(report.euler_characteristic, 0);
    assert_eq!(report.n_components, 1);
    assert!(signed_volume(&mesh) > 0.0);
}

#[test]
fn random_fields_inside_an_outside_border_always_give_closed_consistently_oriented_manifolds() {
    // Random values exercise every cube case, including the ambiguous faces.
    let n = 24usize;
    for seed in 0..8 {
        let mut rng = Rng::new(seed);
        let mut values = vec![1.0f32; n * n * n];
        for k in 1..n - 1 {
            for j in 1..n - 1 {
                for i in 1..n - 1 {
                    values[(k * n + j) * n + i] = (rng.next_f64() * 2.0 - 1.0) as f32;
                }
            }
        }
        let view = ScalarGridView { values: &values, dims: [n; 3], origin: [0.0; 3], spacing: [1.0; 3] };
        let mesh = marching_cubes(view, 0.0, InsideIs::Below).unwrap();
        let report = topology(&mesh);
        assert_eq!(report.n_boundary_edges, 0, "seed {seed}: {report:?}");
        assert_eq!(report.n_nonmanifold_edges, 0, "seed {seed}: {report:?}");
        assert_eq!(report.n_misoriented_edges, 0, "seed {seed}: {report:?}");
        assert_eq!(report.n_nonmanifold_vertices, 0, "seed {seed}: {report:?}");
        assert!(signed_volume(&mesh) > 0.0);
    }
}

#[test]
fn occupancy_grids_extracted_with_inside_above_are_also_outward() {
    let grid = grid_over_unit_cube(64, |p| if length(p.map(|v| v as f64)) < 0.7 { 1.0 } else { 0.0 });
    let mesh = marching_cubes_voxel_grid(&grid, 0.5, InsideIs::Above).unwrap();
    let report = topology(&mesh);
    assert!(report.is_closed_manifold(), "{report:?}");
    assert_eq!(report.euler_characteristic, 2);
    assert!(signed_volume(&mesh) > 0.0);
}

#[test]
fn a_grid_whose_size_disagrees_with_its_dims_is_an_error() {
    let values = vec![0.0f32; 10];
    let view = ScalarGridView { values: &values, dims: [2, 2, 2], origin: [0.0; 3], spacing: [1.0; 3] };
    assert!(marching_cubes(view, 0.0, InsideIs::Below).is_err());
    let nan = vec![f32::NAN; 8];
    let view = ScalarGridView { values: &nan, dims: [2, 2, 2], origin: [0.0; 3], spacing: [1.0; 3] };
    assert!(marching_cubes(view, 0.0, InsideIs::Below).is_err());
}
