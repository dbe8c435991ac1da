//! econ-synth: synthetic clothed subjects with ground truth — the weight-free input of the
//! default graphs and the benchmark set of every ablation.
//!
//! - `synth.subject`: an Anny body (phenotype and pose from the seed or given) dressed in
//!   procedural garments; the ground-truth clothed mesh is one watertight surface (marching
//!   cubes of the clothed implicit field, largest component) with per-vertex labels
//!   ([`outfit::LABEL_NAMES`]); framed as ECON's crop (centred, longer side = 90 % of the
//!   crop, world x right, y up, z toward the camera, crop = world [-1, 1]²); RGB, mask, normal
//!   and depth renders front and back (back mirrored onto the front grid).
//! - `body.perturb`: a body estimator's error simulated on the GT body (seeded).
//! - `normal.oracle`: GT normal maps with optional seeded angular noise and blur.
//!
//! Everything is deterministic in the seed: SplitMix64 streams ([`rng`]), no hash-map
//! iteration, parallel loops only map independent samples in order.
//!
//! Architecture invariant: pure functions of params and inputs; the body comes from
//! `econ-body`, marching cubes and distances from `econ-geometry`, rasterisation from
//! `econ-render`.
//!
//! API boundary: [`generate_subject`] / [`SubjectSpec`], [`perturb_body`], [`oracle_normals`],
//! [`register`].

pub mod field;
mod nodes;
pub mod oracle;
pub mod outfit;
pub mod perturb;
pub mod pose;
pub mod rng;
pub mod subject;

pub use nodes::{BodyPerturbNode, NormalOracleNode, SynthSubjectNode};
pub use oracle::{oracle_normals, OracleOptions};
pub use outfit::{OutfitKind, LABEL_NAMES};
pub use perturb::{perturb_body, PerturbOptions};
pub use subject::{generate_subject, Family, Subject, SubjectSpec};

/// Errors of the generators.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("{0}")]
    Invalid(String),
    #[error("unknown pose `{0}` (known: standing, walking, arms_crossed, sitting, kneeling, dance)")]
    UnknownPose(String),
    #[error("body model: {0}")]
    Model(String),
    #[error("cancelled")]
    Cancelled,
}

/// Registers this crate's node kinds and artifact types.
pub fn register(registry: &mut econ_engine::NodeRegistry) -> Result<(), econ_engine::RegistryError> {
    econ_types::register(registry);
    registry.ensure_artifact::<econ_body::Body>();
    registry.register(SynthSubjectNode)?;
    registry.register(BodyPerturbNode)?;
    registry.register(NormalOracleNode)?;
    Ok(())
}
