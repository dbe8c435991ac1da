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

/// One named float32 array of an `.npz` archive.
pub struct NpzArray<'a> {
    pub name: &'a str,
    pub shape: Vec<u64>,
    pub data: &'a [f32],
}

/// Writes an `.npz` (a zip of `.npy` members, deflated) that `numpy.load` reads.
pub fn write_npz_f32(path: &Path, arrays: &[NpzArray<'_>]) -> Result<(), ExportError> {
    let io = |e: std::io::Error| ExportError::io(path, e);
    let zip_err = |e: zip::result::ZipError| ExportError::Other(format!("cannot write {}: {e}", path.display()));
    let mut zip = zip::ZipWriter::new(create(path)?);
    for a in arrays {
        let mut npy = Vec::new();
        let mut writer = npyz::WriteOptions::new().default_dtype().shape(&a.shape).writer(&mut npy).begin_nd().map_err(io)?;
        writer.extend(a.data.iter().copied()).map_err(io)?;
        writer.finish().map_err(io)?;
        zip.start_file(format!("{}.npy", a.name), zip::write::SimpleFileOptions::default()).map_err(zip_err)?;
        zip.write_all(&npy).map_err(io)?;
    }
    zip.finish().map_err(zip_err)?.flush().map_err(io)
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
    let fortran_order = npy.order() == npyz::Order::Fortran;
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
    Ok((shape.clone(), to_c_order(data, &shape, fortran_order)))
}

/// Reorders column-major (Fortran-order) data into row-major order for the same shape.
fn to_c_order(data: Vec<f64>, shape: &[u64], fortran_order: bool) -> Vec<f64> {
    if !fortran_order || shape.len() < 2 {
        return data;
    }
    let dims: Vec<usize> = shape.iter().map(|&d| d as usize).collect();
    let mut out = vec![0.0; data.len()];
    let mut index = vec![0usize; dims.len()];
    for value in &data {
        // `index` walks the array with the first axis fastest (Fortran order).
        let mut c_offset = 0;
        for (axis, &i) in index.iter().enumerate() {
            c_offset = c_offset * dims[axis] + i;
        }
        out[c_offset] = *value;
        for axis in 0..dims.len() {
            index[axis] += 1;
            if index[axis] < dims[axis] {
                break;
            }
            index[axis] = 0;
        }
    }
    out
}

/// Binary glTF 2.0 (`.glb`) with one triangle primitive: POSITION, NORMAL and COLOR_0
/// (RGBA8, normalised) when present, u32 indices. For Blender and three.js users.
pub fn write_glb(path: &Path, mesh: &Mesh) -> Result<(), ExportError> {
    let mut bin: Vec<u8> = Vec::new();
    let mut views = Vec::new();
    let mut accessors = Vec::new();
    let mut attributes = serde_json::Map::new();
    let n = mesh.positions.len();
    let mut push_view = |bin: &mut Vec<u8>, bytes: &[u8], target: u32| -> usize {
        while bin.len() % 4 != 0 {
            bin.push(0);
        }
        views.push(serde_json::json!({"buffer": 0, "byteOffset": bin.len(), "byteLength": bytes.len(), "target": target}));
        bin.extend_from_slice(bytes);
        views.len() - 1
    };
    let floats = |v: &[[f32; 3]]| -> Vec<u8> { v.iter().flatten().flat_map(|x| x.to_le_bytes()).collect() };
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for p in &mesh.positions {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    if n == 0 {
        (lo, hi) = ([0.0; 3], [0.0; 3]);
    }
    const ARRAY_BUFFER: u32 = 34962;
    const ELEMENT_ARRAY_BUFFER: u32 = 34963;
    let view = push_view(&mut bin, &floats(&mesh.positions), ARRAY_BUFFER);
    accessors.push(serde_json::json!({"bufferView": view, "componentType": 5126, "count": n, "type": "VEC3", "min": lo, "max": hi}));
    attributes.insert("POSITION".into(), (accessors.len() - 1).into());
    if let Some(normals) = &mesh.normals {
        let view = push_view(&mut bin, &floats(normals), ARRAY_BUFFER);
        accessors.push(serde_json::json!({"bufferView": view, "componentType": 5126, "count": n, "type": "VEC3"}));
        attributes.insert("NORMAL".into(), (accessors.len() - 1).into());
    }
    if let Some(colors) = &mesh.colors {
        let rgba: Vec<u8> = colors.iter().flat_map(|c| [c[0], c[1], c[2], 255]).collect();
        let view = push_view(&mut bin, &rgba, ARRAY_BUFFER);
        accessors.push(serde_json::json!({"bufferView": view, "componentType": 5121, "normalized": true, "count": n, "type": "VEC4"}));
        attributes.insert("COLOR_0".into(), (accessors.len() - 1).into());
    }
    let mut primitive = serde_json::json!({"attributes": attributes, "mode": 4});
    if !mesh.triangles.is_empty() {
        let indices: Vec<u8> = mesh.triangles.iter().flatten().flat_map(|i| i.to_le_bytes()).collect();
        let view = push_view(&mut bin, &indices, ELEMENT_ARRAY_BUFFER);
        accessors.push(serde_json::json!({"bufferView": view, "componentType": 5125, "count": mesh.triangles.len() * 3, "type": "SCALAR"}));
        primitive["indices"] = (accessors.len() - 1).into();
    } else {
        primitive["mode"] = 0.into();
    }
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let json = serde_json::json!({
        "asset": {"version": "2.0", "generator": "econ"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [primitive]}],
        "buffers": [{"byteLength": bin.len()}],
        "bufferViews": views,
        "accessors": accessors,
    });
    let mut json_bytes = serde_json::to_vec(&json).map_err(|e| ExportError::Other(e.to_string()))?;
    while json_bytes.len() % 4 != 0 {
        json_bytes.push(b' ');
    }
    let total = 12 + 8 + json_bytes.len() + 8 + bin.len();
    let mut w = create(path)?;
    let io = |e| ExportError::io(path, e);
    for word in [0x4654_6C67u32, 2, total as u32, json_bytes.len() as u32, 0x4E4F_534A] {
        w.write_all(&word.to_le_bytes()).map_err(io)?;
    }
    w.write_all(&json_bytes).map_err(io)?;
    for word in [bin.len() as u32, 0x004E_4942] {
        w.write_all(&word.to_le_bytes()).map_err(io)?;
    }
    w.write_all(&bin).map_err(io)?;
    w.flush().map_err(io)
}

#[cfg(test)]
mod tests {
    use super::to_c_order;

    #[test]
    fn npz_archives_hold_each_array_as_an_npy_member() {
        let path = std::env::temp_dir().join(format!("econ-npz-{}.npz", std::process::id()));
        let values = [1.0f32, 2.0, 3.0, 4.0];
        super::write_npz_f32(&path, &[super::NpzArray { name: "depth", shape: vec![2, 2], data: &values }]).unwrap();
        let mut archive = zip::ZipArchive::new(std::fs::File::open(&path).unwrap()).unwrap();
        let mut member = archive.by_name("depth.npy").unwrap();
        let mut bytes = Vec::new();
        std::io::Read::read_to_end(&mut member, &mut bytes).unwrap();
        let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
        assert_eq!(npy.shape(), &[2, 2]);
        assert_eq!(npy.into_vec::<f32>().unwrap(), values);
        let _ = std::fs::remove_file(path);
    }

    #[test]
    fn fortran_order_npy_data_is_reordered_to_row_major() {
        // A 2×3 array [[0, 1, 2], [3, 4, 5]] stored column-major is 0 3 1 4 2 5.
        let column_major = vec![0.0, 3.0, 1.0, 4.0, 2.0, 5.0];
        assert_eq!(to_c_order(column_major, &[2, 3], true), [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(to_c_order(vec![1.0, 2.0], &[2], true), [1.0, 2.0]);
    }
}
