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

/// Steepest slope |∂z/∂x| a normal predicts in [`DepthJumps`] (|n_z| clamped at 0.1): faces
/// steeper than that are already dropped by any `min_abs_normal_z` above 0.1.
const MAX_PREDICTED_SLOPE: f64 = 10.0;

/// Drops faces that span a depth discontinuity: an edge whose depth change differs from the
/// change the normals at its two ends predict by more than `max_jump` (the frame's units).
/// Integration smears a step in depth over a pixel or two, leaving faces too steep for the
/// surface on either side yet not steep enough for `min_abs_normal_z` (ECON's only test): in
/// side views they stand out as ragged fins where a limb passes in front of another.
#[derive(Debug, Clone, Copy)]
pub struct DepthJumps<'a> {
    /// Unit normal per pixel, in the positions' frame.
    pub normal: &'a [[f64; 3]],
    pub max_jump: f64,
}

impl DepthJumps<'_> {
    /// Whether the edge from `a` to `b` follows the surface its end normals describe.
    fn edge_ok(&self, position: &[[f64; 3]], a: usize, b: usize) -> bool {
        let (p, q) = (position[a], position[b]);
        let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
        let min_abs_nz = 1.0 / MAX_PREDICTED_SLOPE;
        let limit = MAX_PREDICTED_SLOPE * dx.abs().max(dy.abs());
        let predicted = |n: [f64; 3]| {
            let nz = if n[2] >= 0.0 { n[2].max(min_abs_nz) } else { n[2].min(-min_abs_nz) };
            (-(n[0] / nz) * dx - (n[1] / nz) * dy).clamp(-limit, limit)
        };
        let dz_predicted = 0.5 * (predicted(self.normal[a]) + predicted(self.normal[b]));
        ((q[2] - p[2]) - dz_predicted).abs() <= self.max_jump
    }
}

/// Triangulates the pixels with `keep[i]` of `grid`, with vertex `i` at `position[i]` (a frame
/// with x right, y up, z toward the camera). For every 2×2 block fully kept with top-left
/// `tl`: `[tl, bl, br]` and `[tl, br, tr]` (reversed for [`Facing::AwayFromCamera`]). Faces with
/// `|n̂_z| ≤ min_abs_normal_z` are dropped (ECON: 0.2), and with `jumps` the faces across depth
/// discontinuities; then unreferenced vertices.
pub fn grid_mesh(
    grid: &PixelGrid,
    position: &[[f64; 3]],
    keep: &[bool],
    facing: Facing,
    min_abs_normal_z: f64,
    jumps: Option<DepthJumps<'_>>,
) -> Mesh {
    let n = grid.n_pixels();
    let mut triangles: Vec<[u32; 3]> = Vec::with_capacity(2 * n);
    let kept = |j: u32| j != NO_PIXEL && keep[j as usize];
    let face_ok = |t: [u32; 3]| {
        if let Some(j) = &jumps {
            let [a, b, c] = t.map(|v| v as usize);
            if !(j.edge_ok(position, a, b) && j.edge_ok(position, b, c) && j.edge_ok(position, c, a)) {
                return false;
            }
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A 12×12 grid, x right and y up in pixel units, with depth `z(col)` and normals `n(col)`.
    fn surface(z: impl Fn(f64) -> f64, n: impl Fn(f64) -> [f64; 3]) -> (PixelGrid, Vec<[f64; 3]>, Vec<[f64; 3]>) {
        let grid = PixelGrid::new(12, 12, &[true; 144]);
        let position = grid.pixels.iter().map(|&(row, col)| [col as f64, -(row as f64), z(col as f64)]).collect();
        let normal = grid.pixels.iter().map(|&(_, col)| n(col as f64)).collect();
        (grid, position, normal)
    }

    #[test]
    fn depth_jumps_drop_the_faces_across_a_step_and_keep_a_steep_slope() {
        let keep = vec![true; 144];
        let faces = |grid: &PixelGrid, position: &[[f64; 3]], normal: &[[f64; 3]], jumps: bool| {
            let j = jumps.then_some(DepthJumps { normal, max_jump: 1.0 });
            grid_mesh(grid, position, &keep, Facing::TowardCamera, 0.2, j).triangles.len()
        };
        // Two planes facing the camera, 3 px apart: a step smeared over one pixel column.
        let (grid, position, normal) = surface(|c| if c < 6.0 { 0.0 } else { 3.0 }, |_| [0.0, 0.0, 1.0]);
        let all = 2 * 11 * 11;
        // |n̂_z| of the step faces is 1/√10 ≈ 0.32: ECON's test keeps them all.
        assert_eq!(faces(&grid, &position, &normal, false), all);
        // The faces with a vertex on each side of the step go; the 10 columns of blocks on either side stay.
        assert_eq!(faces(&grid, &position, &normal, true), all - 2 * 11);
        // A plane rising 3 px per px (|n̂_z| ≈ 0.32) whose normals say so: nothing is dropped.
        let s = 3.0f64;
        let len = (1.0 + s * s).sqrt();
        let (grid, position, normal) = surface(|c| s * c, |_| [-s / len, 0.0, 1.0 / len]);
        assert_eq!(faces(&grid, &position, &normal, true), all);
        // The same plane with normals facing the camera is a staircase of jumps: everything goes.
        let (grid, position, flat) = surface(|c| s * c, |_| [0.0, 0.0, 1.0]);
        assert_eq!(faces(&grid, &position, &flat, true), 0);
    }
}
