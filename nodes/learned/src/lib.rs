//! econ-learned: the learned ECON stages run through ONNX Runtime — clothed-normal nets
//! (`normal.econ`, `normal.single`), person segmentation (`segment.onnx`) and IF-Nets+ shape
//! completion (`complete.ifnet`: voxelisation, coarse-to-fine occupancy evaluation, meshing).
//!
//! **API boundary:** [`runtime::init_onnxruntime`] takes the library path explicitly; this
//! crate never reads environment variables (the CLI passes `ORT_DYLIB_PATH` on).
//!
//! **Architecture invariant:** nodes are pure functions of params, inputs and model files;
//! the model files' contents enter the cache key through `FilePath` params.

pub mod common;
pub mod complete;
pub mod ifnet;
pub mod normal;
pub mod photo;
pub mod resample;
pub mod runtime;
pub mod segment;

pub use runtime::{DEFAULT_LIBRARY_PATH, INSTALL_HINT, ONNXRUNTIME_VERSION, init_onnxruntime};

/// Registers the learned nodes (and the common artifact types).
pub fn register(registry: &mut econ_engine::NodeRegistry) -> Result<(), econ_engine::RegistryError> {
    econ_types::register(registry);
    registry.register(normal::EconNormalNode)?;
    registry.register(normal::SingleNormalNode)?;
    registry.register(segment::SegmentNode)?;
    registry.register(complete::IfnetNode)?;
    registry.register(photo::CropPersonNode)?;
    Ok(())
}
