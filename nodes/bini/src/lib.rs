//! econ-bini: bilateral normal integration (BiNI) and ECON's two-sided d-BiNI as nodes.

pub mod grid;
pub mod integrate;
pub mod mesh;
mod nodes;
mod par;
pub mod silhouette;
mod solver;
mod stencil;

pub use grid::PixelGrid;
pub use integrate::{
    DbiniWeights, DepthPrior, IntegrationError, IrlsResult, IrlsSettings, NormalField, Projection, SilhouetteRule, bini,
    contour_max_gap_px, dbini,
};
pub use mesh::{Facing, grid_mesh};
pub use nodes::{
    AbsoluteOffset, BiniNode, BiniParams, DbiniNode, DbiniParams, DepthErrorNode, DepthErrorParams, Units,
};
pub use solver::Preconditioner;

/// Registers this crate's node kinds and artifact types.
pub fn register(registry: &mut econ_engine::NodeRegistry) -> Result<(), econ_engine::RegistryError> {
    econ_types::register(registry);
    registry.register(BiniNode)?;
    registry.register(DbiniNode)?;
    registry.register(DepthErrorNode)?;
    Ok(())
}
