//! IF-Nets+ (ECON_IF, §6.2) input preparation: the soft one-hot voxelisation of the d-BiNI
//! front/back depth maps and the query-point layout of the coarse-to-fine evaluation. The
//! `complete.ifnet` node (network + marching cubes) is not written yet.

use econ_types::{DepthKind, DepthMap};

/// Errors of the IF-Nets+ input preparation.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum IfnetError {
    #[error("depth map `{which}` holds {kind:?}; world Z (DepthKind::WorldZ) is needed")]
    WrongKind { which: &'static str, kind: DepthKind },
    #[error("depth maps are {front_w}×{front_h} and {back_w}×{back_h}; both must be the same square, twice the voxel resolution {voxel_res}")]
    WrongSize { front_w: u32, front_h: u32, back_w: u32, back_h: u32, voxel_res: usize },
}

/// 2×2 average (torchvision ≤ 0.16 `Resize(256)` on a 512² tensor); NaN propagates.
fn halve(depth: &[f32], side: usize) -> Vec<f32> {
    let half = side / 2;
    let mut out = vec![0.0f32; half * half];
    for i in 0..half {
        for j in 0..half {
            let at = |r: usize, c: usize| depth[r * side + c];
            out[i * half + j] = (at(2 * i, 2 * j) + at(2 * i, 2 * j + 1) + at(2 * i + 1, 2 * j) + at(2 * i + 1, 2 * j + 1)) / 4.0;
        }
    }
    out
}

/// `TestDataset.depth_to_voxel`: front and back world-Z maps (2·`voxel_res` square) → a
/// `[k, i, j]` grid of `voxel_res³` (k ↑ = +Z toward the camera, i = image row down, j = +X),
/// value `frac` at `ceil(idx)` and `1 − frac` at `floor(idx)` per side, with
/// `idx = clip((Z+1)·0.5·voxel_res − 1, 0, voxel_res − 1)`; columns whose front index is exactly
/// `voxel_res/2 − 1` (Z = 0, i.e. no depth) are zeroed.
pub fn depth_voxels(front: &DepthMap, back: &DepthMap, voxel_res: usize) -> Result<Vec<f32>, IfnetError> {
    for (which, map) in [("front", front), ("back", back)] {
        if map.kind != DepthKind::WorldZ {
            return Err(IfnetError::WrongKind { which, kind: map.kind });
        }
    }
    let side = 2 * voxel_res;
    if [front.width, front.height, back.width, back.height].iter().any(|&d| d as usize != side) {
        return Err(IfnetError::WrongSize {
            front_w: front.width,
            front_h: front.height,
            back_w: back.width,
            back_h: back.height,
            voxel_res,
        });
    }
    let front_small = halve(&front.depth, side);
    let back_small = halve(&back.depth, side);
    let r = voxel_res;
    let mut grid = vec![0.0f32; r * r * r];
    let empty_idx = (r / 2 - 1) as f32;
    for pixel in 0..r * r {
        let valid = !front_small[pixel].is_nan();
        let z_front = if valid { front_small[pixel] } else { 0.0 };
        let z_back = if back_small[pixel].is_nan() || !valid { 0.0 } else { back_small[pixel] };
        let index = |z: f32| ((z + 1.0) * 0.5 * r as f32 - 1.0).clamp(0.0, (r - 1) as f32);
        let idx_front = index(z_front);
        if idx_front == empty_idx {
            continue;
        }
        for idx in [idx_front, index(z_back)] {
            let (lo, hi) = (idx.floor(), idx.ceil());
            let frac = idx - lo;
            grid[lo as usize * r * r + pixel] += 1.0 - frac;
            grid[hi as usize * r * r + pixel] += frac;
        }
    }
    Ok(grid)
}

/// World point of integer coordinate `(cx, cy, cz)` on an `n_per_axis`-point grid:
/// `coord/(n−1)·(b_max − b_min) + b_min` with `b_min = (−1, +1, −1)`, `b_max = (+1, −1, +1)`
/// (y flipped: the grid's H index grows downwards in the image, i.e. toward world −Y).
pub fn query_point(cx: usize, cy: usize, cz: usize, n_per_axis: usize) -> [f32; 3] {
    let t = |c: usize| c as f32 / (n_per_axis - 1) as f32;
    [-1.0 + 2.0 * t(cx), 1.0 - 2.0 * t(cy), -1.0 + 2.0 * t(cz)]
}

/// ECON's level sizes: `2^5+1 … mcube_res+1` (256 → [33, 65, 129, 257]).
pub fn level_sizes(mcube_res: usize) -> Vec<usize> {
    let mut sizes = Vec::new();
    let mut n = 32;
    while n <= mcube_res {
        sizes.push(n + 1);
        n *= 2;
    }
    sizes
}

#[cfg(test)]
mod tests {
    use super::*;

    fn constant_map(side: u32, z: f32) -> DepthMap {
        DepthMap { width: side, height: side, kind: DepthKind::WorldZ, depth: vec![z; (side * side) as usize] }
    }

    #[test]
    fn integer_depth_indices_put_all_weight_in_one_voxel_per_side() {
        // r = 8: front Z = 0.5 → idx (1.5)·4 − 1 = 5; back Z = −0.5 → idx 0.5·4 − 1 = 1.
        let grid = depth_voxels(&constant_map(16, 0.5), &constant_map(16, -0.5), 8).unwrap();
        let column: Vec<f32> = (0..8).map(|k| grid[k * 64 + 9]).collect();
        assert_eq!(column, vec![0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
    }

    #[test]
    fn fractional_indices_split_linearly_and_empty_columns_stay_zero() {
        // r = 8: front Z = 0.6 → idx 5.4: 0.6 at k=5, 0.4 at k=6. Back NaN → Z 0 → idx 3.
        let mut back = constant_map(16, f32::NAN);
        back.depth[0] = 0.0;
        let mut front = constant_map(16, 0.6);
        // Pixel block (0,0) has no front depth (NaN) → column zeroed (front idx = 3).
        front.depth[0] = f32::NAN;
        let grid = depth_voxels(&front, &back, 8).unwrap();
        let column = |p: usize| (0..8).map(|k| grid[k * 64 + p]).collect::<Vec<f32>>();
        let c = column(9);
        assert!((c[5] - 0.6).abs() < 1e-5 && (c[6] - 0.4).abs() < 1e-5 && (c[3] - 1.0).abs() < 1e-6, "{c:?}");
        assert!(column(0).iter().all(|&v| v == 0.0));
    }

    #[test]
    fn query_grid_corners_follow_the_flipped_y_bounds_and_levels_double() {
        assert_eq!(query_point(0, 0, 0, 33), [-1.0, 1.0, -1.0]);
        assert_eq!(query_point(32, 32, 32, 33), [1.0, -1.0, 1.0]);
        assert_eq!(query_point(16, 16, 16, 33), [0.0, 0.0, 0.0]);
        assert_eq!(level_sizes(256), vec![33, 65, 129, 257]);
        assert_eq!(level_sizes(512), vec![33, 65, 129, 257, 513]);
    }

    #[test]
    fn depth_maps_in_pixel_units_are_refused() {
        let mut front = constant_map(16, 0.5);
        front.kind = DepthKind::AxialPx;
        let err = depth_voxels(&front, &constant_map(16, 0.0), 8).unwrap_err();
        assert!(matches!(err, IfnetError::WrongKind { which: "front", .. }));
    }
}
