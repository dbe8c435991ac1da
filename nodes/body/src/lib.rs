//! econ-body: parametric human body models — the embedded Anny model (Apache-2.0 / CC0) and
//! user-supplied SMPL-X files — evaluated in Rust, plus the `body.anny` and `body.smplx` nodes.
//!
//! # Architecture
//! - [`body`]: the model-independent abstraction every later node uses: [`BodyParams`] in,
//!   [`PosedBody`] out (posed vertices, joints, skinning transforms, keypoints), and the
//!   [`Skinning`] pieces (rest joints, weights, per-bone transforms) for analytic gradients.
//! - [`anny`]: the Anny forward pass from the compact model file in `assets/` (written by
//!   `tools/anny/import_anny.py` from the anny 0.6.2 wheel) embedded with `include_bytes!`.
//! - [`smplx`]: SMPL-X from a v1.1 `.npz` the user supplies (never shipped).
//! - [`artifacts`]: the `body` and `keypoints` artifact types; [`nodes`]: the engine nodes.
//!
//! **Architecture invariant:** this crate never reads environment variables or chooses paths;
//! a model file path arrives as a node param (the CLI fills `body.smplx`'s from `ECON_SMPLX`).

pub mod anny;
pub mod artifacts;
pub mod body;
pub mod from_params;
pub mod npz;
pub mod nodes;
pub mod rigid;
pub mod smplx;

pub use anny::{AnnyModel, AnnyPhenotype, AnnyPose, AnnyRestState};
pub use artifacts::{Body, Keypoint, Keypoints};
pub use body::{BodyFrame, BodyModel, BodyParams, FitPieces, KeypointSource, PosedBody, Skinning};
pub use smplx::{SmplxModel, SmplxParams};
pub use nodes::crop_pixel_of_world;

/// Errors loading or evaluating a body model.
#[derive(Debug, thiserror::Error)]
pub enum BodyModelError {
    #[error("{source_name}: missing key `{key}`")]
    MissingKey { source_name: String, key: String },
    #[error("{source_name}: key `{key}` has shape {found}, expected {expected}")]
    WrongShape { source_name: String, key: String, expected: String, found: String },
    #[error("{source_name}: key `{key}` {message}")]
    BadArray { source_name: String, key: String, message: String },
    #[error("{source_name}: {message}")]
    Format { source_name: String, message: String },
    #[error("unknown joint `{name}` (the model's joints are: {known})")]
    UnknownJoint { name: String, known: String },
    #[error("invalid body parameters: {0}")]
    InvalidParams(String),
}

/// Registers this crate's node kinds and artifact types.
pub fn register(registry: &mut econ_engine::NodeRegistry) -> Result<(), econ_engine::RegistryError> {
    econ_types::register(registry);
    registry.register_artifact::<Body>()?;
    registry.register_artifact::<Keypoints>()?;
    registry.register(nodes::AnnyNode)?;
    registry.register(nodes::SmplxNode)?;
    registry.register(from_params::FromParamsNode)?;
    Ok(())
}
