//! Pixel grids: images, masks, normal maps, depth maps and face-index maps. Row-major, row 0
//! at the top, on the front camera's pixel grid (back views are mirrored onto it).

use std::path::Path;

use econ_engine::{ArtifactType, DecodeError, Decoder, Encoder, ExportError};

use crate::artifact_boilerplate;
use crate::io::{write_npy_f32, write_png_u16, write_png_u8};

fn check_len(what: &str, len: usize, width: u32, height: u32, per_pixel: usize) -> Result<(), DecodeError> {
    if len != width as usize * height as usize * per_pixel {
        return Err(DecodeError::Invalid(format!("{what}: {len} values for {width}×{height}")));
    }
    Ok(())
}

/// An image with `channels` interleaved channels (1 grey, 3 RGB, 4 RGBA), values in [0, 1].
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub channels: u32,
    pub data: Vec<f32>,
}

impl Image {
    pub fn new(width: u32, height: u32, channels: u32) -> Self {
        Image { width, height, channels, data: vec![0.0; (width * height * channels) as usize] }
    }
    pub fn pixel(&self, row: u32, col: u32) -> &[f32] {
        let c = self.channels as usize;
        let i = (row * self.width + col) as usize * c;
        &self.data[i..i + c]
    }
    fn encode_payload(&self, out: &mut Encoder) {
        out.u32(self.width);
        out.u32(self.height);
        out.u32(self.channels);
        out.f32s(&self.data);
    }
    fn export_to(&self, path: &Path, format: &str) -> Result<(), ExportError> {
        match format {
            "png" => write_png_u8(path, self.width, self.height, self.channels, &self.data),
            "png16" => write_png_u16(path, self.width, self.height, self.channels, &self.data),
            "npy" => write_npy_f32(path, &[self.height as u64, self.width as u64, self.channels as u64], &self.data),
            _ => Err(ExportError::unsupported::<Self>(format)),
        }
    }
}

impl ArtifactType for Image {
    const TYPE_NAME: &'static str = "image";
    const DOC: &'static str = "image, interleaved channels in [0, 1], row 0 at the top";
    const EXPORT_FORMATS: &'static [&'static str] = &["png", "png16", "npy"];
    fn decode(d: &mut Decoder<'_>) -> Result<Self, DecodeError> {
        let (width, height, channels) = (d.u32()?, d.u32()?, d.u32()?);
        let data = d.f32s()?;
        check_len("image", data.len(), width, height, channels as usize)?;
        Ok(Image { width, height, channels, data })
    }
}
artifact_boilerplate!(Image);

/// A binary mask (true = inside).
#[derive(Debug, Clone, PartialEq)]
pub struct Mask {
    pub width: u32,
    pub height: u32,
    pub data: Vec<bool>,
}

impl Mask {
    pub fn new(width: u32, height: u32) -> Self {
        Mask { width, height, data: vec![false; (width * height) as usize] }
    }
    pub fn get(&self, row: u32, col: u32) -> bool {
        self.data[(row * self.width + col) as usize]
    }
    pub fn n_inside(&self) -> usize {
        self.data.iter().filter(|&&b| b).count()
    }
    fn encode_payload(&self, out: &mut Encoder) {
        out.u32(self.width);
        out.u32(self.height);
        out.bytes(&self.data.iter().map(|&b| b as u8).collect::<Vec<_>>());
    }
    fn export_to(&self, path: &Path, format: &str) -> Result<(), ExportError> {
        let values: Vec<f32> = self.data.iter().map(|&b| b as u8 as f32).collect();
        match format {
            "png" => write_png_u8(path, self.width, self.height, 1, &values),
            "npy" => write_npy_f32(path, &[self.height as u64, self.width as u64], &values),
            _ => Err(ExportError::unsupported::<Self>(format)),
        }
    }
}

impl ArtifactType for Mask {
    const TYPE_NAME: &'static str = "mask";
    const DOC: &'static str = "binary mask, true inside, row 0 at the top";
    const EXPORT_FORMATS: &'static [&'static str] = &["png", "npy"];
    fn decode(d: &mut Decoder<'_>) -> Result<Self, DecodeError> {
        let (width, height) = (d.u32()?, d.u32()?);
        let bytes = d.bytes()?;
        check_len("mask", bytes.len(), width, height, 1)?;
        Ok(Mask { width, height, data: bytes.into_iter().map(|b| b != 0).collect() })
    }
}
artifact_boilerplate!(Mask);

