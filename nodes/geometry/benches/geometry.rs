//! Benchmarks at the real sizes: marching cubes at 256³ and 512³ on a blob-figure field
//! (the same field `mc_peers.py` hands to PyMCubes, scikit-image and VTK Flying Edges),
//! P2S of 100k points against a 20k-face mesh, and decimation of the 256³ and 512³ MC meshes
//! (129k and ~520k faces) to 50k faces. (ECON_EX's depth-10 Poisson output, 2.42 M faces, is
//! timed by `examples/decimate_file.rs`; the README has both.)

use std::sync::OnceLock;

use econ_geometry::{
    decimate, marching_cubes, sample_surface, InsideIs, Rng, ScalarGridView, TriangleBvh, TriangleDistance,
};
use econ_types::Mesh;

fn main() {
    divan::main();
}

#[path = "support/blob.rs"]
mod blob;
use blob::blob_figure;

/// `n³` samples at x_i = −1 + 2i/(n−1), x fastest.
fn blob_grid(n: usize) -> &'static [f32] {
    static G256: OnceLock<Vec<f32>> = OnceLock::new();
    static G512: OnceLock<Vec<f32>> = OnceLock::new();
    let cell = if n == 256 { &G256 } else { &G512 };
    cell.get_or_init(|| {
        use rayon::prelude::*;
        let step = 2.0 / (n - 1) as f32;
        let mut values = vec![0f32; n * n * n];
        values.par_chunks_mut(n * n).enumerate().for_each(|(k, slice)| {
            for j in 0..n {
                for i in 0..n {
                    slice[j * n + i] = blob_figure([-1.0 + i as f32 * step, -1.0 + j as f32 * step, -1.0 + k as f32 * step]);
                }
            }
        });
        values
    })
}

fn view(n: usize) -> ScalarGridView<'static> {
    let step = 2.0 / (n - 1) as f32;
    ScalarGridView { values: blob_grid(n), dims: [n; 3], origin: [-1.0; 3], spacing: [step; 3] }
}

#[divan::bench(args = [256, 512], sample_count = 10)]
fn marching_cubes_blob_figure(bencher: divan::Bencher, n: usize) {
    let grid = view(n);
    bencher.bench(|| marching_cubes(grid, 0.0, InsideIs::Below).unwrap());
}

#[divan::bench(args = [256], sample_count = 10)]
fn marching_cubes_blob_figure_single_thread(bencher: divan::Bencher, n: usize) {
    let grid = view(n);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    bencher.bench(|| pool.install(|| marching_cubes(grid, 0.0, InsideIs::Below).unwrap()));
}

fn p2s_fixture() -> &'static (Mesh, Vec<[f64; 3]>) {
    static F: OnceLock<(Mesh, Vec<[f64; 3]>)> = OnceLock::new();
    F.get_or_init(|| {
        // ~20k faces: the blob figure at 96³, decimated to exactly 20,000 faces.
        let n = 96;
        let step = 2.0 / (n - 1) as f32;
        let mut values = Vec::with_capacity(n * n * n);
        for k in 0..n {
            for j in 0..n {
                for i in 0..n {
                    values.push(blob_figure([-1.0 + i as f32 * step, -1.0 + j as f32 * step, -1.0 + k as f32 * step]));
                }
            }
        }
        let grid = ScalarGridView { values: &values, dims: [n; 3], origin: [-1.0; 3], spacing: [step; 3] };
        let mesh = decimate(&marching_cubes(grid, 0.0, InsideIs::Below).unwrap(), 20_000).unwrap();
        // 100k query points: surface samples pushed off by up to ±2 cm (units: 2 = 1.76 m).
        let samples = sample_surface(&mesh, 100_000, 5).unwrap();
        let mut rng = Rng::new(6);
        let points = samples
            .points
            .iter()
            .zip(&samples.normals)
            .map(|(p, n)| {
                let t = (rng.next_f64() * 2.0 - 1.0) * 0.02;
                [p[0] + t * n[0], p[1] + t * n[1], p[2] + t * n[2]]
            })
            .collect();
        (mesh, points)
    })
}

#[divan::bench(sample_count = 10)]
fn p2s_100k_points_against_20k_faces_including_bvh_build(bencher: divan::Bencher) {
    let (mesh, points) = p2s_fixture();
    bencher.bench(|| {
        let bvh = TriangleBvh::new(mesh).unwrap();
        bvh.distances(points, TriangleDistance::Exact).iter().sum::<f64>()
    });
}

#[divan::bench(args = [256, 512], sample_count = 5)]
fn decimate_marching_cubes_mesh_to_50k_faces(bencher: divan::Bencher, n: usize) {
    let mesh = marching_cubes(view(n), 0.0, InsideIs::Below).unwrap();
    bencher.bench(|| decimate(&mesh, 50_000).unwrap());
}
