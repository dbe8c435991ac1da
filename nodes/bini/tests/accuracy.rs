//! Accuracy against the official BiNI code's and ECON's d-BiNI's reference numbers on the
//! shared data (bini.md §4–5, data/README.md), and against analytic surfaces.

mod support;

use econ_bini::{
    DbiniWeights, DepthPrior, SilhouetteRule, contour_max_gap_px, IrlsSettings, NormalField, PixelGrid, Preconditioner, Projection, bini, dbini,
};

fn no_monitor() -> impl FnMut(usize, usize, f64) -> Result<(), econ_bini::IntegrationError> {
    |_, _, _| Ok(())
}

/// Per-side offset-free and absolute errors, pooled (bini.md §5.2).
struct Errors {
    mae_abs: f64,
    rmse_abs: f64,
    mae_free: f64,
    rmse_free: f64,
}

fn pooled_errors(sides: &[(&[f64], &[f64], f64)]) -> Errors {
    let (mut a1, mut a2, mut f1, mut f2, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &(est, gt, abs_offset) in sides {
        let free_offset = gt.iter().zip(est).map(|(g, e)| g - e).sum::<f64>() / est.len() as f64;
        for (e, g) in est.iter().zip(gt) {
            let a = (e + abs_offset - g).abs();
            let f = (e + free_offset - g).abs();
            a1 += a;
            a2 += a * a;
            f1 += f;
            f2 += f * f;
            n += 1.0;
        }
    }
    Errors { mae_abs: a1 / n, rmse_abs: (a2 / n).sqrt(), mae_free: f1 / n, rmse_free: (f2 / n).sqrt() }
}

struct Synthetic {
    grid: PixelGrid,
    front: NormalField,
    back: NormalField,
    prior_front: DepthPrior,
    prior_back: DepthPrior,
    gt_front: Vec<f64>,
    gt_back: Vec<f64>,
}

fn synthetic(noisy: bool) -> Synthetic {
    let dir = support::data_dir().join("dbini_synthetic");
    let normals_dir = if noisy { dir.join("noisy") } else { dir.clone() };
    let mask = support::read_mask_png(&dir.join("mask.png"));
    let depth_mask = support::read_mask_png(&dir.join("depth_mask.png"));
    let (w, h, nf) = support::read_normal_png(&normals_dir.join("normal_front.png"));
    let (_, _, nb) = support::read_normal_png(&normals_dir.join("normal_back.png"));
    let grid = PixelGrid::new(w, h, &mask);
    let front = NormalField::from_world(&grid, &grid.gather(&nf), Projection::Orthographic).unwrap();
    let back = NormalField::from_world(&grid, &grid.gather(&nb), Projection::Orthographic).unwrap();
    let prior = |name: &str| {
        let (_, d) = support::read_npy(&dir.join(name));
        let valid: Vec<bool> = grid.gather(&depth_mask);
        let value = grid.gather(&d).iter().zip(&valid).map(|(&v, &ok)| if ok { v } else { 0.0 }).collect();
        DepthPrior { value, valid }
    };
    let gt = |name: &str| grid.gather(&support::read_npy(&dir.join(name)).1);
    Synthetic {
        prior_front: prior("depth_front_prior.npy"),
        prior_back: prior("depth_back_prior.npy"),
        gt_front: gt("depth_front_gt.npy"),
        gt_back: gt("depth_back_gt.npy"),
        grid,
        front,
        back,
    }
}

/// ECON's settings with the `dbini` node's solver defaults (multigrid, `cg_tol` 3e-3; its
/// acceptance is on errors).
fn econ_settings() -> IrlsSettings {
    let node = econ_bini::DbiniParams::default();
    assert_eq!((node.k, node.preconditioner.as_str()), (4.0, "multigrid"));
    IrlsSettings { k: node.k, cg_tol: node.cg_tol, preconditioner: Preconditioner::Multigrid, ..IrlsSettings::default() }
}

/// d-BiNI with ECON's weights and settings on a synthetic case, and its pooled front+back
/// errors against the ground truth.
fn dbini_with_econ_settings(s: &Synthetic) -> (econ_bini::IrlsResult, Errors) {
    let r = dbini(
        &s.grid,
        &s.front,
        &s.back,
        &s.prior_front,
        &s.prior_back,
        &DbiniWeights::default(),
        &econ_settings(),
        &mut no_monitor(),
    )
    .unwrap();
    let n = s.grid.n_pixels();
    let e = pooled_errors(&[(&r.z[..n], &s.gt_front, 0.0), (&r.z[n..], &s.gt_back, 0.0)]);
    (r, e)
}

#[test]
fn dbini_on_the_synthetic_case_meets_the_reference_errors_with_gt_normals() {
    let s = synthetic(false);
    let (r, e) = dbini_with_econ_settings(&s);
    eprintln!(
        "d-BiNI: {} IRLS, {} CG, MAE/RMSE abs {:.3}/{:.3}, offset-free {:.3}/{:.3}",
        r.iterations(),
        r.cg_iterations,
        e.mae_abs,
        e.rmse_abs,
        e.mae_free,
        e.rmse_free
    );
    // Issue 4 acceptance: offset-free MAE ≤ 0.50 px, absolute MAE ≤ 3.95 px (reference 0.476 / 3.856).
    assert!(e.mae_free <= 0.50, "offset-free MAE {}", e.mae_free);
    assert!(e.mae_abs <= 3.95, "absolute MAE {}", e.mae_abs);
}

#[test]
fn dbini_on_noisy_normals_meets_the_reference_shape_error() {
    let s = synthetic(true);
    let (r, e) = dbini_with_econ_settings(&s);
    eprintln!("d-BiNI noisy: {} IRLS, offset-free MAE {:.3}, abs MAE {:.3}", r.iterations(), e.mae_free, e.mae_abs);
    // Issue 4 acceptance: offset-free MAE ≤ 1.25 px on noisy/ (reference 1.194).
    assert!(e.mae_free <= 1.25, "offset-free MAE {}", e.mae_free);
}

#[test]
fn bini_on_the_synthetic_case_matches_the_reference_row_within_five_percent() {
    let s = synthetic(false);
    let mut sides = Vec::new();
    for (field, prior, gt) in [(&s.front, &s.prior_front, &s.gt_front), (&s.back, &s.prior_back, &s.gt_back)] {
        let settings = IrlsSettings { k: 4.0, ..IrlsSettings::default() };
        let r = bini(&s.grid, field, None, &settings, &mut no_monitor()).unwrap();
        // Offset snapped to the prior mean over depth_mask (the reference's "prior" convention).
        let (mut sum, mut count) = (0.0, 0.0);
        for i in 0..s.grid.n_pixels() {
            if prior.valid[i] {
                sum += prior.value[i] - r.z[i];
                count += 1.0;
            }
        }
        sides.push((r.z, gt.clone(), sum / count));
    }
    let e = pooled_errors(&sides.iter().map(|(z, g, o)| (&z[..], &g[..], *o)).collect::<Vec<_>>());
    eprintln!("BiNI F+B: abs {:.3}/{:.3}, offset-free {:.3}/{:.3}", e.mae_abs, e.rmse_abs, e.mae_free, e.rmse_free);
    // Reference row (dbini_synthetic/README.md): 3.830 / 3.988 absolute, 0.519 / 1.109 offset-free; 5 % (issue 4).
    for (got, want) in [(e.mae_abs, 3.830), (e.rmse_abs, 3.988), (e.mae_free, 0.519), (e.rmse_free, 1.109)] {
        assert!((got - want).abs() <= 0.05 * want, "{got} vs reference {want}");
    }
}

#[test]
fn bini_on_diligent_cow_matches_the_official_made_within_one_percent() {
    let dir = support::data_dir().join("diligent/cow");
    let (w, h, normals) = support::read_normal_png(&dir.join("normal_map.png"));
    let mask = support::read_mask_png(&dir.join("mask.png"));
    let (fx, fy, cx, cy) = support::read_k(&dir.join("K.txt"));
    let (_, gt) = support::read_npz_member(&dir.join("depth_gt.npz"), "depth_gt");
    let grid = PixelGrid::new(w, h, &mask);
    // 25,776 px (bini.md §4.1).
    assert_eq!(grid.n_pixels(), 25_776);
    let field =
        NormalField::from_world(&grid, &grid.gather(&normals), Projection::Perspective { fx, fy, cx, cy }).unwrap();
    let gt_masked: Vec<f64> = gt.iter().zip(&mask).map(|(&g, &m)| if m { g } else { f64::NAN }).collect();
    // The default stores the operator in f32; the f64 operator must give the same answer.
    let mut results = Vec::new();
    for jacobi_f32_operator in [true, false] {
        let settings = IrlsSettings { jacobi_f32_operator, ..IrlsSettings::default() };
        let r = bini(&grid, &field, None, &settings, &mut no_monitor()).unwrap();
        let depth: Vec<f64> = r.z.iter().map(|z| z.exp()).collect();
        let made = support::made_median_scaled(&grid.to_image(&depth), &gt_masked);
        // Official code: 0.058 mm (data/README.md, 3 decimals; 0.0578 with more); the issue allows 1 %.
        // The Jacobi-PCG default follows the reference's trajectory: 16 IRLS iterations, 2,397 CG steps.
        assert!((made - 0.0578).abs() <= 0.01 * 0.0578, "f32 operator {jacobi_f32_operator}: MADE {made} mm");
        assert_eq!((r.iterations(), r.cg_iterations), (16, 2397), "f32 operator {jacobi_f32_operator}");
        results.push((made, *r.energies.last().unwrap()));
    }
    // Measured: MADE 0.0577681 mm and E 477.963520 with either.
    let ((made_f32, e_f32), (made_f64, e_f64)) = (results[0], results[1]);
    assert!((made_f32 - made_f64).abs() <= 1e-5 * made_f64, "MADE {made_f32} vs {made_f64} mm");
    assert!((e_f32 - e_f64).abs() <= 1e-7 * e_f64, "energy {e_f32} vs {e_f64}");
}

#[test]
fn multigrid_and_jacobi_cg_converge_to_the_same_plane_from_exact_normals() {
    // Plane depth z = 0.3·row − 0.2·col (px): unit normal in BiNI's camera frame is
    // (−∂z/∂up, −∂z/∂right, 1)/‖·‖ with up = −row, so n = (0.3, 0.2, 1)/‖·‖ ... in world frame
    // (x right, y up, z toward the viewer): (ny, nx, −nz).
    let (w, h) = (40u32, 30u32);
    let mask: Vec<bool> = (0..w * h).map(|i| (i % w) > 2 || (i / w) > 5).collect();
    let grid = PixelGrid::new(w, h, &mask);
    let (gu, gr) = (0.3f64, -0.2f64); // dz/drow, dz/dcol
    // BiNI rows: nz (z_up − z_i) = −nx → nx = −nz·(z_up − z_i) = nz·gu; likewise ny = −nz·gr.
    let norm = (gu * gu + gr * gr + 1.0).sqrt();
    let (nx, ny, nz) = (gu / norm, -gr / norm, 1.0 / norm);
    let world = vec![[ny, nx, -nz]; grid.n_pixels()];
    let field = NormalField::from_world(&grid, &world, Projection::Orthographic).unwrap();
    for preconditioner in [Preconditioner::Jacobi, Preconditioner::Multigrid] {
        let settings = IrlsSettings { preconditioner, cg_tol: 1e-10, ..IrlsSettings::default() };
        let r = bini(&grid, &field, None, &settings, &mut no_monitor()).unwrap();
        let exact: Vec<f64> = grid.pixels.iter().map(|&(row, col)| gu * row as f64 + gr * col as f64).collect();
        let offset = exact.iter().zip(&r.z).map(|(e, z)| e - z).sum::<f64>() / exact.len() as f64;
        let max_err = exact.iter().zip(&r.z).map(|(e, z)| (z + offset - e).abs()).fold(0.0, f64::max);
        // Exact normals of a plane are integrated exactly; 1e-6 px leaves room for CG at 1e-10.
        assert!(max_err < 1e-6, "{preconditioner:?}: max error {max_err}");
    }
}

#[test]
fn a_sphere_cap_integrates_to_its_analytic_depth_orthographically() {
    // Sphere of radius 60 px seen from the front, cap of radius 45 px: depth d = −sqrt(R² − ρ²),
    // normals toward the viewer. Discretisation error of one-sided differences is O(h·|z''|).
    let (w, h, radius, cap) = (128u32, 128u32, 60.0f64, 45.0f64);
    let (c_row, c_col) = (64.0, 64.0);
    let mut mask = vec![false; (w * h) as usize];
    let mut normals = vec![[0.0; 3]; (w * h) as usize];
    let mut depth = vec![f64::NAN; (w * h) as usize];
    for row in 0..h {
        for col in 0..w {
            let (y, x) = (c_row - row as f64, col as f64 - c_col); // y up, x right
            let rho2 = x * x + y * y;
            if rho2 <= cap * cap {
                let zt = (radius * radius - rho2).sqrt(); // height toward the viewer
                let i = (row * w + col) as usize;
                mask[i] = true;
                normals[i] = [x / radius, y / radius, zt / radius];
                depth[i] = -zt;
            }
        }
    }
    let grid = PixelGrid::new(w, h, &mask);
    let field = NormalField::from_world(&grid, &grid.gather(&normals), Projection::Orthographic).unwrap();
    let r = bini(&grid, &field, None, &IrlsSettings::default(), &mut no_monitor()).unwrap();
    let exact = grid.gather(&depth);
    let offset = exact.iter().zip(&r.z).map(|(e, z)| e - z).sum::<f64>() / exact.len() as f64;
    let mae = exact.iter().zip(&r.z).map(|(e, z)| (z + offset - e).abs()).sum::<f64>() / exact.len() as f64;
    // Depth spans 20 px; a smooth cap has no discontinuities, so BiNI should be within 0.1 px on average.
    assert!(mae < 0.1, "MAE {mae} px");
}

#[test]
fn dbini_gives_the_same_depths_for_any_thread_count() {
    // The solver splits its passes into fixed chunks and adds partial sums in chunk order, so
    // the answer (and the cache digest downstream) must not depend on the pool size.
    let s = synthetic(true);
    assert!(2 * s.grid.n_pixels() > 4 * 12_288, "the case must be large enough to take the parallel paths");
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| dbini_with_econ_settings(&s).0)
    };
    let one = run(1);
    for threads in [2, 3] {
        let other = run(threads);
        assert_eq!(other.cg_iterations, one.cg_iterations, "{threads} threads");
        assert!(other.z.iter().zip(&one.z).all(|(a, b)| a.to_bits() == b.to_bits()), "{threads} threads: depths differ");
    }
}

