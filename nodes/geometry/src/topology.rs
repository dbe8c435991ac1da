//! Connectivity: connected components, component and face removal, concatenation, and a
//! topology report (Euler characteristic, closedness, manifoldness).

use std::collections::HashMap;

use econ_types::Mesh;

use crate::error::GeometryError;

/// Union–find over `n` elements with path halving; a union makes the lower root the parent.
pub(crate) struct DisjointSets {
    parent: Vec<u32>,
}

impl DisjointSets {
    pub(crate) fn new(n: usize) -> Self {
        DisjointSets { parent: (0..n as u32).collect() }
    }
    pub(crate) fn find(&mut self, mut x: u32) -> u32 {
        while self.parent[x as usize] != x {
            let grand = self.parent[self.parent[x as usize] as usize];
            self.parent[x as usize] = grand;
            x = grand;
        }
        x
    }
    pub(crate) fn union(&mut self, a: u32, b: u32) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
            self.parent[hi as usize] = lo;
        }
    }
}

/// Component id per triangle (components connected through shared vertices), numbered
/// 0.. in order of each component's first triangle, and the number of components.
pub fn face_components(mesh: &Mesh) -> (Vec<u32>, usize) {
    let mut sets = DisjointSets::new(mesh.positions.len());
    for t in &mesh.triangles {
        sets.union(t[0], t[1]);
        sets.union(t[0], t[2]);
    }
    let mut id_of_root: HashMap<u32, u32> = HashMap::new();
    let labels = mesh
        .triangles
        .iter()
        .map(|t| {
            let root = sets.find(t[0]);
            let next = id_of_root.len() as u32;
            *id_of_root.entry(root).or_insert(next)
        })
        .collect();
    (labels, id_of_root.len())
}

/// Keeps the triangles where `keep_face` is true and drops vertices no kept triangle uses;
/// per-vertex attributes follow their vertices.
pub fn keep_faces(mesh: &Mesh, keep_face: &[bool]) -> Mesh {
    let mut new_index = vec![u32::MAX; mesh.positions.len()];
    let mut kept_vertices: Vec<u32> = Vec::new();
    let mut triangles = Vec::new();
    for (t, _) in mesh.triangles.iter().zip(keep_face).filter(|(_, k)| **k) {
        triangles.push(t.map(|v| {
            if new_index[v as usize] == u32::MAX {
                new_index[v as usize] = kept_vertices.len() as u32;
                kept_vertices.push(v);
            }
            new_index[v as usize]
        }));
    }
    select_vertices(mesh, &kept_vertices, triangles)
}

/// A mesh made of the listed old vertices (in that order) and the given triangles, which
/// already index the new order.
fn select_vertices(mesh: &Mesh, old_vertices: &[u32], triangles: Vec<[u32; 3]>) -> Mesh {
    let pick = |i: &u32| *i as usize;
    Mesh {
        positions: old_vertices.iter().map(|i| mesh.positions[pick(i)]).collect(),
        triangles,
        normals: mesh.normals.as_ref().map(|n| old_vertices.iter().map(|i| n[pick(i)]).collect()),
        colors: mesh.colors.as_ref().map(|c| old_vertices.iter().map(|i| c[pick(i)]).collect()),
        labels: mesh.labels.as_ref().map(|l| old_vertices.iter().map(|i| l[pick(i)]).collect()),
        label_names: mesh.label_names.clone(),
    }
}

/// Drops vertices that no triangle uses (keeps vertex order otherwise).
pub fn remove_unreferenced_vertices(mesh: &Mesh) -> Mesh {
    let mut used = vec![false; mesh.positions.len()];
    for t in &mesh.triangles {
        for &v in t {
            used[v as usize] = true;
        }
    }
    let mut new_index = vec![u32::MAX; mesh.positions.len()];
    let mut old_vertices = Vec::new();
    for (i, _) in used.iter().enumerate().filter(|(_, u)| **u) {
        new_index[i] = old_vertices.len() as u32;
        old_vertices.push(i as u32);
    }
    let triangles = mesh.triangles.iter().map(|t| t.map(|v| new_index[v as usize])).collect();
    select_vertices(mesh, &old_vertices, triangles)
}

