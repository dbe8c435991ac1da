//! Clothed-normal prediction: ECON's two pix2pixHD generators (`normal.econ`, §4.1) and a
//! front-only model such as Sapiens (`normal.single`, §4.4), with the reference's input
//! ranges, background values and output normalisation.

use econ_engine::{FilePath, Inputs, Node, NodeContext, NodeError, Outputs, ParamProblem, Params, PortSpec};
use econ_types::{Image, Mask, NormalMap};

use crate::common::{self, check_library, check_model_file, check_provider, node_error};
use crate::resample::{PilFilter, pil_resize_u8, torch_bilinear_planar};
use crate::runtime::{DEFAULT_LIBRARY_PATH, OnnxModel, TensorF32};

/// How to produce ECON's normal-net ONNX files.
pub const ECON_NORMAL_HOWTO: &str = "convert ECON's checkpoint with `python3 tools/onnx/convert_econ.py normal \
--ckpt data/ckpt/normal.ckpt --out-dir .econ/models` (writes econ_normal_front.onnx and econ_normal_back.onnx)";
/// How to produce a front-only normal model.
pub const SINGLE_NORMAL_HOWTO: &str = "export a front normal model (e.g. Sapiens' TorchScript normal model) to ONNX \
with one input `[1,3,H,W]` of normalised RGB and one output `[1,3,h,w]` of normals, e.g. \
`torch.onnx.export(model, torch.zeros(1,3,1024,768), \".econ/models/sapiens_normal.onnx\")`";

/// The rendered-normal background of ECON: grey 128/255 read back as `(rgb − 0.5)·2`.
pub fn body_normal_background() -> f32 {
    ((128.0f64 / 255.0 - 0.5) as f32) * 2.0
}

/// `img_icon` of §2.6 as planar [3, H, W]: `(rgb − 0.5)/0.5` times the mask (background 0).
pub fn image_icon_planar(rgb: &[[f32; 3]], mask: &[bool]) -> Vec<f32> {
    let n = rgb.len();
    let mut planes = vec![0.0f32; 3 * n];
    for (i, (p, &inside)) in rgb.iter().zip(mask).enumerate() {
        let m = if inside { 1.0f32 } else { 0.0 };
        for c in 0..3 {
            planes[c * n + i] = ((p[c] - 0.5) / 0.5) * m;
        }
    }
    planes
}

/// The 6-channel generator input `cat[img_icon, T_normal]`: body normals inside the body's
/// mask, the renderer's grey background (≈ 0.00392) outside.
pub fn econ_generator_input(image_icon: &[f32], body: &NormalMap) -> Vec<f32> {
    let n = body.normal_in_world.len();
    let background = body_normal_background();
    let mut input = Vec::with_capacity(6 * n);
    input.extend_from_slice(image_icon);
    for c in 0..3 {
        input.extend(body.normal_in_world.iter().zip(&body.mask).map(|(v, &m)| if m { v[c] } else { background }));
    }
    input
}

/// ECON's output post-processing: `n/‖n‖` per pixel (no epsilon), kept where the image is not
/// exactly background (`|r|+|g|+|b|` of `img_icon` ≠ 0) and the norm is non-zero.
pub fn econ_generator_output(raw_planar: &[f32], image_icon: &[f32], width: u32, height: u32) -> NormalMap {
    let n = (width * height) as usize;
    let mut map = NormalMap::new(width, height);
    for i in 0..n {
        let icon_sum = image_icon[i].abs() + image_icon[n + i].abs() + image_icon[2 * n + i].abs();
        let v = [raw_planar[i], raw_planar[n + i], raw_planar[2 * n + i]];
        let norm = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if icon_sum != 0.0 && norm > 0.0 {
            map.normal_in_world[i] = [v[0] / norm, v[1] / norm, v[2] / norm];
            map.mask[i] = true;
        }
    }
    map
}

