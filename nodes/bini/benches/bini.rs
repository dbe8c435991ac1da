//! Speed of BiNI on the four DiLiGenT objects (perspective, k 2) and of d-BiNI on the 512²
//! synthetic case (ECON settings), end to end from decoded normals (domain numbering, IRLS,
//! depth), as the reference times `bilateral_normal_integration()`. Run with
//! `cargo bench -p econ-bini`; the official Python code is timed by `benches/reference_timing.py`.

#[path = "../tests/support/mod.rs"]
mod support;

use std::sync::OnceLock;

use econ_bini::{DbiniWeights, IrlsSettings, NormalField, PixelGrid, Preconditioner, Projection, bini, dbini};

fn main() {
    divan::main();
}

struct PerspectiveCase {
    width: u32,
    height: u32,
    mask: Vec<bool>,
    normals: Vec<[f64; 3]>,
    intrinsics: (f64, f64, f64, f64),
}

fn diligent(object: &str) -> &'static PerspectiveCase {
    static CASES: OnceLock<Vec<(String, PerspectiveCase)>> = OnceLock::new();
    let cases = CASES.get_or_init(|| {
        ["bear", "cat", "cow", "pot2"]
            .iter()
            .map(|o| {
                let dir = support::data_dir().join("diligent").join(o);
                let (width, height, normals) = support::read_normal_png(&dir.join("normal_map.png"));
                let mask = support::read_mask_png(&dir.join("mask.png"));
                let intrinsics = support::read_k(&dir.join("K.txt"));
                (o.to_string(), PerspectiveCase { width, height, mask, normals, intrinsics })
            })
            .collect()
    });
    &cases.iter().find(|(o, _)| o == object).unwrap().1
}

fn run_diligent(case: &PerspectiveCase, preconditioner: Preconditioner) -> Vec<f64> {
    run_diligent_with(case, IrlsSettings { preconditioner, ..IrlsSettings::default() })
}

fn run_diligent_with(case: &PerspectiveCase, settings: IrlsSettings) -> Vec<f64> {
    let grid = PixelGrid::new(case.width, case.height, &case.mask);
    let (fx, fy, cx, cy) = case.intrinsics;
    let field =
        NormalField::from_world(&grid, &grid.gather(&case.normals), Projection::Perspective { fx, fy, cx, cy }).unwrap();
    let r = bini(&grid, &field, None, &settings, &mut |_, _, _| Ok(())).unwrap();
    r.z.iter().map(|z| z.exp()).collect()
}

#[divan::bench(args = ["bear", "cat", "cow", "pot2"], sample_count = 5)]
fn bini_diligent_multigrid(object: &str) -> Vec<f64> {
    run_diligent(diligent(object), Preconditioner::Multigrid)
}

#[divan::bench(args = ["bear", "cat", "cow", "pot2"], sample_count = 3)]
fn bini_diligent_jacobi(object: &str) -> Vec<f64> {
    run_diligent(diligent(object), Preconditioner::Jacobi)
}

/// The same with the operator's coefficients in f64 (the `bini` node's `f64_operator`).
#[divan::bench(args = ["bear", "cat", "cow", "pot2"], sample_count = 3)]
fn bini_diligent_jacobi_f64(object: &str) -> Vec<f64> {
    let settings = IrlsSettings { preconditioner: Preconditioner::Jacobi, jacobi_f32_operator: false, ..IrlsSettings::default() };
    run_diligent_with(diligent(object), settings)
}

fn synthetic() -> &'static support::DbiniCase {
    static CASE: OnceLock<support::DbiniCase> = OnceLock::new();
    CASE.get_or_init(support::dbini_case)
}

fn run_dbini(preconditioner: Preconditioner) -> Vec<f64> {
    let s = synthetic();
    let grid = PixelGrid::new(s.grid.width, s.grid.height, &s.mask);
    let front = NormalField::from_world(&grid, &s.front, Projection::Orthographic).unwrap();
    let back = NormalField::from_world(&grid, &s.back, Projection::Orthographic).unwrap();
    // The dbini node's defaults (k 4, cg_tol 3e-3 for multigrid); Jacobi at the reference's 1e-3.
    let node = econ_bini::DbiniParams::default();
    let cg_tol = if preconditioner == Preconditioner::Jacobi { 1e-3 } else { node.cg_tol };
    let settings = IrlsSettings { k: node.k, cg_tol, preconditioner, ..IrlsSettings::default() };
    let r = dbini(&grid, &front, &back, &s.prior_front, &s.prior_back, &DbiniWeights::default(), &settings, &mut |_, _, _| {
        Ok(())
    })
    .unwrap();
    r.z
}

#[divan::bench(sample_count = 5)]
fn dbini_synthetic_512_multigrid() -> Vec<f64> {
    run_dbini(Preconditioner::Multigrid)
}

/// The same on one thread (the solver's passes run on the rayon pool the engine installs).
#[divan::bench(sample_count = 5)]
fn dbini_synthetic_512_multigrid_one_thread() -> Vec<f64> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("a one-thread pool");
    pool.install(|| run_dbini(Preconditioner::Multigrid))
}

#[divan::bench(sample_count = 2)]
fn dbini_synthetic_512_jacobi() -> Vec<f64> {
    run_dbini(Preconditioner::Jacobi)
}

#[divan::bench(sample_count = 3)]
fn bini_synthetic_512_front_and_back_multigrid() -> (Vec<f64>, Vec<f64>) {
    let s = synthetic();
    // BiNI on each side alone, with the dbini node's solver settings (the Table 3 comparison).
    let node = econ_bini::DbiniParams::default();
    let settings =
        IrlsSettings { k: node.k, cg_tol: node.cg_tol, preconditioner: Preconditioner::Multigrid, ..IrlsSettings::default() };
    let run = |n: &[[f64; 3]]| {
        let field = NormalField::from_world(&s.grid, n, Projection::Orthographic).unwrap();
        bini(&s.grid, &field, None, &settings, &mut |_, _, _| Ok(())).unwrap().z
    };
    (run(&s.front), run(&s.back))
}
