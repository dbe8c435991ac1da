//! Photo input (econ-reference §2.2–2.4): the square letterbox of a photo, the person box from a
//! mask, and the 512² crop that centres the box with its longer side at 90 %, keeping the
//! affine from photo pixels to crop pixels so that results can be pasted back.

use econ_engine::{Inputs, Node, NodeContext, NodeError, Outputs, ParamProblem, Params, PortSpec};
use econ_types::{Image, Mask, Metrics};

/// A 2-D affine map of pixel coordinates (x = column, y = row, pixel centres at integers):
/// `[x', y'] = [[a, b], [d, e]]·[x, y] + [c, f]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Affine2 {
    pub a: f64,
    pub b: f64,
    pub c: f64,
    pub d: f64,
    pub e: f64,
    pub f: f64,
}

impl Affine2 {
    /// `p ↦ scale·(p − from_centre) + to_centre` (kornia's `get_affine_matrix2d` without rotation).
    pub fn scale_about(scale: f64, from_centre: [f64; 2], to_centre: [f64; 2]) -> Self {
        Affine2 {
            a: scale,
            b: 0.0,
            c: to_centre[0] - scale * from_centre[0],
            d: 0.0,
            e: scale,
            f: to_centre[1] - scale * from_centre[1],
        }
    }
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        [self.a * p[0] + self.b * p[1] + self.c, self.d * p[0] + self.e * p[1] + self.f]
    }
    /// `self ∘ first`: first `first`, then `self`.
    pub fn after(&self, first: &Affine2) -> Affine2 {
        Affine2 {
            a: self.a * first.a + self.b * first.d,
            b: self.a * first.b + self.b * first.e,
            c: self.a * first.c + self.b * first.f + self.c,
            d: self.d * first.a + self.e * first.d,
            e: self.d * first.b + self.e * first.e,
            f: self.d * first.c + self.e * first.f + self.f,
        }
    }
    pub fn inverse(&self) -> Option<Affine2> {
        let det = self.a * self.e - self.b * self.d;
        if det == 0.0 || !det.is_finite() {
            return None;
        }
        let (a, b, d, e) = (self.e / det, -self.b / det, -self.d / det, self.a / det);
        Some(Affine2 { a, b, c: -(a * self.c + b * self.f), d, e, f: -(d * self.c + e * self.f) })
    }
}

/// §2.2: `p_sq = s1·(p − (W/2, H/2)) + (S/2, S/2)`, `s1 = min(S/W, S/H)` (ECON: S = 1024).
pub fn square_from_photo(width: u32, height: u32, square_px: u32) -> Affine2 {
    let s = square_px as f64;
    let scale = (s / width as f64).min(s / height as f64);
    Affine2::scale_about(scale, [width as f64 / 2.0, height as f64 / 2.0], [s / 2.0, s / 2.0])
}

/// A box `[x1, y1, x2, y2]` in pixel coordinates.
pub type PixelBox = [f64; 4];

/// §2.4: `p_crop = s2·(p − box centre) + (C/2, C/2)`, `s2 = fill·min(C/w, C/h)` (ECON: C = 512,
/// fill 0.9), so the box is centred and its longer side fills `fill` of the crop.
pub fn crop_from_square(person_box: PixelBox, crop_px: u32, fill: f64) -> Affine2 {
    let c = crop_px as f64;
    let (w, h) = ((person_box[2] - person_box[0]).max(1.0), (person_box[3] - person_box[1]).max(1.0));
    let scale = fill * (c / w).min(c / h);
    let centre = [(person_box[0] + person_box[2]) / 2.0, (person_box[1] + person_box[3]) / 2.0];
    Affine2::scale_about(scale, centre, [c / 2.0, c / 2.0])
}

/// The box around a mask's pixels, edges included (`[min col, min row, max col + 1, max row + 1]`
/// in the pixel-edge convention of a detector's box), or `None` for an empty mask.
pub fn mask_box(mask: &Mask) -> Option<PixelBox> {
    let (mut x1, mut y1, mut x2, mut y2) = (u32::MAX, u32::MAX, 0u32, 0u32);
    for (p, &inside) in mask.data.iter().enumerate() {
        if inside {
            let (x, y) = (p as u32 % mask.width, p as u32 / mask.width);
            x1 = x1.min(x);
            y1 = y1.min(y);
            x2 = x2.max(x + 1);
            y2 = y2.max(y + 1);
        }
    }
    (x1 <= x2 && x1 != u32::MAX).then(|| [x1 as f64, y1 as f64, x2 as f64, y2 as f64])
}

