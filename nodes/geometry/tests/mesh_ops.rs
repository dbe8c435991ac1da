//! Normals, connectivity clean-up, smoothing and decimation on analytic meshes and the human GT.

mod fixtures;

use econ_geometry::{
    concat, decimate, laplacian_smooth, largest_component, remove_faces_by_vertex_mask, remove_small_components,
    signed_volume, taubin_smooth, topology, vertex_normals, FaceRemoval, NormalWeighting,
};
use fixtures::{cube, human_gt, icosphere};

fn radius(p: [f32; 3]) -> f64 {
    p.iter().map(|&v| (v as f64).powi(2)).sum::<f64>().sqrt()
}

#[test]
fn vertex_normals_of_an_icosphere_point_along_the_radius() {
    let sphere = icosphere(4);
    for weighting in [NormalWeighting::Area, NormalWeighting::Angle] {
        let normals = vertex_normals(&sphere, weighting);
        // The icosphere's faces are nearly symmetric around each vertex; at 5k faces the
        // averaged normal deviates from the radius by < 1e-2 rad (measured 3e-3).
        for (p, n) in sphere.positions.iter().zip(&normals) {
            let r = radius(*p);
            let cos = (0..3).map(|a| p[a] as f64 * n[a] as f64).sum::<f64>() / r;
            assert!(cos > (1e-2f64).cos(), "{weighting:?}: cos = {cos}");
        }
    }
}

#[test]
fn angle_weighted_normals_of_a_cube_corner_are_the_diagonal() {
    // Each corner meets three faces at a right angle each: angle weights are equal however
    // the quads are split, so the normal is exactly the diagonal.
    let normals = vertex_normals(&cube(-1.0, 1.0), NormalWeighting::Angle);
    let expect = 1.0 / 3f32.sqrt();
    for n in normals {
        for v in n {
            assert!((v.abs() - expect).abs() < 1e-6);
        }
    }
}

#[test]
fn largest_component_and_small_component_removal_pick_by_face_count() {
    let big = icosphere(2);
    let small = cube(3.0, 4.0);
    let both = concat(&[&small, &big]);
    assert_eq!(topology(&both).n_components, 2);
    let largest = largest_component(&both);
    assert_eq!(largest.triangles.len(), big.triangles.len());
    assert_eq!(largest.positions.len(), big.positions.len());
    let cleaned = remove_small_components(&both, 13);
    assert_eq!(cleaned.triangles.len(), big.triangles.len());
    let kept = remove_small_components(&both, 12);
    assert_eq!(kept.triangles.len(), both.triangles.len());
}

#[test]
fn concatenation_offsets_indices_and_keeps_shared_attributes_only() {
    let mut a = cube(0.0, 1.0);
    a.normals = Some(vertex_normals(&a, NormalWeighting::Area));
    let b = cube(2.0, 3.0);
    let joined = concat(&[&a, &b]);
    assert_eq!(joined.positions.len(), 16);
    assert_eq!(joined.triangles[12], b.triangles[0].map(|v| v + 8));
    assert!(joined.normals.is_none(), "b has no normals, so the result has none");
    assert!(joined.check().is_ok());
}

#[test]
fn removing_faces_by_vertex_mask_opens_a_hole_of_the_expected_size() {
    let sphere = icosphere(3);
    let mask: Vec<bool> = sphere.positions.iter().map(|p| p[2] > 0.9).collect();
    let n_masked = mask.iter().filter(|m| **m).count();
    let opened = remove_faces_by_vertex_mask(&sphere, &mask, FaceRemoval::AnyVertex).unwrap();
    assert!(opened.positions.iter().all(|p| p[2] <= 0.9 + 1e-6));
    assert_eq!(opened.positions.len() + n_masked, sphere.positions.len());
    let report = topology(&opened);
    assert!(report.n_boundary_edges > 0);
    assert_eq!(report.euler_characteristic, 1, "a sphere minus a disk is a disk");
    assert!(remove_faces_by_vertex_mask(&sphere, &mask[1..], FaceRemoval::AnyVertex).is_err());
}

