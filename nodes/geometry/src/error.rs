//! The error type of the geometry kernels.

/// What can go wrong in a geometry kernel (bad user input, never an internal invariant).
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum GeometryError {
    #[error("invalid mesh: {0}")]
    InvalidMesh(String),
    #[error("invalid grid: {0}")]
    InvalidGrid(String),
    #[error("{0}")]
    InvalidArgument(String),
}

impl GeometryError {
    pub(crate) fn arg(message: impl Into<String>) -> Self {
        GeometryError::InvalidArgument(message.into())
    }
}

/// Checks indices and attribute lengths of a mesh.
pub(crate) fn check_mesh(mesh: &econ_types::Mesh) -> Result<(), GeometryError> {
    mesh.check().map_err(GeometryError::InvalidMesh)?;
    if mesh.positions.iter().flatten().any(|v| !v.is_finite()) {
        return Err(GeometryError::InvalidMesh("a vertex position is not finite".into()));
    }
    Ok(())
}
