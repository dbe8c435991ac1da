//! Where the clothed silhouette follows the body's, and the d-BiNI pixels of one side that
//! stand far off the body there while the other side lies on it (`dbini`'s `far_side_drop`).
//!
//! A distance transform of each mask says how far a pixel is from its mask's edge; inside a limb
//! the clothes follow (a bare leg below a hem, a sleeve) the clothed mask and the clothed mask
//! ∩ body mask give the same distance, under a skirt the first is the skirt's and the second the
//! leg's.

use crate::grid::PixelGrid;
use crate::integrate::DepthPrior;

/// Exact Euclidean distance (pixels) from each cell of a `width × height` image to the nearest
/// cell where `inside` is false; cells beyond the image count as outside. The separable
/// lower-envelope transform of the squared distances, columns then rows.
pub fn distance_to_outside(width: usize, height: usize, inside: &[bool]) -> Vec<f64> {
    assert_eq!(inside.len(), width * height, "mask size");
    let mut d2: Vec<f64> = inside.iter().map(|&i| if i { f64::INFINITY } else { 0.0 }).collect();
    let (mut column, mut column_out) = (vec![0.0; height], vec![0.0; height]);
    for c in 0..width {
        for r in 0..height {
            column[r] = d2[r * width + c];
        }
        squared_distance_1d(&column, &mut column_out);
        for r in 0..height {
            d2[r * width + c] = column_out[r];
        }
    }
    let mut row_out = vec![0.0; width];
    for r in 0..height {
        let row = &mut d2[r * width..(r + 1) * width];
        squared_distance_1d(row, &mut row_out);
        row.copy_from_slice(&row_out);
    }
    d2.into_iter().map(f64::sqrt).collect()
}

/// `out[x] = min over sites s of (x − s)² + f[s]`, the sites being the cells with finite `f`
/// and one virtual outside cell (f = 0) beyond each end.
fn squared_distance_1d(f: &[f64], out: &mut [f64]) {
    let n = f.len();
    let sites = std::iter::once((-1.0, 0.0))
        .chain(f.iter().enumerate().filter(|(_, v)| v.is_finite()).map(|(q, &v)| (q as f64, v)))
        .chain(std::iter::once((n as f64, 0.0)));
    // The lower envelope: parabola `hull[k]` is lowest from `starts[k]` on.
    let mut hull: Vec<(f64, f64)> = Vec::with_capacity(n + 2);
    let mut starts: Vec<f64> = Vec::with_capacity(n + 2);
    for (sq, fq) in sites {
        loop {
            let Some(&(sp, fp)) = hull.last() else {
                hull.push((sq, fq));
                starts.push(f64::NEG_INFINITY);
                break;
            };
            // Where the new parabola becomes lower than the last one on the hull.
            let x = ((fq + sq * sq) - (fp + sp * sp)) / (2.0 * (sq - sp));
            if hull.len() > 1 && x <= starts[starts.len() - 1] {
                hull.pop();
                starts.pop();
            } else {
                hull.push((sq, fq));
                starts.push(x);
                break;
            }
        }
    }
    let mut k = 0;
    for (q, o) in out.iter_mut().enumerate() {
        let x = q as f64;
        while k + 1 < hull.len() && starts[k + 1] <= x {
            k += 1;
        }
        let (s, fs) = hull[k];
        *o = (x - s) * (x - s) + fs;
    }
}

/// The grid pixels where the clothed silhouette follows the body's: both priors are valid, and
/// the distance to the nearest pixel outside the mask (the grid) differs from the distance to
/// the nearest pixel outside mask ∩ Ω_z by at most `tolerance_px`.
pub fn tight_pixels(grid: &PixelGrid, prior_front: &DepthPrior, prior_back: &DepthPrior, tolerance_px: f64) -> Vec<bool> {
    let (w, h) = (grid.width as usize, grid.height as usize);
    let mut cloth = vec![false; w * h];
    let mut body = vec![false; w * h];
    for (i, &(row, col)) in grid.pixels.iter().enumerate() {
        let cell = row as usize * w + col as usize;
        cloth[cell] = true;
        body[cell] = prior_front.valid[i] && prior_back.valid[i];
    }
    let (d_cloth, d_body) = (distance_to_outside(w, h, &cloth), distance_to_outside(w, h, &body));
    grid.pixels
        .iter()
        .map(|&(row, col)| {
            let cell = row as usize * w + col as usize;
            body[cell] && (d_cloth[cell] - d_body[cell]).abs() <= tolerance_px
        })
        .collect()
}

/// Which side's pixels stand far off the body where the other side lies on it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FarSide {
    /// A side this much (pixels) beyond its prior: in front of the front prior, behind the back.
    pub far_px: f64,
    /// The other side within this much (pixels) of its prior.
    pub near_px: f64,
    /// [`tight_pixels`]' tolerance (pixels).
    pub mask_tolerance_px: f64,
}

