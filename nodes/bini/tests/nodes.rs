//! The `bini`, `dbini` and `eval.depth_error` nodes through the registry: outputs, frames,
//! and clear errors for degenerate input.

use econ_engine::{Inputs, NodeError, NodeRegistry, Outputs};
use econ_types::{Camera, DepthKind, DepthMap, Mask, Mesh, Metrics, NormalMap, Projection};

fn registry() -> NodeRegistry {
    let mut reg = NodeRegistry::new();
    econ_bini::register(&mut reg).unwrap();
    reg
}

fn run(kind: &str, params: &str, inputs: &Inputs) -> Result<Outputs, NodeError> {
    registry().run_node(kind, params, inputs, 1)
}

/// A front-facing sphere cap of `radius_px` on an n×n grid, world-frame normals; and its
/// axial depth in px (growing away from the camera, 0 at the sphere centre plane).
fn sphere(n: u32, radius_px: f64, cap_px: f64, facing_back: bool) -> (NormalMap, Vec<f64>) {
    let mut map = NormalMap::new(n, n);
    let mut depth = vec![f64::NAN; (n * n) as usize];
    let c = n as f64 / 2.0;
    for row in 0..n {
        for col in 0..n {
            let (y, x) = (c - row as f64, col as f64 - c);
            let rho2 = x * x + y * y;
            if rho2 <= cap_px * cap_px {
                let zt = (radius_px * radius_px - rho2).sqrt();
                let i = (row * n + col) as usize;
                map.mask[i] = true;
                let s = if facing_back { -1.0 } else { 1.0 };
                map.normal_in_world[i] = [(x / radius_px) as f32, (y / radius_px) as f32, (s * zt / radius_px) as f32];
                depth[i] = -s * zt;
            }
        }
    }
    (map, depth)
}

fn invalid_message(r: Result<Outputs, NodeError>) -> String {
    match r {
        Err(NodeError::InvalidInput(m)) => m,
        Err(other) => panic!("expected an invalid-input error, got {other}"),
        Ok(_) => panic!("expected an invalid-input error, got outputs"),
    }
}

#[test]
fn bini_node_outputs_depth_mesh_and_stats_for_a_sphere_cap() {
    let (normal, _) = sphere(64, 30.0, 24.0, false);
    let n_px = normal.mask.iter().filter(|&&m| m).count();
    let mut inputs = Inputs::default();
    inputs.insert("normal", normal);
    let out = run("bini", "()", &inputs).unwrap();
    let depth = out.get::<DepthMap>("depth").unwrap();
    assert_eq!(depth.kind, DepthKind::AxialPx);
    assert_eq!(depth.depth.iter().filter(|d| d.is_finite()).count(), n_px);
    let mesh = out.get::<Mesh>("mesh").unwrap();
    assert!(mesh.check().is_ok());
    // Front-facing: every triangle's normal points toward the camera (+z).
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|v| mesh.positions[v as usize]);
        let nz = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
        assert!(nz > 0.0);
    }
    let stats = out.get::<Metrics>("stats").unwrap();
    assert!(stats.values["irls_iterations"] >= 1.0);
}

/// World units of the 64² sphere cases: width / 2 = 32 px per unit (256 at 512²).
const SPHERE_PX_PER_UNIT: f64 = 32.0;

/// `dbini` inputs for a whole 64² sphere (radius 30 px, cap 24 px) seen from the front and
/// the back, with its exact depths as priors, the back prior changed by `back_prior(pixel,
/// depth_px)`; and the front depth in px.
fn sphere_dbini_inputs(back_prior: impl Fn(usize, f64) -> f64) -> (Inputs, Vec<f64>) {
    let (front, depth_front_px) = sphere(64, 30.0, 24.0, false);
    let (back, depth_back_px) = sphere(64, 30.0, 24.0, true);
    let to_world = |d: &[f64]| DepthMap {
        width: 64,
        height: 64,
        kind: DepthKind::WorldZ,
        depth: d.iter().map(|v| (-v / SPHERE_PX_PER_UNIT) as f32).collect(),
    };
    let prior_back: Vec<f64> = depth_back_px.iter().enumerate().map(|(i, &d)| back_prior(i, d)).collect();
    let mut inputs = Inputs::default();
    inputs.insert("prior_front", to_world(&depth_front_px));
    inputs.insert("prior_back", to_world(&prior_back));
    inputs.insert("normal_front", front);
    inputs.insert("normal_back", back);
    (inputs, depth_front_px)
}

