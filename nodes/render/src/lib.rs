//! econ-render: renders triangle meshes into world-frame normal maps, depth maps, masks and
//! face-index maps, with a CPU rasterizer and a wgpu backend that produce the same images.
//!
//! # Conventions (ECON's, `../shared/reference/econ-reference.md` §2.7)
//! - World frame x right, y up, z toward the front camera. An orthographic `n × n` render with
//!   `half_extent` 1 covers world `[-1, 1]²`: the centre of pixel (row `i`, col `j`) is at
//!   `X = (j + 0.5)·2/n − 1`, `Y = 1 − (i + 0.5)·2/n`. Non-square images keep square pixels;
//!   the image height spans `[-half_extent, half_extent]`.
//! - [`Viewpoint::Front`] looks along −z; [`Viewpoint::Back`] looks along +z and is mirrored
//!   horizontally so both share the front pixel grid (a world point lands on the same pixel in
//!   both). [`Viewpoint::Orbit`] gives ECON's `four`/`around` cameras, not mirrored.
//! - Perspective cameras (OpenCV intrinsics, pixel centres at integer coordinates) sit at the
//!   world origin; the front one's OpenCV frame is the world rotated 180° about x
//!   (`x_c = X, y_c = −Y, z_c = −Z`), so put the mesh at negative Z. Triangles with a vertex
//!   within [`view::PERSPECTIVE_NEAR`] of the camera plane or behind it are not drawn.
//! - Normals: area-weighted vertex normals computed from the geometry (the mesh's own normals
//!   are ignored, as ECON's PyTorch3D renderer does), barycentrically interpolated
//!   (perspective-correct) and then **renormalised to unit length**. ECON does not
//!   renormalise; the direction is the same, only the length differs (by at most the
//!   `1 − cos` of the angle between a triangle's vertex normals, ~1e-4 on a 20k-face body).
//!   The maps hold world-frame normals in every view (not camera-frame).
//! - Depth: orthographic front/back renders hold world Z ([`DepthKind::WorldZ`], larger =
//!   closer to the front camera) of the nearest surface; ECON's zbuf is `100 − Z` (front) and
//!   `100 + Z` (back). Orbit views hold the coordinate along the axis toward the camera.
//!   Perspective renders hold the camera-frame z in world units
//!   ([`DepthKind::PerspectiveUpToScale`] with scale 1). NaN outside.
//! - Both faces of every triangle are drawn (no culling); the nearest surface wins, ties go to
//!   the lower face index.
//!
//! Architecture invariant: pure functions of (mesh, camera, viewpoint); the node layer only
//! picks a backend and wires ports. The GPU backend never decides anything the CPU one does
//! not: both use [`view::ScreenMap`] for the projection.
//!
//! API boundary: [`render_cpu`], [`render_view_cpu`], [`render_view_faces_cpu`],
//! [`render_front_back_faces_cpu`], [`render_four_views`],
//! [`normal_strip_image`], [`gpu::GpuRenderer`], [`register`].

pub mod cpu;
pub mod gpu;
mod nodes;
pub mod normals;
pub mod view;

use std::f64::consts::PI;

pub use econ_types::{Camera, DepthKind, DepthMap, FaceIndexMap, Image, Mask, Mesh, NormalMap, Projection, View};
pub use nodes::{Backend, RenderMesh, RenderMeshParams, RenderNormalStrip, RenderNormalStripParams};
pub use normals::area_weighted_vertex_normals;
pub use view::{ScreenMap, Viewpoint};

/// The largest width or height a render may have.
pub const MAX_RESOLUTION: u32 = 16384;

/// The WGSL source of the wgpu backend (folded into the nodes' cache keys).
pub const SHADER_WGSL: &str = include_str!("../../../shaders/render_mesh.wgsl");

/// One view of a mesh: all maps on the same pixel grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Rendered {
    /// World-frame unit normals of the nearest surface, mask = covered pixels.
    pub normal: NormalMap,
    /// Depth of the nearest surface (see the crate docs for what it holds), NaN outside.
    pub depth: DepthMap,
    /// Covered pixels (the silhouette).
    pub mask: Mask,
    /// Index of the nearest triangle, [`FaceIndexMap::BACKGROUND`] outside.
    pub face: FaceIndexMap,
}

impl Rendered {
    /// All background.
    pub fn empty(width: u32, height: u32, kind: DepthKind) -> Self {
        let n_pixels = width as usize * height as usize;
        Rendered {
            normal: NormalMap::new(width, height),
            depth: DepthMap::new(width, height, kind),
            mask: Mask::new(width, height),
            face: FaceIndexMap { width, height, face: vec![FaceIndexMap::BACKGROUND; n_pixels] },
        }
    }
}

/// Errors of the renderers.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("resolution {width}×{height} is outside 1..={MAX_RESOLUTION}")]
    Resolution { width: u32, height: u32 },
    #[error("unusable camera: {0}")]
    Camera(String),
    #[error("invalid mesh: {0}")]
    Mesh(String),
    #[error("no wgpu adapter is available")]
    NoAdapter,
    #[error("wgpu: {0}")]
    Gpu(String),
}

/// Renders one view of `mesh` on the CPU. See the crate docs for the conventions.
///
/// Never panics: triangles indexing past the vertices are skipped, and an unusable camera
/// (zero or over-[`MAX_RESOLUTION`] size, non-positive extent or focal length) gives an
/// all-background render (0×0 when the size itself is unusable). Use [`try_render_view_cpu`]
/// to get those as errors.
pub fn render_cpu(mesh: &Mesh, camera: &Camera, view: View) -> Rendered {
    render_view_cpu(mesh, camera, view.into())
}

