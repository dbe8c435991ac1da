//! Loader nodes for image-like files: `load.normal_map`, `load.mask`, `load.image` (PNG/JPEG),
//! `load.depth` (.npy) and `load.camera` (OpenCV `K.txt`).
//!
//! Normal maps are decoded as the official BiNI code does: `v / 65535 · 2 − 1` for 16-bit PNGs,
//! `v / 255 · 2 − 1` otherwise, channels R = x right, G = y up, B = z toward the viewer (ECON's
//! world frame), without renormalisation unless asked.

use std::path::Path;

use econ_engine::{FilePath, Inputs, Node, NodeContext, NodeError, Outputs, ParamProblem, Params, PortSpec, RegistryError};
use econ_types::{Camera, DepthKind, DepthMap, Image, Mask, NormalMap, Projection};

/// Registers the image-like loaders.
pub(crate) fn register(registry: &mut econ_engine::NodeRegistry) -> Result<(), RegistryError> {
    registry.register(LoadNormalMap)?;
    registry.register(LoadMask)?;
    registry.register(LoadImage)?;
    registry.register(LoadDepth)?;
    registry.register(LoadCamera)?;
    Ok(())
}

fn required_file(field: &'static str, path: &FilePath) -> Vec<ParamProblem> {
    if path.is_empty() { vec![ParamProblem::new(field, "a file path is required")] } else { vec![] }
}

fn open_image(path: &Path) -> Result<image::DynamicImage, NodeError> {
    image::open(path).map_err(|e| NodeError::file(path, e))
}

/// Samples per pixel as values in [0, 1], with the channel count (1, 2, 3 or 4).
fn image_samples(img: &image::DynamicImage) -> (u32, Vec<f64>) {
    use image::DynamicImage as D;
    let channels = img.color().channel_count() as u32;
    let values: Vec<f64> = match img {
        D::ImageLuma8(b) => b.as_raw().iter().map(|&v| v as f64 / 255.0).collect(),
        D::ImageLumaA8(b) => b.as_raw().iter().map(|&v| v as f64 / 255.0).collect(),
        D::ImageRgb8(b) => b.as_raw().iter().map(|&v| v as f64 / 255.0).collect(),
        D::ImageRgba8(b) => b.as_raw().iter().map(|&v| v as f64 / 255.0).collect(),
        D::ImageLuma16(b) => b.as_raw().iter().map(|&v| v as f64 / 65535.0).collect(),
        D::ImageLumaA16(b) => b.as_raw().iter().map(|&v| v as f64 / 65535.0).collect(),
        D::ImageRgb16(b) => b.as_raw().iter().map(|&v| v as f64 / 65535.0).collect(),
        D::ImageRgba16(b) => b.as_raw().iter().map(|&v| v as f64 / 65535.0).collect(),
        other => {
            let rgba = other.to_rgba32f();
            return (4, rgba.as_raw().iter().map(|&v| v as f64).collect());
        }
    };
    (channels, values)
}

/// A binary mask from an image file: a pixel is inside when its grey value is non-zero (as the
/// reference's `astype(bool)` on a grayscale read).
fn read_mask(path: &Path) -> Result<Mask, NodeError> {
    let img = open_image(path)?;
    let grey = img.to_luma16();
    Ok(Mask { width: img.width(), height: img.height(), data: grey.as_raw().iter().map(|&v| v > 0).collect() })
}

econ_engine::params! {
    /// Params of `load.normal_map`.
    pub struct LoadNormalMapParams {
        /// 8- or 16-bit RGB(A) PNG: R = x right, G = y up, B = z toward the viewer, decoded as v·2 − 1.
        path: FilePath = FilePath::default(),
        /// Optional mask PNG (non-zero = inside); empty: pixels with any non-zero channel.
        mask: FilePath = FilePath::default(),
        /// Rescale decoded normals to unit length (the official BiNI does not).
        normalize: bool = false,
    }
}
impl Params for LoadNormalMapParams {
    fn validate(&self) -> Vec<ParamProblem> {
        required_file("path", &self.path)
    }
    fn input_files(&self) -> Vec<(&'static str, &FilePath)> {
        let mut files = vec![("path", &self.path)];
        if !self.mask.is_empty() {
            files.push(("mask", &self.mask));
        }
        files
    }
}

