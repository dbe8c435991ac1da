//! The render nodes: `render.mesh` (front/back normal, depth, mask and face-index maps) and
//! `render.normal_strip` (ECON's 4-view normal strip), with CPU/wgpu backend selection.

use econ_engine::{Inputs, Node, NodeContext, NodeError, Outputs, ParamProblem, Params, PortSpec};
use econ_types::{Camera, DepthMap, FaceIndexMap, Image, Mask, Mesh, NormalMap, Projection};

use crate::gpu::GpuRenderer;
use crate::view::Viewpoint;
use crate::{Rendered, RenderError, FOUR_VIEW_YAWS_RAD, MAX_RESOLUTION, SHADER_WGSL};

/// Which renderer draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    Cpu,
    Wgpu,
    /// wgpu when an adapter can be opened, else the CPU.
    Auto,
}

impl Backend {
    pub const NAMES: [&'static str; 3] = ["auto", "cpu", "wgpu"];
    pub fn parse(name: &str) -> Option<Backend> {
        match name {
            "auto" => Some(Backend::Auto),
            "cpu" => Some(Backend::Cpu),
            "wgpu" => Some(Backend::Wgpu),
            _ => None,
        }
    }
}

/// Renders views with the chosen backend, sharing the vertex normals.
struct ViewRenderer<'a> {
    mesh: &'a Mesh,
    normals: Vec<[f64; 3]>,
    gpu: Option<&'static GpuRenderer>,
}

impl<'a> ViewRenderer<'a> {
    fn new(ctx: &NodeContext<'_>, mesh: &'a Mesh, backend: &str) -> Result<Self, NodeError> {
        mesh.check().map_err(|e| NodeError::invalid(format!("mesh: {e}")))?;
        let backend =
            Backend::parse(backend).ok_or_else(|| NodeError::invalid(format!("unknown backend `{backend}`")))?;
        let gpu = match backend {
            Backend::Cpu => None,
            Backend::Wgpu => Some(GpuRenderer::shared().map_err(|e| NodeError::failed(format!("backend wgpu: {e}")))?),
            Backend::Auto => match GpuRenderer::shared() {
                Ok(gpu) => Some(gpu),
                Err(RenderError::NoAdapter) => None,
                Err(e) => {
                    ctx.warn(&format!("wgpu unusable ({e}); rendering on the CPU"));
                    None
                }
            },
        };
        Ok(ViewRenderer { mesh, normals: crate::area_weighted_vertex_normals(mesh), gpu })
    }

    fn render(&self, camera: &Camera, viewpoint: Viewpoint) -> Result<Rendered, NodeError> {
        let result = match self.gpu {
            Some(gpu) => gpu.render_with_normals(self.mesh, camera, viewpoint, &self.normals),
            None => crate::render_view_cpu_with_normals(self.mesh, camera, viewpoint, &self.normals),
        };
        result.map_err(|e| match e {
            RenderError::Resolution { .. } | RenderError::Camera(_) | RenderError::Mesh(_) => {
                NodeError::invalid(e.to_string())
            }
            _ => NodeError::failed(e.to_string()),
        })
    }
}

fn validate_common(resolution: u32, backend: &str) -> Vec<ParamProblem> {
    let mut problems = Vec::new();
    if !(1..=MAX_RESOLUTION).contains(&resolution) {
        problems.push(ParamProblem::new("resolution", format!("must be in 1..={MAX_RESOLUTION}")));
    }
    if Backend::parse(backend).is_none() {
        problems.push(ParamProblem::new("backend", format!("must be one of {:?}", Backend::NAMES)));
    }
    problems
}

fn shader_salt() -> Vec<u8> {
    SHADER_WGSL.as_bytes().to_vec()
}

econ_engine::params! {
    /// Params of `render.mesh`.
    pub struct RenderMeshParams {
        /// Image width and height in pixels (ignored when a `camera` input is connected).
        resolution: u32 = 512,
        /// Half the side of the square world region the orthographic crop covers
        /// (ECON: 1.0, i.e. world [-1, 1]²; ignored when a `camera` input is connected).
        half_extent: f32 = 1.0,
        /// "cpu" (bit-reproducible on every machine), "auto" (wgpu when an adapter exists,
        /// else CPU) or "wgpu". The backends agree within the tested tolerances, not bit for
        /// bit, and the cache key does not record which one ran: with "auto" a result depends
        /// on the machine (ECON_EX on seed 0: 0.45 cm Chamfer from CPU body renders, 0.36 cm
        /// from lavapipe's), so it is not the default.
        backend: String = "cpu".to_string(),
        /// Which views to render: "front_back", "front" or "back".
        views: String = "front_back".to_string(),
    }
}

impl Params for RenderMeshParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut problems = validate_common(self.resolution, &self.backend);
        if !(self.half_extent.is_finite() && self.half_extent > 0.0) {
            problems.push(ParamProblem::new("half_extent", "must be a positive number"));
        }
        if !["front_back", "front", "back"].contains(&self.views.as_str()) {
            problems.push(ParamProblem::new("views", "must be \"front_back\", \"front\" or \"back\""));
        }
        problems
    }
}

/// `render.mesh`.
pub struct RenderMesh;

