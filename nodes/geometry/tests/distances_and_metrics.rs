//! Exact point-to-mesh distances (BVH against brute force), seeded sampling and ECON's
//! distance metrics on analytic boxes and the real human GT (metres).

mod fixtures;

use econ_geometry::bvh::closest_point_on_triangle;
use econ_geometry::{
    distance_metrics, sample_surface, vertex_normals, DistanceMetricOptions, NormalWeighting, Rng, TriangleBvh,
    TriangleDistance,
};
use econ_types::Mesh;
use fixtures::{cube, human_gt, icosphere};

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[test]
fn bvh_distances_equal_brute_force_over_all_triangles() {
    let mesh = icosphere(3);
    let bvh = TriangleBvh::new(&mesh).unwrap();
    let mut rng = Rng::new(7);
    for _ in 0..500 {
        let q = [0; 3].map(|_| rng.next_f64() * 4.0 - 2.0);
        let brute = mesh
            .triangles
            .iter()
            .map(|t| {
                let p = t.map(|v| mesh.positions[v as usize].map(|x| x as f64));
                dist(q, closest_point_on_triangle(q, p[0], p[1], p[2]))
            })
            .fold(f64::INFINITY, f64::min);
        let hit = bvh.closest_point(q, TriangleDistance::Exact);
        // Same arithmetic on the same triangle: equal up to the choice among ties.
        assert!((hit.distance - brute).abs() < 1e-12, "{} vs {brute}", hit.distance);
    }
}

#[test]
fn sampling_is_seeded_and_uniform_by_area() {
    // Two triangles of areas 0.5 and 1.5: a quarter of the samples must land on the first.
    let mesh = Mesh::new(
        vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [3.0, 0.0, 0.0], [5.0, 0.0, 0.0], [3.0, 1.5, 0.0]],
        vec![[0, 1, 2], [3, 4, 5]],
    );
    let n = 100_000;
    let a = sample_surface(&mesh, n, 42).unwrap();
    assert_eq!(a, sample_surface(&mesh, n, 42).unwrap());
    assert_ne!(a.points[..10], sample_surface(&mesh, n, 43).unwrap().points[..10]);
    let on_first = a.face_idx.iter().filter(|&&f| f == 0).count() as f64 / n as f64;
    // Binomial σ = sqrt(0.25·0.75/1e5) = 1.4e-3; allow 5σ.
    assert!((on_first - 0.25).abs() < 7e-3, "{on_first}");
    // Uniform within a triangle: the mean of samples is its centroid (σ ≈ 0.24/√25k ≈ 1.5e-3).
    let first: Vec<_> = a.points.iter().zip(&a.face_idx).filter(|(_, f)| **f == 0).map(|(p, _)| *p).collect();
    let mean_x = first.iter().map(|p| p[0]).sum::<f64>() / first.len() as f64;
    assert!((mean_x - 1.0 / 3.0).abs() < 8e-3, "{mean_x}");
}

#[test]
fn a_box_grown_by_one_centimetre_has_a_p2s_of_exactly_one_centimetre() {
    // Metres: every point of the 2 m box's faces is exactly 0.01 m from the grown box.
    let reference = cube(-1.0, 1.0);
    let grown = cube(-1.01, 1.01);
    let m = distance_metrics(&grown, &reference, &DistanceMetricOptions { n_samples: 20_000, ..Default::default() }).unwrap();
    assert!((m.p2s_cm - 1.0).abs() < 1e-4, "{m:?}"); // f32 vertex coordinates: 1e-7 m.
    assert!(m.prediction_to_reference_cm >= 1.0 - 1e-4 && m.chamfer_cm >= 1.0 - 1e-4);
    // The ECON protocol measures these large triangles (area 2 m² ≥ 5e-3) exactly too.
    assert!((m.p2s_cm_econ - 1.0).abs() < 1e-4, "{m:?}");
}

#[test]
fn the_human_gt_against_itself_scores_zero() {
    let human = human_gt();
    let m = distance_metrics(&human, &human, &DistanceMetricOptions::default()).unwrap();
    // Samples lie on the very triangles measured: only f64 rounding remains (≤ 1e-12 m).
    assert!(m.p2s_cm < 1e-9 && m.chamfer_cm < 1e-9 && m.hausdorff_cm < 1e-9, "{m:?}");
    // ECON's protocol measures to triangle edges (all human triangles are < 5e-3 m²), so a
    // perfect mesh does not score 0 there: the mean distance to the nearest edge of ~1 cm
    // triangles is a few millimetres.
    assert!(m.p2s_cm_econ > 0.05 && m.p2s_cm_econ < 1.0, "{m:?}");
}

