//! econ-poisson: screened Poisson surface reconstruction (Kazhdan & Hoppe 2013) as the
//! `poisson` node: oriented points → closed, oriented triangle mesh.
//!
//! Architecture invariant: pure numerics on plain slices; the node only converts artifacts
//! and maps errors. **API boundary:** [`reconstruct`], [`PoissonSettings`], [`PoissonNode`].

mod extract;
mod grid;
mod operator;
mod quadratic;
mod solver;

use econ_engine::{Inputs, Node, NodeContext, NodeError, Outputs, ParamProblem, Params, PortSpec, RegistryError};
use econ_types::{Mesh, PointCloud};

pub use solver::{reconstruct, PoissonSettings, PoissonStats};

/// Why a reconstruction could not run.
#[derive(Debug, thiserror::Error)]
pub enum PoissonError {
    #[error("the point cloud has no points")]
    NoPoints,
    #[error("the point cloud has no normals (Poisson reconstruction needs oriented points)")]
    NoNormals,
    #[error("{n_points} points but {n_normals} normals")]
    NormalCount { n_points: usize, n_normals: usize },
    #[error("{n_points} points but {n_weights} weights")]
    WeightCount { n_points: usize, n_weights: usize },
    #[error("point {index} has a non-finite position")]
    NonFinitePosition { index: usize },
    #[error("point {index} has a zero or non-finite normal")]
    ZeroNormal { index: usize },
    #[error("point {index} has a weight that is not a positive finite number")]
    BadWeight { index: usize },
    #[error("all points coincide: there is no extent to reconstruct")]
    Coincident,
    #[error("octree depth {depth} is outside 1..=16 (2..=16 for degree 2)")]
    Depth { depth: u32 },
    #[error("B-spline degree {degree} is not 1 or 2")]
    Degree { degree: u32 },
    #[error(
        "octree depth {depth} would need at least {:.1} GiB, more than the limit of {:.1} GiB",
        *needed_bytes as f64 / (1u64 << 30) as f64,
        *limit_bytes as f64 / (1u64 << 30) as f64
    )]
    Memory { depth: u32, needed_bytes: u64, limit_bytes: u64 },
    #[error("cancelled")]
    Cancelled,
    #[error("{0}")]
    Failed(String),
}

/// Registers the `poisson` node and the artifact types it uses.
pub fn register(registry: &mut econ_engine::NodeRegistry) -> Result<(), RegistryError> {
    econ_types::register(registry);
    registry.register(PoissonNode)
}

econ_engine::params! {
    /// Params of the `poisson` node (defaults as PoissonRecon 18.75).
    pub struct PoissonParams {
        /// Maximum octree depth: the finest cell is the bounding cube / 2^depth.
        depth: u32 = 10,
        /// Screening weight α (0 = unscreened Poisson).
        point_weight: f64 = 2.0,
        /// B-spline degree: 1 (trilinear, on the grid nodes) or 2 (triquadratic, on the grid
        /// cells); set `point_weight: 4.0` with degree 2 (PoissonRecon's default for it).
        degree: u32 = 1,
        /// Samples per node that set each sample's splatting depth (higher for noisy data).
        samples_per_node: f64 = 1.5,
        /// Bounding cube side / largest side of the points' bounding box.
        scale: f64 = 1.1,
        /// Depth of the complete coarse grid.
        full_depth: u32 = 5,
        /// Conjugate-gradient iterations per band level.
        iterations: u32 = 8,
        /// Trim the mesh where the sampling density is low (not implemented; must stay false).
        density_trim: bool = false,
        /// Worker threads (0 = the engine's budget for this node).
        threads: u32 = 0,
        /// Refuse runs that would need more memory than this (GiB).
        max_memory_gib: f64 = 16.0,
    }
}

