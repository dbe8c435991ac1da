//! econ-io: loader nodes that turn plain files (PNG, NPY, PLY, OBJ, K.txt, JSON) into artifacts.
//!
//! Architecture invariant: loaders only parse and check files; no algorithms.

mod images;
mod meshes;
mod ply;

pub use meshes::read_mesh;
pub use ply::read_ply;

/// Registers the loader nodes.
pub fn register(registry: &mut econ_engine::NodeRegistry) -> Result<(), econ_engine::RegistryError> {
    econ_types::register(registry);
    images::register(registry)?;
    ply::register(registry)?;
    meshes::register(registry)?;
    Ok(())
}