/// Keeps only the component with the most triangles (ties: the first one).
pub fn largest_component(mesh: &Mesh) -> Mesh {
    let (labels, n_components) = face_components(mesh);
    if n_components <= 1 {
        return remove_unreferenced_vertices(mesh);
    }
    let mut counts = vec![0usize; n_components];
    for &l in &labels {
        counts[l as usize] += 1;
    }
    let best = (0..n_components).max_by_key(|&c| (counts[c], std::cmp::Reverse(c))).unwrap_or(0) as u32;
    let keep: Vec<bool> = labels.iter().map(|&l| l == best).collect();
    keep_faces(mesh, &keep)
}

/// Removes components with fewer than `min_faces` triangles.
pub fn remove_small_components(mesh: &Mesh, min_faces: usize) -> Mesh {
    let (labels, n_components) = face_components(mesh);
    let mut counts = vec![0usize; n_components];
    for &l in &labels {
        counts[l as usize] += 1;
    }
    let keep: Vec<bool> = labels.iter().map(|&l| counts[l as usize] >= min_faces).collect();
    keep_faces(mesh, &keep)
}

/// Which faces a vertex mask removes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaceRemoval {
    /// A face goes when any of its vertices is masked.
    AnyVertex,
    /// A face goes only when all three vertices are masked.
    AllVertices,
}

/// Removes faces touching masked vertices (`remove_vertex[v]` true), then unused vertices.
pub fn remove_faces_by_vertex_mask(mesh: &Mesh, remove_vertex: &[bool], rule: FaceRemoval) -> Result<Mesh, GeometryError> {
    if remove_vertex.len() != mesh.positions.len() {
        return Err(GeometryError::arg(format!(
            "vertex mask has {} entries for {} vertices",
            remove_vertex.len(),
            mesh.positions.len()
        )));
    }
    let keep: Vec<bool> = mesh
        .triangles
        .iter()
        .map(|t| {
            let masked = t.iter().filter(|&&v| remove_vertex[v as usize]).count();
            match rule {
                FaceRemoval::AnyVertex => masked == 0,
                FaceRemoval::AllVertices => masked < 3,
            }
        })
        .collect();
    Ok(keep_faces(mesh, &keep))
}

/// Concatenates meshes (indices offset). An optional attribute is kept only when every
/// input has it; label names must agree for labels to be kept.
pub fn concat(meshes: &[&Mesh]) -> Mesh {
    let mut out = Mesh::default();
    let all_normals = !meshes.is_empty() && meshes.iter().all(|m| m.normals.is_some());
    let all_colors = !meshes.is_empty() && meshes.iter().all(|m| m.colors.is_some());
    let all_labels = !meshes.is_empty()
        && meshes.iter().all(|m| m.labels.is_some() && m.label_names == meshes[0].label_names);
    let (mut normals, mut colors, mut labels) = (Vec::new(), Vec::new(), Vec::new());
    for m in meshes {
        let offset = out.positions.len() as u32;
        out.positions.extend_from_slice(&m.positions);
        out.triangles.extend(m.triangles.iter().map(|t| t.map(|v| v + offset)));
        if all_normals {
            normals.extend_from_slice(m.normals.as_deref().unwrap_or_default());
        }
        if all_colors {
            colors.extend_from_slice(m.colors.as_deref().unwrap_or_default());
        }
        if all_labels {
            labels.extend_from_slice(m.labels.as_deref().unwrap_or_default());
        }
    }
    out.normals = all_normals.then_some(normals);
    out.colors = all_colors.then_some(colors);
    if all_labels {
        out.labels = Some(labels);
        out.label_names = meshes[0].label_names.clone();
    }
    out
}

/// Topological facts about a triangle mesh.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopologyReport {
    pub n_vertices_used: usize,
    pub n_edges: usize,
    pub n_faces: usize,
    /// V − E + F over the used vertices.
    pub euler_characteristic: i64,
    pub n_components: usize,
    /// Edges with exactly one face.
    pub n_boundary_edges: usize,
    /// Edges with more than two faces.
    pub n_nonmanifold_edges: usize,
    /// Edges whose two faces traverse them in the same direction (inconsistent orientation).
    pub n_misoriented_edges: usize,
    /// Vertices whose faces do not form a single fan.
    pub n_nonmanifold_vertices: usize,
    /// Faces with a repeated vertex index.
    pub n_degenerate_faces: usize,
}

