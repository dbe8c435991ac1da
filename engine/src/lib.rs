//! econ-engine: RON graph files, the node registry, the content-addressed cache and the
//! parallel scheduler.
//!
//! Architecture invariant: the engine knows nothing about humans, meshes or ONNX. It sees
//! nodes through [`ErasedNode`] and artifacts through [`Artifact`].

extern crate self as econ_engine;

pub mod artifact;
pub mod cache;
pub mod exec;
pub mod explain;
pub mod graph;
pub mod node;
pub mod registry;
pub mod session;
pub mod source;
pub mod sweep;
pub mod syntax;
pub mod testing;

pub use artifact::{Artifact, ArtifactType, DecodeError, Decoder, Encoder, ExportError};
pub use node::{
    ErasedNode, ErasedParams, FilePath, Inputs, Node, NodeContext, NodeError, NoProgress, Outputs,
    ParamField, ParamProblem, Params, ParamsMeta, PortSpec, ProgressSink,
};
pub use registry::{ArtifactInfo, NodeRegistry, RegistryError};

#[doc(hidden)]
pub use ron;
#[doc(hidden)]
pub use serde;
