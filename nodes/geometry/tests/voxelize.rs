//! Voxelisation: solid interiors of analytic shapes, robustness to holes, and a round trip
//! through marching cubes.

mod fixtures;

use econ_geometry::{
    marching_cubes_voxel_grid, remove_faces_by_vertex_mask, topology, voxelize, FaceRemoval, InsideIs, VoxelizeOptions,
};
use fixtures::{cube, human_gt, icosphere};

fn unit_box(resolution: u32) -> VoxelizeOptions {
    VoxelizeOptions { dims: [resolution; 3], min: [-1.0; 3], max: [1.0; 3] }
}

fn occupied_fraction(values: &[f32]) -> f64 {
    values.iter().filter(|&&v| v > 0.5).count() as f64 / values.len() as f64
}

#[test]
fn a_voxelised_box_fills_exactly_its_cells() {
    // Box [-0.5, 0.5]³ in a 64³ grid over [-1, 1]³: cells 16..48 on each axis are inside
    // (32³ cells); surface marking adds the cells the faces touch (faces lie on cell
    // boundaries, so each touches one more layer at the upper side at most).
    let grid = voxelize(&cube(-0.5, 0.5), &unit_box(64)).unwrap();
    let n = 64usize;
    let at = |i: usize, j: usize, k: usize| grid.values[(k * n + j) * n + i];
    assert_eq!(at(32, 32, 32), 1.0);
    assert_eq!(at(16, 16, 16), 1.0);
    assert_eq!(at(47, 47, 47), 1.0);
    assert_eq!(at(14, 32, 32), 0.0);
    assert_eq!(at(49, 32, 32), 0.0);
    let n_inside = grid.values.iter().filter(|&&v| v > 0.5).count();
    assert!(n_inside >= 32usize.pow(3) && n_inside <= 34usize.pow(3), "{n_inside}");
}

#[test]
fn a_voxelised_sphere_has_the_sphere_volume() {
    let sphere = icosphere(5);
    let grid = voxelize(&sphere, &unit_box(128)).unwrap();
    let volume = occupied_fraction(&grid.values) * 8.0;
    let analytic = 4.0 / 3.0 * std::f64::consts::PI;
    // Surface cells add up to one voxel layer (area 4π × 2/128 ≈ 0.2 ≈ 5 % of the volume).
    assert!(volume > analytic * 0.99 && volume < analytic * 1.06, "{volume} vs {analytic}");
}

#[test]
fn a_sphere_with_a_small_hole_still_voxelises_solid() {
    let sphere = icosphere(5);
    // Remove a cap of ~0.1 radius (a few voxels across at 128³).
    let mask: Vec<bool> = sphere.positions.iter().map(|p| p[2] > 0.995).collect();
    let holed = remove_faces_by_vertex_mask(&sphere, &mask, FaceRemoval::AnyVertex).unwrap();
    assert!(topology(&holed).n_boundary_edges > 0);
    let solid = voxelize(&sphere, &unit_box(128)).unwrap();
    let with_hole = voxelize(&holed, &unit_box(128)).unwrap();
    let n_differ = solid.values.iter().zip(&with_hole.values).filter(|(a, b)| a != b).count();
    // Rays through the hole along z abstain and x/y rays outvote them: only cells in the
    // hole's own surface layer may change (a few dozen of 2.1M).
    assert!(n_differ < 100, "{n_differ} cells differ");
}

#[test]
fn the_human_gt_voxelised_at_256_cubed_and_re_extracted_is_one_closed_surface() {
    let human = human_gt();
    let options = VoxelizeOptions { dims: [256; 3], min: [-1.0, -0.9, -1.0], max: [1.0, 1.1, 1.0] };
    let grid = voxelize(&human, &options).unwrap();
    let mesh = marching_cubes_voxel_grid(&grid, 0.5, InsideIs::Above).unwrap();
    let report = topology(&mesh);
    assert!(report.is_closed_manifold(), "{report:?}");
    // The body is one solid; the only other pieces are pockets of outside air sealed in by
    // surface voxels where the opening is narrower than a voxel (eye sockets, mouth:
    // measured 732 + 60 + 60 faces next to 79,932).
    let body = econ_geometry::largest_component(&mesh);
    assert!(body.triangles.len() as f64 > 0.98 * mesh.triangles.len() as f64, "{report:?}");
    assert!(report.n_components <= 6, "{report:?}");
    // The voxel surface lies within about one voxel (7.8 mm) of the body.
    let m = econ_geometry::distance_metrics(
        &mesh,
        &human,
        &econ_geometry::DistanceMetricOptions { n_samples: 20_000, ..Default::default() },
    )
    .unwrap();
    assert!(m.chamfer_cm < 0.8, "{m:?}");
}
