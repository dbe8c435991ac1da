//! Writers (and a few readers) for standard files: OBJ, PLY, PNG, NPY.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use econ_engine::ExportError;
use npyz::WriterBuilder;

use crate::Mesh;

fn create(path: &Path) -> Result<BufWriter<File>, ExportError> {
    File::create(path).map(BufWriter::new).map_err(|e| ExportError::io(path, e))
}

/// Wavefront OBJ with `v` (and `vn` when normals exist); faces are 1-based.
pub fn write_obj(path: &Path, mesh: &Mesh) -> Result<(), ExportError> {
    let mut w = create(path)?;
    let io = |e| ExportError::io(path, e);
    for (i, p) in mesh.positions.iter().enumerate() {
        match &mesh.colors {
            Some(c) => {
                let c = c[i];
                writeln!(w, "v {} {} {} {} {} {}", p[0], p[1], p[2], c[0] as f32 / 255.0, c[1] as f32 / 255.0, c[2] as f32 / 255.0)
            }
            None => writeln!(w, "v {} {} {}", p[0], p[1], p[2]),
        }
        .map_err(io)?;
    }
    if let Some(normals) = &mesh.normals {
        for n in normals {
            writeln!(w, "vn {} {} {}", n[0], n[1], n[2]).map_err(io)?;
        }
        for t in &mesh.triangles {
            let (a, b, c) = (t[0] + 1, t[1] + 1, t[2] + 1);
            writeln!(w, "f {a}//{a} {b}//{b} {c}//{c}").map_err(io)?;
        }
    } else {
        for t in &mesh.triangles {
            writeln!(w, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1).map_err(io)?;
        }
    }
    w.flush().map_err(io)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlyEncoding {
    Ascii,
    BinaryLittleEndian,
}

/// PLY with float x y z, optional nx ny nz and uchar red green blue, and int vertex_indices.
pub fn write_ply(path: &Path, mesh: &Mesh, encoding: PlyEncoding) -> Result<(), ExportError> {
    let mut w = create(path)?;
    let io = |e| ExportError::io(path, e);
    let fmt = match encoding {
        PlyEncoding::Ascii => "ascii",
        PlyEncoding::BinaryLittleEndian => "binary_little_endian",
    };
    let mut header = format!("ply\nformat {fmt} 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\n", mesh.positions.len());
    if mesh.normals.is_some() {
        header += "property float nx\nproperty float ny\nproperty float nz\n";
    }
    if mesh.colors.is_some() {
        header += "property uchar red\nproperty uchar green\nproperty uchar blue\n";
    }
    if !mesh.triangles.is_empty() {
        header += &format!("element face {}\nproperty list uchar int vertex_indices\n", mesh.triangles.len());
    }
    header += "end_header\n";
    w.write_all(header.as_bytes()).map_err(io)?;
    for i in 0..mesh.positions.len() {
        let p = mesh.positions[i];
        let n = mesh.normals.as_ref().map(|n| n[i]);
        let c = mesh.colors.as_ref().map(|c| c[i]);
        match encoding {
            PlyEncoding::Ascii => {
                let mut line = format!("{} {} {}", p[0], p[1], p[2]);
                if let Some(n) = n {
                    line += &format!(" {} {} {}", n[0], n[1], n[2]);
                }
                if let Some(c) = c {
                    line += &format!(" {} {} {}", c[0], c[1], c[2]);
                }
                writeln!(w, "{line}").map_err(io)?;
            }
            PlyEncoding::BinaryLittleEndian => {
                for v in p.iter().chain(n.iter().flatten()) {
                    w.write_all(&v.to_le_bytes()).map_err(io)?;
                }
                if let Some(c) = c {
                    w.write_all(&c).map_err(io)?;
                }
            }
        }
    }
    for t in &mesh.triangles {
        match encoding {
            PlyEncoding::Ascii => writeln!(w, "3 {} {} {}", t[0], t[1], t[2]).map_err(io)?,
            PlyEncoding::BinaryLittleEndian => {
                w.write_all(&[3u8]).map_err(io)?;
                for v in t {
                    w.write_all(&(*v as i32).to_le_bytes()).map_err(io)?;
                }
            }
        }
    }
    w.flush().map_err(io)
}

fn to_u8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}
fn to_u16(v: f32) -> u16 {
    (v.clamp(0.0, 1.0) * 65535.0).round() as u16
}