/// `load.normal_map`.
pub struct LoadNormalMap;
impl Node for LoadNormalMap {
    const KIND: &'static str = "load.normal_map";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Reads a normal map PNG (R = x right, G = y up, B = z toward the viewer; v·2 − 1) into \
        world-frame normals, with a mask from a mask file or from the non-zero pixels.";
    type Params = LoadNormalMapParams;
    fn inputs() -> Vec<PortSpec> {
        vec![]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<NormalMap>("normal_map", "world-frame normals with their mask")]
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &LoadNormalMapParams, _: &Inputs) -> Result<Outputs, NodeError> {
        let path = ctx.resolve(&params.path);
        let img = open_image(&path)?;
        let (channels, values) = image_samples(&img);
        if channels < 3 {
            return Err(NodeError::file(&path, format!("a normal map needs RGB channels, found {channels}")));
        }
        let (width, height) = (img.width(), img.height());
        let mask = if params.mask.is_empty() {
            None
        } else {
            let mask_path = ctx.resolve(&params.mask);
            let m = read_mask(&mask_path)?;
            if (m.width, m.height) != (width, height) {
                return Err(NodeError::file(
                    &mask_path,
                    format!("mask is {}×{} but the normal map is {width}×{height}", m.width, m.height),
                ));
            }
            Some(m.data)
        };
        let mut map = NormalMap::new(width, height);
        for i in 0..(width as usize * height as usize) {
            let px = &values[i * channels as usize..i * channels as usize + 3];
            let inside = match &mask {
                Some(m) => m[i],
                None => px.iter().any(|&v| v > 0.0),
            };
            if !inside {
                continue;
            }
            let mut n = [px[0] * 2.0 - 1.0, px[1] * 2.0 - 1.0, px[2] * 2.0 - 1.0];
            if params.normalize {
                let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                if len > 0.0 {
                    n = n.map(|v| v / len);
                }
            }
            map.normal_in_world[i] = n.map(|v| v as f32);
            map.mask[i] = true;
        }
        Ok(Outputs::new().with("normal_map", map))
    }
}

econ_engine::params! {
    /// Params of `load.mask`.
    pub struct LoadMaskParams {
        /// Mask image (PNG/JPEG); a pixel with non-zero grey value is inside.
        path: FilePath = FilePath::default(),
    }
}
impl Params for LoadMaskParams {
    fn validate(&self) -> Vec<ParamProblem> {
        required_file("path", &self.path)
    }
    fn input_files(&self) -> Vec<(&'static str, &FilePath)> {
        vec![("path", &self.path)]
    }
}

/// `load.mask`.
pub struct LoadMask;
impl Node for LoadMask {
    const KIND: &'static str = "load.mask";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Reads a mask image: non-zero grey value = inside.";
    type Params = LoadMaskParams;
    fn inputs() -> Vec<PortSpec> {
        vec![]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Mask>("mask", "true inside")]
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &LoadMaskParams, _: &Inputs) -> Result<Outputs, NodeError> {
        Ok(Outputs::new().with("mask", read_mask(&ctx.resolve(&params.path))?))
    }
}

econ_engine::params! {
    /// Params of `load.image`.
    pub struct LoadImageParams {
        /// PNG or JPEG file.
        path: FilePath = FilePath::default(),
    }
}
impl Params for LoadImageParams {
    fn validate(&self) -> Vec<ParamProblem> {
        required_file("path", &self.path)
    }
    fn input_files(&self) -> Vec<(&'static str, &FilePath)> {
        vec![("path", &self.path)]
    }
}

