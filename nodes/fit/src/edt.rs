//! Exact Euclidean distance transforms of binary masks (Felzenszwalb & Huttenlocher's
//! lower-envelope algorithm, one pass per axis) and the signed distance field the silhouette
//! term samples with its gradient.

/// Squared distance, in pixels², from every pixel to the nearest pixel where `seed` is true
/// (`f64::INFINITY` everywhere when there is none).
pub fn squared_distance_to(seed: &[bool], width: usize, height: usize) -> Vec<f64> {
    assert_eq!(seed.len(), width * height, "mask size");
    let mut grid: Vec<f64> = seed.iter().map(|&s| if s { 0.0 } else { f64::INFINITY }).collect();
    let mut line = Vec::new();
    let mut out = Vec::new();
    // Columns, then rows.
    for c in 0..width {
        line.clear();
        line.extend((0..height).map(|r| grid[r * width + c]));
        lower_envelope(&line, &mut out);
        for r in 0..height {
            grid[r * width + c] = out[r];
        }
    }
    for r in 0..height {
        line.clear();
        line.extend_from_slice(&grid[r * width..(r + 1) * width]);
        lower_envelope(&line, &mut out);
        grid[r * width..(r + 1) * width].copy_from_slice(&out);
    }
    grid
}

/// One dimension: `out[q] = min_p (q − p)² + f[p]`.
fn lower_envelope(f: &[f64], out: &mut Vec<f64>) {
    let n = f.len();
    out.clear();
    out.resize(n, f64::INFINITY);
    let sites: Vec<usize> = (0..n).filter(|&p| f[p].is_finite()).collect();
    if sites.is_empty() {
        return;
    }
    // v: parabola apexes, z: boundaries between them.
    let mut v: Vec<usize> = Vec::with_capacity(sites.len());
    let mut z: Vec<f64> = Vec::with_capacity(sites.len() + 1);
    for &q in &sites {
        let fq = f[q] + (q * q) as f64;
        loop {
            match v.last() {
                None => {
                    v.push(q);
                    z.clear();
                    z.push(f64::NEG_INFINITY);
                    break;
                }
                Some(&p) => {
                    let s = (fq - (f[p] + (p * p) as f64)) / (2.0 * (q as f64 - p as f64));
                    if s <= *z.last().unwrap_or(&f64::NEG_INFINITY) {
                        v.pop();
                        z.pop();
                        continue;
                    }
                    v.push(q);
                    z.push(s);
                    break;
                }
            }
        }
    }
    let mut k = 0;
    for (q, o) in out.iter_mut().enumerate() {
        while k + 1 < v.len() && z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        let d = q as f64 - p as f64;
        *o = d * d + f[p];
    }
}

/// A signed distance field of a mask on its pixel grid: negative inside, positive outside,
/// zero half-way between an inside and an outside pixel centre, in pixels.
#[derive(Debug, Clone)]
pub struct SignedDistance {
    pub width: usize,
    pub height: usize,
    pub values_px: Vec<f64>,
}

impl SignedDistance {
    pub fn of_mask(mask: &[bool], width: usize, height: usize) -> SignedDistance {
        let inside = squared_distance_to(mask, width, height);
        let outside_seed: Vec<bool> = mask.iter().map(|&m| !m).collect();
        let outside = squared_distance_to(&outside_seed, width, height);
        let values_px = mask
            .iter()
            .zip(inside.iter().zip(&outside))
            .map(|(&m, (&di, &d_o))| if m { -(d_o.sqrt() - 0.5) } else { di.sqrt() - 0.5 })
            .collect();
        SignedDistance { width, height, values_px }
    }

