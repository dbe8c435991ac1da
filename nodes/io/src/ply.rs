//! PLY reading (ASCII, binary little/big endian) into a `Mesh`, and the `load.points` node.
//!
//! Reads the `vertex` element's `x y z`, optional `nx ny nz` and `red green blue`, and the
//! `face` element's index list (polygons are fan-triangulated). Every other element and
//! property is parsed and skipped. Scalar types: `char uchar short ushort int uint float
//! double` and their `int8 … float64` aliases.

use std::path::Path;

use econ_engine::{FilePath, Inputs, Node, NodeContext, NodeError, Outputs, ParamProblem, Params, PortSpec, RegistryError};
use econ_types::{Mesh, PointCloud};

/// Registers `load.points`.
pub(crate) fn register(registry: &mut econ_engine::NodeRegistry) -> Result<(), RegistryError> {
    registry.register(LoadPoints)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Format {
    Ascii,
    BinaryLittleEndian,
    BinaryBigEndian,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> Option<Scalar> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }
    fn size_bytes(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }
}

#[derive(Debug, Clone)]
enum PropertyKind {
    Scalar(Scalar),
    List { count: Scalar, item: Scalar },
}

#[derive(Debug, Clone)]
struct Property {
    name: String,
    kind: PropertyKind,
}

#[derive(Debug, Clone)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

struct Header {
    format: Format,
    elements: Vec<Element>,
    body_offset: usize,
}

fn parse_header(bytes: &[u8]) -> Result<Header, String> {
    if !bytes.starts_with(b"ply") {
        return Err("not a PLY file (no `ply` magic)".into());
    }
    let end_marker = b"end_header";
    let end_pos = bytes
        .windows(end_marker.len())
        .position(|w| w == end_marker)
        .ok_or("PLY header has no `end_header`")?;
    let mut body_offset = end_pos + end_marker.len();
    // The header line ends with \n (or \r\n).
    while body_offset < bytes.len() && bytes[body_offset] != b'\n' {
        body_offset += 1;
    }
    body_offset += 1;
    let text = std::str::from_utf8(&bytes[..end_pos]).map_err(|_| "PLY header is not ASCII text")?;
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    for (line_idx, line) in text.lines().enumerate().skip(1) {
        let words: Vec<&str> = line.split_whitespace().collect();
        let bad = |what: &str| format!("PLY header line {}: {what}: `{line}`", line_idx + 1);
        match words.first().copied() {
            None | Some("comment") | Some("obj_info") => {}
            Some("format") => {
                format = Some(match words.get(1).copied() {
                    Some("ascii") => Format::Ascii,
                    Some("binary_little_endian") => Format::BinaryLittleEndian,
                    Some("binary_big_endian") => Format::BinaryBigEndian,
                    _ => return Err(bad("unknown format")),
                });
            }
            Some("element") => {
                let (Some(name), Some(count)) = (words.get(1), words.get(2)) else {
                    return Err(bad("element needs a name and a count"));
                };
                let count = count.parse::<usize>().map_err(|_| bad("element count is not a number"))?;
                elements.push(Element { name: name.to_string(), count, properties: Vec::new() });
            }
            Some("property") => {
                let element = elements.last_mut().ok_or_else(|| bad("property before any element"))?;
                let kind = if words.get(1) == Some(&"list") {
                    let count = words.get(2).and_then(|w| Scalar::parse(w)).ok_or_else(|| bad("bad list count type"))?;
                    let item = words.get(3).and_then(|w| Scalar::parse(w)).ok_or_else(|| bad("bad list item type"))?;
                    PropertyKind::List { count, item }
                } else {
                    PropertyKind::Scalar(words.get(1).and_then(|w| Scalar::parse(w)).ok_or_else(|| bad("bad property type"))?)
                };
                let name = words.last().filter(|_| words.len() >= 3).ok_or_else(|| bad("property needs a name"))?;
                element.properties.push(Property { name: name.to_string(), kind });
            }
            Some(_) => return Err(bad("unknown header keyword")),
        }
    }
    let format = format.ok_or("PLY header has no `format` line")?;
    Ok(Header { format, elements, body_offset })
}

