//! Seeded area-uniform sampling of a mesh surface, with a small deterministic RNG
//! (xoshiro256++ seeded through SplitMix64) so results do not depend on an RNG crate.

use econ_types::Mesh;

use crate::error::{check_mesh, GeometryError};
use crate::vec3::{add, cross, norm, normalize, scale, sub, to_f64, V3};

/// xoshiro256++ (Blackman & Vigna), seeded from a `u64` through SplitMix64.
#[derive(Debug, Clone)]
pub struct Rng {
    state: [u64; 4],
}

impl Rng {
    pub fn new(seed: u64) -> Self {
        let mut x = seed;
        let mut split_mix = || {
            x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = x;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        };
        Rng { state: [split_mix(), split_mix(), split_mix(), split_mix()] }
    }
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.state;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }
    /// Uniform in `[0, 1)` with 53 random bits.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// Points on a mesh surface with the unit normal of the face each lies on.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SurfaceSamples {
    pub points: Vec<[f64; 3]>,
    pub normals: Vec<[f64; 3]>,
    pub face_idx: Vec<u32>,
}

/// Draws `n_samples` points uniformly by area: a face with probability proportional to its
/// area, then barycentrics `w0 = 1 − √u, w1 = √u(1 − v), w2 = √u·v` (as ECON/PyTorch3D).
/// The same `(mesh, n_samples, seed)` always gives the same points.
pub fn sample_surface(mesh: &Mesh, n_samples: usize, seed: u64) -> Result<SurfaceSamples, GeometryError> {
    check_mesh(mesh)?;
    let corners: Vec<[V3; 3]> = mesh.triangles.iter().map(|t| t.map(|v| to_f64(mesh.positions[v as usize]))).collect();
    let mut cumulative_area = Vec::with_capacity(corners.len());
    let mut total = 0.0;
    for c in &corners {
        total += 0.5 * norm(cross(sub(c[1], c[0]), sub(c[2], c[0])));
        cumulative_area.push(total);
    }
    if !(total > 0.0) {
        return Err(GeometryError::InvalidMesh("the mesh has no area to sample".into()));
    }
    let mut rng = Rng::new(seed);
    let mut samples = SurfaceSamples {
        points: Vec::with_capacity(n_samples),
        normals: Vec::with_capacity(n_samples),
        face_idx: Vec::with_capacity(n_samples),
    };
    for _ in 0..n_samples {
        let target = rng.next_f64() * total;
        let f = cumulative_area.partition_point(|&a| a <= target).min(corners.len() - 1);
        let (u, v) = (rng.next_f64(), rng.next_f64());
        let su = u.sqrt();
        let (w0, w1, w2) = (1.0 - su, su * (1.0 - v), su * v);
        let c = &corners[f];
        samples.points.push(add(add(scale(c[0], w0), scale(c[1], w1)), scale(c[2], w2)));
        samples.normals.push(normalize(cross(sub(c[1], c[0]), sub(c[2], c[0]))));
        samples.face_idx.push(f as u32);
    }
    Ok(samples)
}