/// `load.image`.
pub struct LoadImage;
impl Node for LoadImage {
    const KIND: &'static str = "load.image";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Reads a PNG/JPEG image into values in [0, 1] (grey, grey+alpha as RGBA, RGB or RGBA).";
    type Params = LoadImageParams;
    fn inputs() -> Vec<PortSpec> {
        vec![]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Image>("image", "the image")]
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &LoadImageParams, _: &Inputs) -> Result<Outputs, NodeError> {
        let img = open_image(&ctx.resolve(&params.path))?;
        let (width, height) = (img.width(), img.height());
        let (channels, data) = match img.color().channel_count() {
            1 => (1, img.to_luma32f().into_raw()),
            3 => (3, img.to_rgb32f().into_raw()),
            _ => (4, img.to_rgba32f().into_raw()),
        };
        Ok(Outputs::new().with("image", Image { width, height, channels, data }))
    }
}

/// What the values of a loaded depth file mean.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DepthFileKind {
    /// Axial depth in pixels, growing away from the camera.
    AxialPx,
    /// World Z (larger = closer to the front camera).
    WorldZ,
    /// Perspective depth known up to scale.
    PerspectiveUpToScale,
}

impl DepthFileKind {
    fn parse(s: &str) -> Option<Self> {
        match s {
            "axial_px" => Some(DepthFileKind::AxialPx),
            "world_z" => Some(DepthFileKind::WorldZ),
            "perspective_up_to_scale" => Some(DepthFileKind::PerspectiveUpToScale),
            _ => None,
        }
    }
}

econ_engine::params! {
    /// Params of `load.depth`.
    pub struct LoadDepthParams {
        /// `.npy` file, float64 or float32, shape H×W, NaN = no value.
        path: FilePath = FilePath::default(),
        /// What the values mean: "axial_px", "world_z" or "perspective_up_to_scale".
        kind: String = "axial_px".to_string(),
    }
}
impl Params for LoadDepthParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut p = required_file("path", &self.path);
        if DepthFileKind::parse(&self.kind).is_none() {
            p.push(ParamProblem::new("kind", "must be \"axial_px\", \"world_z\" or \"perspective_up_to_scale\""));
        }
        p
    }
    fn input_files(&self) -> Vec<(&'static str, &FilePath)> {
        vec![("path", &self.path)]
    }
}

/// `load.depth`.
pub struct LoadDepth;
impl Node for LoadDepth {
    const KIND: &'static str = "load.depth";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Reads an H×W float .npy depth map (NaN = no value).";
    type Params = LoadDepthParams;
    fn inputs() -> Vec<PortSpec> {
        vec![]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<DepthMap>("depth_map", "the depth map")]
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &LoadDepthParams, _: &Inputs) -> Result<Outputs, NodeError> {
        let path = ctx.resolve(&params.path);
        let (shape, data) = econ_types::read_npy_f64(&path).map_err(|e| NodeError::file(&path, e))?;
        let [height, width] = shape[..] else {
            return Err(NodeError::file(&path, format!("expected an H×W array, found shape {shape:?}")));
        };
        let (Ok(width), Ok(height)) = (u32::try_from(width), u32::try_from(height)) else {
            return Err(NodeError::file(&path, format!("shape {shape:?} is too large")));
        };
        let file_kind = DepthFileKind::parse(&params.kind)
            .ok_or_else(|| NodeError::invalid(format!("unknown depth kind `{}`", params.kind)))?;
        let kind = match file_kind {
            DepthFileKind::AxialPx => DepthKind::AxialPx,
            DepthFileKind::WorldZ => DepthKind::WorldZ,
            DepthFileKind::PerspectiveUpToScale => DepthKind::PerspectiveUpToScale,
        };
        let depth = data.into_iter().map(|v| if v.is_finite() { v as f32 } else { f32::NAN }).collect();
        Ok(Outputs::new().with("depth_map", DepthMap { width, height, kind, depth }))
    }
}