/// Offsets every face plane of `mesh` by `offset_m` outward: each vertex moves to the
/// least-squares meeting point of its shifted face planes, `d = h·(Σ A nnᵀ)⁻¹ Σ A n`
/// (regularised towards `h·n_vertex` where the faces are nearly coplanar). Moving vertices
/// by `h` along vertex normals instead would move each face plane only by `h·cos θ`
/// (measured: P2S 0.965 cm for 1 cm on this mesh).
fn offset_surface(mesh: &Mesh, offset_m: f64) -> Mesh {
    let normals = vertex_normals(mesh, NormalWeighting::Area);
    let mut normal_matrix = vec![[0.0f64; 9]; mesh.positions.len()];
    let mut rhs = vec![[0.0f64; 3]; mesh.positions.len()];
    for t in &mesh.triangles {
        let p = t.map(|v| mesh.positions[v as usize].map(|x| x as f64));
        let (u, w) = ([0, 1, 2].map(|a| p[1][a] - p[0][a]), [0, 1, 2].map(|a| p[2][a] - p[0][a]));
        let c = [u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]];
        let double_area = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
        let n = c.map(|x| x / double_area);
        for &v in t {
            for r in 0..3 {
                for col in 0..3 {
                    normal_matrix[v as usize][3 * r + col] += double_area * n[r] * n[col];
                }
                rhs[v as usize][r] += double_area * n[r];
            }
        }
    }
    let mut out = mesh.clone();
    for (v, p) in out.positions.iter_mut().enumerate() {
        let mut m = normal_matrix[v];
        let trace = m[0] + m[4] + m[8];
        let regulariser = 1e-3 * trace;
        let nv = normals[v].map(|x| x as f64);
        let mut b = rhs[v];
        for a in 0..3 {
            m[4 * a] += regulariser;
            b[a] += regulariser * nv[a];
        }
        let det = |m: &[f64; 9]| {
            m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6]) + m[2] * (m[3] * m[7] - m[4] * m[6])
        };
        let d0 = det(&m);
        let solved: [f64; 3] = std::array::from_fn(|col| {
            let mut mc = m;
            for r in 0..3 {
                mc[3 * r + col] = b[r];
            }
            det(&mc) / d0
        });
        for a in 0..3 {
            p[a] += (offset_m * solved[a]) as f32;
        }
    }
    out
}

#[test]
fn the_human_gt_displaced_one_centimetre_along_its_normals_scores_a_p2s_of_one_centimetre() {
    let human = human_gt();
    let displaced = offset_surface(&human, 0.01);
    let m = distance_metrics(&displaced, &human, &DistanceMetricOptions::default()).unwrap();
    // Acceptance: P2S ≈ 1.0 cm ± 2 %. Flat parts move exactly 1 cm; creases, fingers and
    // concave folds (where offsets overlap) account for the rest.
    assert!((m.p2s_cm - 1.0).abs() < 0.02, "{m:?}");
    assert!((m.chamfer_cm - 1.0).abs() < 0.02, "{m:?}");
}

#[test]
fn an_empty_mesh_is_an_error_not_a_panic() {
    let empty = Mesh::default();
    assert!(TriangleBvh::new(&empty).is_err());
    assert!(sample_surface(&empty, 10, 1).is_err());
    assert!(distance_metrics(&empty, &cube(0.0, 1.0), &DistanceMetricOptions::default()).is_err());
    let bad = Mesh::new(vec![[0.0; 3]], vec![[0, 1, 2]]);
    assert!(TriangleBvh::new(&bad).is_err());
}

#[test]
fn normal_image_error_is_zero_for_equal_views_and_counts_background_as_minus_one() {
    use econ_types::NormalMap;
    let mut a = NormalMap::new(2, 2);
    a.mask[0] = true;
    a.normal_in_world[0] = [0.0, 0.0, 2.0]; // normalised to +z before comparing
    let mut b = a.clone();
    b.normal_in_world[0] = [0.0, 0.0, 1.0];
    assert_eq!(econ_geometry::normal_image_error(&[a.clone()], &[b.clone()]).unwrap(), 0.0);
    // One of four pixels goes from +z to background (−1,−1,−1)/√3:
    // ‖(0,0,1) − (−1,−1,−1)/√3‖² = 2 + 2/√3; averaged over 4 pixels.
    b.mask[0] = false;
    let e = econ_geometry::normal_image_error(&[a], &[b]).unwrap();
    assert!((e - (2.0 + 2.0 / 3f64.sqrt()) / 4.0).abs() < 1e-12, "{e}");
}
