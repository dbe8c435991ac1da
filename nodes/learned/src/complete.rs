//! `complete.ifnet` (ECON_IF, §6.2): IF-Nets+ run through ONNX Runtime on the voxelised d-BiNI
//! depth maps and body, evaluated coarse to fine and meshed into the side mesh of the fusion.

use econ_engine::{FilePath, Inputs, Node, NodeContext, NodeError, Outputs, ParamProblem, Params, PortSpec};
use econ_geometry::FaceRemoval;
use econ_types::{DepthMap, Mesh, Metrics};

use crate::common::{self, check_library, check_model_file, check_provider, node_error};
use crate::ifnet::{self, IfnetError, OccupancyField};
use crate::runtime::{DEFAULT_LIBRARY_PATH, OnnxModel, TensorF32};

/// How to produce the IF-Nets+ ONNX file.
pub const IFNET_HOWTO: &str = "convert ECON's checkpoint with `python3 tools/onnx/convert_econ.py ifnet \
--ckpt data/ckpt/ifnet.ckpt --out-dir .econ/models` (writes econ_ifnet.onnx; `--random --width-scale 0.25` \
writes a random-weight stand-in of the same signature)";

impl From<IfnetError> for NodeError {
    fn from(e: IfnetError) -> Self {
        match e {
            IfnetError::Empty(_) | IfnetError::WrongOutputLength { .. } => NodeError::failed(e.to_string()),
            _ => NodeError::invalid(e.to_string()),
        }
    }
}

/// The voxel resolution R of an IF-Nets+ model: its `depth_voxels` input must be `[1, R, R, R]`
/// and it must have `body_voxels` (same shape) and `points` inputs.
pub fn model_voxel_resolution(model: &OnnxModel) -> Result<usize, NodeError> {
    let names: Vec<&str> = model.inputs().iter().map(|p| p.name.as_str()).collect();
    let index = |name: &str| {
        names.iter().position(|n| *n == name).ok_or_else(|| {
            node_error(model.signature_error(format!(
                "has inputs {names:?}; IF-Nets+ needs `depth_voxels`, `body_voxels` [1,R,R,R] and `points` [1,N,3] \
(tools/onnx/convert_econ.py writes them)"
            )))
        })
    };
    let depth_shape = model.static_input_shape(index("depth_voxels")?).map_err(node_error)?;
    let body_shape = model.static_input_shape(index("body_voxels")?).map_err(node_error)?;
    index("points")?;
    let r = depth_shape.get(1).copied().unwrap_or(0);
    if depth_shape != [1, r, r, r] || body_shape != depth_shape || r < 2 {
        return Err(node_error(model.signature_error(format!(
            "voxel inputs have shapes {depth_shape:?} and {body_shape:?}; both must be [1, R, R, R] (ECON: R = 256)"
        ))));
    }
    Ok(r)
}

/// Runs the coarse-to-fine evaluation of a loaded IF-Nets+ model on prepared `[k, i, j]` grids.
pub fn occupancy_with_model(
    model: &OnnxModel,
    depth_voxels: &[f32],
    body_voxels: &[f32],
    voxel_res: usize,
    mcube_res: usize,
) -> Result<OccupancyField, NodeError> {
    let grid_shape = vec![1, voxel_res, voxel_res, voxel_res];
    ifnet::coarse_to_fine(mcube_res, |points: &[[f32; 3]]| -> Result<Vec<f32>, NodeError> {
        let flat: Vec<f32> = points.iter().flatten().copied().collect();
        let outputs = model
            .run(vec![
                ("depth_voxels", TensorF32::new(grid_shape.clone(), depth_voxels.to_vec())),
                ("body_voxels", TensorF32::new(grid_shape.clone(), body_voxels.to_vec())),
                ("points", TensorF32::new(vec![1, points.len(), 3], flat)),
            ])
            .map_err(node_error)?;
        let occupancy = outputs.into_iter().next().ok_or_else(|| NodeError::failed("IF-Nets+ returned no output"))?;
        Ok(occupancy.values)
    })
}