/// d-BiNI with ECON's settings and the given weights; pooled absolute and offset-free errors.
fn dbini_errors(s: &Synthetic, weights: &DbiniWeights) -> Errors {
    let r = dbini(&s.grid, &s.front, &s.back, &s.prior_front, &s.prior_back, weights, &econ_settings(), &mut no_monitor())
        .unwrap();
    let n = s.grid.n_pixels();
    pooled_errors(&[(&r.z[..n], &s.gt_front, 0.0), (&r.z[n..], &s.gt_back, 0.0)])
}

#[test]
fn robust_prior_keeps_tight_surfaces_and_lets_loose_ones_leave_the_body() {
    // σ = 0.01 world units at 512² (256 px per unit), the ECON graphs' setting.
    let robust = DbiniWeights { prior_robust_px: 2.56, ..DbiniWeights::default() };
    // Where the prior is right up to ECON's inflation, the robust prior changes little.
    let mut s = synthetic(false);
    let (quadratic_tight, robust_tight) = (dbini_errors(&s, &DbiniWeights::default()), dbini_errors(&s, &robust));
    eprintln!(
        "tight: quadratic abs/free {:.3}/{:.3}, robust {:.3}/{:.3}",
        quadratic_tight.mae_abs, quadratic_tight.mae_free, robust_tight.mae_abs, robust_tight.mae_free
    );
    assert!(robust_tight.mae_free <= 0.50, "offset-free MAE {}", robust_tight.mae_free);
    assert!(robust_tight.mae_abs <= quadratic_tight.mae_abs + 0.2, "{} vs {}", robust_tight.mae_abs, quadratic_tight.mae_abs);
    // A loose garment: on the lower half of the mask the body lies 25 px inside the surface
    // on both sides (front prior farther from the camera, back prior nearer).
    let rows: Vec<u32> = s.grid.pixels.iter().map(|&(row, _)| row).collect();
    let mut sorted = rows.clone();
    sorted.sort_unstable();
    let median_row = sorted[sorted.len() / 2];
    for (i, &row) in rows.iter().enumerate() {
        if row > median_row {
            s.prior_front.value[i] += 25.0;
            s.prior_back.value[i] -= 25.0;
        }
    }
    let (quadratic_loose, robust_loose) = (dbini_errors(&s, &DbiniWeights::default()), dbini_errors(&s, &robust));
    eprintln!(
        "loose: quadratic abs/free {:.3}/{:.3}, robust {:.3}/{:.3}",
        quadratic_loose.mae_abs, quadratic_loose.mae_free, robust_loose.mae_abs, robust_loose.mae_free
    );
    // Measured: absolute 16.2 → 10.2 px, offset-free 8.5 → 5.7 px. (VERSION 3's Cauchy-weighted
    // offset gave 5.19 / 0.77 px with an early start of the robust stage, but 21.2 / 5.7 px
    // from the converged quadratic stage, and the early start cost ECON_EX poses seed 6
    // 0.2 cm of Chamfer.)
    assert!(robust_loose.mae_abs < 0.75 * quadratic_loose.mae_abs, "{} vs {}", robust_loose.mae_abs, quadratic_loose.mae_abs);
    assert!(robust_loose.mae_free < 0.75 * quadratic_loose.mae_free, "{} vs {}", robust_loose.mae_free, quadratic_loose.mae_free);
}