#[test]
fn taubin_smoothing_keeps_the_volume_that_laplacian_smoothing_loses() {
    let sphere = icosphere(4);
    let v0 = signed_volume(&sphere);
    let laplacian = laplacian_smooth(&sphere, 20, 0.5).unwrap();
    let taubin = taubin_smooth(&sphere, 20, 0.5, -0.53).unwrap();
    let (lv, tv) = (signed_volume(&laplacian) / v0, signed_volume(&taubin) / v0);
    // Plain umbrella steps shrink a 5k-face sphere by ~1 % per 20 steps of 0.5 (measured);
    // Taubin's pass-band filter keeps it within 0.5 %.
    assert!(lv < 0.995, "laplacian volume ratio {lv}");
    assert!((tv - 1.0).abs() < 5e-3, "taubin volume ratio {tv}");
    assert!(taubin_smooth(&sphere, 1, 0.5, -0.4).is_err(), "mu must exceed lambda in magnitude");
}

#[test]
fn decimating_an_icosphere_keeps_a_closed_genus_zero_manifold_near_the_sphere() {
    let sphere = icosphere(5); // 20,480 faces
    let coarse = decimate(&sphere, 2_000).unwrap();
    let report = topology(&coarse);
    assert!(report.is_closed_manifold(), "{report:?}");
    assert_eq!(report.euler_characteristic, 2);
    assert!(coarse.triangles.len() <= 2_000 && coarse.triangles.len() >= 1_990, "{} faces", coarse.triangles.len());
    // 2,000 faces of a unit sphere have edges of ~0.09; quadric placement keeps vertices
    // within 1 % of the radius (measured ~2e-3).
    let worst = coarse.positions.iter().map(|&p| (radius(p) - 1.0).abs()).fold(0.0, f64::max);
    assert!(worst < 1e-2, "worst radial error {worst}");
}

#[test]
fn decimating_far_below_the_input_runs_the_batched_passes_and_stays_a_close_closed_sphere() {
    // 81,920 → 2,000 faces: the excess is far above the greedy tail, so most collapses come
    // from the batched passes (sorted costs, locked one-rings) before the heap finishes.
    let sphere = icosphere(6);
    let coarse = decimate(&sphere, 2_000).unwrap();
    let report = topology(&coarse);
    assert!(report.is_closed_manifold(), "{report:?}");
    assert_eq!(report.euler_characteristic, 2);
    assert!(coarse.triangles.len() <= 2_000 && coarse.triangles.len() >= 1_990, "{} faces", coarse.triangles.len());
    let worst = coarse.positions.iter().map(|&p| (radius(p) - 1.0).abs()).fold(0.0, f64::max);
    assert!(worst < 1e-2, "worst radial error {worst}");
    // Deterministic whatever the thread count (parallel cost evaluation and sort).
    let single = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(|| decimate(&sphere, 2_000).unwrap());
    assert_eq!(single, coarse);
}

#[test]
fn decimating_the_human_gt_to_5k_faces_stays_closed_and_close() {
    let human = human_gt();
    let coarse = decimate(&human, 5_000).unwrap();
    let report = topology(&coarse);
    assert!(report.is_closed_manifold(), "{report:?}");
    assert_eq!(report.euler_characteristic, 2);
    assert!(coarse.triangles.len() <= 5_000 && coarse.triangles.len() > 4_900);
    let metrics = econ_geometry::distance_metrics(
        &coarse,
        &human,
        &econ_geometry::DistanceMetricOptions { n_samples: 20_000, ..Default::default() },
    )
    .unwrap();
    // A 5× reduction of a 1.67 m body moves the surface by a fraction of a millimetre on
    // average; 0.1 cm is a loose bound (measured below 0.05 cm).
    assert!(metrics.chamfer_cm < 0.1, "{metrics:?}");
}
