//! Cameras, voxel grids and metric tables.

use std::collections::BTreeMap;
use std::path::Path;

use econ_engine::{ArtifactType, DecodeError, Decoder, Encoder, ExportError};

use crate::artifact_boilerplate;
use crate::io::write_npy_f32;

/// How a camera projects.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Projection {
    /// ECON's crop camera: the image covers world `[-half_extent, half_extent]²` in x/y.
    Orthographic { half_extent: f32 },
    /// OpenCV pinhole intrinsics in pixels (x right, y down, z forward in the camera frame).
    Perspective { fx: f32, fy: f32, cx: f32, cy: f32 },
}

/// Which way a camera looks (see the crate docs for the back-view mirroring).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    Front,
    Back,
}

/// An image-forming camera: resolution and projection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    pub projection: Projection,
}

impl Camera {
    pub fn orthographic(resolution: u32) -> Self {
        Camera { width: resolution, height: resolution, projection: Projection::Orthographic { half_extent: 1.0 } }
    }
    fn encode_payload(&self, out: &mut Encoder) {
        out.u32(self.width);
        out.u32(self.height);
        match self.projection {
            Projection::Orthographic { half_extent } => {
                out.u8(0);
                out.f32(half_extent);
            }
            Projection::Perspective { fx, fy, cx, cy } => {
                out.u8(1);
                for v in [fx, fy, cx, cy] {
                    out.f32(v);
                }
            }
        }
    }
    fn export_to(&self, path: &Path, format: &str) -> Result<(), ExportError> {
        match format {
            "json" => {
                let v = match self.projection {
                    Projection::Orthographic { half_extent } => serde_json::json!({
                        "width": self.width, "height": self.height, "projection": "orthographic", "half_extent": half_extent}),
                    Projection::Perspective { fx, fy, cx, cy } => serde_json::json!({
                        "width": self.width, "height": self.height, "projection": "perspective",
                        "fx": fx, "fy": fy, "cx": cx, "cy": cy}),
                };
                std::fs::write(path, serde_json::to_string_pretty(&v).unwrap()).map_err(|e| ExportError::io(path, e))
            }
            _ => Err(ExportError::unsupported::<Self>(format)),
        }
    }
}

impl ArtifactType for Camera {
    const TYPE_NAME: &'static str = "camera";
    const DOC: &'static str = "resolution and projection (orthographic crop or OpenCV pinhole)";
    const EXPORT_FORMATS: &'static [&'static str] = &["json"];
    fn decode(d: &mut Decoder<'_>) -> Result<Self, DecodeError> {
        let (width, height) = (d.u32()?, d.u32()?);
        let projection = match d.u8()? {
            0 => Projection::Orthographic { half_extent: d.f32()? },
            1 => Projection::Perspective { fx: d.f32()?, fy: d.f32()?, cx: d.f32()?, cy: d.f32()? },
            k => return Err(DecodeError::Invalid(format!("projection {k}"))),
        };
        Ok(Camera { width, height, projection })
    }
}
artifact_boilerplate!(Camera);

/// A dense scalar grid over an axis-aligned world box; value `(ix, iy, iz)` sits at
/// `min + (i + 0.5)·(max − min)/dims` (cell centres), stored with x fastest.
#[derive(Debug, Clone, PartialEq)]
pub struct VoxelGrid {
    pub dims: [u32; 3],
    pub min: [f32; 3],
    pub max: [f32; 3],
    pub values: Vec<f32>,
}

impl VoxelGrid {
    pub fn index(&self, ix: u32, iy: u32, iz: u32) -> usize {
        ((iz * self.dims[1] + iy) * self.dims[0] + ix) as usize
    }
    fn encode_payload(&self, out: &mut Encoder) {
        for v in self.dims {
            out.u32(v);
        }
        for v in self.min.iter().chain(&self.max) {
            out.f32(*v);
        }
        out.f32s(&self.values);
    }
    fn export_to(&self, path: &Path, format: &str) -> Result<(), ExportError> {
        match format {
            "npy" => write_npy_f32(path, &[self.dims[2] as u64, self.dims[1] as u64, self.dims[0] as u64], &self.values),
            _ => Err(ExportError::unsupported::<Self>(format)),
        }
    }
}

impl ArtifactType for VoxelGrid {
    const TYPE_NAME: &'static str = "voxel_grid";
    const DOC: &'static str = "dense scalar grid over a world box, cell-centred, x fastest";
    const EXPORT_FORMATS: &'static [&'static str] = &["npy"];
    fn decode(d: &mut Decoder<'_>) -> Result<Self, DecodeError> {
        let dims = [d.u32()?, d.u32()?, d.u32()?];
        let min = [d.f32()?, d.f32()?, d.f32()?];
        let max = [d.f32()?, d.f32()?, d.f32()?];
        let values = d.f32s()?;
        if values.len() != dims.iter().map(|&x| x as usize).product::<usize>() {
            return Err(DecodeError::Invalid("voxel grid size mismatch".into()));
        }
        Ok(VoxelGrid { dims, min, max, values })
    }
}
artifact_boilerplate!(VoxelGrid);

/// Named scalar results (errors in the unit their name says: `chamfer_cm`, `secs`, …).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Metrics {
    pub values: BTreeMap<String, f64>,
}

impl Metrics {
    pub fn insert(&mut self, name: &str, value: f64) {
        self.values.insert(name.to_string(), value);
    }
    fn encode_payload(&self, out: &mut Encoder) {
        out.u64(self.values.len() as u64);
        for (k, v) in &self.values {
            out.str(k);
            out.f64(*v);
        }
    }
    fn export_to(&self, path: &Path, format: &str) -> Result<(), ExportError> {
        let text = match format {
            "json" => {
                let map: serde_json::Map<String, serde_json::Value> = self
                    .values
                    .iter()
                    .map(|(k, v)| (k.clone(), serde_json::Number::from_f64(*v).map_or(serde_json::Value::Null, Into::into)))
                    .collect();
                serde_json::to_string_pretty(&map).unwrap() + "\n"
            }
            "csv" => {
                let mut s = String::from("name,value\n");
                for (k, v) in &self.values {
                    s += &format!("{k},{v}\n");
                }
                s
            }
            _ => return Err(ExportError::unsupported::<Self>(format)),
        };
        std::fs::write(path, text).map_err(|e| ExportError::io(path, e))
    }
}

impl ArtifactType for Metrics {
    const TYPE_NAME: &'static str = "metrics";
    const DOC: &'static str = "named scalar results; units in the names (chamfer_cm, p2s_cm, secs)";
    const EXPORT_FORMATS: &'static [&'static str] = &["json", "csv"];
    fn decode(d: &mut Decoder<'_>) -> Result<Self, DecodeError> {
        let n = d.u64()? as usize;
        let mut values = BTreeMap::new();
        for _ in 0..n {
            let k = d.str()?;
            values.insert(k, d.f64()?);
        }
        Ok(Metrics { values })
    }
}
artifact_boilerplate!(Metrics, |m: &Metrics| m.values.iter().map(|(k, v)| (k.clone(), *v)).collect());
