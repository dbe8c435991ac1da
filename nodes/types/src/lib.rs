//! econ-types: the artifact types shared by the node crates, with their conventions.
//!
//! # Conventions (ECON's, see ARCHITECTURE.md)
//! - **World frame**: x right, y up, z toward the camera, right-handed. A square crop of
//!   `n × n` pixels covers world `[-1, 1]²`; the centre of pixel (row `i`, col `j`) is at
//!   `X = (j + 0.5)·2/n − 1`, `Y = 1 − (i + 0.5)·2/n` (at 512²: `(j+0.5)/256 − 1`).
//! - **Front camera**: orthographic, looks along −z. **Back camera**: looks along +z, and its
//!   images are mirrored horizontally so that both share the front pixel grid.
//! - Grids are row-major, row 0 at the top.
//! - Normal maps hold world-frame unit normals with a mask of where they are defined.
//! - Depth maps say what they hold in [`DepthKind`]; NaN outside.
//!
//! Architecture invariant: plain data plus encodings and exporters; no algorithms beyond
//! what exporting needs.

mod grids;
mod io;
mod mesh;
mod misc;

pub use grids::{DepthKind, DepthMap, FaceIndexMap, Image, Mask, NormalMap};
pub use io::{read_npy_f64, write_glb, write_npy_f32, write_npy_f64, write_obj, write_ply, PlyEncoding};
pub use mesh::{Mesh, PointCloud};
pub use misc::{Camera, Metrics, Projection, View, VoxelGrid};

/// Registers the common artifact types.
pub fn register(registry: &mut econ_engine::NodeRegistry) {
    registry.ensure_artifact::<Mesh>();
    registry.ensure_artifact::<PointCloud>();
    registry.ensure_artifact::<Image>();
    registry.ensure_artifact::<Mask>();
    registry.ensure_artifact::<NormalMap>();
    registry.ensure_artifact::<DepthMap>();
    registry.ensure_artifact::<FaceIndexMap>();
    registry.ensure_artifact::<Camera>();
    registry.ensure_artifact::<VoxelGrid>();
    registry.ensure_artifact::<Metrics>();
}

/// Implements `Artifact` for a type that already implements `ArtifactType`'s pieces through
/// `encode_payload`/`export_to`.
macro_rules! artifact_boilerplate {
    ($t:ty) => {
        artifact_boilerplate!($t, |_this: &$t| Vec::new());
    };
    ($t:ty, $scalars:expr) => {
        impl econ_engine::Artifact for $t {
            fn type_name(&self) -> &'static str {
                <$t as econ_engine::ArtifactType>::TYPE_NAME
            }
            fn encode(&self, out: &mut econ_engine::Encoder) {
                self.encode_payload(out)
            }
            fn export(&self, path: &std::path::Path, format: &str) -> Result<(), econ_engine::ExportError> {
                self.export_to(path, format)
            }
            fn as_any(&self) -> &dyn std::any::Any {
                self
            }
            fn scalars(&self) -> Vec<(String, f64)> {
                ($scalars)(self)
            }
        }
    };
}
pub(crate) use artifact_boilerplate;
