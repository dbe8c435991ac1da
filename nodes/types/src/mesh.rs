//! Triangle meshes and oriented point clouds (world frame unless the producer says otherwise).

use std::path::Path;

use econ_engine::{ArtifactType, DecodeError, Decoder, Encoder, ExportError};

use crate::artifact_boilerplate;
use crate::io::{write_glb, write_obj, write_ply, PlyEncoding};

/// A triangle mesh. Triangles are counter-clockwise seen from outside (outward normals).
/// Optional per-vertex attributes have one entry per position when present.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    pub positions: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
    /// Unit per-vertex normals.
    pub normals: Option<Vec<[f32; 3]>>,
    /// sRGB per-vertex colours.
    pub colors: Option<Vec<[u8; 3]>>,
    /// Per-vertex labels indexing `label_names`.
    pub labels: Option<Vec<u16>>,
    pub label_names: Vec<String>,
}

impl Mesh {
    /// An icosphere: the icosahedron subdivided `subdivisions` times (20·4ⁿ triangles),
    /// vertices projected onto the sphere of `radius` about `centre` (computed in f64),
    /// triangles counter-clockwise seen from outside. The analytic test body of every crate.
    pub fn icosphere(subdivisions: u32, radius: f32, centre: [f32; 3]) -> Mesh {
        let t = (1.0 + 5.0f64.sqrt()) / 2.0;
        let normalise = |p: [f64; 3]| {
            let l = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            p.map(|x| x / l)
        };
        let mut positions: Vec<[f64; 3]> = [
            [-1.0, t, 0.0], [1.0, t, 0.0], [-1.0, -t, 0.0], [1.0, -t, 0.0],
            [0.0, -1.0, t], [0.0, 1.0, t], [0.0, -1.0, -t], [0.0, 1.0, -t],
            [t, 0.0, -1.0], [t, 0.0, 1.0], [-t, 0.0, -1.0], [-t, 0.0, 1.0],
        ]
        .into_iter()
        .map(normalise)
        .collect();
        let mut triangles: Vec<[u32; 3]> = vec![
            [0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
            [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
            [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
            [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1],
        ];
        for _ in 0..subdivisions {
            let mut midpoint: std::collections::HashMap<(u32, u32), u32> = std::collections::HashMap::new();
            let mut next = Vec::with_capacity(triangles.len() * 4);
            let mut mid = |a: u32, b: u32, positions: &mut Vec<[f64; 3]>| {
                *midpoint.entry((a.min(b), a.max(b))).or_insert_with(|| {
                    let (pa, pb) = (positions[a as usize], positions[b as usize]);
                    positions.push(normalise([pa[0] + pb[0], pa[1] + pb[1], pa[2] + pb[2]]));
                    positions.len() as u32 - 1
                })
            };
            for [a, b, c] in triangles {
                let (ab, bc, ca) = (mid(a, b, &mut positions), mid(b, c, &mut positions), mid(c, a, &mut positions));
                next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
            }
            triangles = next;
        }
        let positions = positions.into_iter().map(|p| [0, 1, 2].map(|k| (p[k] * radius as f64 + centre[k] as f64) as f32)).collect();
        Mesh::new(positions, triangles)
    }

    pub fn new(positions: Vec<[f32; 3]>, triangles: Vec<[u32; 3]>) -> Self {
        Mesh { positions, triangles, ..Default::default() }
    }
    pub fn n_vertices(&self) -> usize {
        self.positions.len()
    }
    pub fn n_triangles(&self) -> usize {
        self.triangles.len()
    }
    /// Checks indices and attribute lengths.
    pub fn check(&self) -> Result<(), String> {
        let n = self.positions.len();
        if let Some(t) = self.triangles.iter().find(|t| t.iter().any(|&v| v as usize >= n)) {
            return Err(format!("triangle {t:?} indexes past {n} vertices"));
        }
        for (name, len) in [
            ("normals", self.normals.as_ref().map(|v| v.len())),
            ("colors", self.colors.as_ref().map(|v| v.len())),
            ("labels", self.labels.as_ref().map(|v| v.len())),
        ] {
            if let Some(len) = len
                && len != n
            {
                return Err(format!("{name} has {len} entries for {n} vertices"));
            }
        }
        Ok(())
    }
    fn encode_payload(&self, out: &mut Encoder) {
        out.vec3s(&self.positions);
        out.tri_u32s(&self.triangles);
        out.bool(self.normals.is_some());
        if let Some(n) = &self.normals {
            out.vec3s(n);
        }
        out.bool(self.colors.is_some());
        if let Some(c) = &self.colors {
            let flat: Vec<u8> = c.iter().flatten().copied().collect();
            out.bytes(&flat);
        }
        out.bool(self.labels.is_some());
        if let Some(l) = &self.labels {
            out.u32s(&l.iter().map(|&x| x as u32).collect::<Vec<_>>());
        }
        out.u64(self.label_names.len() as u64);
        for name in &self.label_names {
            out.str(name);
        }
    }
    fn export_to(&self, path: &Path, format: &str) -> Result<(), ExportError> {
        match format {
            "obj" => write_obj(path, self),
            "ply" => write_ply(path, self, PlyEncoding::BinaryLittleEndian),
            "glb" => write_glb(path, self),
            _ => Err(ExportError::unsupported::<Self>(format)),
        }
    }
}

impl ArtifactType for Mesh {
    const TYPE_NAME: &'static str = "mesh";
    const DOC: &'static str = "triangle mesh, world frame (x right, y up, z toward the camera), CCW outward";
    const EXPORT_FORMATS: &'static [&'static str] = &["obj", "ply", "glb"];
    fn decode(d: &mut Decoder<'_>) -> Result<Self, DecodeError> {
        let positions = d.vec3s()?;
        let triangles = d.tri_u32s()?;
        let normals = if d.bool()? { Some(d.vec3s()?) } else { None };
        let colors = if d.bool()? {
            let flat = d.bytes()?;
            Some(flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
        } else {
            None
        };
        let labels = if d.bool()? { Some(d.u32s()?.into_iter().map(|x| x as u16).collect()) } else { None };
        let n_names = d.u64()? as usize;
        let mut label_names = Vec::with_capacity(n_names.min(1 << 16));
        for _ in 0..n_names {
            label_names.push(d.str()?);
        }
        let mesh = Mesh { positions, triangles, normals, colors, labels, label_names };
        mesh.check().map_err(DecodeError::Invalid)?;
        Ok(mesh)
    }
}
artifact_boilerplate!(Mesh);

/// Oriented points: positions with unit normals and optional per-point confidence weights.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    pub positions: Vec<[f32; 3]>,
    pub normals: Option<Vec<[f32; 3]>>,
    pub weights: Option<Vec<f32>>,
}

impl PointCloud {
    fn encode_payload(&self, out: &mut Encoder) {
        out.vec3s(&self.positions);
        out.bool(self.normals.is_some());
        if let Some(n) = &self.normals {
            out.vec3s(n);
        }
        out.bool(self.weights.is_some());
        if let Some(w) = &self.weights {
            out.f32s(w);
        }
    }
    fn export_to(&self, path: &Path, format: &str) -> Result<(), ExportError> {
        match format {
            "ply" => {
                let mesh = Mesh { positions: self.positions.clone(), normals: self.normals.clone(), ..Default::default() };
                write_ply(path, &mesh, PlyEncoding::BinaryLittleEndian)
            }
            _ => Err(ExportError::unsupported::<Self>(format)),
        }
    }
}

impl ArtifactType for PointCloud {
    const TYPE_NAME: &'static str = "point_cloud";
    const DOC: &'static str = "points with optional unit normals and confidence weights, world frame";
    const EXPORT_FORMATS: &'static [&'static str] = &["ply"];
    fn decode(d: &mut Decoder<'_>) -> Result<Self, DecodeError> {
        let positions = d.vec3s()?;
        let normals = if d.bool()? { Some(d.vec3s()?) } else { None };
        let weights = if d.bool()? { Some(d.f32s()?) } else { None };
        Ok(PointCloud { positions, normals, weights })
    }
}
artifact_boilerplate!(PointCloud);
