//! econ-geometry: the geometric toolbox every ECON stage stands on — vertex normals,
//! connectivity clean-up, decimation, smoothing, marching cubes, voxelisation, exact
//! point-to-mesh distances, seeded surface sampling and ECON's benchmark metrics — plus
//! the nodes that expose them.
//!
//! Architecture invariant: pure functions of meshes and grids; the node layer
//! ([`nodes`]) only converts params and artifacts and never holds algorithm code.

mod error;
mod vec3;

pub mod bvh;
pub mod cut;
pub mod decimate;
pub mod hem;
pub mod marching_cubes;
pub mod metrics;
pub mod nodes;
pub mod normals;
pub mod register;
pub mod sample;
pub mod smooth;
pub mod swap;
pub mod voxelize;
pub mod topology;

pub use bvh::{ClosestPoint, TriangleBvh, TriangleDistance};
pub use cut::cut_near;
pub use decimate::decimate;
pub use error::GeometryError;
pub use metrics::{distance_metrics, normal_image_error, DistanceMetricOptions, DistanceMetrics};
pub use register::{register_nonrigid, RegistrationOptions, RegistrationReport};
pub use sample::{sample_surface, Rng, SurfaceSamples};
pub use smooth::{laplacian_smooth, taubin_smooth};
pub use swap::{remove_near_part, select_part, SwapPart};
pub use voxelize::{voxelize, VoxelizeOptions};
pub use marching_cubes::{marching_cubes, marching_cubes_voxel_grid, InsideIs, ScalarGridView};
pub use normals::{face_normals, vertex_normals, NormalWeighting};
pub use topology::{
    concat, face_components, keep_faces, largest_component, remove_faces_by_vertex_mask, remove_small_components,
    remove_unreferenced_vertices, signed_volume, surface_area, topology, FaceRemoval, TopologyReport,
};

/// Registers this crate's node kinds and artifact types.
pub fn register(registry: &mut econ_engine::NodeRegistry) -> Result<(), econ_engine::RegistryError> {
    econ_types::register(registry);
    nodes::register_nodes(registry)
}