impl Node for RenderMesh {
    const KIND: &'static str = "render.mesh";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Renders a mesh from the front (looking along −z) and the back (looking along +z, \
        mirrored onto the front grid) into world-frame unit normal maps (area-weighted vertex normals, \
        interpolated and renormalised), depth maps (world Z for the orthographic crop camera, camera z for a \
        perspective one), the front silhouette and triangle-index maps, as ECON's renderer does.";
    type Params = RenderMeshParams;

    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<Mesh>("mesh", "mesh in the world frame"),
            PortSpec::optional::<Camera>(
                "camera",
                "overrides resolution/half_extent: any orthographic or perspective camera",
            ),
        ]
    }

    fn outputs() -> Vec<PortSpec> {
        vec![
            PortSpec::optional::<NormalMap>("normal_front", "front-view world normals"),
            PortSpec::optional::<NormalMap>("normal_back", "back-view world normals, mirrored onto the front grid"),
            PortSpec::optional::<DepthMap>("depth_front", "front-view depth of the nearest surface"),
            PortSpec::optional::<DepthMap>("depth_back", "back-view depth of the nearest surface (front grid)"),
            PortSpec::required::<Mask>("mask", "silhouette (front view; the back one where only it is rendered)"),
            PortSpec::optional::<FaceIndexMap>("face_front", "front-view triangle index"),
            PortSpec::optional::<FaceIndexMap>("face_back", "back-view triangle index (front grid)"),
        ]
    }

    fn key_salt() -> Vec<u8> {
        shader_salt()
    }

    fn run(&self, ctx: &NodeContext<'_>, params: &RenderMeshParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        if let Some(problem) = params.validate().first() {
            return Err(NodeError::invalid(format!("{}: {}", problem.field, problem.message)));
        }
        let mesh = inputs.get::<Mesh>("mesh")?;
        let camera = match inputs.get_optional::<Camera>("camera")? {
            Some(c) => *c,
            None => Camera {
                width: params.resolution,
                height: params.resolution,
                projection: Projection::Orthographic { half_extent: params.half_extent },
            },
        };
        let renderer = ViewRenderer::new(ctx, mesh, &params.backend)?;
        let mut outputs = Outputs::new();
        let mut mask = None;
        let views: &[(Viewpoint, &str)] = match params.views.as_str() {
            "front" => &[(Viewpoint::Front, "front")],
            "back" => &[(Viewpoint::Back, "back")],
            _ => &[(Viewpoint::Front, "front"), (Viewpoint::Back, "back")],
        };
        for (k, &(viewpoint, name)) in views.iter().enumerate() {
            ctx.check_cancelled()?;
            ctx.progress(k as f32 / views.len() as f32, &format!("rendering the {name} view"));
            let rendered = renderer.render(&camera, viewpoint)?;
            mask.get_or_insert_with(|| rendered.mask.clone());
            outputs.set(&format!("normal_{name}"), rendered.normal);
            outputs.set(&format!("depth_{name}"), rendered.depth);
            outputs.set(&format!("face_{name}"), rendered.face);
        }
        if let Some(mask) = mask {
            outputs.set("mask", mask);
        }
        ctx.progress(1.0, "rendered");
        Ok(outputs)
    }
}

econ_engine::params! {
    /// Params of `render.normal_strip`.
    pub struct RenderNormalStripParams {
        /// Side of each view in pixels.
        resolution: u32 = 512,
        /// "cpu" (the default, bit-reproducible), "auto" (wgpu when an adapter exists, else
        /// CPU) or "wgpu"; see `render.mesh`'s `backend`.
        backend: String = "cpu".to_string(),
    }
}

impl Params for RenderNormalStripParams {
    fn validate(&self) -> Vec<ParamProblem> {
        validate_common(self.resolution, &self.backend)
    }
}

/// `render.normal_strip`.
pub struct RenderNormalStrip;

impl Node for RenderNormalStrip {
    const KIND: &'static str = "render.normal_strip";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Renders world-frame normals of a mesh from ECON's four cameras (front, +x, back, −x; \
        orthographic crop, not mirrored) and puts them side by side as one RGB image, colour (n+1)/2 on grey: \
        what ECON's `_cloth.png` shows.";
    type Params = RenderNormalStripParams;

    fn inputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Mesh>("mesh", "mesh in the world frame")]
    }

    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Image>("image", "4 views side by side, RGB, (4·resolution)×resolution")]
    }

    fn key_salt() -> Vec<u8> {
        shader_salt()
    }

    fn run(&self, ctx: &NodeContext<'_>, params: &RenderNormalStripParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        if let Some(problem) = params.validate().first() {
            return Err(NodeError::invalid(format!("{}: {}", problem.field, problem.message)));
        }
        let mesh = inputs.get::<Mesh>("mesh")?;
        let renderer = ViewRenderer::new(ctx, mesh, &params.backend)?;
        let camera = Camera::orthographic(params.resolution);
        let mut maps = Vec::with_capacity(4);
        for (k, &yaw_rad) in FOUR_VIEW_YAWS_RAD.iter().enumerate() {
            ctx.check_cancelled()?;
            ctx.progress(k as f32 / 4.0, "rendering the four views");
            maps.push(renderer.render(&camera, Viewpoint::Orbit { yaw_rad })?.normal);
        }
        ctx.progress(1.0, "rendered");
        Ok(Outputs::new().with("image", crate::normal_strip_image(&maps)))
    }
}
