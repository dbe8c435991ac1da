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
pub(crate) const MAX_PREDICTED_SLOPE: f64 = 10.0;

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

/// Normals with |n_z| below this count as grazing in [`occlusion_rims`]: the pixel sits on a
/// silhouette, of the person or of a limb in front of another.
const RIM_MAX_ABS_NORMAL_Z: f64 = 0.3;
/// |n_z| clamp of the step a grazing normal predicts in [`occlusion_rims`] (slope ≤ 100).
const RIM_MIN_ABS_NORMAL_Z: f64 = 0.01;
/// A rim pixel is cut off from the surface it belongs to when the depth step to its inward
/// neighbour exceeds twice the predicted step plus this many pixels.
const RIM_STEP_MARGIN_PX: f64 = 3.0;
/// Half-width of the run of pixels, along the step, in which the body prior must jump too.
const RIM_PRIOR_WINDOW_PX: usize = 3;

/// The body depth prior [`occlusion_rims`] consults: axial px like the depths, per pixel.
#[derive(Debug, Clone, Copy)]
pub struct RimPrior<'a> {
    pub depth_px: &'a [f64],
    pub valid: &'a [bool],
}

/// The neighbour a grazing pixel's surface continues into: against the normal's in-image
/// direction along its dominant axis (a normal pointing left is the left edge of something to
/// its right; +y is one row up).
struct Inward<'a> {
    /// Pixel index of the inward neighbour.
    neighbour: usize,
    /// Which component of the normal points outward in the image (0 = x, 1 = y).
    axis: usize,
    /// +1 when that component is positive, −1 when negative.
    outward_sign: f64,
    /// Neighbour tables running along the rim's axis, one each way.
    towards: &'a [u32],
    back: &'a [u32],
}

fn inward<'a>(grid: &'a PixelGrid, i: usize, n: [f64; 3]) -> Option<Inward<'a>> {
    let [nx, ny, _] = n;
    let (neighbour, axis, outward_sign, towards, back) = if nx.abs() >= ny.abs() {
        if nx < 0.0 { (grid.right[i], 0, -1.0, &grid.right, &grid.left) } else { (grid.left[i], 0, 1.0, &grid.left, &grid.right) }
    } else if ny < 0.0 {
        (grid.up[i], 1, -1.0, &grid.up, &grid.down)
    } else {
        (grid.down[i], 1, 1.0, &grid.down, &grid.up)
    };
    (neighbour != NO_PIXEL).then_some(Inward { neighbour: neighbour as usize, axis, outward_sign, towards, back })
}

/// The one-pixel depth step (≥ 0, px) that normal `n` predicts outward along `inward`'s axis:
/// |n_axis| / |n_z|, |n_z| clamped at 0.01; 0 where `n` points inward on that axis.
fn predicted_step_px(n: [f64; 3], inward: &Inward<'_>) -> f64 {
    (n[inward.axis] * inward.outward_sign).max(0.0) / n[2].abs().max(RIM_MIN_ABS_NORMAL_Z)
}

