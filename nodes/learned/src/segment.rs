//! Person segmentation with a U²-Net-style ONNX model (rembg's `u2net.onnx` signature) and
//! ECON's pre/post-processing (§2.5): LANCZOS to the model size, `/max`, ImageNet
//! normalisation; first output min-max normalised to u8, LANCZOS back; morphological opening,
//! Gaussian blur, threshold; then only the largest blob is kept (`remove_floats`).

use econ_engine::{FilePath, Inputs, Node, NodeContext, NodeError, Outputs, ParamProblem, Params, PortSpec};
use econ_types::{Image, Mask};

use crate::common::{self, check_library, check_model_file, check_provider, node_error};
use crate::resample::{PilFilter, pil_resize_u8};
use crate::runtime::{DEFAULT_LIBRARY_PATH, OnnxModel, TensorF32};

/// How to get the segmentation model.
pub const U2NET_HOWTO: &str = "download rembg's u2net.onnx (e.g. `python3 -m pip install rembg` and run it once; it caches \
~/.u2net/u2net.onnx) and copy it to .econ/models/u2net.onnx, or give a mask file or the image's alpha instead";

/// Every intermediate of one segmentation, for checking against the reference.
#[derive(Debug, Clone)]
pub struct Segmentation {
    /// The model's first output at its own resolution (row-major).
    pub prediction: Vec<f32>,
    /// Min-max normalised prediction as u8, resized back to the image (rembg's mask).
    pub soft_u8: Vec<u8>,
    /// The final mask after post-processing and `remove_floats`.
    pub mask: Mask,
}

/// Settings of [`segment_person`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentSettings {
    /// rembg's `post_process_mask` (opening, blur, threshold); ECON sets it.
    pub post_process: bool,
    /// ECON's `remove_floats`: keep the largest blob only.
    pub keep_largest_blob: bool,
}

const IMAGENET_MEAN: [f64; 3] = [0.485, 0.456, 0.406];
const IMAGENET_STD: [f64; 3] = [0.229, 0.224, 0.225];

/// Runs the whole §2.5 segmentation on an RGB(A) image (alpha ignored).
pub fn segment_person(model: &OnnxModel, image: &Image, settings: SegmentSettings) -> Result<Segmentation, NodeError> {
    let shape = model.static_input_shape(0).map_err(node_error)?;
    if shape.len() != 4 || shape[0] != 1 || shape[1] != 3 {
        return Err(NodeError::invalid(format!("model {} input shape {shape:?} is not [1, 3, H, W]", model.path())));
    }
    let (model_h, model_w) = (shape[2], shape[3]);
    let (width, height) = (image.width as usize, image.height as usize);
    let rgb = common::rgb_u8_of(image)?;
    let small = pil_resize_u8(&rgb, width, height, 3, model_w, model_h, PilFilter::Lanczos);
    let max_value = small.iter().copied().max().unwrap_or(0) as f64;
    if max_value == 0.0 {
        return Err(NodeError::invalid("the image is black; nothing to segment"));
    }
    let n_small = model_h * model_w;
    let mut input = vec![0.0f32; 3 * n_small];
    for i in 0..n_small {
        for c in 0..3 {
            input[c * n_small + i] = ((small[i * 3 + c] as f64 / max_value - IMAGENET_MEAN[c]) / IMAGENET_STD[c]) as f32;
        }
    }
    let name = model.inputs()[0].name.clone();
    let outputs = model.run(vec![(name.as_str(), TensorF32::new(shape.clone(), input))]).map_err(node_error)?;
    let first = outputs.into_iter().next().ok_or_else(|| NodeError::failed("the segmentation model returned no output"))?;
    if first.values.len() < n_small || first.shape.iter().product::<usize>() % n_small != 0 {
        return Err(NodeError::invalid(format!("segmentation output shape {:?} has no {model_h}×{model_w} map", first.shape)));
    }
    let prediction = first.values[..n_small].to_vec();
    let (lo, hi) = prediction.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    let span = hi - lo;
    // numpy: ((pred − mi)/(ma − mi) · 255).astype(uint8) truncates; a flat map gives NaN → 0.
    let normalised_u8: Vec<u8> =
        prediction.iter().map(|&v| if span > 0.0 { (((v - lo) / span) * 255.0) as u8 } else { 0 }).collect();
    let soft_u8 = pil_resize_u8(&normalised_u8, model_w, model_h, 1, width, height, PilFilter::Lanczos);
    let mut binary: Vec<u8> = if settings.post_process {
        let opened = dilate_cross(&erode_cross(&soft_u8, width, height), width, height);
        let blurred = gaussian_5x5_sigma2(&opened, width, height);
        blurred.iter().map(|&v| if v < 127 { 0 } else { 255 }).collect()
    } else {
        soft_u8.iter().map(|&v| if v < 127 { 0 } else { 255 }).collect()
    };
    if settings.keep_largest_blob {
        binary = keep_largest_blob(&binary, width, height);
    }
    let mask = Mask { width: image.width, height: image.height, data: binary.iter().map(|&v| v != 0).collect() };
    Ok(Segmentation { prediction, soft_u8, mask })
}