/// World-frame unit normals per pixel, defined where `mask` is true (zero elsewhere).
/// Back-view maps are mirrored horizontally onto the front grid.
#[derive(Debug, Clone, PartialEq)]
pub struct NormalMap {
    pub width: u32,
    pub height: u32,
    pub normal_in_world: Vec<[f32; 3]>,
    pub mask: Vec<bool>,
}

impl NormalMap {
    pub fn new(width: u32, height: u32) -> Self {
        let n = (width * height) as usize;
        NormalMap { width, height, normal_in_world: vec![[0.0; 3]; n], mask: vec![false; n] }
    }
    pub fn mask(&self) -> Mask {
        Mask { width: self.width, height: self.height, data: self.mask.clone() }
    }
    fn encode_payload(&self, out: &mut Encoder) {
        out.u32(self.width);
        out.u32(self.height);
        out.vec3s(&self.normal_in_world);
        out.bytes(&self.mask.iter().map(|&b| b as u8).collect::<Vec<_>>());
    }
    /// Colour encoding `(n + 1) / 2`, background mid-grey, as ECON's renders.
    pub fn to_rgb(&self) -> Vec<f32> {
        let mut rgb = Vec::with_capacity(self.normal_in_world.len() * 3);
        for (n, &m) in self.normal_in_world.iter().zip(&self.mask) {
            for c in n {
                rgb.push(if m { (c + 1.0) * 0.5 } else { 0.5 });
            }
        }
        rgb
    }
    fn export_to(&self, path: &Path, format: &str) -> Result<(), ExportError> {
        match format {
            "png" => write_png_u8(path, self.width, self.height, 3, &self.to_rgb()),
            "png16" => write_png_u16(path, self.width, self.height, 3, &self.to_rgb()),
            "npy" => {
                let flat: Vec<f32> = self
                    .normal_in_world
                    .iter()
                    .zip(&self.mask)
                    .flat_map(|(n, &m)| if m { *n } else { [f32::NAN; 3] })
                    .collect();
                write_npy_f32(path, &[self.height as u64, self.width as u64, 3], &flat)
            }
            _ => Err(ExportError::unsupported::<Self>(format)),
        }
    }
}

impl ArtifactType for NormalMap {
    const TYPE_NAME: &'static str = "normal_map";
    const DOC: &'static str = "world-frame unit normals per pixel with a mask; back views mirrored onto the front grid";
    const EXPORT_FORMATS: &'static [&'static str] = &["png", "png16", "npy"];
    fn decode(d: &mut Decoder<'_>) -> Result<Self, DecodeError> {
        let (width, height) = (d.u32()?, d.u32()?);
        let normal_in_world = d.vec3s()?;
        let mask = d.bytes()?;
        check_len("normal map", normal_in_world.len(), width, height, 1)?;
        check_len("normal map mask", mask.len(), width, height, 1)?;
        Ok(NormalMap { width, height, normal_in_world, mask: mask.into_iter().map(|b| b != 0).collect() })
    }
}
artifact_boilerplate!(NormalMap);

/// What the values of a [`DepthMap`] mean.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum DepthKind {
    /// World Z in world units (larger = closer to the front camera).
    WorldZ,
    /// Distance along the viewing axis in pixel units, growing away from the camera
    /// (BiNI's and the d-BiNI file graphs' convention).
    AxialPx,
    /// Perspective depth, known only up to a global scale.
    PerspectiveUpToScale,
}

impl DepthKind {
    fn code(self) -> u8 {
        match self {
            DepthKind::WorldZ => 0,
            DepthKind::AxialPx => 1,
            DepthKind::PerspectiveUpToScale => 2,
        }
    }
}

/// Per-pixel depth, NaN where undefined.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthMap {
    pub width: u32,
    pub height: u32,
    pub kind: DepthKind,
    pub depth: Vec<f32>,
}