/// Warps `values` (`channels` interleaved, `width × height`) to a `out_w × out_h` grid with
/// `out_from_in`: bilinear, zeros outside (kornia `warp_affine`, align_corners, zero padding).
pub fn warp_bilinear(
    values: &[f32],
    width: u32,
    height: u32,
    channels: usize,
    out_from_in: &Affine2,
    out_w: u32,
    out_h: u32,
) -> Option<Vec<f32>> {
    let in_from_out = out_from_in.inverse()?;
    let (w, h) = (width as i64, height as i64);
    let mut out = vec![0.0f32; out_w as usize * out_h as usize * channels];
    for y in 0..out_h as usize {
        for x in 0..out_w as usize {
            let [sx, sy] = in_from_out.apply([x as f64, y as f64]);
            let (x0, y0) = (sx.floor(), sy.floor());
            let (fx, fy) = (sx - x0, sy - y0);
            let (x0, y0) = (x0 as i64, y0 as i64);
            let target = &mut out[(y * out_w as usize + x) * channels..][..channels];
            for (dy, wy) in [(0, 1.0 - fy), (1, fy)] {
                for (dx, wx) in [(0, 1.0 - fx), (1, fx)] {
                    let (px, py) = (x0 + dx, y0 + dy);
                    let weight = wx * wy;
                    if weight == 0.0 || px < 0 || py < 0 || px >= w || py >= h {
                        continue;
                    }
                    let source = &values[(py as usize * width as usize + px as usize) * channels..][..channels];
                    for (t, s) in target.iter_mut().zip(source) {
                        *t += (weight * *s as f64) as f32;
                    }
                }
            }
        }
    }
    Some(out)
}

/// What [`crop_person`] produces.
#[derive(Debug, Clone, PartialEq)]
pub struct PersonCrop {
    /// RGBA crop: the photo's RGB, alpha = the crop mask.
    pub image: Image,
    pub mask: Mask,
    /// Photo pixel → crop pixel.
    pub crop_from_photo: Affine2,
    pub person_box_in_square: PixelBox,
}

/// §2.2–2.4: letterbox to `square_px`, the person box from the letterboxed mask, the crop.
pub fn crop_person(
    image: &Image,
    mask: &Mask,
    square_px: u32,
    crop_px: u32,
    fill: f64,
) -> Result<PersonCrop, NodeError> {
    if mask.width != image.width || mask.height != image.height {
        return Err(NodeError::invalid(format!(
            "mask is {}×{} but the photo is {}×{}",
            mask.width, mask.height, image.width, image.height
        )));
    }
    let square_from = square_from_photo(image.width, image.height, square_px);
    let mask_values: Vec<f32> = mask.data.iter().map(|&m| if m { 1.0 } else { 0.0 }).collect();
    let singular = || NodeError::invalid("the crop transform is singular");
    let square_mask = warp_bilinear(&mask_values, mask.width, mask.height, 1, &square_from, square_px, square_px)
        .ok_or_else(singular)?;
    let square_mask =
        Mask { width: square_px, height: square_px, data: square_mask.iter().map(|&v| v > 0.5).collect() };
    let person_box = mask_box(&square_mask).ok_or_else(|| NodeError::invalid("the person mask is empty"))?;
    let crop_from = crop_from_square(person_box, crop_px, fill).after(&square_from);
    let rgb = crate::common::rgb_of(image)?;
    let mut rgba: Vec<f32> = Vec::with_capacity(rgb.len() * 4);
    for (p, &m) in rgb.iter().zip(&mask_values) {
        rgba.extend_from_slice(&[p[0], p[1], p[2], m]);
    }
    let crop = warp_bilinear(&rgba, image.width, image.height, 4, &crop_from, crop_px, crop_px).ok_or_else(singular)?;
    let crop_mask = Mask { width: crop_px, height: crop_px, data: crop.chunks_exact(4).map(|p| p[3] > 0.5).collect() };
    let mut data = crop;
    for (p, &m) in data.chunks_exact_mut(4).zip(&crop_mask.data) {
        p[3] = if m { 1.0 } else { 0.0 };
    }
    Ok(PersonCrop {
        image: Image { width: crop_px, height: crop_px, channels: 4, data },
        mask: crop_mask,
        crop_from_photo: crop_from,
        person_box_in_square: person_box,
    })
}

econ_engine::params! {
    /// Params of `image.crop_person`.
    pub struct CropPersonParams {
        /// Side of the square letterbox the box is found in (ECON: 1024).
        square_px: u32 = 1024,
        /// Side of the crop (ECON: 512; the normal nets need 512).
        crop_px: u32 = 512,
        /// Fraction of the crop the box's longer side fills (ECON: 0.9).
        fill: f64 = 0.9,
    }
}

impl Params for CropPersonParams {
    fn validate(&self) -> Vec<ParamProblem> {
        let mut problems = Vec::new();
        for (field, px) in [("square_px", self.square_px), ("crop_px", self.crop_px)] {
            if !(16..=8192).contains(&px) {
                problems.push(ParamProblem::new(field, "must be in 16..=8192"));
            }
        }
        if !(self.fill.is_finite() && self.fill > 0.0 && self.fill <= 1.0) {
            problems.push(ParamProblem::new("fill", "must be in (0, 1]"));
        }
        problems
    }
}

/// `image.crop_person`: ECON's photo preprocessing up to the person crop.
pub struct CropPersonNode;