econ_engine::params! {
    /// Params of `load.camera`.
    pub struct LoadCameraParams {
        /// OpenCV K.txt (3×3, whitespace separated: fx 0 cx / 0 fy cy / 0 0 1); empty = orthographic.
        intrinsics: FilePath = FilePath::default(),
        /// Image width in pixels; 0 = not stated (consumers then take the image's).
        width: u32 = 0,
        /// Image height in pixels; 0 = not stated.
        height: u32 = 0,
        /// Orthographic only: the image covers world [-half_extent, half_extent] horizontally.
        half_extent: f32 = 1.0,
    }
}
impl Params for LoadCameraParams {
    fn validate(&self) -> Vec<ParamProblem> {
        if self.half_extent.is_finite() && self.half_extent > 0.0 {
            vec![]
        } else {
            vec![ParamProblem::new("half_extent", "must be finite and > 0")]
        }
    }
    fn input_files(&self) -> Vec<(&'static str, &FilePath)> {
        if self.intrinsics.is_empty() { vec![] } else { vec![("intrinsics", &self.intrinsics)] }
    }
}

/// Parses an OpenCV intrinsics matrix into (fx, fy, cx, cy).
fn parse_intrinsics(text: &str) -> Result<[f32; 4], String> {
    let values: Vec<f64> = text
        .split(|c: char| c.is_whitespace() || c == ',')
        .filter(|t| !t.is_empty())
        .map(|t| t.parse::<f64>().map_err(|e| format!("`{t}` is not a number: {e}")))
        .collect::<Result<_, _>>()?;
    if values.len() != 9 {
        return Err(format!("expected 9 numbers (3×3), found {}", values.len()));
    }
    let (fx, fy, cx, cy) = (values[0], values[4], values[2], values[5]);
    if !(fx.is_finite() && fy.is_finite() && fx > 0.0 && fy > 0.0 && cx.is_finite() && cy.is_finite()) {
        return Err(format!("focal lengths must be positive and finite (fx {fx}, fy {fy}, cx {cx}, cy {cy})"));
    }
    Ok([fx as f32, fy as f32, cx as f32, cy as f32])
}

