//! ONNX Runtime set-up (the shared library loaded at run time from an explicit path) and a
//! small f32-tensor session wrapper used by every learned node.
//!
//! The library is never downloaded at build time: it comes from the `onnxruntime` PyPI wheel
//! (`tools/onnx/install_onnxruntime.sh` puts it at [`DEFAULT_LIBRARY_PATH`]). This crate never
//! reads environment variables: the CLI passes `ORT_DYLIB_PATH` (or a node param) to
//! [`init_onnxruntime`]. The first successful initialisation wins for the whole process.

use std::path::Path;
use std::sync::{Mutex, OnceLock};

use ort::session::Session;
use ort::value::Tensor;

/// The ONNX Runtime release this crate is built against (`ort`'s `api-24`).
pub const ONNXRUNTIME_VERSION: &str = "1.24.4";
/// Where `tools/onnx/install_onnxruntime.sh` installs the library, relative to the repository root.
pub const DEFAULT_LIBRARY_PATH: &str = ".econ/onnxruntime/libonnxruntime.so";
/// How to install the library; part of every load error.
pub const INSTALL_HINT: &str = "install ONNX Runtime 1.24.x with `tools/onnx/install_onnxruntime.sh` \
(it runs `python3 -m pip download onnxruntime==1.24.4 --no-deps --only-binary=:all: --python-version 3.11 \
--platform manylinux_2_28_x86_64 -d wheels` and extracts onnxruntime/capi/libonnxruntime.so.1.24.4 to \
.econ/onnxruntime/libonnxruntime.so), or point ORT_DYLIB_PATH or the node's `onnxruntime` param at a \
libonnxruntime.so of version 1.24.x";

/// Errors of the ONNX Runtime layer.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    #[error("ONNX Runtime library not found at {path}; {INSTALL_HINT}")]
    LibraryMissing { path: String },
    #[error("cannot load ONNX Runtime from {path}: {message}; {INSTALL_HINT}")]
    LibraryUnusable { path: String, message: String },
    #[error("execution provider `{0}` is unknown (use `cpu` or `cuda`)")]
    UnknownProvider(String),
    #[error("cannot load model {path}: {message}")]
    Model { path: String, message: String },
    #[error("model {path}: {message}")]
    Signature { path: String, message: String },
    #[error("running model {path} failed: {message}")]
    Run { path: String, message: String },
}

static ENVIRONMENT: OnceLock<ort::environment::Environment> = OnceLock::new();
static INIT_LOCK: Mutex<()> = Mutex::new(());

/// Loads ONNX Runtime from `library_path` (a `libonnxruntime.so` of version 1.24.x) once per
/// process. Later calls return `Ok` without loading anything, whatever path they name.
pub fn init_onnxruntime(library_path: &Path) -> Result<(), RuntimeError> {
    let _guard = INIT_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    if ENVIRONMENT.get().is_some() {
        return Ok(());
    }
    let path = library_path.display().to_string();
    if !library_path.is_file() {
        return Err(RuntimeError::LibraryMissing { path });
    }
    let builder = ort::init_from(library_path)
        .map_err(|e| RuntimeError::LibraryUnusable { path: path.clone(), message: e.to_string() })?;
    let environment = builder
        .with_name("econ")
        .build()
        .map_err(|e| RuntimeError::LibraryUnusable { path, message: e.to_string() })?;
    let _ = ENVIRONMENT.set(environment);
    Ok(())
}

/// Whether [`init_onnxruntime`] has succeeded in this process.
pub fn is_initialised() -> bool {
    ENVIRONMENT.get().is_some()
}

/// Where ONNX Runtime runs a model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExecutionProvider {
    Cpu,
    /// NVIDIA CUDA; needs the user's onnxruntime-gpu build. Fails (no silent CPU fallback).
    Cuda,
}

impl ExecutionProvider {
    /// Parses the `provider` param: `cpu` or `cuda`.
    pub fn parse(name: &str) -> Result<Self, RuntimeError> {
        match name {
            "cpu" => Ok(ExecutionProvider::Cpu),
            "cuda" => Ok(ExecutionProvider::Cuda),
            other => Err(RuntimeError::UnknownProvider(other.to_string())),
        }
    }
}

/// A dense f32 tensor: shape (row-major, last dimension fastest) and values.
#[derive(Debug, Clone, PartialEq)]
pub struct TensorF32 {
    pub shape: Vec<usize>,
    pub values: Vec<f32>,
}

impl TensorF32 {
    pub fn new(shape: Vec<usize>, values: Vec<f32>) -> Self {
        debug_assert_eq!(shape.iter().product::<usize>(), values.len());
        TensorF32 { shape, values }
    }
}