#[test]
fn dbini_node_in_world_units_puts_front_before_back_and_orients_meshes_outward() {
    let (inputs, depth_front_px) = sphere_dbini_inputs(|_, d| d);
    let scale = SPHERE_PX_PER_UNIT;
    let out = run("dbini", "(thickness: 0.0)", &inputs).unwrap();
    let f = out.get::<DepthMap>("depth_front").unwrap();
    let b = out.get::<DepthMap>("depth_back").unwrap();
    assert_eq!(f.kind, DepthKind::WorldZ);
    // World Z: the front surface is closer to the camera (larger Z) than the back.
    let mut n_checked = 0;
    for (zf, zb) in f.depth.iter().zip(&b.depth) {
        if zf.is_finite() && zb.is_finite() {
            assert!(zf > zb);
            n_checked += 1;
        }
    }
    assert!(n_checked > 1000);
    // The prior is exact here, so the result sits on it: within 0.05 world units (1.6 px).
    for (zf, want) in f.depth.iter().zip(&depth_front_px) {
        if zf.is_finite() {
            assert!((*zf as f64 + want / scale).abs() < 0.05, "{zf} vs {}", -want / scale);
        }
    }
    // A lone sphere occludes nothing: snapping finds no rim and changes nothing.
    let snapped = run("dbini", "(thickness: 0.0, occlusion_rims: \"snap\")", &inputs).unwrap();
    let stats = snapped.get::<Metrics>("stats").unwrap();
    assert_eq!((stats.values["n_rim_px_front"], stats.values["n_rim_px_back"]), (0.0, 0.0));
    for name in ["depth_front", "depth_back"] {
        let (kept, snapped) = (out.get::<DepthMap>(name).unwrap(), snapped.get::<DepthMap>(name).unwrap());
        assert!(kept.depth.iter().zip(&snapped.depth).all(|(a, b)| a.to_bits() == b.to_bits()), "{name}");
    }
    for (name, sign) in [("mesh_front", 1.0f32), ("mesh_back", -1.0f32)] {
        let mesh = out.get::<Mesh>(name).unwrap();
        assert!(mesh.n_triangles() > 1000);
        for t in &mesh.triangles {
            let [a, b, c] = t.map(|v| mesh.positions[v as usize]);
            let nz = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
            assert!(nz * sign > 0.0, "{name}: face with n_z·sign ≤ 0");
        }
    }
}

#[test]
fn degenerate_inputs_give_clear_node_errors() {
    let (normal, depth) = sphere(32, 14.0, 10.0, false);
    let with = |normal: NormalMap, mask: Option<Mask>| {
        let mut inputs = Inputs::default();
        inputs.insert("normal", normal);
        if let Some(m) = mask {
            inputs.insert("mask", m);
        }
        inputs
    };
    // Empty mask.
    let m = invalid_message(run("bini", "()", &with(normal.clone(), Some(Mask::new(32, 32)))));
    assert!(m.contains("empty"), "{m}");
    // One pixel.
    let mut one = Mask::new(32, 32);
    one.data[16 * 32 + 16] = true;
    let m = invalid_message(run("bini", "()", &with(normal.clone(), Some(one))));
    assert!(m.contains("1 pixel"), "{m}");
    // n_z = 0.
    let mut flat = normal.clone();
    flat.normal_in_world.iter_mut().zip(&flat.mask).filter(|(_, m)| **m).for_each(|(n, _)| *n = [1.0, 0.0, 0.0]);
    let m = invalid_message(run("bini", "()", &with(flat, None)));
    assert!(m.contains("n_z = 0"), "{m}");
    // NaN and non-unit normals.
    let mut nan = normal.clone();
    nan.normal_in_world[16 * 32 + 16] = [f32::NAN, 0.0, 1.0];
    assert!(invalid_message(run("bini", "()", &with(nan, None))).contains("not finite"));
    let mut long = normal.clone();
    long.normal_in_world[16 * 32 + 16] = [0.0, 0.0, 2.0];
    assert!(invalid_message(run("bini", "()", &with(long, None))).contains("length"));
    // A mask covering pixels without normals is the same non-unit error, not NaNs.
    let all = Mask { width: 32, height: 32, data: vec![true; 32 * 32] };
    assert!(invalid_message(run("bini", "()", &with(normal.clone(), Some(all)))).contains("length"));
    // Prior of the wrong shape, for both nodes.
    let small_prior = DepthMap::new(16, 16, DepthKind::AxialPx);
    let mut inputs = with(normal.clone(), None);
    inputs.insert("prior", small_prior.clone());
    assert!(invalid_message(run("bini", "()", &inputs)).contains("16×16"));
    let mut inputs = Inputs::default();
    inputs.insert("normal_front", normal.clone());
    inputs.insert("normal_back", normal.clone());
    inputs.insert("prior_front", small_prior.clone());
    inputs.insert("prior_back", small_prior);
    assert!(invalid_message(run("dbini", "(units: \"px\")", &inputs)).contains("16×16"));
    // Camera of another size.
    let mut inputs = with(normal, None);
    inputs.insert(
        "camera",
        Camera { width: 10, height: 10, projection: Projection::Perspective { fx: 100.0, fy: 100.0, cx: 5.0, cy: 5.0 } },
    );
    assert!(invalid_message(run("bini", "()", &inputs)).contains("10×10"));
    let _ = depth;
}

