//! The nodes of this crate: thin adapters from params and artifacts to the kernels.

use econ_engine::{Inputs, Node, NodeContext, NodeError, NodeRegistry, Outputs, ParamProblem, Params, PortSpec, RegistryError};
use econ_types::{Mesh, Metrics, PointCloud, VoxelGrid};

use crate::error::GeometryError;
use crate::vec3::to_f32;

fn invalid(e: GeometryError) -> NodeError {
    NodeError::invalid(e.to_string())
}

fn one_of(field: &str, value: &str, allowed: &[&str]) -> Vec<ParamProblem> {
    if allowed.contains(&value) {
        vec![]
    } else {
        vec![ParamProblem::new(field, format!("must be one of {allowed:?}, got {value:?}"))]
    }
}

/// Registers every node of this crate.
pub fn register_nodes(registry: &mut NodeRegistry) -> Result<(), RegistryError> {
    registry.register(VertexNormalsNode)?;
    registry.register(LargestComponentNode)?;
    registry.register(RemoveSmallComponentsNode)?;
    registry.register(DecimateNode)?;
    registry.register(SmoothNode)?;
    registry.register(ConcatNode)?;
    registry.register(crate::cut::CutNearNode)?;
    registry.register(crate::cut::CutCoveredNode)?;
    registry.register(crate::hem::HemFloorNode)?;
    registry.register(crate::swap::SwapPartsNode)?;
    registry.register(crate::register::RegisterNode)?;
    registry.register(MarchingCubesNode)?;
    registry.register(VoxelizeNode)?;
    registry.register(SampleNode)?;
    registry.register(MeshMetricsNode)?;
    Ok(())
}

fn mesh_in() -> Vec<PortSpec> {
    vec![PortSpec::required::<Mesh>("mesh", "input mesh")]
}
fn mesh_out() -> Vec<PortSpec> {
    vec![PortSpec::required::<Mesh>("mesh", "output mesh")]
}

econ_engine::params! {
    /// Params of `mesh.normals`.
    pub struct NormalsParams {
        /// How face normals are weighted at a vertex: "area" or "angle".
        weighting: String = "angle".to_string(),
    }
}
impl Params for NormalsParams {
    fn validate(&self) -> Vec<ParamProblem> {
        one_of("weighting", &self.weighting, &["area", "angle"])
    }
}

/// `mesh.normals`: sets per-vertex unit normals.
pub struct VertexNormalsNode;
impl Node for VertexNormalsNode {
    const KIND: &'static str = "mesh.normals";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Sets per-vertex unit normals from face normals weighted by area or corner angle.";
    type Params = NormalsParams;
    fn inputs() -> Vec<PortSpec> {
        mesh_in()
    }
    fn outputs() -> Vec<PortSpec> {
        mesh_out()
    }
    fn run(&self, _: &NodeContext<'_>, params: &NormalsParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        let weighting = match params.weighting.as_str() {
            "area" => crate::NormalWeighting::Area,
            "angle" => crate::NormalWeighting::Angle,
            other => return Err(NodeError::invalid(format!("unknown weighting {other:?}"))),
        };
        let mut mesh = inputs.get::<Mesh>("mesh")?.clone();
        mesh.check().map_err(NodeError::invalid)?;
        mesh.normals = Some(crate::vertex_normals(&mesh, weighting));
        Ok(Outputs::new().with("mesh", mesh))
    }
}

econ_engine::params! {
    /// Params of `mesh.largest_component` (none).
    pub struct NoParams {}
}
impl Params for NoParams {}

/// `mesh.largest_component`: keeps the component with the most faces.
pub struct LargestComponentNode;
impl Node for LargestComponentNode {
    const KIND: &'static str = "mesh.largest_component";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Keeps only the connected component with the most triangles.";
    type Params = NoParams;
    fn inputs() -> Vec<PortSpec> {
        mesh_in()
    }
    fn outputs() -> Vec<PortSpec> {
        mesh_out()
    }
    fn run(&self, _: &NodeContext<'_>, _: &NoParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        let mesh = inputs.get::<Mesh>("mesh")?;
        mesh.check().map_err(NodeError::invalid)?;
        Ok(Outputs::new().with("mesh", crate::largest_component(mesh)))
    }
}

econ_engine::params! {
    /// Params of `mesh.remove_small_components`.
    pub struct SmallComponentParams {
        /// Components with fewer triangles than this are removed.
        min_faces: u64 = 100,
    }
}
impl Params for SmallComponentParams {}

