//! Test and benchmark fixtures: analytic meshes (icosphere, box) and a reader for the
//! MakeHuman body in ../shared/data/psr/human_gt.ply.
#![allow(dead_code)]

use econ_types::Mesh;

/// The MakeHuman hm08 body (13,380 vertices, 26,756 triangles, metres, y up, z front).
pub const HUMAN_GT_PLY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/psr/human_gt.ply");

/// An icosphere of `radius` about `centre` ([`Mesh::icosphere`]).
pub fn icosphere(subdivisions: u32, radius: f32, centre: [f32; 3]) -> Mesh {
    Mesh::icosphere(subdivisions, radius, centre)
}

/// Rotation about x then y (world_from_box = R_y(yaw)·R_x(pitch)), columns = box axes.
pub fn box_axes(yaw_rad: f64, pitch_rad: f64) -> [[f64; 3]; 3] {
    let (sy, cy) = yaw_rad.sin_cos();
    let (sp, cp) = pitch_rad.sin_cos();
    // R_x(pitch) axes: ex = (1,0,0), ey = (0,cp,sp), ez = (0,-sp,cp); then R_y(yaw).
    let ry = |v: [f64; 3]| [cy * v[0] + sy * v[2], v[1], -sy * v[0] + cy * v[2]];
    [ry([1.0, 0.0, 0.0]), ry([0.0, cp, sp]), ry([0.0, -sp, cp])]
}

/// A box with 4 vertices per face (24 in all, so vertex normals are exactly face normals),
/// half sizes `half` along `axes`, centred at `centre`, outward counter-clockwise triangles.
pub fn box_mesh(half: [f64; 3], axes: [[f64; 3]; 3], centre: [f64; 3]) -> Mesh {
    let mut positions = Vec::new();
    let mut triangles = Vec::new();
    for k in 0..3 {
        for sign in [-1.0f64, 1.0] {
            // Face with outward normal sign·axes[k]; (u, v) span it with u × v = normal.
            let (u, v) = ((k + 1) % 3, (k + 2) % 3);
            let (u, v) = if sign > 0.0 { (u, v) } else { (v, u) };
            let base = positions.len() as u32;
            for (su, sv) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                let mut p = centre;
                for c in 0..3 {
                    p[c] += sign * half[k] * axes[k][c] + su * half[u] * axes[u][c] + sv * half[v] * axes[v][c];
                }
                positions.push(p.map(|x| x as f32));
            }
            triangles.push([base, base + 1, base + 2]);
            triangles.push([base, base + 2, base + 3]);
        }
    }
    Mesh::new(positions, triangles)
}

/// Reads the binary little-endian PLY layout of `human_gt.ply` (float x,y,z; uchar-int face
/// lists of triangles). Only that layout: this is a fixture reader, not the project's PLY reader.
pub fn read_human_gt() -> Mesh {
    let bytes = std::fs::read(HUMAN_GT_PLY).expect("human_gt.ply is in ../shared/data/psr");
    let header_end = bytes.windows(11).position(|w| w == b"end_header\n").expect("PLY header") + 11;
    let header = std::str::from_utf8(&bytes[..header_end]).expect("ASCII header");
    let count = |element: &str| -> usize {
        header
            .lines()
            .find_map(|l| l.strip_prefix(&format!("element {element} ")))
            .and_then(|n| n.trim().parse().ok())
            .expect("element count")
    };
    let (n_vertices, n_faces) = (count("vertex"), count("face"));
    let f32_at = |o: usize| f32::from_le_bytes(bytes[o..o + 4].try_into().unwrap());
    let u32_at = |o: usize| i32::from_le_bytes(bytes[o..o + 4].try_into().unwrap()) as u32;
    let positions: Vec<[f32; 3]> =
        (0..n_vertices).map(|i| [0, 1, 2].map(|k| f32_at(header_end + i * 12 + k * 4))).collect();
    let mut o = header_end + n_vertices * 12;
    let mut triangles = Vec::with_capacity(n_faces);
    for _ in 0..n_faces {
        assert_eq!(bytes[o], 3, "triangles only");
        triangles.push([u32_at(o + 1), u32_at(o + 5), u32_at(o + 9)]);
        o += 13;
    }
    Mesh::new(positions, triangles)
}

/// The human body centred and scaled to 1.8 units tall, as ECON's crop frames a person
/// (1 unit = 256 px at 512²).
pub fn human_in_crop() -> Mesh {
    let mut mesh = read_human_gt();
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for p in &mesh.positions {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let scale = 1.8 / (hi[1] - lo[1]);
    for p in &mut mesh.positions {
        for k in 0..3 {
            p[k] = (p[k] - (lo[k] + hi[k]) / 2.0) * scale;
        }
    }
    mesh
}
