//! econ-fit: body fitting (ECON Eq. 1, reference §3) — refine an estimated body so that its
//! normals match the clothed normal maps, its outline the person mask and its keypoints 2D
//! landmarks — and the nodes around it: `body.fit`, `landmarks.load`, `landmarks.from_body`
//! and `metrics.body`.
//!
//! # Architecture
//! - [`landmarks`]: the `landmarks` artifact and its JSON forms.
//! - [`edt`]: exact distance transforms; the mask's signed distance field.
//! - [`objective`]: the loss terms over body vertices with per-iteration correspondences from a
//!   hard render, and the analytic gradient through linear blend skinning
//!   ([`econ_body::FitPieces`]).
//! - [`fit`]: ECON's optimiser loop (Adam/AMSGrad, plateau schedule, fixed iteration count).
//! - [`nodes`]: the engine nodes.
//!
//! **Architecture invariant:** the fitter sees a body only through [`econ_body::BodyModel`]
//! (Anny and SMPL-X alike) and images only on ECON's orthographic crop grid; it never reads
//! files itself (the nodes do) and never decides which body model to use from anything but
//! the body artifact's `model_id`.

pub mod edt;
pub mod fit;
pub mod landmarks;
mod nodes;
pub mod objective;

pub use fit::{fit_body, FitOptions, FitResult, FreeParams};
pub use landmarks::{Landmark, Landmarks, COCO17};
pub use nodes::{BodyFitNode, BodyMetricsNode, LandmarksFromBodyNode, LoadLandmarksNode, LossCurve};

/// Errors of fitting.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    #[error("landmarks: {0}")]
    Landmarks(String),
    #[error("invalid input: {0}")]
    Input(String),
    #[error("body model: {0}")]
    Model(String),
    #[error("the fit diverged at iteration {iteration} (loss {total})")]
    Diverged { iteration: u32, total: f64 },
    #[error("cancelled")]
    Cancelled,
}

/// Registers the nodes and artifact types of this crate.
pub fn register(registry: &mut econ_engine::NodeRegistry) -> Result<(), econ_engine::RegistryError> {
    econ_types::register(registry);
    registry.register_artifact::<Landmarks>()?;
    registry.register_artifact::<LossCurve>()?;
    registry.register(BodyFitNode)?;
    registry.register(LoadLandmarksNode)?;
    registry.register(LandmarksFromBodyNode)?;
    registry.register(BodyMetricsNode)?;
    Ok(())
}