/// Reads values one at a time from the body, whatever the encoding.
struct BodyReader<'a> {
    bytes: &'a [u8],
    pos: usize,
    format: Format,
}

impl BodyReader<'_> {
    fn next_token(&mut self) -> Result<&str, String> {
        let b = self.bytes;
        while self.pos < b.len() && b[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        let start = self.pos;
        while self.pos < b.len() && !b[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
        if start == self.pos {
            return Err("PLY body ends early".into());
        }
        std::str::from_utf8(&b[start..self.pos]).map_err(|_| "PLY body has non-ASCII text".to_string())
    }

    fn read(&mut self, scalar: Scalar) -> Result<f64, String> {
        if self.format == Format::Ascii {
            let token = self.next_token()?;
            return token.parse::<f64>().map_err(|_| format!("PLY body: `{token}` is not a number"));
        }
        let n = scalar.size_bytes();
        let Some(raw) = self.bytes.get(self.pos..self.pos + n) else {
            return Err("PLY body ends early".into());
        };
        self.pos += n;
        let mut buf = [0u8; 8];
        buf[..n].copy_from_slice(raw);
        if self.format == Format::BinaryBigEndian {
            buf[..n].reverse();
        }
        Ok(match scalar {
            Scalar::I8 => buf[0] as i8 as f64,
            Scalar::U8 => buf[0] as f64,
            Scalar::I16 => i16::from_le_bytes([buf[0], buf[1]]) as f64,
            Scalar::U16 => u16::from_le_bytes([buf[0], buf[1]]) as f64,
            Scalar::I32 => i32::from_le_bytes([buf[0], buf[1], buf[2], buf[3]]) as f64,
            Scalar::U32 => u32::from_le_bytes([buf[0], buf[1], buf[2], buf[3]]) as f64,
            Scalar::F32 => f32::from_le_bytes([buf[0], buf[1], buf[2], buf[3]]) as f64,
            Scalar::F64 => f64::from_le_bytes(buf),
        })
    }
}

/// Reads a PLY mesh or point cloud: positions, optional normals and colours, triangles.
///
/// Errors name the file and what is wrong with it.
pub fn read_ply(path: &Path) -> Result<Mesh, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    parse_ply(&bytes).map_err(|e| format!("{e} ({})", path.display()))
}

fn parse_ply(bytes: &[u8]) -> Result<Mesh, String> {
    let header = parse_header(bytes)?;
    let mut reader = BodyReader { bytes, pos: header.body_offset.min(bytes.len()), format: header.format };
    let mut mesh = Mesh::default();
    let mut saw_vertex = false;
    for element in &header.elements {
        match element.name.as_str() {
            "vertex" => {
                saw_vertex = true;
                read_vertices(&mut reader, element, &mut mesh)?;
            }
            "face" => read_faces(&mut reader, element, &mut mesh)?,
            _ => skip_element(&mut reader, element)?,
        }
    }
    if !saw_vertex {
        return Err("PLY file has no `vertex` element".into());
    }
    mesh.check()?;
    Ok(mesh)
}

