//! `normal.oracle`'s algorithm: ground-truth normal maps degraded like a predicted normal map —
//! a masked box blur followed by seeded per-pixel angular noise.

use econ_types::NormalMap;

use crate::rng::hash64;

/// Degradation of an oracle normal map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OracleOptions {
    pub seed: u64,
    /// Angle of the per-pixel noise rotation, degrees (0 = none).
    pub noise_deg: f64,
    /// Box blur radius in pixels over the mask (0 = none).
    pub blur_radius_px: u32,
}

fn normalize(v: [f64; 3]) -> Option<[f64; 3]> {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    (n > 1e-12).then(|| v.map(|x| x / n))
}

/// The degraded map (`stream` decorrelates the front and back noise).
pub fn oracle_normals(map: &NormalMap, options: &OracleOptions, stream: u64) -> NormalMap {
    let (w, h) = (map.width as usize, map.height as usize);
    let mut normals: Vec<[f64; 3]> = map.normal_in_world.iter().map(|n| n.map(|x| x as f64)).collect();
    let r = options.blur_radius_px as usize;
    if r > 0 {
        // Separable masked box blur: rows, then columns.
        let mut rows = normals.clone();
        for y in 0..h {
            for x in 0..w {
                if !map.mask[y * w + x] {
                    continue;
                }
                let mut sum = [0.0; 3];
                for xx in x.saturating_sub(r)..(x + r + 1).min(w) {
                    if map.mask[y * w + xx] {
                        for a in 0..3 {
                            sum[a] += normals[y * w + xx][a];
                        }
                    }
                }
                rows[y * w + x] = sum;
            }
        }
        for y in 0..h {
            for x in 0..w {
                if !map.mask[y * w + x] {
                    continue;
                }
                let mut sum = [0.0; 3];
                for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
                    if map.mask[yy * w + x] {
                        for a in 0..3 {
                            sum[a] += rows[yy * w + x][a];
                        }
                    }
                }
                normals[y * w + x] = normalize(sum).unwrap_or(normals[y * w + x]);
            }
        }
    }
    if options.noise_deg > 0.0 {
        let angle = options.noise_deg.to_radians();
        for (i, n) in normals.iter_mut().enumerate() {
            if !map.mask[i] {
                continue;
            }
            // A random tangent direction: rotate n by `angle` toward it.
            let hsh = hash64(&[options.seed, stream, i as u64]);
            let u = (hsh >> 11) as f64 / (1u64 << 53) as f64;
            let phi = u * std::f64::consts::TAU;
            let helper = if n[0].abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
            let t1 = normalize(cross(*n, helper)).unwrap_or([0.0, 0.0, 1.0]);
            let t2 = cross(*n, t1);
            let dir = [0, 1, 2].map(|a| phi.cos() * t1[a] + phi.sin() * t2[a]);
            let rotated = [0, 1, 2].map(|a| angle.cos() * n[a] + angle.sin() * dir[a]);
            *n = normalize(rotated).unwrap_or(*n);
        }
    }
    NormalMap {
        width: map.width,
        height: map.height,
        normal_in_world: normals
            .iter()
            .zip(&map.mask)
            .zip(&map.normal_in_world)
            .map(|((n, &m), original)| if m { n.map(|x| x as f32) } else { *original })
            .collect(),
        mask: map.mask.clone(),
    }
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