/// `load.camera`.
pub struct LoadCamera;
impl Node for LoadCamera {
    const KIND: &'static str = "load.camera";
    const VERSION: u32 = 1;
    const DOC: &'static str = "A camera from an OpenCV K.txt (perspective), or orthographic when no file is given.";
    type Params = LoadCameraParams;
    fn inputs() -> Vec<PortSpec> {
        vec![]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Camera>("camera", "resolution (0 = unstated) and projection")]
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &LoadCameraParams, _: &Inputs) -> Result<Outputs, NodeError> {
        let projection = if params.intrinsics.is_empty() {
            Projection::Orthographic { half_extent: params.half_extent }
        } else {
            let path = ctx.resolve(&params.intrinsics);
            let text = std::fs::read_to_string(&path).map_err(|e| NodeError::file(&path, e))?;
            let [fx, fy, cx, cy] = parse_intrinsics(&text).map_err(|e| NodeError::file(&path, e))?;
            Projection::Perspective { fx, fy, cx, cy }
        };
        Ok(Outputs::new().with("camera", Camera { width: params.width, height: params.height, projection }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicBool;

    fn data(rel: &str) -> String {
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/").to_string() + rel
    }

    fn run_node<N: Node>(node: N, params: N::Params) -> Result<Outputs, NodeError> {
        let cancel = AtomicBool::new(false);
        let ctx = NodeContext::new("t", 1, Path::new("/"), &econ_engine::NoProgress, &cancel);
        node.run(&ctx, &params, &Inputs::default())
    }

    #[test]
    fn sixteen_bit_normal_map_decodes_to_near_unit_world_normals_inside_the_mask() {
        let params = LoadNormalMapParams {
            path: FilePath(data("dbini_synthetic/normal_front.png")),
            mask: FilePath(data("dbini_synthetic/mask.png")),
            normalize: false,
        };
        let out = run_node(LoadNormalMap, params).unwrap();
        let map = out.get::<NormalMap>("normal_map").unwrap();
        assert_eq!((map.width, map.height), (512, 512));
        // 66,626 mask pixels (dbini_synthetic/README.md).
        assert_eq!(map.mask.iter().filter(|&&m| m).count(), 66_626);
        let mut max_dev = 0.0f32;
        let mut min_z = f32::INFINITY;
        for (n, &m) in map.normal_in_world.iter().zip(&map.mask) {
            if m {
                let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                max_dev = max_dev.max((len - 1.0).abs());
                min_z = min_z.min(n[2]);
            }
        }
        // 16-bit quantisation: each component is off by ≤ 1/65535, so |n| by ≤ ~3e-5.
        assert!(max_dev < 1e-4, "max | |n| − 1 | = {max_dev}");
        // Front normals face the viewer (B > 0 = toward the viewer), up to near-silhouette pixels.
        assert!(min_z > -0.05, "min n_z = {min_z}");
    }

    #[test]
    fn eight_bit_normal_map_without_mask_file_uses_non_zero_pixels() {
        let params = LoadNormalMapParams { path: FilePath(data("bini_human/normal_map.png")), ..Default::default() };
        let out = run_node(LoadNormalMap, params).unwrap();
        let map = out.get::<NormalMap>("normal_map").unwrap();
        let mask = run_node(LoadMask, LoadMaskParams { path: FilePath(data("bini_human/mask.png")) }).unwrap();
        let mask = mask.get::<Mask>("mask").unwrap();
        // bini.md §4.1: the human mask has 56,108 px.
        assert_eq!(mask.n_inside(), 56_108);
        assert!(map.mask.iter().filter(|&&m| m).count() >= mask.n_inside());
    }

    #[test]
    fn k_txt_loads_as_opencv_intrinsics_and_empty_means_orthographic() {
        let out = run_node(
            LoadCamera,
            LoadCameraParams { intrinsics: FilePath(data("diligent/bear/K.txt")), ..Default::default() },
        )
        .unwrap();
        let cam = out.get::<Camera>("camera").unwrap();
        let Projection::Perspective { fx, fy, cx, cy } = cam.projection else { panic!("expected perspective") };
        // Values of diligent/bear/K.txt (f32 precision).
        assert!((fx - 3772.0775).abs() < 1e-2 && (fy - 3759.0054).abs() < 1e-2);
        assert!((cx - 305.875).abs() < 1e-4 && (cy - 255.125).abs() < 1e-4);
        let out = run_node(LoadCamera, LoadCameraParams::default()).unwrap();
        assert!(matches!(out.get::<Camera>("camera").unwrap().projection, Projection::Orthographic { .. }));
    }

    #[test]
    fn depth_npy_loads_with_nan_outside_and_rejects_a_missing_file() {
        let params = LoadDepthParams { path: FilePath(data("dbini_synthetic/depth_front_prior.npy")), ..Default::default() };
        let out = run_node(LoadDepth, params).unwrap();
        let d = out.get::<DepthMap>("depth_map").unwrap();
        assert_eq!((d.width, d.height, d.kind), (512, 512, DepthKind::AxialPx));
        // depth_mask has 61,836 px (dbini_synthetic/README.md), the prior is NaN elsewhere.
        assert_eq!(d.depth.iter().filter(|v| v.is_finite()).count(), 61_836);
        let missing = LoadDepthParams { path: FilePath(data("dbini_synthetic/nope.npy")), ..Default::default() };
        assert!(matches!(run_node(LoadDepth, missing), Err(NodeError::File { .. })));
    }

    #[test]
    fn malformed_intrinsics_are_reported_not_panicked_on() {
        assert!(parse_intrinsics("1 2 3").is_err());
        assert!(parse_intrinsics("0 0 1 0 0 1 0 0 1").is_err());
        assert!(parse_intrinsics("a 0 1 0 1 1 0 0 1").is_err());
        assert_eq!(parse_intrinsics("10 0 3 0 20 4 0 0 1").unwrap(), [10.0, 20.0, 3.0, 4.0]);
    }
}