impl Params for PoissonParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut problems = Vec::new();
        if !(1..=16).contains(&self.depth) {
            problems.push(ParamProblem::new("depth", "must be in 1..=16"));
        }
        if !(self.point_weight.is_finite() && self.point_weight >= 0.0) {
            problems.push(ParamProblem::new("point_weight", "must be a finite number >= 0"));
        }
        if !(1..=2).contains(&self.degree) {
            problems.push(ParamProblem::new("degree", "must be 1 or 2"));
        } else if self.degree == 2 && self.depth < 2 {
            problems.push(ParamProblem::new("depth", "must be >= 2 for degree 2"));
        }
        if !(self.samples_per_node.is_finite() && self.samples_per_node > 0.0) {
            problems.push(ParamProblem::new("samples_per_node", "must be > 0"));
        }
        if !(self.scale.is_finite() && self.scale >= 1.0) {
            problems.push(ParamProblem::new("scale", "must be >= 1"));
        }
        if self.full_depth == 0 || self.full_depth > 8 {
            problems.push(ParamProblem::new("full_depth", "must be in 1..=8"));
        }
        if self.iterations == 0 {
            problems.push(ParamProblem::new("iterations", "must be >= 1"));
        }
        if self.density_trim {
            problems.push(ParamProblem::new("density_trim", "density trimming is not implemented"));
        }
        if !(self.max_memory_gib.is_finite() && self.max_memory_gib > 0.0) {
            problems.push(ParamProblem::new("max_memory_gib", "must be > 0"));
        }
        problems
    }
}

impl PoissonParams {
    pub fn settings(&self) -> PoissonSettings {
        PoissonSettings {
            depth: self.depth,
            degree: self.degree,
            point_weight: self.point_weight,
            samples_per_node: self.samples_per_node,
            scale: self.scale,
            full_depth: self.full_depth,
            iterations: self.iterations,
            max_memory_bytes: (self.max_memory_gib * (1u64 << 30) as f64) as u64,
        }
    }
}

/// `poisson`: screened Poisson reconstruction of oriented points into a closed mesh.
pub struct PoissonNode;

impl Node for PoissonNode {
    const KIND: &'static str = "poisson";
    const VERSION: u32 = 4;
    const DOC: &'static str = "Screened Poisson surface reconstruction (Kazhdan & Hoppe 2013): oriented points → closed, oriented, 2-manifold triangle mesh.";
    type Params = PoissonParams;
    fn inputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<PointCloud>("points", "oriented points (normals required, weights optional)")]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Mesh>("mesh", "closed triangle mesh, CCW seen from outside")]
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &PoissonParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        let problems = params.validate();
        if let Some(p) = problems.first() {
            return Err(NodeError::invalid(format!("{}: {}", p.field, p.message)));
        }
        let cloud = inputs.get::<PointCloud>("points")?;
        let normals = cloud.normals.as_deref().ok_or_else(|| NodeError::invalid(PoissonError::NoNormals.to_string()))?;
        let threads = if params.threads == 0 { ctx.threads.max(1) } else { params.threads as usize };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| NodeError::failed(format!("thread pool: {e}")))?;
        if params.degree == 2 && params.point_weight == PoissonParams::default().point_weight {
            // Measured on human_200k: degree 2 at α = 2 is less accurate than degree 1 at depths 8–9.
            ctx.warn("degree 2 with point_weight 2 (degree 1's default): PoissonRecon uses 4 for degree 2, set `point_weight: 4.0`");
        }
        ctx.progress(0.0, "screened Poisson reconstruction");
        let cancelled = || ctx.check_cancelled().is_err();
        let result = pool.install(|| {
            reconstruct(&cloud.positions, normals, cloud.weights.as_deref(), &params.settings(), &cancelled)
        });
        let (positions, triangles, _stats) = result.map_err(|e| match e {
            PoissonError::Cancelled => NodeError::Cancelled,
            PoissonError::Failed(m) => NodeError::failed(m),
            other => NodeError::invalid(other.to_string()),
        })?;
        ctx.progress(1.0, "done");
        Ok(Outputs::new().with("mesh", Mesh::new(positions, triangles)))
    }
}