impl TopologyReport {
    /// Closed, edge- and vertex-manifold, and consistently oriented.
    pub fn is_closed_manifold(&self) -> bool {
        self.n_boundary_edges == 0
            && self.n_nonmanifold_edges == 0
            && self.n_nonmanifold_vertices == 0
            && self.n_misoriented_edges == 0
            && self.n_degenerate_faces == 0
    }
}

/// Computes the [`TopologyReport`] of a mesh.
pub fn topology(mesh: &Mesh) -> TopologyReport {
    // Directed edge counts keyed by the undirected pair.
    let mut edges: HashMap<(u32, u32), (u32, u32)> = HashMap::with_capacity(mesh.triangles.len() * 2);
    let mut n_degenerate_faces = 0;
    let mut used = vec![false; mesh.positions.len()];
    for t in &mesh.triangles {
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
            n_degenerate_faces += 1;
        }
        for k in 0..3 {
            used[t[k] as usize] = true;
            let (a, b) = (t[k], t[(k + 1) % 3]);
            let entry = edges.entry((a.min(b), a.max(b))).or_insert((0, 0));
            if a < b {
                entry.0 += 1;
            } else {
                entry.1 += 1;
            }
        }
    }
    let (mut n_boundary_edges, mut n_nonmanifold_edges, mut n_misoriented_edges) = (0, 0, 0);
    for &(forward, backward) in edges.values() {
        match forward + backward {
            1 => n_boundary_edges += 1,
            2 if forward != 1 => n_misoriented_edges += 1,
            2 => {}
            _ => n_nonmanifold_edges += 1,
        }
    }
    // Vertex manifoldness: the faces around a vertex, linked through shared edges, must form
    // one connected fan.
    let mut faces_of_vertex: Vec<Vec<u32>> = vec![Vec::new(); mesh.positions.len()];
    for (f, t) in mesh.triangles.iter().enumerate() {
        for &v in t {
            faces_of_vertex[v as usize].push(f as u32);
        }
    }
    let mut n_nonmanifold_vertices = 0;
    for (v, faces) in faces_of_vertex.iter().enumerate() {
        if faces.len() <= 1 {
            continue;
        }
        // Union the faces around v that share an edge (v, w).
        let mut sets = DisjointSets::new(faces.len());
        let mut first_with_neighbour: HashMap<u32, u32> = HashMap::new();
        for (local, &f) in faces.iter().enumerate() {
            for &w in &mesh.triangles[f as usize] {
                if w as usize == v {
                    continue;
                }
                match first_with_neighbour.get(&w) {
                    Some(&other) => sets.union(other, local as u32),
                    None => {
                        first_with_neighbour.insert(w, local as u32);
                    }
                }
            }
        }
        let root = sets.find(0);
        if (1..faces.len() as u32).any(|l| sets.find(l) != root) {
            n_nonmanifold_vertices += 1;
        }
    }
    let n_vertices_used = used.iter().filter(|u| **u).count();
    TopologyReport {
        n_vertices_used,
        n_edges: edges.len(),
        n_faces: mesh.triangles.len(),
        euler_characteristic: n_vertices_used as i64 - edges.len() as i64 + mesh.triangles.len() as i64,
        n_components: face_components(mesh).1,
        n_boundary_edges,
        n_nonmanifold_edges,
        n_misoriented_edges,
        n_nonmanifold_vertices,
        n_degenerate_faces,
    }
}

/// Signed volume enclosed by a closed mesh (positive when faces are CCW seen from outside).
pub fn signed_volume(mesh: &Mesh) -> f64 {
    use crate::vec3::{cross, dot, to_f64};
    mesh.triangles
        .iter()
        .map(|t| {
            let p = t.map(|v| to_f64(mesh.positions[v as usize]));
            dot(p[0], cross(p[1], p[2])) / 6.0
        })
        .sum()
}

/// Total surface area.
pub fn surface_area(mesh: &Mesh) -> f64 {
    use crate::vec3::{cross, norm, sub, to_f64};
    mesh.triangles
        .iter()
        .map(|t| {
            let p = t.map(|v| to_f64(mesh.positions[v as usize]));
            0.5 * norm(cross(sub(p[1], p[0]), sub(p[2], p[0])))
        })
        .sum()
}