fn color_type(channels: u32, sixteen: bool) -> Result<image::ExtendedColorType, ExportError> {
    use image::ExtendedColorType as C;
    Ok(match (channels, sixteen) {
        (1, false) => C::L8,
        (3, false) => C::Rgb8,
        (4, false) => C::Rgba8,
        (1, true) => C::L16,
        (3, true) => C::Rgb16,
        (4, true) => C::Rgba16,
        _ => return Err(ExportError::Other(format!("cannot write a {channels}-channel PNG"))),
    })
}

/// 8-bit PNG from values in [0, 1].
pub fn write_png_u8(path: &Path, width: u32, height: u32, channels: u32, data: &[f32]) -> Result<(), ExportError> {
    let bytes: Vec<u8> = data.iter().map(|&v| to_u8(v)).collect();
    image::save_buffer(path, &bytes, width, height, color_type(channels, false)?)
        .map_err(|e| ExportError::Other(format!("cannot write {}: {e}", path.display())))
}

/// 16-bit PNG from values in [0, 1].
pub fn write_png_u16(path: &Path, width: u32, height: u32, channels: u32, data: &[f32]) -> Result<(), ExportError> {
    // image expects native-endian u16 samples as bytes for 16-bit buffers.
    let bytes: Vec<u8> = data.iter().flat_map(|&v| to_u16(v).to_ne_bytes()).collect();
    image::save_buffer(path, &bytes, width, height, color_type(channels, true)?)
        .map_err(|e| ExportError::Other(format!("cannot write {}: {e}", path.display())))
}

fn write_npy<T: npyz::Serialize + npyz::AutoSerialize + Copy>(path: &Path, shape: &[u64], data: &[T]) -> Result<(), ExportError> {
    let file = create(path)?;
    let mut writer = npyz::WriteOptions::new()
        .default_dtype()
        .shape(shape)
        .writer(file)
        .begin_nd()
        .map_err(|e| ExportError::io(path, e))?;
    writer.extend(data.iter().copied()).map_err(|e| ExportError::io(path, e))?;
    writer.finish().map_err(|e| ExportError::io(path, e))
}

pub fn write_npy_f32(path: &Path, shape: &[u64], data: &[f32]) -> Result<(), ExportError> {
    write_npy(path, shape, data)
}

pub fn write_npy_f64(path: &Path, shape: &[u64], data: &[f64]) -> Result<(), ExportError> {
    write_npy(path, shape, data)
}

/// Reads a float32/float64 `.npy` as f64 with its shape.
pub fn read_npy_f64(path: &Path) -> Result<(Vec<u64>, Vec<f64>), String> {
    let bytes = std::fs::read(path).map_err(|e| e.to_string())?;
    let npy = npyz::NpyFile::new(&bytes[..]).map_err(|e| e.to_string())?;
    let shape = npy.shape().to_vec();
    let dtype = npy.dtype();
    let data: Vec<f64> = match dtype {
        npyz::DType::Plain(t) if t.type_char() == npyz::TypeChar::Float && t.size_field() == 8 => {
            npy.into_vec::<f64>().map_err(|e| e.to_string())?
        }
        npyz::DType::Plain(t) if t.type_char() == npyz::TypeChar::Float && t.size_field() == 4 => {
            npy.into_vec::<f32>().map_err(|e| e.to_string())?.into_iter().map(|v| v as f64).collect()
        }
        other => return Err(format!("unsupported npy dtype {}", other.descr())),
    };
    Ok((shape, data))
}
