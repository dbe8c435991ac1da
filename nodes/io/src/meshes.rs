//! placeholder: loaders being written.

pub(crate) fn register(_registry: &mut econ_engine::NodeRegistry) -> Result<(), econ_engine::RegistryError> {
    Ok(())
}