/// One declared model input or output: its name and shape (`None` = dynamic dimension).
#[derive(Debug, Clone, PartialEq)]
pub struct PortShape {
    pub name: String,
    pub shape: Option<Vec<Option<usize>>>,
}

/// A loaded ONNX model with f32 inputs and outputs.
pub struct OnnxModel {
    path: String,
    session: Mutex<Session>,
    inputs: Vec<PortShape>,
    outputs: Vec<PortShape>,
}

fn port_shapes(outlets: &[ort::value::Outlet]) -> Vec<PortShape> {
    outlets
        .iter()
        .map(|o| PortShape {
            name: o.name().to_string(),
            shape: o.dtype().tensor_shape().map(|s| {
                s.iter().map(|&d| if d >= 0 { Some(d as usize) } else { None }).collect()
            }),
        })
        .collect()
}

impl OnnxModel {
    /// Loads `model_path`. ONNX Runtime must be initialised first ([`init_onnxruntime`]).
    pub fn load(model_path: &Path, provider: ExecutionProvider, n_threads: usize) -> Result<Self, RuntimeError> {
        let path = model_path.display().to_string();
        let environment = ENVIRONMENT.get().ok_or_else(|| RuntimeError::LibraryMissing { path: "(not initialised)".into() })?;
        if !model_path.is_file() {
            return Err(RuntimeError::Model { path, message: "file not found".into() });
        }
        let model_err = |e: ort::Error| RuntimeError::Model { path: path.clone(), message: e.to_string() };
        let mut builder = Session::builder(environment).map_err(model_err)?;
        builder = builder.with_intra_threads(n_threads.max(1)).map_err(|e| model_err(e.into()))?;
        if provider == ExecutionProvider::Cuda {
            builder = builder
                .with_execution_providers([ort::ep::CUDA::default().build().error_on_failure()])
                .map_err(|e| model_err(e.into()))?;
        }
        let session = builder.commit_from_file(model_path).map_err(model_err)?;
        let inputs = port_shapes(session.inputs());
        let outputs = port_shapes(session.outputs());
        Ok(OnnxModel { path, session: Mutex::new(session), inputs, outputs })
    }

    pub fn path(&self) -> &str {
        &self.path
    }
    pub fn inputs(&self) -> &[PortShape] {
        &self.inputs
    }
    pub fn outputs(&self) -> &[PortShape] {
        &self.outputs
    }

    /// A signature problem, named after this model.
    pub fn signature_error(&self, message: impl Into<String>) -> RuntimeError {
        RuntimeError::Signature { path: self.path.clone(), message: message.into() }
    }

    /// The static shape of input `index`, or an error naming what is dynamic or missing.
    pub fn static_input_shape(&self, index: usize) -> Result<Vec<usize>, RuntimeError> {
        let port = self.inputs.get(index).ok_or_else(|| self.signature_error(format!("has no input #{index}")))?;
        let dims = port.shape.as_ref().ok_or_else(|| self.signature_error(format!("input `{}` is not a tensor", port.name)))?;
        dims.iter()
            .map(|d| d.ok_or_else(|| self.signature_error(format!("input `{}` has a dynamic shape {dims:?}", port.name))))
            .collect()
    }

    /// Runs the model on named f32 inputs and returns every output, in declaration order.
    pub fn run(&self, inputs: Vec<(&str, TensorF32)>) -> Result<Vec<TensorF32>, RuntimeError> {
        let run_err = |e: ort::Error| RuntimeError::Run { path: self.path.clone(), message: e.to_string() };
        let mut values = Vec::with_capacity(inputs.len());
        for (name, tensor) in inputs {
            let shape: Vec<i64> = tensor.shape.iter().map(|&d| d as i64).collect();
            let value = Tensor::from_array((shape, tensor.values)).map_err(run_err)?;
            values.push((std::borrow::Cow::Owned(name.to_string()), ort::session::SessionInputValue::from(value)));
        }
        let mut session = self.session.lock().unwrap_or_else(|e| e.into_inner());
        let outputs = session.run(values).map_err(run_err)?;
        let mut result = Vec::with_capacity(outputs.len());
        for (_, value) in outputs.iter() {
            let (shape, data) = value.try_extract_tensor::<f32>().map_err(run_err)?;
            result.push(TensorF32::new(shape.iter().map(|&d| d.max(0) as usize).collect(), data.to_vec()));
        }
        Ok(result)
    }
}

/// Resolves the runtime library and loads a model in one step (what each node does first).
pub fn load_model(
    library_path: &Path,
    model_path: &Path,
    provider: &str,
    n_threads: usize,
) -> Result<OnnxModel, RuntimeError> {
    init_onnxruntime(library_path)?;
    OnnxModel::load(model_path, ExecutionProvider::parse(provider)?, n_threads)
}