/// Per pixel, whether the front (`.0`) or the back (`.1`) stands off the body as [`FarSide`]
/// says, among the [`tight_pixels`]. Depths in pixels, growing away from the front camera.
pub fn far_side_pixels(
    grid: &PixelGrid,
    z_front: &[f64],
    z_back: &[f64],
    prior_front: &DepthPrior,
    prior_back: &DepthPrior,
    rule: FarSide,
) -> (Vec<bool>, Vec<bool>) {
    let tight = tight_pixels(grid, prior_front, prior_back, rule.mask_tolerance_px);
    let n = grid.n_pixels();
    let (mut front, mut back) = (vec![false; n], vec![false; n]);
    for i in (0..n).filter(|&i| tight[i]) {
        let front_out = prior_front.value[i] - z_front[i];
        let back_out = z_back[i] - prior_back.value[i];
        front[i] = front_out > rule.far_px && back_out.abs() <= rule.near_px;
        back[i] = back_out > rule.far_px && front_out.abs() <= rule.near_px;
    }
    (front, back)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute_force(width: usize, height: usize, inside: &[bool]) -> Vec<f64> {
        let mut out = vec![0.0; width * height];
        for r in 0..height {
            for c in 0..width {
                if !inside[r * width + c] {
                    continue;
                }
                let mut best = f64::INFINITY;
                // Outside cells, including a one-cell ring beyond the image.
                for rr in -1..=height as i64 {
                    for cc in -1..=width as i64 {
                        let beyond = rr < 0 || cc < 0 || rr >= height as i64 || cc >= width as i64;
                        if beyond || !inside[rr as usize * width + cc as usize] {
                            let d = ((rr - r as i64).pow(2) + (cc - c as i64).pow(2)) as f64;
                            best = best.min(d);
                        }
                    }
                }
                out[r * width + c] = best.sqrt();
            }
        }
        out
    }

    #[test]
    fn the_distance_transform_is_exact() {
        let (w, h) = (13, 9);
        // A blob with a hole and a notch, touching the image's top edge.
        let inside: Vec<bool> = (0..w * h)
            .map(|k| {
                let (r, c) = ((k / w) as i64, (k % w) as i64);
                let blob = (r - 3).pow(2) + (c - 6).pow(2) <= 20;
                blob && !(r == 4 && c == 6) && !(r == 1 && c >= 9)
            })
            .collect();
        let fast = distance_to_outside(w, h, &inside);
        let slow = brute_force(w, h, &inside);
        for (k, (a, b)) in fast.iter().zip(&slow).enumerate() {
            assert!((a - b).abs() < 1e-12, "cell {k}: {a} vs {b}");
        }
        assert!(distance_to_outside(4, 3, &[true; 12]).iter().all(|&d| d >= 1.0), "the border is outside");
    }

    /// A 3-column "leg" (rows 0–9) whose body prior covers it all, beside a "skirt" column the
    /// body does not reach.
    fn leg_and_skirt() -> (PixelGrid, DepthPrior, DepthPrior) {
        let (w, h) = (6u32, 10u32);
        let mask: Vec<bool> = (0..w * h).map(|k| (1..=4).contains(&(k % w))).collect();
        let grid = PixelGrid::new(w, h, &mask);
        let valid: Vec<bool> = grid.pixels.iter().map(|&(_, col)| col <= 3).collect();
        let prior = |value: f64| DepthPrior { value: vec![value; grid.n_pixels()], valid: valid.clone() };
        let (front, back) = (prior(0.0), prior(10.0));
        (grid, front, back)
    }

    #[test]
    fn the_back_of_a_leg_far_behind_the_body_is_found_where_its_front_is_on_the_body() {
        let (grid, prior_front, prior_back) = leg_and_skirt();
        let tight = tight_pixels(&grid, &prior_front, &prior_back, 0.5);
        // Column 4 has no body; columns 1–3 are body but column 3 lies beside it, where the
        // clothed mask's edge is farther than the body's (away from the top and bottom rows,
        // where the image border is the nearest edge of both).
        for (&(row, col), &t) in grid.pixels.iter().zip(&tight) {
            if (2..=7).contains(&row) {
                assert_eq!(t, col <= 2, "({row}, {col})");
            }
        }
        let n = grid.n_pixels();
        let z_front = vec![1.0; n];
        // The back of rows ≥ 5 stands 30 px behind the body; rows < 5 lie on it.
        let z_back: Vec<f64> = grid.pixels.iter().map(|&(row, _)| if row >= 5 { 40.0 } else { 11.0 }).collect();
        let rule = FarSide { far_px: 20.0, near_px: 5.0, mask_tolerance_px: 0.5 };
        let (front, back) = far_side_pixels(&grid, &z_front, &z_back, &prior_front, &prior_back, rule);
        assert!(front.iter().all(|&f| !f));
        for (&(row, col), &b) in grid.pixels.iter().zip(&back) {
            assert_eq!(b, row >= 5 && tight[grid.index_of_cell[(row * 6 + col) as usize] as usize], "({row}, {col})");
            if (5..=7).contains(&row) {
                assert_eq!(b, col <= 2, "({row}, {col})");
            }
        }
        // With the front off the body too (loose cloth on both sides), nothing is found.
        let z_front_loose = vec![-10.0; n];
        let (_, back) = far_side_pixels(&grid, &z_front_loose, &z_back, &prior_front, &prior_back, rule);
        assert!(back.iter().all(|&b| !b));
    }
}
