//! Acceptance checks of the synthetic subjects at test size (256², 10 mm grid; the full 512²
//! check over ≥ 20 seeds per family is `examples/contact_sheet.rs --check 20`): topology,
//! loose-garment flare, normals against the depth map, determinism, and the nodes through the
//! registry.

use std::sync::atomic::AtomicBool;

use econ_engine::{Artifact, Encoder, Inputs, NodeRegistry, NoProgress, NodeContext};
use econ_geometry::{topology, TriangleBvh, TriangleDistance};
use econ_synth::{generate_subject, oracle_normals, perturb_body, Family, OracleOptions, PerturbOptions, Subject, SubjectSpec, LABEL_NAMES};
use econ_types::NormalMap;

fn test_spec(seed: u64, family: Family) -> SubjectSpec {
    let mut spec = SubjectSpec::new(seed, family);
    spec.resolution = 256;
    spec.voxel_m = 0.01;
    spec
}

fn subject(seed: u64, family: Family) -> Subject {
    generate_subject(&test_spec(seed, family), &|| false).expect("subject")
}

fn digest(artifact: &dyn Artifact) -> blake3::Hash {
    let mut enc = Encoder::new();
    artifact.encode(&mut enc);
    blake3::hash(&enc.bytes)
}

#[test]
fn clothed_meshes_are_watertight_manifold_single_components_in_both_families() {
    for family in [Family::Poses, Family::Outfits] {
        for seed in 0..3 {
            let s = subject(seed, family);
            let topo = topology(&s.mesh);
            assert!(topo.is_closed_manifold(), "{family:?} seed {seed}: {topo:?}");
            assert_eq!(topo.n_components, 1, "{family:?} seed {seed}");
            assert_eq!(s.mesh.labels.as_ref().map(|l| l.len()), Some(s.mesh.n_vertices()));
        }
    }
}

