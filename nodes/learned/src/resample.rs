//! Image resampling that reproduces the libraries ECON's preprocessing calls: Pillow's 8-bit
//! convolution resize (BILINEAR, LANCZOS; separable, horizontal pass first, 22-bit fixed
//! point, clipped to u8 after each pass) and PyTorch's `F.interpolate(mode="bilinear",
//! align_corners=False)` on float maps.

/// A Pillow resampling filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PilFilter {
    /// Triangle filter, support 1.
    Bilinear,
    /// Lanczos-3 windowed sinc, support 3.
    Lanczos,
}

impl PilFilter {
    fn support(self) -> f64 {
        match self {
            PilFilter::Bilinear => 1.0,
            PilFilter::Lanczos => 3.0,
        }
    }
    fn weight(self, x: f64) -> f64 {
        match self {
            PilFilter::Bilinear => {
                let x = x.abs();
                if x < 1.0 { 1.0 - x } else { 0.0 }
            }
            PilFilter::Lanczos => {
                if (-3.0..3.0).contains(&x) { sinc(x) * sinc(x / 3.0) } else { 0.0 }
            }
        }
    }
}

fn sinc(x: f64) -> f64 {
    if x == 0.0 {
        1.0
    } else {
        let px = x * std::f64::consts::PI;
        px.sin() / px
    }
}

const PRECISION_BITS: u32 = 32 - 8 - 2;

/// Per output sample: first input index and fixed-point weights.
struct Taps {
    first: Vec<usize>,
    weights: Vec<Vec<i32>>,
}

fn taps(in_size: usize, out_size: usize, filter: PilFilter) -> Taps {
    let scale = in_size as f64 / out_size as f64;
    let filter_scale = scale.max(1.0);
    let support = filter.support() * filter_scale;
    let mut first = Vec::with_capacity(out_size);
    let mut weights = Vec::with_capacity(out_size);
    for out_idx in 0..out_size {
        let center = (out_idx as f64 + 0.5) * scale;
        // C casts truncate toward zero.
        let x_min = ((center - support + 0.5) as i64).max(0) as usize;
        let x_max = ((center + support + 0.5) as i64).min(in_size as i64) as usize;
        let mut k: Vec<f64> = (x_min..x_max)
            .map(|x| filter.weight((x as f64 - center + 0.5) / filter_scale))
            .collect();
        let total: f64 = k.iter().sum();
        if total != 0.0 {
            for w in &mut k {
                *w /= total;
            }
        }
        let fixed = k
            .iter()
            .map(|&w| {
                let v = w * (1u32 << PRECISION_BITS) as f64;
                (if w < 0.0 { v - 0.5 } else { v + 0.5 }) as i32
            })
            .collect();
        first.push(x_min);
        weights.push(fixed);
    }
    Taps { first, weights }
}

fn clip8(acc: i64) -> u8 {
    (acc >> PRECISION_BITS).clamp(0, 255) as u8
}

/// Pillow's `Image.resize((out_width, out_height), filter)` of an 8-bit image with
/// `channels` interleaved channels.
pub fn pil_resize_u8(
    pixels: &[u8],
    width: usize,
    height: usize,
    channels: usize,
    out_width: usize,
    out_height: usize,
    filter: PilFilter,
) -> Vec<u8> {
    let rounding = 1i64 << (PRECISION_BITS - 1);
    // Horizontal pass (only when the width changes, as Pillow).
    let horizontal: Vec<u8> = if out_width != width {
        let t = taps(width, out_width, filter);
        let mut out = vec![0u8; out_width * height * channels];
        for row in 0..height {
            for (x, (&x0, w)) in t.first.iter().zip(&t.weights).enumerate() {
                for c in 0..channels {
                    let mut acc = rounding;
                    for (i, &wi) in w.iter().enumerate() {
                        acc += pixels[(row * width + x0 + i) * channels + c] as i64 * wi as i64;
                    }
                    out[(row * out_width + x) * channels + c] = clip8(acc);
                }
            }
        }
        out
    } else {
        pixels.to_vec()
    };
    if out_height == height {
        return horizontal;
    }
    let t = taps(height, out_height, filter);
    let mut out = vec![0u8; out_width * out_height * channels];
    for (y, (&y0, w)) in t.first.iter().zip(&t.weights).enumerate() {
        for x in 0..out_width {
            for c in 0..channels {
                let mut acc = rounding;
                for (i, &wi) in w.iter().enumerate() {
                    acc += horizontal[((y0 + i) * out_width + x) * channels + c] as i64 * wi as i64;
                }
                out[(y * out_width + x) * channels + c] = clip8(acc);
            }
        }
    }
    out
}

/// PyTorch `F.interpolate(x, (out_height, out_width), mode="bilinear", align_corners=False)`
/// of a planar `[channels, height, width]` map, computed in f64.
pub fn torch_bilinear_planar(
    planes: &[f32],
    channels: usize,
    height: usize,
    width: usize,
    out_height: usize,
    out_width: usize,
) -> Vec<f64> {
    fn axis(n_out: usize, n_in: usize) -> Vec<(usize, usize, f64)> {
        let scale = n_in as f64 / n_out as f64;
        (0..n_out)
            .map(|o| {
                let src = ((o as f64 + 0.5) * scale - 0.5).max(0.0);
                let i0 = (src.floor() as usize).min(n_in - 1);
                let i1 = (i0 + 1).min(n_in - 1);
                (i0, i1, src - i0 as f64)
            })
            .collect()
    }
    let rows = axis(out_height, height);
    let cols = axis(out_width, width);
    let mut out = vec![0.0f64; channels * out_height * out_width];
    for c in 0..channels {
        let plane = &planes[c * height * width..(c + 1) * height * width];
        for (y, &(y0, y1, fy)) in rows.iter().enumerate() {
            for (x, &(x0, x1, fx)) in cols.iter().enumerate() {
                let at = |r: usize, q: usize| plane[r * width + q] as f64;
                let top = at(y0, x0) * (1.0 - fx) + at(y0, x1) * fx;
                let bottom = at(y1, x0) * (1.0 - fx) + at(y1, x1) * fx;
                out[(c * out_height + y) * out_width + x] = top * (1.0 - fy) + bottom * fy;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resizing_to_the_same_size_returns_the_input() {
        let pixels: Vec<u8> = (0..48).map(|v| (v * 5) as u8).collect();
        assert_eq!(pil_resize_u8(&pixels, 4, 4, 3, 4, 4, PilFilter::Lanczos), pixels);
    }

    #[test]
    fn a_constant_image_stays_constant_under_both_filters() {
        // Normalised weights sum to 2^22 up to rounding of each tap (≤ 0.5 each), far below
        // one grey level, so a constant image maps to itself exactly.
        let pixels = vec![77u8; 37 * 23];
        for filter in [PilFilter::Bilinear, PilFilter::Lanczos] {
            let out = pil_resize_u8(&pixels, 37, 23, 1, 16, 50, filter);
            assert!(out.iter().all(|&v| v == 77), "{filter:?}");
        }
    }

    #[test]
    fn torch_bilinear_upsampling_by_two_matches_hand_values() {
        // 1×2 → 1×4, align_corners=False: source coords −0.25→0, 0.25, 0.75, 1.25→clamped.
        let out = torch_bilinear_planar(&[0.0, 4.0], 1, 1, 2, 1, 4);
        assert_eq!(out, vec![0.0, 1.0, 3.0, 4.0]);
    }
}
