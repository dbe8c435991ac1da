//! Reading `.npz` archives (zips of `.npy` members) into flat `f64`/`i64` arrays with checked shapes.

use std::io::{Cursor, Read};

use npyz::{DType, NpyFile, TypeChar};

use crate::BodyModelError;

/// One array read from an archive: its shape and its values, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct NpzArray<T> {
    pub shape: Vec<usize>,
    pub values: Vec<T>,
}

/// An opened `.npz` archive; `source` names it in errors.
pub struct Npz<'a> {
    archive: zip::ZipArchive<Cursor<&'a [u8]>>,
    source: String,
}

/// What a shape check expects for one axis.
#[derive(Debug, Clone, Copy)]
pub enum Dim {
    Exactly(usize),
    Any,
}

impl<'a> Npz<'a> {
    pub fn open(bytes: &'a [u8], source: impl Into<String>) -> Result<Self, BodyModelError> {
        let source = source.into();
        let archive = zip::ZipArchive::new(Cursor::new(bytes))
            .map_err(|e| BodyModelError::Format { source_name: source.clone(), message: format!("not a zip/npz archive: {e}") })?;
        Ok(Npz { archive, source })
    }

    pub fn has(&self, key: &str) -> bool {
        self.archive.index_for_name(&format!("{key}.npy")).is_some()
    }

    fn member_bytes(&mut self, member: &str) -> Result<Vec<u8>, BodyModelError> {
        let mut file = self.archive.by_name(member).map_err(|_| BodyModelError::MissingKey {
            source_name: self.source.clone(),
            key: member.trim_end_matches(".npy").to_string(),
        })?;
        let mut bytes = Vec::with_capacity(file.size() as usize);
        let read = file.read_to_end(&mut bytes).map_err(|e| e.to_string());
        drop(file);
        read.map_err(|e| self.bad(member, format!("cannot decompress: {e}")))?;
        Ok(bytes)
    }

    fn bad(&self, key: &str, message: String) -> BodyModelError {
        BodyModelError::BadArray { source_name: self.source.clone(), key: key.trim_end_matches(".npy").to_string(), message }
    }

    /// A plain member that is not an array (e.g. `meta.json`).
    pub fn raw(&mut self, member: &str) -> Result<Vec<u8>, BodyModelError> {
        self.member_bytes(member)
    }

    /// Any float or integer array, converted to `f64`, with its shape checked against `expected`.
    pub fn f64s(&mut self, key: &str, expected: &[Dim]) -> Result<NpzArray<f64>, BodyModelError> {
        let (shape, values) = self.read_numeric(key)?;
        self.check_shape(key, &shape, expected)?;
        Ok(NpzArray { shape, values })
    }

    /// Any integer array (or float array with integral values), converted to `i64`.
    pub fn i64s(&mut self, key: &str, expected: &[Dim]) -> Result<NpzArray<i64>, BodyModelError> {
        let (shape, values) = self.read_numeric(key)?;
        self.check_shape(key, &shape, expected)?;
        let mut out = Vec::with_capacity(values.len());
        for v in values {
            if v.fract() != 0.0 || !v.is_finite() {
                return Err(self.bad(key, format!("holds the non-integer value {v}")));
            }
            out.push(v as i64);
        }
        Ok(NpzArray { shape, values: out })
    }

    /// A `uint32`-aware integer read: values ≥ 2³¹ in a u32 array are kept as is (SMPL's
    /// `kintree_table` stores −1 as 4294967295).
    fn read_numeric(&mut self, key: &str) -> Result<(Vec<usize>, Vec<f64>), BodyModelError> {
        let member = format!("{key}.npy");
        let bytes = self.member_bytes(&member)?;
        let npy = NpyFile::new(&bytes[..]).map_err(|e| self.bad(key, format!("not a .npy array: {e}")))?;
        let shape: Vec<usize> = npy.shape().iter().map(|&d| d as usize).collect();
        if npy.order() == npyz::Order::Fortran && shape.len() > 1 {
            return Err(self.bad(key, "is stored in Fortran order; save it C-contiguous".into()));
        }
        let DType::Plain(type_str) = npy.dtype() else {
            return Err(self.bad(key, "has a structured dtype".into()));
        };
        let size = type_str.size_field();
        let read_err = |e: std::io::Error| self.bad(key, format!("cannot read values: {e}"));
        let values: Vec<f64> = match (type_str.type_char(), size) {
            (TypeChar::Float, 4) => npy.into_vec::<f32>().map_err(read_err)?.into_iter().map(f64::from).collect(),
            (TypeChar::Float, 8) => npy.into_vec::<f64>().map_err(read_err)?,
            (TypeChar::Int, 1) => npy.into_vec::<i8>().map_err(read_err)?.into_iter().map(f64::from).collect(),
            (TypeChar::Int, 2) => npy.into_vec::<i16>().map_err(read_err)?.into_iter().map(f64::from).collect(),
            (TypeChar::Int, 4) => npy.into_vec::<i32>().map_err(read_err)?.into_iter().map(f64::from).collect(),
            (TypeChar::Int, 8) => npy.into_vec::<i64>().map_err(read_err)?.into_iter().map(|v| v as f64).collect(),
            (TypeChar::Uint, 1) | (TypeChar::Bool, 1) => npy.into_vec::<u8>().map_err(read_err)?.into_iter().map(f64::from).collect(),
            (TypeChar::Uint, 2) => npy.into_vec::<u16>().map_err(read_err)?.into_iter().map(f64::from).collect(),
            (TypeChar::Uint, 4) => npy.into_vec::<u32>().map_err(read_err)?.into_iter().map(f64::from).collect(),
            (TypeChar::Uint, 8) => npy.into_vec::<u64>().map_err(read_err)?.into_iter().map(|v| v as f64).collect(),
            (c, s) => return Err(self.bad(key, format!("has unsupported dtype {c:?}{s} (need float or integer)"))),
        };
        Ok((shape, values))
    }

    fn check_shape(&self, key: &str, shape: &[usize], expected: &[Dim]) -> Result<(), BodyModelError> {
        let matches = shape.len() == expected.len()
            && shape.iter().zip(expected).all(|(&s, e)| match e {
                Dim::Exactly(n) => s == *n,
                Dim::Any => true,
            });
        if matches {
            Ok(())
        } else {
            let want: Vec<String> = expected
                .iter()
                .map(|e| match e {
                    Dim::Exactly(n) => n.to_string(),
                    Dim::Any => "_".into(),
                })
                .collect();
            Err(BodyModelError::WrongShape {
                source_name: self.source.clone(),
                key: key.to_string(),
                expected: format!("({})", want.join(", ")),
                found: format!("{shape:?}"),
            })
        }
    }
}