#[test]
fn invalid_params_are_reported_per_field() {
    let reg = registry();
    let node = reg.node("dbini").unwrap();
    let params =
        node.parse_params("(k: -1.0, max_iter: 0, lambda_depth: -1.0, min_face_normal_z: 1.5, occlusion_rims: \"snapp\", silhouette_rule: \"touch\", far_side_drop: -1.0)").unwrap();
    let fields: Vec<String> = params.validate().into_iter().map(|p| p.field).collect();
    assert_eq!(fields, ["k", "max_iter", "lambda_depth", "far_side_drop", "min_face_normal_z", "occlusion_rims", "silhouette_rule"]);
    assert!(node.parse_params("(kk: 1.0)").is_err());
}

#[test]
fn depth_error_node_reports_offset_free_and_absolute_errors() {
    let gt: Vec<f32> = (0..100).map(|i| i as f32).collect();
    let est: Vec<f32> = gt.iter().enumerate().map(|(i, g)| g + 5.0 + if i % 2 == 0 { 1.0 } else { -1.0 }).collect();
    let map = |d: Vec<f32>| DepthMap { width: 10, height: 10, kind: DepthKind::AxialPx, depth: d };
    let mut inputs = Inputs::default();
    inputs.insert("depth_front", map(est));
    inputs.insert("gt_front", map(gt));
    let out = run("eval.depth_error", "()", &inputs).unwrap();
    let m = &out.get::<Metrics>("metrics").unwrap().values;
    // est − gt = 5 ± 1: absolute MAE 5, offset-free (offset −5) MAE 1; exact in f32.
    assert!((m["mae_px"] - 5.0).abs() < 1e-9 && (m["mae_offset_free_px"] - 1.0).abs() < 1e-9, "{m:?}");
}

#[test]
fn far_side_drop_leaves_out_a_back_that_stands_off_its_prior_where_the_front_is_on_it() {
    // The back prior 20 px toward the front camera on the left half and 20 px away on the right
    // (its mean stays right): the integrated back stands 20 px behind it on the left.
    let (inputs, _) = sphere_dbini_inputs(|i, d| if i % 64 < 32 { d - 20.0 } else { d + 20.0 });
    let finite = |m: &DepthMap| m.depth.iter().filter(|d| d.is_finite()).count();
    let off = run("dbini", "(thickness: 0.0)", &inputs).unwrap();
    // 0.3 world units = 9.6 px here; the front must lie within 0.1 (3.2 px) of its prior.
    let on = run("dbini", "(thickness: 0.0, far_side_drop: 0.3, far_side_near: 0.1)", &inputs).unwrap();
    let stats = on.get::<Metrics>("stats").unwrap();
    let (n_front, n_back) = (stats.values["n_far_side_px_front"], stats.values["n_far_side_px_back"]);
    assert_eq!(n_front, 0.0);
    assert!(n_back > 300.0, "{n_back} back pixels left out");
    let (back_off, back_on) = (off.get::<DepthMap>("depth_back").unwrap(), on.get::<DepthMap>("depth_back").unwrap());
    assert_eq!(finite(back_off) - finite(back_on), n_back as usize);
    // Only on the left half, and the front is untouched.
    for (i, (a, b)) in back_off.depth.iter().zip(&back_on.depth).enumerate() {
        if a.is_finite() && !b.is_finite() {
            assert!(i % 64 < 32, "pixel {i} left out on the right half");
        }
    }
    let (front_off, front_on) = (off.get::<DepthMap>("depth_front").unwrap(), on.get::<DepthMap>("depth_front").unwrap());
    assert!(front_off.depth.iter().zip(&front_on.depth).all(|(a, b)| a.to_bits() == b.to_bits()));
    let (mesh_off, mesh_on) = (off.get::<Mesh>("mesh_back").unwrap(), on.get::<Mesh>("mesh_back").unwrap());
    assert!(mesh_on.n_triangles() < mesh_off.n_triangles());
}