/// `mesh.remove_small_components`.
pub struct RemoveSmallComponentsNode;
impl Node for RemoveSmallComponentsNode {
    const KIND: &'static str = "mesh.remove_small_components";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Removes connected components with fewer than `min_faces` triangles.";
    type Params = SmallComponentParams;
    fn inputs() -> Vec<PortSpec> {
        mesh_in()
    }
    fn outputs() -> Vec<PortSpec> {
        mesh_out()
    }
    fn run(&self, _: &NodeContext<'_>, params: &SmallComponentParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        let mesh = inputs.get::<Mesh>("mesh")?;
        mesh.check().map_err(NodeError::invalid)?;
        Ok(Outputs::new().with("mesh", crate::remove_small_components(mesh, params.min_faces as usize)))
    }
}

econ_engine::params! {
    /// Params of `mesh.decimate`.
    pub struct DecimateParams {
        /// Target number of triangles (ECON decimates its final mesh to 50k).
        target_faces: u64 = 50_000,
    }
}
impl Params for DecimateParams {
    fn validate(&self) -> Vec<ParamProblem> {
        if self.target_faces < 4 { vec![ParamProblem::new("target_faces", "must be at least 4")] } else { vec![] }
    }
}

/// `mesh.decimate`: quadric-error edge collapse keeping the manifold.
pub struct DecimateNode;
impl Node for DecimateNode {
    const KIND: &'static str = "mesh.decimate";
    const VERSION: u32 = 2;
    const DOC: &'static str = "Quadric-error edge-collapse decimation to a target face count; keeps closed manifolds closed and manifold.";
    type Params = DecimateParams;
    fn inputs() -> Vec<PortSpec> {
        mesh_in()
    }
    fn outputs() -> Vec<PortSpec> {
        mesh_out()
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &DecimateParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        ctx.progress(0.0, "decimating");
        let mesh = crate::decimate(inputs.get::<Mesh>("mesh")?, params.target_faces as usize).map_err(invalid)?;
        Ok(Outputs::new().with("mesh", mesh))
    }
}

econ_engine::params! {
    /// Params of `mesh.smooth`.
    pub struct SmoothParams {
        /// "taubin" (no shrinking) or "laplacian".
        method: String = "taubin".to_string(),
        /// Number of iterations (a Taubin iteration is one λ and one μ step).
        iterations: u64 = 10,
        /// Step size λ in (0, 1].
        lambda: f32 = 0.5,
        /// Taubin's μ in [−1, −λ).
        mu: f32 = -0.53,
    }
}
impl Params for SmoothParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut problems = one_of("method", &self.method, &["taubin", "laplacian"]);
        if !(self.lambda > 0.0 && self.lambda <= 1.0) {
            problems.push(ParamProblem::new("lambda", "must be in (0, 1]"));
        }
        if self.method == "taubin" && !(self.mu < -self.lambda && self.mu >= -1.0) {
            problems.push(ParamProblem::new("mu", "must be in [-1, -lambda)"));
        }
        problems
    }
}

/// `mesh.smooth`.
pub struct SmoothNode;
impl Node for SmoothNode {
    const KIND: &'static str = "mesh.smooth";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Laplacian or Taubin λ|μ smoothing with uniform weights.";
    type Params = SmoothParams;
    fn inputs() -> Vec<PortSpec> {
        mesh_in()
    }
    fn outputs() -> Vec<PortSpec> {
        mesh_out()
    }
    fn run(&self, _: &NodeContext<'_>, p: &SmoothParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        let mesh = inputs.get::<Mesh>("mesh")?;
        let out = match p.method.as_str() {
            "taubin" => crate::taubin_smooth(mesh, p.iterations as usize, p.lambda, p.mu),
            "laplacian" => crate::laplacian_smooth(mesh, p.iterations as usize, p.lambda),
            other => return Err(NodeError::invalid(format!("unknown smoothing method {other:?}"))),
        }
        .map_err(invalid)?;
        Ok(Outputs::new().with("mesh", out))
    }
}

/// `mesh.concat`: joins up to five meshes.
pub struct ConcatNode;
impl Node for ConcatNode {
    const KIND: &'static str = "mesh.concat";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Concatenates meshes a, b (and optional c, d, e); attributes are kept when every input has them.";
    type Params = NoParams;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<Mesh>("a", "first mesh"),
            PortSpec::required::<Mesh>("b", "second mesh"),
            PortSpec::optional::<Mesh>("c", "third mesh"),
            PortSpec::optional::<Mesh>("d", "fourth mesh"),
            PortSpec::optional::<Mesh>("e", "fifth mesh"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        mesh_out()
    }
    fn run(&self, _: &NodeContext<'_>, _: &NoParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        let mut meshes = vec![inputs.get::<Mesh>("a")?, inputs.get::<Mesh>("b")?];
        for port in ["c", "d", "e"] {
            if let Some(m) = inputs.get_optional::<Mesh>(port)? {
                meshes.push(m);
            }
        }
        for m in &meshes {
            m.check().map_err(NodeError::invalid)?;
        }
        Ok(Outputs::new().with("mesh", crate::concat(&meshes)))
    }
}