#[test]
fn the_silhouette_term_can_be_limited_to_occluding_contours() {
    let s = synthetic(false);
    let solve = |lambda_silhouette: f64, silhouette_max_normal_z: f64| {
        let w = DbiniWeights { lambda_silhouette, silhouette_max_normal_z, ..DbiniWeights::default() };
        dbini(&s.grid, &s.front, &s.back, &s.prior_front, &s.prior_back, &w, &econ_settings(), &mut no_monitor()).unwrap().z
    };
    let same = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
    let none = solve(0.0, 1.0);
    // No boundary normal has |n_z| ≤ 0 (the nodes reject n_z = 0): no silhouette term at all.
    assert!(same(&solve(1e-3, 0.0), &none), "a threshold of 0 must switch the term off");
    // 1 keeps every boundary pixel (ECON); 0.3 keeps only some of them, so it differs from both.
    let all = solve(1e-3, 1.0);
    let contours = solve(1e-3, 0.3);
    assert!(!same(&all, &none));
    assert!(!same(&contours, &none) && !same(&contours, &all), "0.3 must keep a strict, non-empty part of ∂Ω");
    // The default is ECON's term on all of ∂Ω.
    assert_eq!(DbiniWeights::default().silhouette_max_normal_z, 1.0);
}

#[test]
fn the_bound_silhouette_rule_leaves_contours_their_thickness() {
    // The gap a contour may have: 2 px per side over |n_z|, floored at |n_z| = 0.1.
    assert!((contour_max_gap_px(0.25, -0.25) - 16.0).abs() < 1e-12);
    assert!((contour_max_gap_px(0.01, 0.5) - (20.0 + 4.0)).abs() < 1e-12);
    let s = synthetic(false);
    let n = s.grid.n_pixels();
    // The boundary pixels the term holds on at |n_z| ≤ 0.2 (the ECON graphs' threshold).
    let contour: Vec<usize> = s
        .grid
        .boundary()
        .into_iter()
        .enumerate()
        .filter(|&(i, b)| b && s.front.nz_vertical[i].abs() <= 0.2 && s.back.nz_vertical[i].abs() <= 0.2)
        .map(|(i, _)| i)
        .collect();
    assert!(contour.len() > 300, "{} contour pixels", contour.len());
    let solve = |silhouette_rule: SilhouetteRule| {
        let w = DbiniWeights {
            lambda_silhouette: 1e-2,
            silhouette_max_normal_z: 0.2,
            silhouette_rule,
            prior_robust_px: 2.56,
            ..DbiniWeights::default()
        };
        dbini(&s.grid, &s.front, &s.back, &s.prior_front, &s.prior_back, &w, &econ_settings(), &mut no_monitor()).unwrap().z
    };
    // Mean |gap − GT gap| on the contour pixels (GT: ~8 px there).
    let gap_error = |z: &[f64]| {
        contour.iter().map(|&i| ((z[n + i] - z[i]) - (s.gt_back[i] - s.gt_front[i])).abs()).sum::<f64>() / contour.len() as f64
    };
    let (meet, bound) = (solve(SilhouetteRule::Meet), solve(SilhouetteRule::Bound));
    let (meet_err, bound_err) = (gap_error(&meet), gap_error(&bound));
    let errors = |z: &[f64]| pooled_errors(&[(&z[..n], &s.gt_front, 0.0), (&z[n..], &s.gt_back, 0.0)]);
    let (meet_all, bound_all) = (errors(&meet), errors(&bound));
    eprintln!(
        "contour gap error meet {meet_err:.2} px, bound {bound_err:.2} px; MAE free meet {:.3}, bound {:.3} px",
        meet_all.mae_free, bound_all.mae_free
    );
    // Measured (robust prior σ 2.56 px, as the ECON graphs): gap error 7.83 → 6.95 px, offset-free
    // MAE 0.555 → 0.485 px. Meeting pinches the contours shut; the band leaves them their gap.
    assert!(bound_err < 0.95 * meet_err, "bound {bound_err} vs meet {meet_err}");
    assert!(bound_all.mae_free < 0.95 * meet_all.mae_free, "{} vs {}", bound_all.mae_free, meet_all.mae_free);
    assert_eq!(DbiniWeights::default().silhouette_rule, SilhouetteRule::Meet);
}
