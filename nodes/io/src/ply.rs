//! placeholder: loaders being written.

pub(crate) fn register(_registry: &mut econ_engine::NodeRegistry) -> Result<(), econ_engine::RegistryError> {
    Ok(())
}

/// Reads a PLY mesh or point cloud (placeholder until the reader lands).
pub fn read_ply(path: &std::path::Path) -> Result<econ_types::Mesh, String> {
    Err(format!("PLY reading is not implemented yet: {}", path.display()))
}
