//! The one list of built-in node crates.

use econ_engine::{NodeRegistry, RegistryError};

/// Every built-in node kind and artifact type.
pub fn registry() -> Result<NodeRegistry, RegistryError> {
    let mut registry = NodeRegistry::new();
    econ_types::register(&mut registry);
    econ_io::register(&mut registry)?;
    econ_geometry::register(&mut registry)?;
    econ_render::register(&mut registry)?;
    econ_bini::register(&mut registry)?;
    econ_poisson::register(&mut registry)?;
    econ_body::register(&mut registry)?;
    registry.check()?;
    Ok(registry)
}
