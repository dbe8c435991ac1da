//! 2.5D surface meshes from integrated depth: two triangles per 2×2 pixel block inside the
//! domain, wound outward, with faces nearly parallel to the viewing axis removed.

use econ_types::Mesh;

use crate::grid::{NO_PIXEL, PixelGrid};

/// Which way the surface faces.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Facing {
    /// Outward normals toward the camera (+z of the output frame).
    TowardCamera,
    /// Outward normals away from the camera (back surfaces).
    AwayFromCamera,
}

/// Triangulates the pixels with `keep[i]` of `grid`, with vertex `i` at `position[i]` (a frame
/// with x right, y up, z toward the camera). For every 2×2 block fully kept with top-left
/// `tl`: `[tl, bl, br]` and `[tl, br, tr]` (reversed for [`Facing::AwayFromCamera`]). Faces with
/// `|n̂_z| ≤ min_abs_normal_z` are dropped (ECON: 0.2), then unreferenced vertices.
pub fn grid_mesh(grid: &PixelGrid, position: &[[f64; 3]], keep: &[bool], facing: Facing, min_abs_normal_z: f64) -> Mesh {
    let n = grid.n_pixels();
    let mut triangles: Vec<[u32; 3]> = Vec::with_capacity(2 * n);
    let kept = |j: u32| j != NO_PIXEL && keep[j as usize];
    let face_ok = |t: [u32; 3]| {
        if min_abs_normal_z <= 0.0 {
            return true;
        }
        let [a, b, c] = t.map(|v| position[v as usize]);
        let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let nrm = [e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]];
        let len = (nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2]).sqrt();
        len > 0.0 && (nrm[2] / len).abs() > min_abs_normal_z
    };
    // Raster order of the top-left corners, whatever the pixel numbering.
    for tl in grid.index_of_cell.iter().filter(|&&i| i != NO_PIXEL).map(|&i| i as usize) {
        if !keep[tl] {
            continue;
        }
        let tr = grid.right[tl];
        let bl = grid.down[tl];
        if !kept(tr) || !kept(bl) {
            continue;
        }
        let br = grid.right[bl as usize];
        if !kept(br) {
            continue;
        }
        let tl = tl as u32;
        let pair = match facing {
            Facing::TowardCamera => [[tl, bl, br], [tl, br, tr]],
            Facing::AwayFromCamera => [[tl, tr, br], [tl, br, bl]],
        };
        for t in pair {
            if face_ok(t) {
                triangles.push(t);
            }
        }
    }
    let mut new_index = vec![u32::MAX; n];
    let mut positions = Vec::new();
    for t in &mut triangles {
        for v in t.iter_mut() {
            let slot = &mut new_index[*v as usize];
            if *slot == u32::MAX {
                *slot = positions.len() as u32;
                let p = position[*v as usize];
                positions.push([p[0] as f32, p[1] as f32, p[2] as f32]);
            }
            *v = *slot;
        }
    }
    Mesh::new(positions, triangles)
}
