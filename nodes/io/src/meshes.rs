//! Mesh loader node `load.mesh`: OBJ (via `tobj`, all groups merged, polygons fan
//! triangulated) or PLY (via [`crate::ply::read_ply`]), chosen by file extension.

use std::path::Path;

use econ_engine::{FilePath, Inputs, Node, NodeContext, NodeError, NodeRegistry, Outputs, ParamProblem, Params, PortSpec, RegistryError};
use econ_types::Mesh;

pub(crate) fn register(registry: &mut NodeRegistry) -> Result<(), RegistryError> {
    registry.register(LoadMeshNode)?;
    Ok(())
}

econ_engine::params! {
    /// Params of `load.mesh`.
    pub struct LoadMeshParams {
        /// An `.obj` or `.ply` file (world frame and units as written).
        path: FilePath = FilePath::default(),
    }
}
impl Params for LoadMeshParams {
    fn validate(&self) -> Vec<ParamProblem> {
        if self.path.is_empty() {
            return vec![ParamProblem::new("path", "a mesh file is required")];
        }
        match mesh_format(Path::new(self.path.as_str())) {
            Some(_) => vec![],
            None => vec![ParamProblem::new("path", "must end in .obj or .ply")],
        }
    }
    fn input_files(&self) -> Vec<(&'static str, &FilePath)> {
        vec![("path", &self.path)]
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum MeshFormat {
    Obj,
    Ply,
}

fn mesh_format(path: &Path) -> Option<MeshFormat> {
    match path.extension()?.to_str()?.to_ascii_lowercase().as_str() {
        "obj" => Some(MeshFormat::Obj),
        "ply" => Some(MeshFormat::Ply),
        _ => None,
    }
}

/// Reads a mesh file (OBJ or PLY by extension) and checks it.
pub fn read_mesh(path: &Path) -> Result<Mesh, NodeError> {
    let mesh = match mesh_format(path) {
        Some(MeshFormat::Obj) => read_obj(path)?,
        Some(MeshFormat::Ply) => crate::ply::read_ply(path).map_err(|e| NodeError::file(path, e))?,
        None => return Err(NodeError::file(path, "unknown mesh format (expected .obj or .ply)")),
    };
    mesh.check().map_err(|e| NodeError::file(path, e))?;
    if mesh.positions.iter().flatten().any(|v| !v.is_finite()) {
        return Err(NodeError::file(path, "a vertex position is not finite"));
    }
    Ok(mesh)
}

/// Reads a Wavefront OBJ: every object/group merged into one mesh, with per-vertex normals
/// and colours when every part has them.
pub fn read_obj(path: &Path) -> Result<Mesh, NodeError> {
    let options = tobj::LoadOptions { single_index: true, triangulate: true, ignore_points: true, ignore_lines: true, ..Default::default() };
    let (models, _materials) = tobj::load_obj(path, &options).map_err(|e| NodeError::file(path, e))?;
    let mut mesh = Mesh::default();
    let all_normals = models.iter().all(|m| m.mesh.normals.len() == m.mesh.positions.len());
    let all_colors = models.iter().all(|m| m.mesh.vertex_color.len() == m.mesh.positions.len());
    let (mut normals, mut colors) = (Vec::new(), Vec::new());
    for model in &models {
        let m = &model.mesh;
        let offset = mesh.positions.len() as u32;
        mesh.positions.extend(m.positions.chunks_exact(3).map(|p| [p[0], p[1], p[2]]));
        mesh.triangles.extend(m.indices.chunks_exact(3).map(|t| [t[0] + offset, t[1] + offset, t[2] + offset]));
        if all_normals {
            normals.extend(m.normals.chunks_exact(3).map(|n| [n[0], n[1], n[2]]));
        }
        if all_colors {
            colors.extend(m.vertex_color.chunks_exact(3).map(|c| [c[0], c[1], c[2]].map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)));
        }
    }
    if all_normals && !mesh.positions.is_empty() {
        mesh.normals = Some(normals);
    }
    if all_colors && !mesh.positions.is_empty() {
        mesh.colors = Some(colors);
    }
    Ok(mesh)
}

/// `load.mesh`.
pub struct LoadMeshNode;
impl Node for LoadMeshNode {
    const KIND: &'static str = "load.mesh";
    const VERSION: u32 = 1;
    const DOC: &'static str = "Loads a triangle mesh from an OBJ or PLY file.";
    type Params = LoadMeshParams;
    fn inputs() -> Vec<PortSpec> {
        vec![]
    }
    fn outputs() -> Vec<PortSpec> {
        vec![PortSpec::required::<Mesh>("mesh", "the mesh as stored in the file")]
    }
    fn run(&self, ctx: &NodeContext<'_>, params: &LoadMeshParams, _: &Inputs) -> Result<Outputs, NodeError> {
        let path = ctx.resolve(&params.path);
        Ok(Outputs::new().with("mesh", read_mesh(&path)?))
    }
}