/// Pixels on the rim of an occluding limb that integration attached to the surface behind it.
/// Where a limb passes in front of another, the limb's outermost pixel has a grazing normal
/// whose in-image direction says which side it belongs to: the surface continues from it
/// against that direction (a normal pointing left is the left edge of something to its right).
/// Integration cannot tell the two sides of the step apart from that pixel's clamped slope and
/// often joins it to the far surface, which then rises by several pixels into a one-pixel lip:
/// in side views, a ragged fin along the step. A pixel is flagged when
/// - its normal is grazing (|n_z| < 0.3),
/// - the depth step to its inward neighbour is far larger than the normal predicts,
/// - it lies on the far side of that step as seen by `facing`'s camera (a lip on the surface
///   behind; `depth_px` is axial depth from the front camera, growing away from it), and
/// - the body prior jumps there too (within 3 px along the step, by at least half the step):
///   the body says a limb passes in front of another. Without that test, rolled hems and other
///   edges curving faster than a pixel resolves, whose steps also exceed their normals', are
///   flagged (measured on a dress: +0.07 cm Chamfer).
///
/// `normal` is per pixel, x right, y up (back normals may have z < 0).
pub fn occlusion_rims(grid: &PixelGrid, depth_px: &[f64], normal: &[[f64; 3]], facing: Facing, prior: RimPrior<'_>) -> Vec<bool> {
    // The largest prior jump between consecutive valid pixels on the run through `i`.
    let prior_jump = |i: usize, towards: &[u32], back: &[u32]| -> f64 {
        let mut run = vec![i];
        for table in [towards, back] {
            let mut at = i;
            for _ in 0..RIM_PRIOR_WINDOW_PX {
                match table[at] {
                    NO_PIXEL => break,
                    next => {
                        at = next as usize;
                        run.push(at);
                    }
                }
            }
        }
        let values: Vec<f64> = run.iter().filter(|&&k| prior.valid[k]).map(|&k| prior.depth_px[k]).collect();
        let (lo, hi) = values.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)));
        if values.len() < 2 { 0.0 } else { hi - lo }
    };
    (0..grid.n_pixels())
        .map(|i| {
            if !(normal[i][2].abs() < RIM_MAX_ABS_NORMAL_Z) {
                return false;
            }
            let Some(inward) = inward(grid, i, normal[i]) else {
                return false;
            };
            let predicted = predicted_step_px(normal[i], &inward);
            let step = depth_px[i] - depth_px[inward.neighbour];
            let behind = match facing {
                Facing::TowardCamera => step > 0.0,
                Facing::AwayFromCamera => step < 0.0,
            };
            behind
                && step.abs() > 2.0 * predicted + RIM_STEP_MARGIN_PX
                && prior_jump(i, inward.towards, inward.back) >= 0.5 * step.abs()
        })
        .collect()
}