fn read_vertices(reader: &mut BodyReader<'_>, element: &Element, mesh: &mut Mesh) -> Result<(), String> {
    let find = |name: &str| element.properties.iter().position(|p| p.name == name);
    let slots = |names: [&str; 3]| -> Option<[usize; 3]> { Some([find(names[0])?, find(names[1])?, find(names[2])?]) };
    let position_slots = slots(["x", "y", "z"]).ok_or("PLY vertex element lacks x, y or z")?;
    let normal_slots = slots(["nx", "ny", "nz"]);
    let color_slots = slots(["red", "green", "blue"]);
    let n = element.count;
    mesh.positions = Vec::with_capacity(n.min(1 << 26));
    let mut normals = normal_slots.map(|_| Vec::with_capacity(n.min(1 << 26)));
    let mut colors = color_slots.map(|_| Vec::with_capacity(n.min(1 << 26)));
    let mut values = vec![0.0f64; element.properties.len()];
    for _ in 0..n {
        for (value, property) in values.iter_mut().zip(&element.properties) {
            *value = match property.kind {
                PropertyKind::Scalar(s) => reader.read(s)?,
                PropertyKind::List { count, item } => {
                    let len = reader.read(count)? as usize;
                    for _ in 0..len {
                        reader.read(item)?;
                    }
                    0.0
                }
            };
        }
        let pick = |s: [usize; 3]| [values[s[0]] as f32, values[s[1]] as f32, values[s[2]] as f32];
        mesh.positions.push(pick(position_slots));
        if let (Some(out), Some(s)) = (normals.as_mut(), normal_slots) {
            out.push(pick(s));
        }
        if let (Some(out), Some(s)) = (colors.as_mut(), color_slots) {
            out.push([values[s[0]] as u8, values[s[1]] as u8, values[s[2]] as u8]);
        }
    }
    mesh.normals = normals;
    mesh.colors = colors;
    Ok(())
}

fn read_faces(reader: &mut BodyReader<'_>, element: &Element, mesh: &mut Mesh) -> Result<(), String> {
    let list_idx = element
        .properties
        .iter()
        .position(|p| matches!(p.kind, PropertyKind::List { .. }) && (p.name == "vertex_indices" || p.name == "vertex_index"))
        .or_else(|| element.properties.iter().position(|p| matches!(p.kind, PropertyKind::List { .. })))
        .ok_or("PLY face element has no index list")?;
    mesh.triangles.reserve(element.count.min(1 << 26));
    let mut polygon: Vec<u32> = Vec::new();
    for face_idx in 0..element.count {
        for (prop_idx, property) in element.properties.iter().enumerate() {
            match property.kind {
                PropertyKind::Scalar(s) => {
                    reader.read(s)?;
                }
                PropertyKind::List { count, item } => {
                    let len = reader.read(count)?;
                    if !(0.0..=1e6).contains(&len) {
                        return Err(format!("PLY face {face_idx} has a list length of {len}"));
                    }
                    polygon.clear();
                    for _ in 0..len as usize {
                        let v = reader.read(item)?;
                        if prop_idx == list_idx {
                            if !(0.0..=u32::MAX as f64).contains(&v) {
                                return Err(format!("PLY face {face_idx} has vertex index {v}"));
                            }
                            polygon.push(v as u32);
                        }
                    }
                    if prop_idx == list_idx {
                        for k in 1..polygon.len().saturating_sub(1) {
                            mesh.triangles.push([polygon[0], polygon[k], polygon[k + 1]]);
                        }
                    }
                }
            }
        }
    }
    Ok(())
}

fn skip_element(reader: &mut BodyReader<'_>, element: &Element) -> Result<(), String> {
    for _ in 0..element.count {
        for property in &element.properties {
            match property.kind {
                PropertyKind::Scalar(s) => {
                    reader.read(s)?;
                }
                PropertyKind::List { count, item } => {
                    let len = reader.read(count)? as usize;
                    for _ in 0..len {
                        reader.read(item)?;
                    }
                }
            }
        }
    }
    Ok(())
}

econ_engine::params! {
    /// Params of `load.points`.
    pub struct LoadPointsParams {
        /// PLY file with a `vertex` element holding `x y z`, usually `nx ny nz` too.
        path: FilePath = FilePath::default(),
    }
}

impl Params for LoadPointsParams {
    fn validate(&self) -> Vec<ParamProblem> {
        if self.path.is_empty() { vec![ParamProblem::new("path", "must name a PLY file")] } else { Vec::new() }
    }
    fn input_files(&self) -> Vec<(&'static str, &FilePath)> {
        vec![("path", &self.path)]
    }
}

/// `load.points`: a PLY point cloud (faces, if any, are ignored) as a `point_cloud`.
pub struct LoadPoints;