econ_engine::params! {
    /// Params of `mesh.marching_cubes`.
    pub struct MarchingCubesParams {
        /// Iso level of the surface.
        iso: f32 = 0.0,
        /// "below" (signed distance, negative inside) or "above" (occupancy).
        inside: String = "below".to_string(),
    }
}
impl Params for MarchingCubesParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut problems = one_of("inside", &self.inside, &["below", "above"]);
        if !self.iso.is_finite() {
            problems.push(ParamProblem::new("iso", "must be finite"));
        }
        problems
    }
}

/// `mesh.marching_cubes`.
pub struct MarchingCubesNode;
impl Node for MarchingCubesNode {
    const KIND: &'static str = "mesh.marching_cubes";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Extracts the iso surface of a voxel grid as a welded, watertight, outward-oriented mesh (world units of the grid).";
    type Params = MarchingCubesParams;
    fn inputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<VoxelGrid>("voxel_grid", "scalar grid (cell-centred)")]
    }
    fn outputs() -> Vec<PortSpec> {
        mesh_out()
    }
    fn run(&self, _: &NodeContext<'_>, p: &MarchingCubesParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        let inside = if p.inside == "above" { crate::InsideIs::Above } else { crate::InsideIs::Below };
        let mesh = crate::marching_cubes_voxel_grid(inputs.get::<VoxelGrid>("voxel_grid")?, p.iso, inside).map_err(invalid)?;
        Ok(Outputs::new().with("mesh", mesh))
    }
}

econ_engine::params! {
    /// Params of `mesh.voxelize`.
    pub struct VoxelizeParams {
        /// Cells per axis.
        resolution: u32 = 256,
        /// World box corner (min x, y, z).
        min: [f32; 3] = [-1.0, -1.0, -1.0],
        /// World box corner (max x, y, z).
        max: [f32; 3] = [1.0, 1.0, 1.0],
    }
}
impl Params for VoxelizeParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut problems = vec![];
        if !(1..=1024).contains(&self.resolution) {
            problems.push(ParamProblem::new("resolution", "must be in 1..=1024"));
        }
        if (0..3).any(|a| !(self.max[a] > self.min[a])) {
            problems.push(ParamProblem::new("max", "must exceed min on every axis"));
        }
        problems
    }
}

/// `mesh.voxelize`.
pub struct VoxelizeNode;
impl Node for VoxelizeNode {
    const KIND: &'static str = "mesh.voxelize";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Occupancy grid of a mesh (1 inside or on the surface, 0 outside): 3-axis ray-parity majority vote, robust to small holes.";
    type Params = VoxelizeParams;
    fn inputs() -> Vec<PortSpec> {
        mesh_in()
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<VoxelGrid>("voxel_grid", "occupancy grid")]
    }
    fn run(&self, _: &NodeContext<'_>, p: &VoxelizeParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        let options = crate::VoxelizeOptions { dims: [p.resolution; 3], min: p.min, max: p.max };
        let grid = crate::voxelize(inputs.get::<Mesh>("mesh")?, &options).map_err(invalid)?;
        Ok(Outputs::new().with("voxel_grid", grid))
    }
}

econ_engine::params! {
    /// Params of `mesh.sample`.
    pub struct SampleParams {
        /// Number of points.
        n_samples: u64 = 100_000,
        /// RNG seed (same seed, same points).
        seed: u64 = 1,
    }
}
impl Params for SampleParams {
    fn validate(&self) -> Vec<ParamProblem> {
        if self.n_samples == 0 || self.n_samples > 100_000_000 {
            vec![ParamProblem::new("n_samples", "must be in 1..=100000000")]
        } else {
            vec![]
        }
    }
}

/// `mesh.sample`.
pub struct SampleNode;
impl Node for SampleNode {
    const KIND: &'static str = "mesh.sample";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Seeded area-uniform surface samples with the normals of their faces.";
    type Params = SampleParams;
    fn inputs() -> Vec<PortSpec> {
        mesh_in()
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<PointCloud>("point_cloud", "surface samples with face normals")]
    }
    fn run(&self, _: &NodeContext<'_>, p: &SampleParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        let s = crate::sample_surface(inputs.get::<Mesh>("mesh")?, p.n_samples as usize, p.seed).map_err(invalid)?;
        let cloud = PointCloud {
            positions: s.points.into_iter().map(to_f32).collect(),
            normals: Some(s.normals.into_iter().map(to_f32).collect()),
            weights: None,
        };
        Ok(Outputs::new().with("point_cloud", cloud))
    }
}

