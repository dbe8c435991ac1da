//! Artifacts: the immutable typed values that flow between nodes, their binary blob framing,
//! and the little-endian codec artifact types use to encode themselves.
//!
//! The engine knows artifacts only through the [`Artifact`] trait: a type name, an encoding and
//! exporters. The concrete types (meshes, maps, …) live in node crates and are registered
//! explicitly, like nodes.

use std::any::Any;
use std::fmt;
use std::path::Path;

/// A value that flows along a graph edge. Artifacts are immutable once produced.
pub trait Artifact: Any + Send + Sync + fmt::Debug {
    /// The registered type name (`"mesh"`, `"normal_map"`, …).
    fn type_name(&self) -> &'static str;
    /// Appends the canonical binary encoding (payload only; the engine adds framing).
    fn encode(&self, out: &mut Encoder);
    /// Writes the artifact to a standard file format named by `format` (an extension such as
    /// `"ply"`, one of the type's [`ArtifactType::EXPORT_FORMATS`]).
    fn export(&self, path: &Path, format: &str) -> Result<(), ExportError>;
    fn as_any(&self) -> &dyn Any;
    /// Named scalars this artifact holds (metric tables), collected by sweeps into columns.
    fn scalars(&self) -> Vec<(String, f64)> {
        Vec::new()
    }
}

