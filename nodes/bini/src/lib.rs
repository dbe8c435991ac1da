//! placeholder: this crate's nodes are being written.

/// Registers this crate's node kinds and artifact types.
pub fn register(registry: &mut econ_engine::NodeRegistry) -> Result<(), econ_engine::RegistryError> {
    econ_types::register(registry);
    Ok(())
}
