//! What the learned nodes share: runtime params, model-file checks with the conversion
//! command, and conversions between artifacts and network tensors.

use std::path::Path;

use econ_engine::{FilePath, NodeContext, NodeError, ParamProblem};
use econ_types::{Image, Mask};

use crate::runtime::{self, OnnxModel, RuntimeError};

/// Converts a runtime error into a node error (the message carries the install hint).
pub fn node_error(e: RuntimeError) -> NodeError {
    match e {
        RuntimeError::Signature { .. } => NodeError::invalid(e.to_string()),
        _ => NodeError::failed(e.to_string()),
    }
}

/// Problems with a model param: empty, or a file that does not exist (relative paths are
/// checked against the working directory, which is where `econ run` resolves them).
pub fn check_model_file(field: &str, path: &FilePath, how_to_get_it: &str) -> Vec<ParamProblem> {
    if path.is_empty() {
        return vec![ParamProblem::new(field, format!("no model file given; {how_to_get_it}"))];
    }
    if !Path::new(path.as_str()).is_file() {
        return vec![ParamProblem::new(field, format!("model file `{}` does not exist; {how_to_get_it}", path.as_str()))];
    }
    Vec::new()
}

/// Problems with the `provider` param.
pub fn check_provider(field: &str, provider: &str) -> Vec<ParamProblem> {
    match runtime::ExecutionProvider::parse(provider) {
        Ok(_) => Vec::new(),
        Err(e) => vec![ParamProblem::new(field, e.to_string())],
    }
}

/// Problems with the `onnxruntime` library param (empty only; a missing file is reported
/// when the node runs, with the install command).
pub fn check_library(field: &str, library: &str) -> Vec<ParamProblem> {
    if library.is_empty() {
        vec![ParamProblem::new(field, format!("no ONNX Runtime library given; {}", runtime::INSTALL_HINT))]
    } else {
        Vec::new()
    }
}

/// Initialises ONNX Runtime from the `onnxruntime` param and loads a model file param.
pub fn load(ctx: &NodeContext<'_>, library: &str, model: &FilePath, provider: &str) -> Result<OnnxModel, NodeError> {
    let library_path = ctx.resolve(&FilePath(library.to_string()));
    runtime::load_model(&library_path, &ctx.resolve(model), provider, ctx.threads).map_err(node_error)
}

/// RGB values in [0, 1] of an image with 3 or 4 channels (alpha dropped).
pub fn rgb_of(image: &Image) -> Result<Vec<[f32; 3]>, NodeError> {
    let c = image.channels as usize;
    if c != 3 && c != 4 {
        return Err(NodeError::invalid(format!("image has {c} channels; an RGB or RGBA image is needed")));
    }
    Ok(image.data.chunks_exact(c).map(|p| [p[0], p[1], p[2]]).collect())
}

/// u8 RGB of an image in [0, 1] (rounded, clamped), as the 8-bit photo ECON reads.
pub fn rgb_u8_of(image: &Image) -> Result<Vec<u8>, NodeError> {
    Ok(rgb_of(image)?.iter().flat_map(|p| p.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)).collect())
}

/// Checks that a mask has the image's size.
pub fn check_same_size(what: &str, mask: &Mask, width: u32, height: u32) -> Result<(), NodeError> {
    if mask.width != width || mask.height != height {
        return Err(NodeError::invalid(format!(
            "{what} is {}×{} but the image is {width}×{height}",
            mask.width, mask.height
        )));
    }
    Ok(())
}