#[test]
fn subjects_fill_ninety_percent_of_the_crop_and_are_centred() {
    let s = subject(4, Family::Poses);
    let mut lo = [f32::INFINITY; 2];
    let mut hi = [f32::NEG_INFINITY; 2];
    for p in &s.mesh.positions {
        for a in 0..2 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let longer = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    // Framing is exact up to f32 rounding of the positions: 1e-4 world units.
    assert!((longer - 1.8).abs() < 1e-4, "longer side {longer}");
    for a in 0..2 {
        assert!((lo[a] + hi[a]).abs() < 1e-4, "axis {a} not centred: {} {}", lo[a], hi[a]);
    }
}

#[test]
fn loose_garments_flare_at_least_ten_centimetres_from_the_body() {
    for (seed, garment) in [(1, "skirt"), (2, "dress"), (3, "coat")] {
        let mut spec = test_spec(seed, Family::Outfits);
        spec.outfit = econ_synth::OutfitKind::parse(garment);
        let s = generate_subject(&spec, &|| false).expect("subject");
        let label = LABEL_NAMES.iter().position(|l| *l == garment).unwrap() as u16;
        let labels = s.mesh.labels.as_ref().unwrap();
        let points: Vec<[f64; 3]> =
            s.mesh.positions.iter().zip(labels).filter(|(_, l)| **l == label).map(|(p, _)| p.map(|x| x as f64)).collect();
        assert!(!points.is_empty(), "{garment}: no vertices labelled");
        let bvh = TriangleBvh::new(&s.body_mesh).unwrap();
        let farthest_m = bvh.distances(&points, TriangleDistance::Exact).into_iter().fold(0.0, f64::max) / s.world_per_m;
        // The threshold: ≥ 10 cm.
        assert!(farthest_m >= 0.10, "{garment}: only {farthest_m} m from the body");
    }
}

#[test]
fn the_body_lies_inside_the_clothed_surface() {
    let s = subject(5, Family::Poses);
    // Every body vertex is at most one grid cell outside the clothed surface: the level set
    // is at or outside the skin, and marching cubes cuts corners by up to about a cell.
    let bvh = TriangleBvh::new(&s.mesh).unwrap();
    let points: Vec<[f64; 3]> = s.body_mesh.positions.iter().step_by(7).map(|p| p.map(|x| x as f64)).collect();
    let normals = econ_render::area_weighted_vertex_normals(&s.mesh);
    let mut outside = 0;
    for p in &points {
        let cp = bvh.closest_point(*p, TriangleDistance::Exact);
        let tri = s.mesh.triangles[cp.face_idx as usize];
        let n = normals[tri[0] as usize];
        let d = [p[0] - cp.point[0], p[1] - cp.point[1], p[2] - cp.point[2]];
        if d[0] * n[0] + d[1] * n[1] + d[2] * n[2] > 0.0 && cp.distance > 0.012 * s.world_per_m {
            outside += 1;
        }
    }
    // Allow 0.5 % for the mouth and eye regions, which are excluded from the body distance.
    assert!(outside * 200 <= points.len(), "{outside} of {} body vertices outside", points.len());
}

fn angle_deg(a: [f64; 3], b: [f64; 3]) -> f64 {
    let dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let na = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    let nb = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
    (dot / (na * nb)).clamp(-1.0, 1.0).acos().to_degrees()
}

#[test]
fn normal_maps_agree_with_finite_differences_of_the_depth_maps() {
    for (seed, family) in [(0, Family::Poses), (1, Family::Outfits)] {
        let s = subject(seed, family);
        for (rendered, sign) in [(&s.front, 1.0), (&s.back, -1.0)] {
            let (w, h) = (rendered.depth.width as usize, rendered.depth.height as usize);
            let px = 2.0 / w as f64;
            let z = |r: usize, c: usize| rendered.depth.depth[r * w + c] as f64;
            let mut angles = Vec::new();
            for r in 1..h - 1 {
                for c in 1..w - 1 {
                    let nbrs = [z(r, c), z(r, c - 1), z(r, c + 1), z(r - 1, c), z(r + 1, c)];
                    if nbrs.iter().any(|v| v.is_nan()) {
                        continue;
                    }
                    // Central differences on the front grid: x grows with columns, y shrinks with rows.
                    let dzdx = (z(r, c + 1) - z(r, c - 1)) / (2.0 * px);
                    let dzdy = (z(r - 1, c) - z(r + 1, c)) / (2.0 * px);
                    let from_depth = [-dzdx * sign, -dzdy * sign, sign];
                    let n = rendered.normal.normal_in_world[r * w + c].map(|x| x as f64);
                    angles.push(angle_deg(from_depth, n));
                }
            }
            angles.sort_by(|a, b| a.total_cmp(b));
            let median = angles[angles.len() / 2];
            // The acceptance bound: median ≤ 2°.
            assert!(median <= 2.0, "seed {seed} {family:?} sign {sign}: median {median}°");
        }
    }
}

#[test]
fn subjects_are_identical_for_a_seed_whatever_the_thread_count_and_differ_between_seeds() {
    let a = subject(7, Family::Outfits);
    // Another machine may have another core count: one thread must give the same bytes.
    let b = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(|| subject(7, Family::Outfits));
    let c = subject(8, Family::Outfits);
    assert_eq!(digest(&a.mesh), digest(&b.mesh));
    assert_eq!(digest(&a.body), digest(&b.body));
    assert_eq!(digest(&a.rgb_front), digest(&b.rgb_front));
    assert_eq!(digest(&a.front.normal), digest(&b.front.normal));
    assert_ne!(digest(&a.mesh), digest(&c.mesh));
}

#[test]
fn perturbation_is_seeded_and_moves_the_body_by_centimetres() {
    let s = subject(2, Family::Poses);
    let options = PerturbOptions { seed: 3, ..Default::default() };
    let (b1, m1) = perturb_body(&s.body, &options).unwrap();
    let (b2, _) = perturb_body(&s.body, &options).unwrap();
    assert_eq!(digest(&b1), digest(&b2));
    let (b3, _) = perturb_body(&s.body, &PerturbOptions { seed: 4, ..Default::default() }).unwrap();
    assert_ne!(digest(&b1), digest(&b3));
    // Mean vertex displacement of a good regressor: 1–9 cm (per-vertex errors of good image
    // regressors are ~6–9 cm; here 5° on the 16 main joints, 1.5 cm shift, 1 % scale).
    let n = m1.positions.len();
    let mean_m = m1
        .positions
        .iter()
        .zip(&s.body_mesh.positions)
        .map(|(a, b)| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt() as f64)
        .sum::<f64>()
        / n as f64
        / s.world_per_m;
    assert!((0.01..0.09).contains(&mean_m), "mean displacement {mean_m} m");
    // No noise at all gives the GT body back (to f32 skinning precision, 1e-5 world units).
    let zero = PerturbOptions { seed: 3, joint_noise_deg: 0.0, shape_noise: 0.0, translation_m: 0.0, depth_translation_m: 0.0, scale_noise: 0.0 };
    let (_, m0) = perturb_body(&s.body, &zero).unwrap();
    let worst = m0.positions.iter().zip(&s.body_mesh.positions).map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0f32, f32::max)).fold(0.0f32, f32::max);
    assert!(worst < 1e-5, "{worst}");
}

