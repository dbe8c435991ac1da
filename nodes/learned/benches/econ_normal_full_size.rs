//! Time of one full-size ECON normal generator (pix2pixHD global, ngf 64, 512² input) on the
//! CPU provider. Needs the runtime library (tools/onnx/install_onnxruntime.sh) and a random-
//! weight model: `python3 tools/onnx/convert_econ.py normal --random --out-dir .econ/models/random`.

use std::path::Path;

use econ_learned::runtime::{ExecutionProvider, OnnxModel, TensorF32};

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

fn main() {
    divan::main();
}

#[divan::bench(sample_count = 3, sample_size = 1)]
fn econ_front_generator_512(bencher: divan::Bencher) {
    let library = format!("{ROOT}/{}", econ_learned::DEFAULT_LIBRARY_PATH);
    econ_learned::init_onnxruntime(Path::new(&library)).unwrap_or_else(|e| panic!("{e}"));
    let model_path = format!("{ROOT}/.econ/models/random/econ_normal_front.onnx");
    let n_threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let model = OnnxModel::load(Path::new(&model_path), ExecutionProvider::Cpu, n_threads).unwrap_or_else(|e| {
        panic!("{e}; create it with `python3 tools/onnx/convert_econ.py normal --random --out-dir .econ/models/random`")
    });
    let input: Vec<f32> = (0..6 * 512 * 512).map(|i| ((i % 97) as f32 / 48.5) - 1.0).collect();
    bencher.bench_local(|| model.run(vec![("input", TensorF32::new(vec![1, 6, 512, 512], input.clone()))]).unwrap());
}