impl Node for CropPersonNode {
    const KIND: &'static str = "image.crop_person";
    const VERSION: u32 = 1;
    const DOC: &'static str = "ECON's photo preprocessing (§2.2–2.4): letterbox to a square (1024), the person box from \
the mask (a user mask file, the photo's alpha, or segment.onnx's output), and the crop (512²) centring the box with its \
longer side at 90 %; one bilinear warp photo → crop (ECON warps twice). Outputs the RGBA crop (alpha = mask), the mask \
and the photo → crop affine (`crop_from_photo_{a..f}`: x' = a·x + b·y + c, y' = d·x + e·y + f, pixel centres at integers).";
    type Params = CropPersonParams;
    fn inputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<Image>("image", "the photo, RGB(A), any size"),
            PortSpec::optional::<Mask>("mask", "person mask of the photo (default: alpha > 0.5)"),
        ]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![
            PortSpec::required::<Image>("image", "RGBA crop, alpha = the person mask"),
            PortSpec::required::<Mask>("mask", "person mask of the crop"),
            PortSpec::required::<Metrics>("crop", "photo → crop affine, person box in the square, photo size"),
        ]
    }
    fn run(&self, _ctx: &NodeContext<'_>, params: &CropPersonParams, inputs: &Inputs) -> Result<Outputs, NodeError> {
        let image = inputs.get::<Image>("image")?;
        let mask = match inputs.get_optional::<Mask>("mask")? {
            Some(mask) => mask.clone(),
            None if image.channels == 4 => Mask {
                width: image.width,
                height: image.height,
                data: image.data.chunks_exact(4).map(|p| p[3] > 0.5).collect(),
            },
            None => {
                return Err(NodeError::invalid(
                    "no person mask: connect `mask` (load.mask or segment.onnx) or give a photo with alpha",
                ));
            }
        };
        let crop = crop_person(image, &mask, params.square_px, params.crop_px, params.fill)?;
        let mut info = Metrics::default();
        let m = crop.crop_from_photo;
        for (name, value) in [("a", m.a), ("b", m.b), ("c", m.c), ("d", m.d), ("e", m.e), ("f", m.f)] {
            info.insert(&format!("crop_from_photo_{name}"), value);
        }
        for (name, value) in ["x1", "y1", "x2", "y2"].iter().zip(crop.person_box_in_square) {
            info.insert(&format!("box_in_square_{name}"), value);
        }
        info.insert("photo_width", image.width as f64);
        info.insert("photo_height", image.height as f64);
        Ok(Outputs::new().with("image", crop.image).with("mask", crop.mask).with("crop", info))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wide_photo_is_letterboxed_and_the_box_fills_ninety_percent_of_the_crop() {
        // 200×100 photo, person = columns 120..140, rows 20..80 (60 px tall).
        let (w, h) = (200u32, 100u32);
        let mut mask = Mask { width: w, height: h, data: vec![false; (w * h) as usize] };
        for y in 20..80 {
            for x in 120..140 {
                mask.data[(y * w + x) as usize] = true;
            }
        }
        let image = Image { width: w, height: h, channels: 3, data: vec![0.5; (w * h * 3) as usize] };
        let crop = crop_person(&image, &mask, 400, 128, 0.9).unwrap();
        // Letterbox: s1 = min(400/200, 400/100) = 2, rows shifted by 100.
        assert_eq!(square_from_photo(w, h, 400).apply([100.0, 50.0]), [200.0, 200.0]);
        let b = crop.person_box_in_square;
        assert!((b[3] - b[1] - 120.0).abs() <= 2.0, "box height {}", b[3] - b[1]);
        let rows: Vec<usize> = (0..128).filter(|&y| (0..128).any(|x| crop.mask.data[y * 128 + x])).collect();
        let height = rows.len() as f64;
        assert!((height - 0.9 * 128.0).abs() <= 2.0, "person is {height} rows of 128");
        let centre = (rows[0] + rows[rows.len() - 1]) as f64 / 2.0;
        assert!((centre - 63.5).abs() <= 1.0, "centred at row {centre}");
        // The affine maps the person's photo centre to the crop centre.
        let c = crop.crop_from_photo.apply([129.5, 49.5]);
        assert!((c[0] - 63.5).abs() < 1.5 && (c[1] - 63.5).abs() < 1.5, "{c:?}");
        assert!(crop.image.data.chunks_exact(4).zip(&crop.mask.data).all(|(p, &m)| p[3] == if m { 1.0 } else { 0.0 }));
    }

    #[test]
    fn affine_inverse_and_composition_round_trip() {
        let m = Affine2::scale_about(1.7, [3.0, -2.0], [10.0, 20.0]);
        let n = Affine2 { a: 0.5, b: 0.2, c: 1.0, d: -0.1, e: 2.0, f: -3.0 };
        let p = [4.25, -7.5];
        let q = m.after(&n).apply(p);
        let back = n.inverse().unwrap().apply(m.inverse().unwrap().apply(q));
        assert!((back[0] - p[0]).abs() < 1e-12 && (back[1] - p[1]).abs() < 1e-12);
    }
}