/// The person mask the image is multiplied by: the mask input, else the alpha channel
/// (> 0.5), else every pixel.
fn person_mask(image: &Image, mask: Option<&Mask>) -> Result<Vec<bool>, NodeError> {
    if let Some(mask) = mask {
        common::check_same_size("mask", mask, image.width, image.height)?;
        return Ok(mask.data.clone());
    }
    if image.channels == 4 {
        return Ok(image.data.chunks_exact(4).map(|p| p[3] > 0.5).collect());
    }
    Ok(vec![true; (image.width * image.height) as usize])
}

fn check_generator(model: &OnnxModel, width: u32, height: u32) -> Result<(), NodeError> {
    let shape = model.static_input_shape(0).map_err(node_error)?;
    let expected = vec![1, 6, height as usize, width as usize];
    if shape != expected {
        return Err(node_error(model.signature_error(format!(
            "input shape {shape:?} does not fit a {width}×{height} crop (expected {expected:?}, ECON's is [1, 6, 512, 512])"
        ))));
    }
    Ok(())
}

/// Runs one ECON generator on a prepared 6-channel input; returns the raw [3, H, W] output.
pub fn run_generator(model: &OnnxModel, input: Vec<f32>, width: u32, height: u32) -> Result<Vec<f32>, NodeError> {
    check_generator(model, width, height)?;
    let name = model.inputs()[0].name.clone();
    let shape = vec![1, 6, height as usize, width as usize];
    let outputs = model.run(vec![(name.as_str(), TensorF32::new(shape, input))]).map_err(node_error)?;
    let out = outputs.into_iter().next().ok_or_else(|| NodeError::failed("the normal net returned no output"))?;
    if out.shape != [1, 3, height as usize, width as usize] {
        return Err(NodeError::invalid(format!("the normal net returned shape {:?}, expected [1, 3, {height}, {width}]", out.shape)));
    }
    Ok(out.values)
}

/// ECON's front and back clothed normals from loaded generators (the whole of §4.1).
pub fn predict_econ_normals(
    front_model: &OnnxModel,
    back_model: &OnnxModel,
    image: &Image,
    mask: Option<&Mask>,
    body_front: &NormalMap,
    body_back: &NormalMap,
) -> Result<(NormalMap, NormalMap), NodeError> {
    let (width, height) = (image.width, image.height);
    for (what, body) in [("body_normal_front", body_front), ("body_normal_back", body_back)] {
        if body.width != width || body.height != height {
            return Err(NodeError::invalid(format!("{what} is {}×{} but the image is {width}×{height}", body.width, body.height)));
        }
    }
    let rgb = common::rgb_of(image)?;
    let icon = image_icon_planar(&rgb, &person_mask(image, mask)?);
    let raw_front = run_generator(front_model, econ_generator_input(&icon, body_front), width, height)?;
    let raw_back = run_generator(back_model, econ_generator_input(&icon, body_back), width, height)?;
    Ok((
        econ_generator_output(&raw_front, &icon, width, height),
        econ_generator_output(&raw_back, &icon, width, height),
    ))
}

econ_engine::params! {
    /// Params of `normal.econ`.
    pub struct EconNormalParams {
        /// ONNX file of ECON's front generator (netF), input `[1,6,512,512]`, output `[1,3,512,512]`.
        model_front: FilePath = FilePath(".econ/models/econ_normal_front.onnx".into()),
        /// ONNX file of ECON's back generator (netB), same signature.
        model_back: FilePath = FilePath(".econ/models/econ_normal_back.onnx".into()),
        /// Path of libonnxruntime.so (1.24.x); used unless the runtime was already initialised (e.g. by the CLI from ORT_DYLIB_PATH).
        onnxruntime: String = DEFAULT_LIBRARY_PATH.into(),
        /// Execution provider: `cpu` or `cuda`.
        provider: String = "cpu".into(),
    }
}

impl Params for EconNormalParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut problems = check_model_file("model_front", &self.model_front, ECON_NORMAL_HOWTO);
        problems.extend(check_model_file("model_back", &self.model_back, ECON_NORMAL_HOWTO));
        problems.extend(check_library("onnxruntime", &self.onnxruntime));
        problems.extend(check_provider("provider", &self.provider));
        problems
    }
    fn input_files(&self) -> Vec<(&'static str, &FilePath)> {
        vec![("model_front", &self.model_front), ("model_back", &self.model_back)]
    }
}

