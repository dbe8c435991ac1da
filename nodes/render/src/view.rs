//! Where a camera looks from and how world points land on the pixel grid; shared by the CPU
//! rasterizer and the wgpu backend so both project identically.
//!
//! Screen coordinates are continuous pixel coordinates, x to the right and y down, with the
//! centre of pixel (row `i`, col `j`) at `(j + 0.5, i + 0.5)`.

use econ_types::{Camera, Projection, View};

use crate::RenderError;

/// Which way the camera looks. Orthographic cameras see the whole world slab; perspective
/// cameras sit at the world origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Viewpoint {
    /// Looks along −z from +z (ECON's `front` camera).
    Front,
    /// Looks along +z from −z; the image is mirrored horizontally onto the front grid
    /// (ECON's "frontback" index 1 after `torch.flip`).
    Back,
    /// A camera on the xz circle, looking at the origin with up = +y, not mirrored: the camera
    /// sits in direction `(sin yaw, 0, cos yaw)`. `yaw_rad = 0` is the front camera, `π/2` the
    /// camera at +x, `π` the (unmirrored) back camera, `3π/2` the camera at −x — ECON's `four`
    /// and `around` cameras.
    Orbit { yaw_rad: f64 },
}

impl From<View> for Viewpoint {
    fn from(view: View) -> Self {
        match view {
            View::Front => Viewpoint::Front,
            View::Back => Viewpoint::Back,
        }
    }
}

/// The affine-per-view map from world points to screen coordinates, closeness and stored depth.
///
/// Orthographic: `x' = right·p`, `y' = up·p`, closeness `toward·p` (larger = nearer),
/// stored depth `depth_axis·p`.
/// Perspective: camera z `z_c = −toward·p`, `x' = right·p / z_c`, `y' = −up·p / z_c`,
/// closeness `1 / z_c`, stored depth `z_c`.
/// Both: `sx = ax·x' + bx`, `sy = ay·y' + by` (a horizontal mirror is folded into `ax`, `bx`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScreenMap {
    pub width: u32,
    pub height: u32,
    pub right: [f64; 3],
    pub up: [f64; 3],
    pub toward: [f64; 3],
    pub depth_axis: [f64; 3],
    pub perspective: bool,
    pub ax: f64,
    pub bx: f64,
    pub ay: f64,
    pub by: f64,
}

/// Points closer than this to a perspective camera's plane (in world units) are not drawn;
/// triangles with a vertex that close or behind are skipped by both backends.
pub const PERSPECTIVE_NEAR: f64 = 1e-4;

/// One vertex on the screen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScreenVertex {
    pub sx: f64,
    pub sy: f64,
    /// `1/w` of the projection: 1 for orthographic, `1/z_c` for perspective.
    pub inv_w: f64,
    /// Larger is nearer; affine in screen space.
    pub closeness: f64,
    /// The value stored in the depth map (world Z, view-axis coordinate or camera z).
    pub depth: f64,
    /// False when the vertex is at or behind a perspective camera's near plane.
    pub in_front: bool,
}

fn dot(a: [f64; 3], p: [f32; 3]) -> f64 {
    a[0] * p[0] as f64 + a[1] * p[1] as f64 + a[2] * p[2] as f64
}

impl ScreenMap {
    pub fn new(camera: &Camera, viewpoint: Viewpoint) -> Result<ScreenMap, RenderError> {
        let (width, height) = (camera.width, camera.height);
        if width == 0 || height == 0 || width > crate::MAX_RESOLUTION || height > crate::MAX_RESOLUTION {
            return Err(RenderError::Resolution { width, height });
        }
        let (right, up, toward, depth_axis, mirror) = match viewpoint {
            Viewpoint::Front => ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], false),
            Viewpoint::Back => ([-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0], true),
            Viewpoint::Orbit { yaw_rad } => {
                if !yaw_rad.is_finite() {
                    return Err(RenderError::Camera(format!("yaw {yaw_rad} is not finite")));
                }
                // Exact zeros at multiples of π/2 keep the four views bit-exact.
                let snap = |x: f64| if x.abs() < 1e-15 { 0.0 } else { x };
                let (s, c) = yaw_rad.sin_cos();
                let (s, c) = (snap(s), snap(c));
                ([c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c], [s, 0.0, c], false)
            }
        };
        let (w, h) = (width as f64, height as f64);
        let (perspective, mut ax, mut bx, ay, by) = match camera.projection {
            Projection::Orthographic { half_extent } => {
                if !(half_extent.is_finite() && half_extent > 0.0) {
                    return Err(RenderError::Camera(format!("half extent {half_extent} must be positive")));
                }
                // Square pixels; the image height spans [-half_extent, half_extent].
                let px_per_unit = h / (2.0 * half_extent as f64);
                (false, px_per_unit, w / 2.0, -px_per_unit, h / 2.0)
            }
            Projection::Perspective { fx, fy, cx, cy } => {
                if ![fx, fy, cx, cy].iter().all(|v| v.is_finite()) || fx <= 0.0 || fy <= 0.0 {
                    return Err(RenderError::Camera(format!(
                        "intrinsics fx={fx} fy={fy} cx={cx} cy={cy} must be finite with positive focal lengths"
                    )));
                }
                // OpenCV puts pixel centres at integer coordinates; ours are at +0.5.
                (true, fx as f64, cx as f64 + 0.5, fy as f64, cy as f64 + 0.5)
            }
        };
        if mirror {
            ax = -ax;
            bx = w - bx;
        }
        Ok(ScreenMap { width, height, right, up, toward, depth_axis, perspective, ax, bx, ay, by })
    }

    pub fn project(&self, p: [f32; 3]) -> ScreenVertex {
        let r = dot(self.right, p);
        let u = dot(self.up, p);
        let t = dot(self.toward, p);
        if self.perspective {
            let z_c = -t;
            let in_front = z_c > PERSPECTIVE_NEAR;
            let inv_w = 1.0 / z_c;
            ScreenVertex {
                sx: self.ax * r * inv_w + self.bx,
                sy: self.ay * (-u) * inv_w + self.by,
                inv_w,
                closeness: inv_w,
                depth: z_c,
                in_front,
            }
        } else {
            ScreenVertex {
                sx: self.ax * r + self.bx,
                sy: self.ay * u + self.by,
                inv_w: 1.0,
                closeness: t,
                depth: dot(self.depth_axis, p),
                in_front: true,
            }
        }
    }
}

/// What the depth values of a render mean, for [`econ_types::DepthMap::kind`].
pub fn depth_kind(camera: &Camera) -> econ_types::DepthKind {
    match camera.projection {
        Projection::Orthographic { .. } => econ_types::DepthKind::WorldZ,
        Projection::Perspective { .. } => econ_types::DepthKind::PerspectiveUpToScale,
    }
}