impl DepthMap {
    pub fn new(width: u32, height: u32, kind: DepthKind) -> Self {
        DepthMap { width, height, kind, depth: vec![f32::NAN; (width * height) as usize] }
    }
    pub fn mask(&self) -> Mask {
        Mask { width: self.width, height: self.height, data: self.depth.iter().map(|d| !d.is_nan()).collect() }
    }
    fn encode_payload(&self, out: &mut Encoder) {
        out.u32(self.width);
        out.u32(self.height);
        out.u8(self.kind.code());
        out.f32s(&self.depth);
    }
    fn export_to(&self, path: &Path, format: &str) -> Result<(), ExportError> {
        match format {
            "npz" => crate::io::write_npz_f32(
                path,
                &[crate::io::NpzArray { name: "depth", shape: vec![self.height as u64, self.width as u64], data: &self.depth }],
            ),
            "npy" => {
                let d64: Vec<f64> = self.depth.iter().map(|&d| d as f64).collect();
                crate::io::write_npy_f64(path, &[self.height as u64, self.width as u64], &d64)
            }
            "png16" | "png" => {
                // Normalised to the finite range, background 0; for looking at, not for data.
                let (lo, hi) = self
                    .depth
                    .iter()
                    .filter(|d| d.is_finite())
                    .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &d| (lo.min(d), hi.max(d)));
                let span = (hi - lo).max(1e-12);
                let v: Vec<f32> =
                    self.depth.iter().map(|&d| if d.is_finite() { 0.1 + 0.9 * (d - lo) / span } else { 0.0 }).collect();
                if format == "png" {
                    write_png_u8(path, self.width, self.height, 1, &v)
                } else {
                    write_png_u16(path, self.width, self.height, 1, &v)
                }
            }
            _ => Err(ExportError::unsupported::<Self>(format)),
        }
    }
}

impl ArtifactType for DepthMap {
    const TYPE_NAME: &'static str = "depth_map";
    const DOC: &'static str = "per-pixel depth (meaning in `kind`: world Z, axial pixels, or perspective up to scale), NaN outside";
    const EXPORT_FORMATS: &'static [&'static str] = &["npy", "npz", "png16", "png"];
    fn decode(d: &mut Decoder<'_>) -> Result<Self, DecodeError> {
        let (width, height) = (d.u32()?, d.u32()?);
        let kind = match d.u8()? {
            0 => DepthKind::WorldZ,
            1 => DepthKind::AxialPx,
            2 => DepthKind::PerspectiveUpToScale,
            k => return Err(DecodeError::Invalid(format!("depth kind {k}"))),
        };
        let depth = d.f32s()?;
        check_len("depth map", depth.len(), width, height, 1)?;
        Ok(DepthMap { width, height, kind, depth })
    }
}
artifact_boilerplate!(DepthMap);

/// Index of the mesh triangle seen at each pixel, `u32::MAX` for background.
#[derive(Debug, Clone, PartialEq)]
pub struct FaceIndexMap {
    pub width: u32,
    pub height: u32,
    pub face: Vec<u32>,
}

impl FaceIndexMap {
    pub const BACKGROUND: u32 = u32::MAX;
    fn encode_payload(&self, out: &mut Encoder) {
        out.u32(self.width);
        out.u32(self.height);
        out.u32s(&self.face);
    }
    fn export_to(&self, path: &Path, format: &str) -> Result<(), ExportError> {
        match format {
            "npy" => {
                let v: Vec<f32> = self.face.iter().map(|&f| if f == Self::BACKGROUND { -1.0 } else { f as f32 }).collect();
                write_npy_f32(path, &[self.height as u64, self.width as u64], &v)
            }
            _ => Err(ExportError::unsupported::<Self>(format)),
        }
    }
}

impl ArtifactType for FaceIndexMap {
    const TYPE_NAME: &'static str = "face_index_map";
    const DOC: &'static str = "triangle index per pixel, u32::MAX = background";
    const EXPORT_FORMATS: &'static [&'static str] = &["npy"];
    fn decode(d: &mut Decoder<'_>) -> Result<Self, DecodeError> {
        let (width, height) = (d.u32()?, d.u32()?);
        let face = d.u32s()?;
        check_len("face index map", face.len(), width, height, 1)?;
        Ok(FaceIndexMap { width, height, face })
    }
}
artifact_boilerplate!(FaceIndexMap);