/// `normal.econ`: ECON's clothed front/back normal prediction.
pub struct EconNormalNode;

impl Node for EconNormalNode {
    const KIND: &'static str = "normal.econ";
    const VERSION: u32 = 1;
    const DOC: &'static str = "ECON's two pix2pixHD generators (§4.1): front = netF(cat[image, body front normals]), \
back = netB(cat[image, body back normals]); image (rgb−0.5)/0.5 masked to 0, body normals with ECON's grey \
background; outputs unit world-frame normals inside the image silhouette, the back map mirrored onto the front grid.";
    type Params = EconNormalParams;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<Image>("image", "the RGB(A) crop, values in [0, 1]"),
            PortSpec::optional::<Mask>("mask", "person mask the image is multiplied by (default: alpha, else all)"),
            PortSpec::required::<NormalMap>("body_normal_front", "rendered body normals, front view"),
            PortSpec::required::<NormalMap>("body_normal_back", "rendered body normals, back view mirrored onto the front grid"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<NormalMap>("normal_front", "clothed front normals, world frame"),
            PortSpec::required::<NormalMap>("normal_back", "clothed back normals, world frame, mirrored onto the front grid"),
        ]
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &EconNormalParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        ctx.progress(0.0, "loading ECON's normal nets");
        let front_model = common::load(ctx, &params.onnxruntime, &params.model_front, &params.provider)?;
        let back_model = common::load(ctx, &params.onnxruntime, &params.model_back, &params.provider)?;
        ctx.check_cancelled()?;
        ctx.progress(0.2, "predicting clothed normals");
        let (front, back) = predict_econ_normals(
            &front_model,
            &back_model,
            inputs.get::<Image>("image")?,
            inputs.get_optional::<Mask>("mask")?,
            inputs.get::<NormalMap>("body_normal_front")?,
            inputs.get::<NormalMap>("body_normal_back")?,
        )?;
        Ok(Outputs::new().with("normal_front", front).with("normal_back", back))
    }
}

/// Pre/post-processing settings of a front-only normal model (Sapiens' by default).
#[derive(Debug, Clone, PartialEq)]
pub struct SingleNormalSettings {
    /// Per-channel mean, in 0…255 units.
    pub mean_255: [f32; 3],
    /// Per-channel standard deviation, in 0…255 units.
    pub std_255: [f32; 3],
}

/// §4.4: PIL bilinear resize to the model's input size, ToTensor, Normalize; the output is
/// bilinearly resized (align_corners=False) to the image size, normalised with `n/(‖n‖+1e-5)`
/// and zeroed outside the mask.
pub fn predict_single_normals(
    model: &OnnxModel,
    image: &Image,
    mask: &[bool],
    settings: &SingleNormalSettings,
) -> Result<NormalMap, NodeError> {
    let shape = model.static_input_shape(0).map_err(node_error)?;
    if shape.len() != 4 || shape[0] != 1 || shape[1] != 3 {
        return Err(NodeError::invalid(format!("model {} input shape {shape:?} is not [1, 3, H, W]", model.path())));
    }
    let (model_h, model_w) = (shape[2], shape[3]);
    let (width, height) = (image.width as usize, image.height as usize);
    let small = pil_resize_u8(&common::rgb_u8_of(image)?, width, height, 3, model_w, model_h, PilFilter::Bilinear);
    let n_small = model_h * model_w;
    let mut input = vec![0.0f32; 3 * n_small];
    for i in 0..n_small {
        for c in 0..3 {
            let mean = settings.mean_255[c] / 255.0;
            let std = settings.std_255[c] / 255.0;
            input[c * n_small + i] = (small[i * 3 + c] as f32 / 255.0 - mean) / std;
        }
    }
    let name = model.inputs()[0].name.clone();
    let outputs = model.run(vec![(name.as_str(), TensorF32::new(shape.clone(), input))]).map_err(node_error)?;
    let out = outputs.into_iter().next().ok_or_else(|| NodeError::failed("the normal model returned no output"))?;
    if out.shape.len() != 4 || out.shape[0] != 1 || out.shape[1] != 3 {
        return Err(NodeError::invalid(format!("the normal model returned shape {:?}, expected [1, 3, h, w]", out.shape)));
    }
    let up = torch_bilinear_planar(&out.values, 3, out.shape[2], out.shape[3], height, width);
    let n = width * height;
    let mut map = NormalMap::new(image.width, image.height);
    for i in 0..n {
        if !mask[i] {
            continue;
        }
        let v = [up[i], up[n + i], up[2 * n + i]];
        let norm = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt() + 1e-5;
        map.normal_in_world[i] = [(v[0] / norm) as f32, (v[1] / norm) as f32, (v[2] / norm) as f32];
        map.mask[i] = true;
    }
    Ok(map)
}