#[test]
fn perturbed_translation_lies_in_the_image_plane_unless_a_depth_shift_is_asked_for() {
    let s = subject(2, Family::Poses);
    let only_shift = |depth_translation_m: f64| PerturbOptions {
        seed: 5,
        joint_noise_deg: 0.0,
        shape_noise: 0.0,
        translation_m: 0.015,
        depth_translation_m,
        scale_noise: 0.0,
    };
    // A pure translation moves every vertex by the same world vector: read it off vertex 0.
    let shift_m = |options: &PerturbOptions| {
        let (_, m) = perturb_body(&s.body, options).unwrap();
        let d: Vec<f64> = (0..3).map(|k| (m.positions[0][k] - s.body_mesh.positions[0][k]) as f64 / s.world_per_m).collect();
        [d[0], d[1], d[2]]
    };
    let planar = shift_m(&only_shift(0.0));
    assert!(planar[2].abs() < 1e-5, "depth shift {} m with depth_translation_m = 0", planar[2]);
    assert!((planar[0].hypot(planar[1]) - 0.015).abs() < 1e-5, "{planar:?}");
    let with_depth = shift_m(&only_shift(0.03));
    assert!(with_depth[2].abs() > 1e-4 && with_depth[2].abs() <= 0.03 + 1e-5, "{with_depth:?}");
    // The image-plane part does not depend on the depth shift.
    assert!((with_depth[0] - planar[0]).abs() < 1e-5 && (with_depth[1] - planar[1]).abs() < 1e-5);
}

#[test]
fn oracle_noise_rotates_normals_by_the_requested_angle() {
    let mut map = NormalMap::new(8, 8);
    for i in 0..64 {
        map.mask[i] = true;
        map.normal_in_world[i] = [0.0, 0.6, 0.8];
    }
    let noisy = oracle_normals(&map, &OracleOptions { seed: 1, noise_deg: 10.0, blur_radius_px: 0 }, 0);
    for i in 0..64 {
        let a = angle_deg(noisy.normal_in_world[i].map(|x| x as f64), [0.0, 0.6, 0.8]);
        // f32 storage: 1e-3° of rounding.
        assert!((a - 10.0).abs() < 1e-3, "{a}");
    }
    // Blurring a constant field changes nothing (to f32 rounding).
    let blurred = oracle_normals(&map, &OracleOptions { seed: 1, noise_deg: 0.0, blur_radius_px: 3 }, 0);
    assert!(blurred.normal_in_world.iter().all(|n| (n[1] - 0.6).abs() < 1e-6 && (n[2] - 0.8).abs() < 1e-6));
}

#[test]
fn nodes_run_through_the_registry() {
    let mut registry = NodeRegistry::new();
    econ_body::register(&mut registry).unwrap();
    econ_synth::register(&mut registry).unwrap();
    registry.check().unwrap();
    let cancel = AtomicBool::new(false);
    let ctx = NodeContext::new("subject", 1, std::path::Path::new("."), &NoProgress, &cancel);
    let node = registry.node("synth.subject").unwrap();
    let params = node.parse_params("(seed: 3, family: \"outfits\", resolution: 128, voxel_mm: 14.0)").unwrap();
    let out = node.run(&ctx, params.as_ref(), &Inputs::default()).unwrap();
    let map = out.into_map();
    for port in ["mesh", "body", "body_mesh", "rgb_front", "rgb_back", "mask", "normal_front", "normal_back", "depth_front", "depth_back"] {
        assert!(map.contains_key(port), "missing {port}");
    }
    let perturb = registry.node("body.perturb").unwrap();
    let mut inputs = Inputs::default();
    inputs.insert("body", map["body"].as_any().downcast_ref::<econ_body::Body>().unwrap().clone());
    let pp = perturb.parse_params("(seed: 1)").unwrap();
    let est = perturb.run(&ctx, pp.as_ref(), &inputs).unwrap();
    assert!(est.get::<econ_body::Body>("body").is_some());
    assert!(node.parse_params("(family: \"capes\")").map(|p| p.validate()).unwrap().iter().any(|p| p.field == "family"));
}