/// Meshing and clean-up settings of the side mesh (ECON: `clean_mesh`, `remesh_laplacian`).
#[derive(Debug, Clone, PartialEq)]
pub struct SideMeshSettings {
    pub target_faces: usize,
    pub smooth_iterations: usize,
    pub smooth_alpha: f64,
    pub smooth_beta: f64,
}

/// Marching cubes → largest component → quadric decimation → Humphrey smoothing.
pub fn side_mesh(field: &OccupancyField, settings: &SideMeshSettings) -> Result<Mesh, NodeError> {
    let geometry = |e: econ_geometry::GeometryError| NodeError::failed(format!("meshing the IF-Nets+ field: {e}"));
    let mesh = ifnet::field_to_mesh(field).map_err(geometry)?;
    let mesh = econ_geometry::largest_component(&mesh);
    if mesh.triangles.is_empty() {
        return Err(NodeError::failed("the IF-Nets+ field has no 0.5 iso surface inside the grid"));
    }
    let mesh = if mesh.triangles.len() > settings.target_faces {
        econ_geometry::decimate(&mesh, settings.target_faces).map_err(geometry)?
    } else {
        mesh
    };
    Ok(ifnet::humphrey_smooth(&mesh, settings.smooth_alpha, settings.smooth_beta, settings.smooth_iterations))
}

/// The body without the faces carrying one of `drop_labels` on any vertex (ECON removes the
/// eyeballs before voxelising).
pub fn body_without(body: &Mesh, drop_labels: &[String]) -> Result<Mesh, NodeError> {
    let Some(labels) = &body.labels else { return Ok(body.clone()) };
    let dropped: Vec<bool> = body.label_names.iter().map(|name| drop_labels.contains(name)).collect();
    let remove: Vec<bool> = labels.iter().map(|&l| dropped.get(l as usize).copied().unwrap_or(false)).collect();
    econ_geometry::remove_faces_by_vertex_mask(body, &remove, FaceRemoval::AnyVertex)
        .map_err(|e| NodeError::invalid(format!("body: {e}")))
}

econ_engine::params! {
    /// Params of `complete.ifnet`.
    pub struct IfnetParams {
        /// ONNX file of IF-Nets+: `depth_voxels`, `body_voxels` [1,R,R,R] and `points` [1,N,3] → `occupancy` [1,N].
        model: FilePath = FilePath(".econ/models/econ_ifnet.onnx".into()),
        /// Marching-cubes resolution: levels 33 … this + 1, the last only interpolated (ECON: 256 in the benchmark, 512 in infer).
        mcube_resolution: usize = 256,
        /// Body faces with a vertex carrying one of these labels are removed before voxelising (ECON: the eyeballs).
        drop_labels: Vec<String> = vec!["eyes".into()],
        /// Quadric decimation target of the side mesh (ECON: 50 000).
        target_faces: usize = 50000,
        /// Humphrey (HC) smoothing iterations (ECON: 10).
        smooth_iterations: usize = 10,
        /// HC α: pull toward the original positions (ECON: 0.1).
        smooth_alpha: f64 = 0.1,
        /// HC β: weight of a vertex's own push-back against its neighbours' (ECON: 0.5).
        smooth_beta: f64 = 0.5,
        /// Path of libonnxruntime.so (1.24.x); used unless the runtime was already initialised.
        onnxruntime: String = DEFAULT_LIBRARY_PATH.into(),
        /// Execution provider: `cpu` or `cuda`.
        provider: String = "cpu".into(),
    }
}

