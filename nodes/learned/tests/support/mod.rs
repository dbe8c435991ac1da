//! Shared helpers of the econ-learned integration tests: fixture paths, runtime set-up and
//! the inputs derived from ../shared/data/dbini_synthetic exactly as tools/onnx/make_fixtures.py does.
#![allow(dead_code)]

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use econ_engine::{Inputs, NoProgress, NodeContext, NodeError, NodeRegistry, Outputs};
use econ_types::{Image, NormalMap};

pub const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/dbini_synthetic");
pub const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures");
/// Where tools/onnx/install_onnxruntime.sh puts the library (CI runs it before the tests).
pub const LIBRARY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../.econ/onnxruntime/libonnxruntime.so");

pub fn fixture(name: &str) -> String {
    format!("{FIXTURES}/{name}")
}

/// Loads ONNX Runtime or fails the test with the install instructions.
pub fn init_runtime() {
    if let Err(e) = econ_learned::init_onnxruntime(std::path::Path::new(LIBRARY)) {
        panic!("{e}");
    }
}

pub fn read_npy_f32(path: &str) -> (Vec<u64>, Vec<f32>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    let shape = npy.shape().to_vec();
    (shape, npy.into_vec::<f32>().unwrap())
}

/// 16-bit normal PNG → f64 normals `v/65535·2 − 1`, row-major [H·W].
pub fn read_normals_png(path: &str) -> (u32, u32, Vec<[f64; 3]>) {
    let img = image::open(path).unwrap_or_else(|e| panic!("{path}: {e}")).into_rgb16();
    let (w, h) = img.dimensions();
    let n = img.pixels().map(|p| p.0.map(|v| v as f64 / 65535.0 * 2.0 - 1.0)).collect();
    (w, h, n)
}

pub fn read_mask_png(path: &str) -> (u32, u32, Vec<bool>) {
    let img = image::open(path).unwrap_or_else(|e| panic!("{path}: {e}")).into_luma8();
    let (w, h) = img.dimensions();
    (w, h, img.pixels().map(|p| p.0[0] > 127).collect())
}

/// Every `step`-th pixel from `offset` in both directions.
pub fn subsample<T: Copy>(values: &[T], width: u32, height: u32, step: u32, offset: u32) -> (u32, u32, Vec<T>) {
    let rows: Vec<u32> = (offset..height).step_by(step as usize).collect();
    let cols: Vec<u32> = (offset..width).step_by(step as usize).collect();
    let mut out = Vec::with_capacity(rows.len() * cols.len());
    for &r in &rows {
        for &c in &cols {
            out.push(values[(r * width + c) as usize]);
        }
    }
    (cols.len() as u32, rows.len() as u32, out)
}

/// The test photo: normal colour `(n+1)/2` quantised to u8 inside the mask, black outside.
pub fn normal_colour_u8(normals: &[[f64; 3]], mask: &[bool]) -> Vec<u8> {
    normals
        .iter()
        .zip(mask)
        .flat_map(|(n, &m)| n.map(|v| if m { ((v + 1.0) * 0.5 * 255.0 + 0.5).floor().clamp(0.0, 255.0) as u8 } else { 0 }))
        .collect()
}

pub fn image_from_u8(width: u32, height: u32, rgb: &[u8]) -> Image {
    Image { width, height, channels: 3, data: rgb.iter().map(|&v| v as f32 / 255.0).collect() }
}

pub fn normal_map(width: u32, height: u32, normals: &[[f64; 3]], mask: &[bool]) -> NormalMap {
    NormalMap {
        width,
        height,
        normal_in_world: normals.iter().map(|n| n.map(|v| v as f32)).collect(),
        mask: mask.to_vec(),
    }
}

pub fn registry() -> NodeRegistry {
    let mut registry = NodeRegistry::new();
    econ_learned::register(&mut registry).unwrap();
    registry
}

/// Runs a registered node by kind with RON params, as the engine does.
pub fn run_node(kind: &str, params_ron: &str, inputs: &Inputs) -> Result<Outputs, NodeError> {
    let registry = registry();
    let node = registry.node(kind).unwrap_or_else(|| panic!("{kind} is registered"));
    let params = node.parse_params(params_ron).unwrap();
    let problems = params.validate();
    assert!(problems.is_empty(), "{problems:?}");
    let cancel = AtomicBool::new(false);
    let base: PathBuf = PathBuf::from("/");
    let ctx = NodeContext::new(kind, 2, &base, &NoProgress, &cancel);
    node.run(&ctx, params.as_ref(), inputs)
}