/// The 4-neighbour cross: OpenCV's 3×3 `MORPH_ELLIPSE`.
const CROSS: [(i64, i64); 5] = [(0, 0), (-1, 0), (1, 0), (0, -1), (0, 1)];

fn morph(values: &[u8], width: usize, height: usize, take_min: bool) -> Vec<u8> {
    let mut out = vec![0u8; values.len()];
    for r in 0..height {
        for c in 0..width {
            let mut acc = if take_min { u8::MAX } else { u8::MIN };
            for (dr, dc) in CROSS {
                let (rr, cc) = (r as i64 + dr, c as i64 + dc);
                // OpenCV's default morphology border never changes the result.
                if rr < 0 || cc < 0 || rr >= height as i64 || cc >= width as i64 {
                    continue;
                }
                let v = values[rr as usize * width + cc as usize];
                acc = if take_min { acc.min(v) } else { acc.max(v) };
            }
            out[r * width + c] = acc;
        }
    }
    out
}

fn erode_cross(values: &[u8], width: usize, height: usize) -> Vec<u8> {
    morph(values, width, height, true)
}

fn dilate_cross(values: &[u8], width: usize, height: usize) -> Vec<u8> {
    morph(values, width, height, false)
}

/// OpenCV `GaussianBlur(ksize 5×5, σ = 2)` with `BORDER_REFLECT_101`, computed in f64 and
/// rounded (OpenCV's 8-bit path is fixed point; results differ by at most one grey level).
fn gaussian_5x5_sigma2(values: &[u8], width: usize, height: usize) -> Vec<u8> {
    let raw: Vec<f64> = (-2..=2).map(|i: i32| (-(i * i) as f64 / (2.0 * 4.0)).exp()).collect();
    let total: f64 = raw.iter().sum();
    let k: Vec<f64> = raw.iter().map(|v| v / total).collect();
    let reflect = |i: i64, n: usize| -> usize {
        let n = n as i64;
        if n == 1 {
            return 0;
        }
        let mut i = i;
        while i < 0 || i >= n {
            i = if i < 0 { -i } else { 2 * (n - 1) - i };
        }
        i as usize
    };
    let mut rows = vec![0.0f64; values.len()];
    for r in 0..height {
        for c in 0..width {
            rows[r * width + c] =
                (0..5).map(|t| k[t] * values[r * width + reflect(c as i64 + t as i64 - 2, width)] as f64).sum();
        }
    }
    let mut out = vec![0u8; values.len()];
    for r in 0..height {
        for c in 0..width {
            let v: f64 = (0..5).map(|t| k[t] * rows[reflect(r as i64 + t as i64 - 2, height) * width + c]).sum();
            out[r * width + c] = v.round().clamp(0.0, 255.0) as u8;
        }
    }
    out
}

/// ECON's `remove_floats`: the largest 8-connected foreground blob, without the pixels that
/// border its holes (OpenCV fills the hole contours, which run along those pixels, with 0).
pub fn keep_largest_blob(binary: &[u8], width: usize, height: usize) -> Vec<u8> {
    let n = width * height;
    let mut label = vec![u32::MAX; n];
    let mut best = (0usize, u32::MAX);
    let mut stack = Vec::new();
    let mut next_label = 0u32;
    for start in 0..n {
        if binary[start] == 0 || label[start] != u32::MAX {
            continue;
        }
        let mut size = 0usize;
        label[start] = next_label;
        stack.push(start);
        while let Some(p) = stack.pop() {
            size += 1;
            let (r, c) = ((p / width) as i64, (p % width) as i64);
            for dr in -1..=1 {
                for dc in -1..=1 {
                    let (rr, cc) = (r + dr, c + dc);
                    if rr < 0 || cc < 0 || rr >= height as i64 || cc >= width as i64 {
                        continue;
                    }
                    let q = rr as usize * width + cc as usize;
                    if binary[q] != 0 && label[q] == u32::MAX {
                        label[q] = next_label;
                        stack.push(q);
                    }
                }
            }
        }
        if size > best.0 {
            best = (size, next_label);
        }
        next_label += 1;
    }
    let mut out = vec![0u8; n];
    if best.1 == u32::MAX {
        return out;
    }
    let blob: Vec<bool> = label.iter().map(|&l| l == best.1).collect();
    // Background reachable from the border (4-connected) is outside; the rest is hole.
    let mut outside = vec![false; n];
    for p in 0..n {
        let (r, c) = (p / width, p % width);
        if (r == 0 || c == 0 || r == height - 1 || c == width - 1) && !blob[p] && !outside[p] {
            outside[p] = true;
            stack.push(p);
            while let Some(q) = stack.pop() {
                let (qr, qc) = ((q / width) as i64, (q % width) as i64);
                for (dr, dc) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                    let (rr, cc) = (qr + dr, qc + dc);
                    if rr < 0 || cc < 0 || rr >= height as i64 || cc >= width as i64 {
                        continue;
                    }
                    let s = rr as usize * width + cc as usize;
                    if !blob[s] && !outside[s] {
                        outside[s] = true;
                        stack.push(s);
                    }
                }
            }
        }
    }
    for p in 0..n {
        if !blob[p] {
            continue;
        }
        let (r, c) = ((p / width) as i64, (p % width) as i64);
        let borders_hole = [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)].iter().any(|(dr, dc)| {
            let (rr, cc) = (r + dr, c + dc);
            rr >= 0 && cc >= 0 && rr < height as i64 && cc < width as i64 && {
                let s = rr as usize * width + cc as usize;
                !blob[s] && !outside[s]
            }
        });
        if !borders_hole {
            out[p] = 1;
        }
    }
    out
}