    /// Bilinear value and gradient (d/dx, d/dy) at continuous pixel coordinates (x = column,
    /// y = row, pixel centres at +0.5). Outside the grid the field continues linearly with the
    /// distance to the border (so bodies leaving the image are pulled back).
    pub fn sample(&self, x: f64, y: f64) -> (f64, [f64; 2]) {
        let (w, h) = (self.width as f64, self.height as f64);
        let cx = x.clamp(0.5, w - 0.5);
        let cy = y.clamp(0.5, h - 0.5);
        let fx = cx - 0.5;
        let fy = cy - 0.5;
        let j0 = (fx.floor() as usize).min(self.width.saturating_sub(2));
        let i0 = (fy.floor() as usize).min(self.height.saturating_sub(2));
        let (j1, i1) = ((j0 + 1).min(self.width - 1), (i0 + 1).min(self.height - 1));
        let tx = (fx - j0 as f64).clamp(0.0, 1.0);
        let ty = (fy - i0 as f64).clamp(0.0, 1.0);
        let at = |i: usize, j: usize| self.values_px[i * self.width + j];
        let (a, b, c, d) = (at(i0, j0), at(i0, j1), at(i1, j0), at(i1, j1));
        let value = a * (1.0 - tx) * (1.0 - ty) + b * tx * (1.0 - ty) + c * (1.0 - tx) * ty + d * tx * ty;
        let mut gx = if j1 > j0 { (b - a) * (1.0 - ty) + (d - c) * ty } else { 0.0 };
        let mut gy = if i1 > i0 { (c - a) * (1.0 - tx) + (d - b) * tx } else { 0.0 };
        let mut value = value;
        // Beyond the border: + distance outside the grid, slope 1 away from the image.
        if x != cx {
            value += (x - cx).abs();
            gx = (x - cx).signum();
        }
        if y != cy {
            value += (y - cy).abs();
            gy = (y - cy).signum();
        }
        (value, [gx, gy])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_brute_force_on_a_random_mask() {
        let (w, h) = (23, 17);
        let mut state = 12345u64;
        let mask: Vec<bool> = (0..w * h)
            .map(|_| {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (state >> 33) % 7 == 0
            })
            .collect();
        let d2 = squared_distance_to(&mask, w, h);
        for i in 0..h {
            for j in 0..w {
                let mut best = f64::INFINITY;
                for k in 0..h {
                    for l in 0..w {
                        if mask[k * w + l] {
                            let d = ((i as f64 - k as f64).powi(2) + (j as f64 - l as f64).powi(2)) as f64;
                            best = best.min(d);
                        }
                    }
                }
                assert_eq!(d2[i * w + j], best, "pixel ({i}, {j})");
            }
        }
    }

    #[test]
    fn signed_distance_of_a_disc_is_the_radius_difference() {
        let (w, h) = (64, 64);
        let r = 20.0;
        let mask: Vec<bool> = (0..w * h)
            .map(|k| {
                let (i, j) = ((k / w) as f64 + 0.5, (k % w) as f64 + 0.5);
                ((i - 32.0).powi(2) + (j - 32.0).powi(2)).sqrt() < r
            })
            .collect();
        let sdf = SignedDistance::of_mask(&mask, w, h);
        for &(x, y) in &[(32.0, 32.0 + 30.0), (32.0 + 5.0, 32.0), (32.0 + 20.0, 32.0), (10.0, 40.0)] {
            let (value, grad) = sdf.sample(x, y);
            let radial = ((x - 32.0f64).powi(2) + (y - 32.0f64).powi(2)).sqrt();
            assert!((value - (radial - r)).abs() < 1.0, "at ({x}, {y}): {value} vs {}", radial - r);
            let gnorm = (grad[0] * grad[0] + grad[1] * grad[1]).sqrt();
            assert!((gnorm - 1.0).abs() < 0.3, "gradient {grad:?}");
        }
        // Outside the image the field keeps growing.
        assert!(sdf.sample(-10.0, 32.0).0 > sdf.sample(0.5, 32.0).0 + 9.0);
        let empty = SignedDistance::of_mask(&vec![false; 16], 4, 4);
        assert!(empty.values_px.iter().all(|v| v.is_infinite()));
    }
}