/// The static side of an artifact type, used for registration and decoding.
pub trait ArtifactType: Artifact + Sized {
    const TYPE_NAME: &'static str;
    /// One line: what the artifact holds, with its frame and units.
    const DOC: &'static str;
    /// File formats `export` understands; the first is the default extension.
    const EXPORT_FORMATS: &'static [&'static str];
    fn decode(decoder: &mut Decoder<'_>) -> Result<Self, DecodeError>;
}

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("cannot write {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("format `{format}` is not supported for `{type_name}` (supported: {supported})")]
    UnsupportedFormat { type_name: &'static str, format: String, supported: String },
    #[error("{0}")]
    Other(String),
}

impl ExportError {
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        ExportError::Io { path: path.display().to_string(), source }
    }
    pub fn unsupported<T: ArtifactType>(format: &str) -> Self {
        ExportError::UnsupportedFormat {
            type_name: T::TYPE_NAME,
            format: format.to_string(),
            supported: T::EXPORT_FORMATS.join(", "),
        }
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DecodeError {
    #[error("blob is truncated (wanted {wanted} more bytes at offset {offset})")]
    Truncated { offset: usize, wanted: usize },
    #[error("blob is invalid: {0}")]
    Invalid(String),
}

/// Little-endian binary writer used by artifact encodings.
#[derive(Default)]
pub struct Encoder {
    pub bytes: Vec<u8>,
}

impl Encoder {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn u8(&mut self, v: u8) {
        self.bytes.push(v);
    }
    pub fn bool(&mut self, v: bool) {
        self.bytes.push(v as u8);
    }
    pub fn u32(&mut self, v: u32) {
        self.bytes.extend_from_slice(&v.to_le_bytes());
    }
    pub fn u64(&mut self, v: u64) {
        self.bytes.extend_from_slice(&v.to_le_bytes());
    }
    pub fn f32(&mut self, v: f32) {
        self.bytes.extend_from_slice(&v.to_le_bytes());
    }
    pub fn f64(&mut self, v: f64) {
        self.bytes.extend_from_slice(&v.to_le_bytes());
    }
    pub fn str(&mut self, v: &str) {
        self.u64(v.len() as u64);
        self.bytes.extend_from_slice(v.as_bytes());
    }
    pub fn bytes(&mut self, v: &[u8]) {
        self.u64(v.len() as u64);
        self.bytes.extend_from_slice(v);
    }
    pub fn f32s(&mut self, v: &[f32]) {
        self.u64(v.len() as u64);
        self.bytes.reserve(v.len() * 4);
        for x in v {
            self.bytes.extend_from_slice(&x.to_le_bytes());
        }
    }
    pub fn f64s(&mut self, v: &[f64]) {
        self.u64(v.len() as u64);
        self.bytes.reserve(v.len() * 8);
        for x in v {
            self.bytes.extend_from_slice(&x.to_le_bytes());
        }
    }
    pub fn u32s(&mut self, v: &[u32]) {
        self.u64(v.len() as u64);
        self.bytes.reserve(v.len() * 4);
        for x in v {
            self.bytes.extend_from_slice(&x.to_le_bytes());
        }
    }
    pub fn vec3s(&mut self, v: &[[f32; 3]]) {
        self.f32s(bytemuck_flat3(v));
    }
    pub fn tri_u32s(&mut self, v: &[[u32; 3]]) {
        self.u32s(bytemuck_flat3(v));
    }
}

fn bytemuck_flat3<T>(v: &[[T; 3]]) -> &[T] {
    // SAFETY: [T; 3] has the layout of three consecutive T with no padding.
    unsafe { std::slice::from_raw_parts(v.as_ptr() as *const T, v.len() * 3) }
}

/// Little-endian binary reader matching [`Encoder`]; every read is bounds-checked.
pub struct Decoder<'a> {
    bytes: &'a [u8],
    offset: usize,
}

impl<'a> Decoder<'a> {
    pub fn new(bytes: &'a [u8]) -> Self {
        Self { bytes, offset: 0 }
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], DecodeError> {
        if self.bytes.len() - self.offset < n {
            return Err(DecodeError::Truncated { offset: self.offset, wanted: n });
        }
        let s = &self.bytes[self.offset..self.offset + n];
        self.offset += n;
        Ok(s)
    }
    pub fn is_finished(&self) -> bool {
        self.offset == self.bytes.len()
    }
    pub fn u8(&mut self) -> Result<u8, DecodeError> {
        Ok(self.take(1)?[0])
    }
    pub fn bool(&mut self) -> Result<bool, DecodeError> {
        match self.u8()? {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(DecodeError::Invalid(format!("bool byte {v}"))),
        }
    }
    pub fn u32(&mut self) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    pub fn u64(&mut self) -> Result<u64, DecodeError> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    pub fn f32(&mut self) -> Result<f32, DecodeError> {
        Ok(f32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    pub fn f64(&mut self) -> Result<f64, DecodeError> {
        Ok(f64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    fn len(&mut self, elem_size: usize) -> Result<usize, DecodeError> {
        let n = self.u64()? as usize;
        if n.checked_mul(elem_size).is_none_or(|b| b > self.bytes.len() - self.offset) {
            return Err(DecodeError::Truncated { offset: self.offset, wanted: n.saturating_mul(elem_size) });
        }
        Ok(n)
    }
    pub fn str(&mut self) -> Result<String, DecodeError> {
        let n = self.len(1)?;
        String::from_utf8(self.take(n)?.to_vec()).map_err(|e| DecodeError::Invalid(e.to_string()))
    }
    pub fn bytes(&mut self) -> Result<Vec<u8>, DecodeError> {
        let n = self.len(1)?;
        Ok(self.take(n)?.to_vec())
    }
    pub fn f32s(&mut self) -> Result<Vec<f32>, DecodeError> {
        let n = self.len(4)?;
        Ok(self.take(n * 4)?.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect())
    }
    pub fn f64s(&mut self) -> Result<Vec<f64>, DecodeError> {
        let n = self.len(8)?;
        Ok(self.take(n * 8)?.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect())
    }
    pub fn u32s(&mut self) -> Result<Vec<u32>, DecodeError> {
        let n = self.len(4)?;
        Ok(self.take(n * 4)?.chunks_exact(4).map(|c| u32::from_le_bytes(c.try_into().unwrap())).collect())
    }
    pub fn vec3s(&mut self) -> Result<Vec<[f32; 3]>, DecodeError> {
        let flat = self.f32s()?;
        if flat.len() % 3 != 0 {
            return Err(DecodeError::Invalid("vec3 array length not a multiple of 3".into()));
        }
        Ok(flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
    }
    pub fn tri_u32s(&mut self) -> Result<Vec<[u32; 3]>, DecodeError> {
        let flat = self.u32s()?;
        if flat.len() % 3 != 0 {
            return Err(DecodeError::Invalid("triangle array length not a multiple of 3".into()));
        }
        Ok(flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
    }
}

/// Blob framing: magic, format version, type name, payload, blake3 checksum of all before it.
pub const BLOB_MAGIC: &[u8; 8] = b"ECONBLB\0";
pub const BLOB_FORMAT_VERSION: u32 = 1;

/// Frames an artifact's payload into a self-checking blob.
pub fn frame_blob(artifact: &dyn Artifact) -> Vec<u8> {
    let mut enc = Encoder::new();
    enc.bytes.extend_from_slice(BLOB_MAGIC);
    enc.u32(BLOB_FORMAT_VERSION);
    enc.str(artifact.type_name());
    let header_len = enc.bytes.len();
    enc.u64(0); // payload length placeholder
    let payload_start = enc.bytes.len();
    artifact.encode(&mut enc);
    let payload_len = (enc.bytes.len() - payload_start) as u64;
    enc.bytes[header_len..header_len + 8].copy_from_slice(&payload_len.to_le_bytes());
    let checksum = blake3::hash(&enc.bytes);
    enc.bytes.extend_from_slice(checksum.as_bytes());
    enc.bytes
}

/// Checks a blob's framing and returns (type name, payload).
pub fn unframe_blob(blob: &[u8]) -> Result<(String, &[u8]), DecodeError> {
    if blob.len() < BLOB_MAGIC.len() + 4 + 8 + 8 + 32 {
        return Err(DecodeError::Truncated { offset: 0, wanted: 60 });
    }
    let (body, checksum) = blob.split_at(blob.len() - 32);
    if blake3::hash(body).as_bytes() != checksum {
        return Err(DecodeError::Invalid("checksum mismatch".into()));
    }
    if &body[..8] != BLOB_MAGIC {
        return Err(DecodeError::Invalid("bad magic".into()));
    }
    let mut dec = Decoder::new(&body[8..]);
    let version = dec.u32()?;
    if version != BLOB_FORMAT_VERSION {
        return Err(DecodeError::Invalid(format!("unknown blob format version {version}")));
    }
    let type_name = dec.str()?;
    let payload_len = dec.u64()? as usize;
    let start = 8 + dec.offset;
    if body.len() - start != payload_len {
        return Err(DecodeError::Invalid("payload length mismatch".into()));
    }
    Ok((type_name, &body[start..]))
}