impl Params for IfnetParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut problems = check_model_file("model", &self.model, IFNET_HOWTO);
        if self.mcube_resolution < 32 || !self.mcube_resolution.is_power_of_two() || self.mcube_resolution > 1024 {
            problems
                .push(ParamProblem::new("mcube_resolution", "must be a power of two in 32..=1024 (ECON: 256 or 512)"));
        }
        if self.target_faces < 4 {
            problems.push(ParamProblem::new("target_faces", "must be at least 4"));
        }
        for (field, value) in [("smooth_alpha", self.smooth_alpha), ("smooth_beta", self.smooth_beta)] {
            if !(value.is_finite() && (0.0..=1.0).contains(&value)) {
                problems.push(ParamProblem::new(field, "must be in [0, 1]"));
            }
        }
        problems.extend(check_library("onnxruntime", &self.onnxruntime));
        problems.extend(check_provider("provider", &self.provider));
        problems
    }
    fn input_files(&self) -> Vec<(&'static str, &FilePath)> {
        vec![("model", &self.model)]
    }
}

/// `complete.ifnet`: ECON_IF's shape completion.
pub struct IfnetNode;

impl Node for IfnetNode {
    const KIND: &'static str = "complete.ifnet";
    const VERSION: u32 = 1;
    const DOC: &'static str = "IF-Nets+ shape completion (ECON_IF, §6.2): d-BiNI depth maps → soft one-hot depth voxels, \
body → occupancy voxels (triangle–box overlap or ±z parity), both R³ over [−1, 1]³ in [k, i, j] order; the ONNX model is \
queried coarse to fine (33 → 65 → 129, then 257 interpolated at mcube_resolution 256); marching cubes at 0.5, largest \
component, quadric decimation, Humphrey smoothing → the side mesh, world frame.";
    type Params = IfnetParams;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<DepthMap>(
                "depth_front",
                "d-BiNI front depth, world Z, 2R × 2R (512² for ECON's R = 256), NaN outside",
            ),
            PortSpec::required::<DepthMap>(
                "depth_back",
                "d-BiNI back depth on the front pixel grid, world Z, NaN outside",
            ),
            PortSpec::required::<Mesh>("body", "the fitted body mesh, world frame, with region labels"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<Mesh>("mesh", "the completed side mesh, world frame, outward faces"),
            PortSpec::required::<Metrics>("stats", "points queried per level, iso-surface faces before decimation"),
        ]
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &IfnetParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        ctx.progress(0.0, "loading IF-Nets+");
        let model = common::load(ctx, &params.onnxruntime, &params.model, &params.provider)?;
        let voxel_res = model_voxel_resolution(&model)?;
        ctx.progress(0.05, "voxelising the depth maps and the body");
        let depth = ifnet::depth_voxels(
            inputs.get::<DepthMap>("depth_front")?,
            inputs.get::<DepthMap>("depth_back")?,
            voxel_res,
        )?;
        let body = body_without(inputs.get::<Mesh>("body")?, &params.drop_labels)?;
        let body = ifnet::body_voxels(&body, voxel_res)?;
        ctx.check_cancelled()?;
        ctx.progress(0.1, "querying IF-Nets+ coarse to fine");
        let field = occupancy_with_model(&model, &depth, &body, voxel_res, params.mcube_resolution)?;
        ctx.check_cancelled()?;
        ctx.progress(0.8, "meshing the occupancy");
        let settings = SideMeshSettings {
            target_faces: params.target_faces,
            smooth_iterations: params.smooth_iterations,
            smooth_alpha: params.smooth_alpha,
            smooth_beta: params.smooth_beta,
        };
        let mesh = side_mesh(&field, &settings)?;
        let mut stats = Metrics::default();
        for (level, n) in field.n_queried_per_level.iter().enumerate() {
            stats.insert(&format!("n_queried_level{level}"), *n as f64);
        }
        stats.insert("n_queried", field.n_queried_per_level.iter().sum::<usize>() as f64);
        stats.insert("voxel_resolution", voxel_res as f64);
        stats.insert("n_faces", mesh.triangles.len() as f64);
        Ok(Outputs::new().with("mesh", mesh).with("stats", stats))
    }
}