/// Moves the flagged `rims` of `depth_px` (from [`occlusion_rims`] on the same depths) onto the
/// limb they belong to and returns how many moved. A rim pixel gets its inward neighbour's
/// depth plus the one-pixel step the two normals predict by the trapezoid rule,
/// ½ (s_rim + s_inward) with s = |n_axis| / |n_z| along the rim's axis, s_inward capped at
/// s_rim (on a convex silhouette the slope only steepens outward, so the chord is no steeper
/// than the rim's own slope), away from `facing`'s camera: the limb's edge curves away from the
/// camera that sees it. A flag requires a step of more than 2 s_rim + 3 px, so a snapped rim
/// stays less than half-way across it, on its own limb's side; the faces to the far surface
/// then rise by the rest of the step, more than s_rim + 3 px (over 5 px for any grazing
/// normal) across one pixel, steeper than the 4.9 px at which ECON's `|n̂_z| ≤ 0.2` rule of
/// [`grid_mesh`] removes a face. Neighbour depths are taken from the depths as given, so the
/// result does not depend on the pixel order.
pub fn snap_occlusion_rims(grid: &PixelGrid, depth_px: &mut [f64], normal: &[[f64; 3]], facing: Facing, rims: &[bool]) -> usize {
    let away_from_camera = match facing {
        Facing::TowardCamera => 1.0,
        Facing::AwayFromCamera => -1.0,
    };
    let snapped: Vec<(usize, f64)> = (0..grid.n_pixels())
        .filter(|&i| rims[i])
        .filter_map(|i| {
            let inward = inward(grid, i, normal[i])?;
            let rim_step = predicted_step_px(normal[i], &inward);
            let inward_step = predicted_step_px(normal[inward.neighbour], &inward).min(rim_step);
            Some((i, depth_px[inward.neighbour] + away_from_camera * 0.5 * (rim_step + inward_step)))
        })
        .collect();
    for &(i, depth) in &snapped {
        depth_px[i] = depth;
    }
    snapped.len()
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
    fn occlusion_rims_flag_the_limb_edge_joined_to_the_far_surface_only() {
        // Axial depth growing away from the camera. Columns 0–5: a far plane at 40 px facing the
        // camera; columns 6–11: a near limb at 0 px whose left edge (column 6) has a grazing
        // normal pointing left (slope 4).
        let normal = |c: f64| if c == 6.0 { [-0.97, 0.0, 0.243] } else { [0.0, 0.0, 1.0] };
        let (grid, _, normals) = surface(|_| 0.0, normal);
        let depth = |edge: f64| -> Vec<f64> {
            grid.pixels.iter().map(|&(_, col)| if col < 6 { 40.0 } else if col == 6 { edge } else { 0.0 }).collect()
        };
        let body_step: Vec<f64> = grid.pixels.iter().map(|&(_, col)| if col < 6 { 41.0 } else { 1.0 }).collect();
        let body_smooth: Vec<f64> = grid.pixels.iter().map(|&(_, col)| col as f64).collect();
        let valid = vec![true; 144];
        let flagged = |d: &[f64], body: &[f64], facing: Facing| {
            let rims = occlusion_rims(&grid, d, &normals, facing, RimPrior { depth_px: body, valid: &valid });
            grid.pixels.iter().zip(rims).filter(|(_, r)| *r).map(|(p, _)| p.1).collect::<Vec<_>>()
        };
        // The edge integrated with the limb (4 px behind it, as its slope predicts): nothing flagged.
        assert!(flagged(&depth(4.0), &body_step, Facing::TowardCamera).is_empty());
        // The edge joined to the far plane (a 4 px lip on it): the whole edge column, nothing else.
        let lip = flagged(&depth(36.0), &body_step, Facing::TowardCamera);
        assert_eq!(lip.len(), 12);
        assert!(lip.iter().all(|&c| c == 6));
        // The same step where the body is smooth (a rolled hem, not a limb in front of another): kept.
        assert!(flagged(&depth(36.0), &body_smooth, Facing::TowardCamera).is_empty());
        // Seen from behind, the edge pixel is on the near side of the step: not a lip.
        assert!(flagged(&depth(36.0), &body_step, Facing::AwayFromCamera).is_empty());
        // The person's outer silhouette: grazing normals whose inward neighbour continues smoothly.
        let (grid, _, normals) = surface(|_| 0.0, |c| if c == 0.0 { [-0.97, 0.0, 0.243] } else { [0.0, 0.0, 1.0] });
        let d: Vec<f64> = grid.pixels.iter().map(|&(_, col)| if col == 0 { 4.0 } else { 0.0 }).collect();
        let rims = occlusion_rims(&grid, &d, &normals, Facing::TowardCamera, RimPrior { depth_px: &body_step, valid: &valid });
        assert!(rims.iter().all(|r| !r));
    }

    /// Flags the rims of `depth_px` and snaps them.
    fn snap_rims(grid: &PixelGrid, depth_px: &mut [f64], normal: &[[f64; 3]], facing: Facing, prior: RimPrior<'_>) -> usize {
        let rims = occlusion_rims(grid, depth_px, normal, facing, prior);
        snap_occlusion_rims(grid, depth_px, normal, facing, &rims)
    }

    #[test]
    fn snapped_occlusion_rims_join_their_own_limb_and_the_faces_across_the_step_go() {
        // The crossed-limb step of the test above: a far plane at 40 px (columns 0–5), a near
        // limb at 0 px (columns 7–11), and its grazing left edge (column 6, slope 4) integrated
        // onto the far plane as a 4 px lip.
        let normal = |c: f64| if c == 6.0 { [-0.97, 0.0, 0.243] } else { [0.0, 0.0, 1.0] };
        let (grid, _, normals) = surface(|_| 0.0, normal);
        let lip: Vec<f64> = grid.pixels.iter().map(|&(_, col)| if col < 6 { 40.0 } else if col == 6 { 36.0 } else { 0.0 }).collect();
        let body_step: Vec<f64> = grid.pixels.iter().map(|&(_, col)| if col < 6 { 41.0 } else { 1.0 }).collect();
        let valid = vec![true; 144];
        let prior = RimPrior { depth_px: &body_step, valid: &valid };
        // Faces of the blocks whose left column is `col`, with ECON's |n̂_z| ≤ 0.2 rule only.
        let faces_at = |depth_px: &[f64], col: f32| -> usize {
            let position: Vec<[f64; 3]> =
                grid.pixels.iter().zip(depth_px).map(|(&(row, c), &d)| [c as f64, -(row as f64), -d]).collect();
            let mesh = grid_mesh(&grid, &position, &[true; 144], Facing::TowardCamera, 0.2, None);
            mesh.triangles.iter().filter(|t| t.iter().map(|&v| mesh.positions[v as usize][0]).fold(f32::INFINITY, f32::min) == col).count()
        };
        let faces_per_block_column = 2 * 11;
        // As integrated: the lip's faces to the far plane (a 4 px rise, |n̂_z| ≈ 0.24) stay as a fin,
        // those to the limb (36 px) go.
        assert_eq!(faces_at(&lip, 5.0), faces_per_block_column);
        assert_eq!(faces_at(&lip, 6.0), 0);
        let mut snapped = lip.clone();
        assert_eq!(snap_rims(&grid, &mut snapped, &normals, Facing::TowardCamera, prior), 12);
        for (&(_, col), (&before, &after)) in grid.pixels.iter().zip(lip.iter().zip(&snapped)) {
            if col == 6 {
                // The limb's depth plus ½ (4 + 0) px: the rim's slope and the flat limb's, averaged.
                assert!((after - 0.5 * (0.97 / 0.243)).abs() < 1e-9, "rim snapped to {after} px");
            } else {
                assert_eq!(before, after, "column {col} is no rim");
            }
        }
        // Snapped: the faces across the 38 px step go, the rim closes the limb's edge instead.
        assert_eq!(faces_at(&snapped, 5.0), 0);
        assert_eq!(faces_at(&snapped, 6.0), faces_per_block_column);
        // Where the body is smooth (a rolled hem), or seen from behind, nothing moves.
        let body_smooth: Vec<f64> = grid.pixels.iter().map(|&(_, col)| col as f64).collect();
        let mut hem = lip.clone();
        let smooth = RimPrior { depth_px: &body_smooth, valid: &valid };
        assert_eq!(snap_rims(&grid, &mut hem, &normals, Facing::TowardCamera, smooth), 0);
        let mut from_behind = lip.clone();
        assert_eq!(snap_rims(&grid, &mut from_behind, &normals, Facing::AwayFromCamera, prior), 0);
        assert_eq!((hem, from_behind), (lip.clone(), lip));
    }

    #[test]
    fn snapped_back_rims_move_away_from_the_back_camera() {
        // The back surface of the same crossing, mirrored in depth: the back camera looks from
        // +depth, the near limb's back at 40 px, the far surface's at 0 px, the rim joined to
        // the far one as a lip at 4 px; the rim curves toward the front camera, to 40 − 2 px.
        let normal = |c: f64| if c == 6.0 { [-0.97, 0.0, -0.243] } else { [0.0, 0.0, -1.0] };
        let (grid, _, normals) = surface(|_| 0.0, normal);
        let lip: Vec<f64> = grid.pixels.iter().map(|&(_, col)| if col < 6 { 0.0 } else if col == 6 { 4.0 } else { 40.0 }).collect();
        let body: Vec<f64> = grid.pixels.iter().map(|&(_, col)| if col < 6 { 1.0 } else { 41.0 }).collect();
        let valid = vec![true; 144];
        let mut snapped = lip.clone();
        let n = snap_rims(&grid, &mut snapped, &normals, Facing::AwayFromCamera, RimPrior { depth_px: &body, valid: &valid });
        assert_eq!(n, 12);
        for (&(_, col), &d) in grid.pixels.iter().zip(&snapped) {
            let expected = if col == 6 { 40.0 - 0.5 * (0.97 / 0.243) } else if col < 6 { 0.0 } else { 40.0 };
            assert!((d - expected).abs() < 1e-9, "column {col}: {d} px");
        }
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