econ_engine::params! {
    /// Params of `segment.onnx`.
    pub struct SegmentParams {
        /// U²-Net-style ONNX model (rembg's u2net.onnx): input `[1,3,320,320]`, first output `[1,1,320,320]`.
        model: FilePath = FilePath(".econ/models/u2net.onnx".into()),
        /// rembg's post_process_mask: 3×3 opening, Gaussian 5×5 σ=2, threshold 127 (ECON: on).
        post_process: bool = true,
        /// ECON's remove_floats: keep only the largest blob.
        keep_largest_blob: bool = true,
        /// Path of libonnxruntime.so (1.24.x); used unless the runtime was already initialised.
        onnxruntime: String = DEFAULT_LIBRARY_PATH.into(),
        /// Execution provider: `cpu` or `cuda`.
        provider: String = "cpu".into(),
    }
}

impl Params for SegmentParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut problems = check_model_file("model", &self.model, U2NET_HOWTO);
        problems.extend(check_library("onnxruntime", &self.onnxruntime));
        problems.extend(check_provider("provider", &self.provider));
        problems
    }
    fn input_files(&self) -> Vec<(&'static str, &FilePath)> {
        vec![("model", &self.model)]
    }
}

/// `segment.onnx`: person mask of a crop with a U²-Net-style model.
pub struct SegmentNode;

impl Node for SegmentNode {
    const KIND: &'static str = "segment.onnx";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Person mask with a U²-Net-style ONNX model and ECON's rembg pre/post-processing (§2.5): \
LANCZOS to the model size, /max, ImageNet mean/std; first output min-max to u8, LANCZOS back; opening, Gaussian \
blur, threshold 127; largest blob only.";
    type Params = SegmentParams;
    fn inputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Image>("image", "RGB(A) crop, values in [0, 1]; alpha is ignored")]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Mask>("mask", "person mask, true inside")]
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &SegmentParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        ctx.progress(0.0, "loading the segmentation model");
        let model = common::load(ctx, &params.onnxruntime, &params.model, &params.provider)?;
        ctx.check_cancelled()?;
        ctx.progress(0.3, "segmenting");
        let settings = SegmentSettings { post_process: params.post_process, keep_largest_blob: params.keep_largest_blob };
        let result = segment_person(&model, inputs.get::<Image>("image")?, settings)?;
        if result.mask.n_inside() == 0 {
            return Err(NodeError::invalid("the segmentation found no person in the image"));
        }
        Ok(Outputs::new().with("mask", result.mask))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_largest_blob_survives_and_a_hole_keeps_its_border_cleared() {
        // 7×5: a 4×5 blob with a one-pixel hole at (2, 2) and a single-pixel float at (0, 6).
        #[rustfmt::skip]
        let binary: Vec<u8> = vec![
            1, 1, 1, 1, 0, 0, 1,
            1, 1, 1, 1, 0, 0, 0,
            1, 1, 0, 1, 0, 0, 0,
            1, 1, 1, 1, 0, 0, 0,
            1, 1, 1, 1, 0, 0, 0,
        ];
        let out = keep_largest_blob(&binary, 7, 5);
        assert_eq!(out[6], 0, "the float is removed");
        assert_eq!(out[2 * 7 + 2], 0, "the hole stays empty");
        for p in [7 + 2, 2 * 7 + 1, 2 * 7 + 3, 3 * 7 + 2] {
            assert_eq!(out[p], 0, "hole border pixel {p} is cleared like OpenCV's filled hole contour");
        }
        assert_eq!(out.iter().filter(|&&v| v != 0).count(), 19 - 4);
    }

    #[test]
    fn opening_removes_a_one_pixel_speck_but_keeps_a_block() {
        let mut values = vec![0u8; 10 * 10];
        values[2 * 10 + 2] = 255;
        for r in 5..9 {
            for c in 5..9 {
                values[r * 10 + c] = 255;
            }
        }
        let opened = dilate_cross(&erode_cross(&values, 10, 10), 10, 10);
        assert_eq!(opened[2 * 10 + 2], 0);
        assert_eq!(opened[6 * 10 + 6], 255);
    }
}