impl Node for LoadPoints {
    const KIND: &'static str = "load.points";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Loads oriented points (x y z [nx ny nz]) from a PLY file; faces are ignored.";
    type Params = LoadPointsParams;
    fn inputs() -> Vec<PortSpec> {
        Vec::new()
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<PointCloud>("point_cloud", "the points, with normals when the file has them")]
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &LoadPointsParams, _inputs: &Inputs) -> Result<Outputs, NodeError> {
        let path = ctx.resolve(&params.path);
        let mesh = read_ply(&path).map_err(|e| NodeError::file(&path, e))?;
        let cloud = PointCloud { positions: mesh.positions, normals: mesh.normals, weights: None };
        Ok(Outputs::new().with("point_cloud", cloud))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DATA_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/psr");

    #[test]
    fn human_points_load_with_unit_outward_normals() {
        let mesh = read_ply(&Path::new(DATA_DIR).join("human_200k.ply")).unwrap();
        assert_eq!(mesh.positions.len(), 200_000, "count from data/psr/README.md");
        let normals = mesh.normals.as_ref().unwrap();
        // float32 unit normals: |n| = 1 to float precision (1e-5 covers float32 rounding).
        assert!(normals.iter().all(|n| ((n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt() - 1.0).abs() < 1e-5));
        assert!(mesh.triangles.is_empty());
        // 1.666 m tall, +y up (data/psr/README.md).
        let (lo, hi) = mesh.positions.iter().fold((f32::MAX, f32::MIN), |(lo, hi), p| (lo.min(p[1]), hi.max(p[1])));
        assert!((hi - lo - 1.666).abs() < 0.01, "height {}", hi - lo);
    }

    #[test]
    fn ground_truth_human_mesh_loads_as_closed_triangles() {
        let mesh = read_ply(&Path::new(DATA_DIR).join("human_gt.ply")).unwrap();
        assert_eq!((mesh.positions.len(), mesh.triangles.len()), (13_380, 26_756), "counts from data/psr/README.md");
        assert!(mesh.normals.is_none());
        // Closed mesh: E = 3F/2 and every edge is used twice.
        let mut edges = std::collections::HashMap::new();
        for t in &mesh.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            }
        }
        assert!(edges.values().all(|&c| c == 2));
    }

    #[test]
    fn ascii_and_big_endian_files_give_the_same_mesh_as_little_endian() {
        let ascii = b"ply\nformat ascii 1.0\ncomment hi\nelement vertex 4\nproperty double x\nproperty double y\nproperty double z\n\
property uchar red\nproperty uchar green\nproperty uchar blue\nelement face 1\nproperty list uchar int vertex_indices\n\
element extra 1\nproperty int q\nend_header\n0 0 0 255 0 0\n1 0 0 0 255 0\n1 1 0 0 0 255\n0 1 0 1 2 3\n4 0 1 2 3\n7\n";
        let m = parse_ply(ascii).unwrap();
        assert_eq!(m.positions, vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]]);
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]], "a quad is fan-triangulated");
        assert_eq!(m.colors.as_ref().unwrap()[3], [1, 2, 3]);

        let mut big = b"ply\nformat binary_big_endian 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n\
property uchar red\nproperty uchar green\nproperty uchar blue\nelement face 1\nproperty list uchar uint vertex_indices\nend_header\n"
            .to_vec();
        for (p, c) in m.positions.iter().zip(m.colors.as_ref().unwrap()) {
            for v in p {
                big.extend_from_slice(&v.to_be_bytes());
            }
            big.extend_from_slice(c);
        }
        big.push(4);
        for i in 0u32..4 {
            big.extend_from_slice(&i.to_be_bytes());
        }
        let b = parse_ply(&big).unwrap();
        assert_eq!(b, m);
    }

    #[test]
    fn truncated_and_malformed_files_are_errors_not_panics() {
        assert!(parse_ply(b"hello").is_err());
        assert!(parse_ply(b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nend_header\n1 2\n").unwrap_err().contains("x, y or z"));
        let truncated = b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n\0\0\0\0";
        assert!(parse_ply(truncated).unwrap_err().contains("ends early"));
        let bad_index = b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n\
element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n3 0 1 2\n";
        assert!(parse_ply(bad_index).is_err());
    }
}