econ_engine::params! {
    /// Params of `normal.single`.
    pub struct SingleNormalParams {
        /// ONNX file of a front normal model with input `[1,3,H,W]` (normalised RGB) and output `[1,3,h,w]`.
        model: FilePath = FilePath(".econ/models/sapiens_normal.onnx".into()),
        /// Per-channel mean subtracted after ToTensor, in 0…255 units (Sapiens').
        mean_255: [f32; 3] = [123.5, 116.5, 103.5],
        /// Per-channel standard deviation, in 0…255 units (Sapiens').
        std_255: [f32; 3] = [58.5, 57.0, 57.5],
        /// Path of libonnxruntime.so (1.24.x); used unless the runtime was already initialised.
        onnxruntime: String = DEFAULT_LIBRARY_PATH.into(),
        /// Execution provider: `cpu` or `cuda`.
        provider: String = "cpu".into(),
    }
}

impl Params for SingleNormalParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut problems = check_model_file("model", &self.model, SINGLE_NORMAL_HOWTO);
        for (c, s) in self.std_255.iter().enumerate() {
            if !(s.is_finite() && *s > 0.0) {
                problems.push(ParamProblem::new(format!("std_255[{c}]"), "must be finite and positive"));
            }
        }
        for (c, m) in self.mean_255.iter().enumerate() {
            if !m.is_finite() {
                problems.push(ParamProblem::new(format!("mean_255[{c}]"), "must be finite"));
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

/// `normal.single`: a front-only normal model (Sapiens-style) replacing ECON's front map.
pub struct SingleNormalNode;

impl Node for SingleNormalNode {
    const KIND: &'static str = "normal.single";
    const VERSION: u32 = 1;
    const DOC: &'static str = "A front-only normal model such as Sapiens (§4.4): PIL-bilinear resize to the model's \
input size, Normalize(mean, std), output resized back bilinearly, n/(‖n‖+1e-5), zero outside the mask. Wire its \
output in place of normal.econ's front map (ECON keeps netB's back map).";
    type Params = SingleNormalParams;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<Image>("image", "RGB(A) image, values in [0, 1] (the crop the normals are wanted on)"),
            PortSpec::optional::<Mask>("mask", "foreground; normals are zero outside (default: alpha, else all)"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<NormalMap>("normal_front", "front normals, world frame (x right, y up, z toward the viewer)")]
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &SingleNormalParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        ctx.progress(0.0, "loading the front normal model");
        let model = common::load(ctx, &params.onnxruntime, &params.model, &params.provider)?;
        let image = inputs.get::<Image>("image")?;
        let mask = person_mask(image, inputs.get_optional::<Mask>("mask")?)?;
        ctx.check_cancelled()?;
        ctx.progress(0.2, "predicting front normals");
        let settings = SingleNormalSettings { mean_255: params.mean_255, std_255: params.std_255 };
        let map = predict_single_normals(&model, image, &mask, &settings)?;
        Ok(Outputs::new().with("normal_front", map))
    }
}