/// [`render_cpu`] for any [`Viewpoint`].
pub fn render_view_cpu(mesh: &Mesh, camera: &Camera, viewpoint: Viewpoint) -> Rendered {
    match try_render_view_cpu(mesh, camera, viewpoint) {
        Ok(r) => r,
        Err(_) => {
            let fits = (1..=MAX_RESOLUTION).contains(&camera.width) && (1..=MAX_RESOLUTION).contains(&camera.height);
            let (w, h) = if fits { (camera.width, camera.height) } else { (0, 0) };
            Rendered::empty(w, h, view::depth_kind(camera))
        }
    }
}

/// [`render_view_cpu`] reporting an unusable camera as an error.
pub fn try_render_view_cpu(mesh: &Mesh, camera: &Camera, viewpoint: Viewpoint) -> Result<Rendered, RenderError> {
    let normals = area_weighted_vertex_normals(mesh);
    render_view_cpu_with_normals(mesh, camera, viewpoint, &normals)
}

/// [`try_render_view_cpu`] with precomputed unit vertex normals (one per position), so several
/// views of one mesh share them.
pub fn render_view_cpu_with_normals(
    mesh: &Mesh,
    camera: &Camera,
    viewpoint: Viewpoint,
    vertex_normals: &[[f64; 3]],
) -> Result<Rendered, RenderError> {
    check_vertex_normals(mesh, vertex_normals)?;
    let map = ScreenMap::new(camera, viewpoint)?;
    Ok(cpu::render_with_normals(mesh, &map, vertex_normals, view::depth_kind(camera)))
}

/// Only the face-index map of one view on the CPU ([`FaceIndexMap::BACKGROUND`] outside),
/// the same as [`render_view_cpu`]'s `face`, without shading: for visibility tests that run
/// every iteration (the body fit's).
pub fn render_view_faces_cpu(mesh: &Mesh, camera: &Camera, viewpoint: Viewpoint) -> Result<FaceIndexMap, RenderError> {
    let map = ScreenMap::new(camera, viewpoint)?;
    Ok(cpu::render_faces(mesh, &map))
}

/// The face-index maps of [`Viewpoint::Front`] and [`Viewpoint::Back`] of an orthographic
/// camera in one pass (one triangle set-up for both; bit-equal to two
/// [`render_view_faces_cpu`] calls). A perspective camera is an error: its back view is
/// another projection.
pub fn render_front_back_faces_cpu(mesh: &Mesh, camera: &Camera) -> Result<[FaceIndexMap; 2], RenderError> {
    if !matches!(camera.projection, Projection::Orthographic { .. }) {
        return Err(RenderError::Camera("front and back faces in one pass need an orthographic camera".into()));
    }
    let map = ScreenMap::new(camera, Viewpoint::Front)?;
    Ok(cpu::render_front_back_faces(mesh, &map))
}

/// Precomputed normals must have one entry per vertex (both backends check this).
pub(crate) fn check_vertex_normals(mesh: &Mesh, vertex_normals: &[[f64; 3]]) -> Result<(), RenderError> {
    if vertex_normals.len() != mesh.positions.len() {
        return Err(RenderError::Mesh(format!("{} vertex normals for {} vertices", vertex_normals.len(), mesh.positions.len())));
    }
    Ok(())
}

/// The yaw angles of ECON's `four` cameras: front (0,0,+100), (+100,0,0), back (0,0,−100),
/// (−100,0,0).
pub const FOUR_VIEW_YAWS_RAD: [f64; 4] = [0.0, PI / 2.0, PI, 3.0 * PI / 2.0];

/// Normal maps of ECON's `four` cameras at `resolution`² (orthographic crop camera): front,
/// camera at +x, back, camera at −x — each as its camera sees it (the back view is **not**
/// mirrored, exactly as ECON's benchmark and `_cloth.png` use them). Normals are world-frame.
/// A resolution of 0 or above [`MAX_RESOLUTION`] gives 0×0 maps.
pub fn render_four_views(mesh: &Mesh, resolution: u32) -> [NormalMap; 4] {
    let camera = Camera::orthographic(resolution);
    let normals = area_weighted_vertex_normals(mesh);
    FOUR_VIEW_YAWS_RAD.map(|yaw_rad| {
        render_view_cpu_with_normals(mesh, &camera, Viewpoint::Orbit { yaw_rad }, &normals)
            .unwrap_or_else(|_| Rendered::empty(0, 0, DepthKind::WorldZ))
            .normal
    })
}

/// The maps side by side, left to right, as an RGB image with ECON's colour encoding
/// `(n + 1)/2` and mid-grey (0.5) background; maps of different heights are top-aligned and
/// padded with grey. No maps give a 0×0 image.
pub fn normal_strip_image(maps: &[NormalMap]) -> Image {
    let width: u32 = maps.iter().map(|m| m.width).sum();
    let height = maps.iter().map(|m| m.height).max().unwrap_or(0);
    let mut image = Image { width, height, channels: 3, data: vec![0.5; width as usize * height as usize * 3] };
    let mut col_offset = 0usize;
    for map in maps {
        let rgb = map.to_rgb();
        for row in 0..map.height as usize {
            let src = &rgb[row * map.width as usize * 3..(row + 1) * map.width as usize * 3];
            let dst_start = (row * width as usize + col_offset) * 3;
            image.data[dst_start..dst_start + src.len()].copy_from_slice(src);
        }
        col_offset += map.width as usize;
    }
    image
}

/// Registers this crate's node kinds and artifact types.
pub fn register(registry: &mut econ_engine::NodeRegistry) -> Result<(), econ_engine::RegistryError> {
    econ_types::register(registry);
    registry.register(RenderMesh)?;
    registry.register(RenderNormalStrip)?;
    Ok(())
}