econ_engine::params! {
    /// Params of `metrics.mesh`.
    pub struct MeshMetricsParams {
        /// Samples per mesh for the dense exact numbers.
        n_samples: u64 = 100_000,
        /// Seed of the prediction's samples (the reference's is seed + 1).
        seed: u64 = 1,
        /// Centimetres per mesh unit (100 for metres and for ECON's normalised frame).
        cm_per_unit: f64 = 100.0,
        /// Samples per mesh under ECON's protocol.
        econ_n_samples: u64 = 1000,
        /// Triangles below this area (units²) count as their edges under ECON's protocol.
        econ_min_triangle_area: f64 = 5e-3,
        /// Side of the four normal renders (0°, 90°, 180°, 270°; crop camera, world [−1, 1]²)
        /// compared for `normal_l2`, ECON's 512. 0 skips the normal-image error.
        normal_resolution_px: u32 = 512,
    }
}
impl Params for MeshMetricsParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut problems = vec![];
        if self.n_samples == 0 {
            problems.push(ParamProblem::new("n_samples", "must be positive"));
        }
        if self.econ_n_samples == 0 {
            problems.push(ParamProblem::new("econ_n_samples", "must be positive"));
        }
        if !(self.cm_per_unit > 0.0 && self.cm_per_unit.is_finite()) {
            problems.push(ParamProblem::new("cm_per_unit", "must be positive"));
        }
        if self.normal_resolution_px > econ_render::MAX_RESOLUTION {
            problems.push(ParamProblem::new("normal_resolution_px", format!("at most {}", econ_render::MAX_RESOLUTION)));
        }
        if !(self.econ_min_triangle_area >= 0.0) {
            problems.push(ParamProblem::new("econ_min_triangle_area", "must be non-negative"));
        }
        problems
    }
}

/// `metrics.mesh`.
pub struct MeshMetricsNode;
impl Node for MeshMetricsNode {
    const KIND: &'static str = "metrics.mesh";
    const VERSION: u32 = 2;
    const DOC: &'static str = "ECON's benchmark in cm: P2S (reference samples to prediction), Chamfer, Hausdorff, from exact point-to-triangle distances on dense seeded samples, plus P2S/Chamfer under ECON's 1000-sample edge-distance protocol, and the normal-image error `normal_l2` over the four 0/90/180/270° views.";
    type Params = MeshMetricsParams;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<Mesh>("mesh", "predicted mesh"),
            PortSpec::required::<Mesh>("reference", "ground-truth mesh, same frame and units"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Metrics>("metrics", "chamfer_cm, p2s_cm, hausdorff_cm, *_econ, normal_l2")]
    }
    fn run(&self, ctx: &NodeContext<'_>, p: &MeshMetricsParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        ctx.progress(0.0, "sampling and measuring distances");
        let options = crate::DistanceMetricOptions {
            n_samples: p.n_samples as usize,
            seed: p.seed,
            cm_per_unit: p.cm_per_unit,
            econ_n_samples: p.econ_n_samples as usize,
            econ_min_triangle_area: p.econ_min_triangle_area,
        };
        let (mesh, reference) = (inputs.get::<Mesh>("mesh")?, inputs.get::<Mesh>("reference")?);
        let d = crate::distance_metrics(mesh, reference, &options).map_err(invalid)?;
        ctx.check_cancelled()?;
        let normal_l2 = if p.normal_resolution_px > 0 {
            ctx.progress(0.8, "rendering the four normal views");
            let (predicted, truth) = rayon::join(
                || econ_render::render_four_views(mesh, p.normal_resolution_px),
                || econ_render::render_four_views(reference, p.normal_resolution_px),
            );
            Some(crate::normal_image_error(&predicted, &truth).map_err(invalid)?)
        } else {
            None
        };
        let mut metrics = Metrics::default();
        metrics.insert("chamfer_cm", d.chamfer_cm);
        metrics.insert("p2s_cm", d.p2s_cm);
        metrics.insert("prediction_to_reference_cm", d.prediction_to_reference_cm);
        metrics.insert("hausdorff_cm", d.hausdorff_cm);
        metrics.insert("chamfer_cm_econ", d.chamfer_cm_econ);
        metrics.insert("p2s_cm_econ", d.p2s_cm_econ);
        if let Some(e) = normal_l2 {
            metrics.insert("normal_l2", e);
        }
        metrics.insert("n_samples", p.n_samples as f64);
        Ok(Outputs::new().with("metrics", metrics))
    }
}
