//! The blob-figure benchmark field (kept apart so `mc_peers.py` can mirror it).

/// Polynomial smooth minimum (k = 0.08), as in the reference's benchmark field.
fn smooth_min(a: f32, b: f32, k: f32) -> f32 {
    let h = (0.5 + 0.5 * (b - a) / k).clamp(0.0, 1.0);
    b + (a - b) * h - k * h * (1.0 - h)
}

fn capsule(p: [f32; 3], a: [f32; 3], b: [f32; 3], r: f32) -> f32 {
    let pa = [p[0] - a[0], p[1] - a[1], p[2] - a[2]];
    let ba = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let dot = |u: [f32; 3], v: [f32; 3]| u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
    let h = (dot(pa, ba) / dot(ba, ba)).clamp(0.0, 1.0);
    let d = [pa[0] - ba[0] * h, pa[1] - ba[1] * h, pa[2] - ba[2] * h];
    dot(d, d).sqrt() - r
}

/// A closed genus-0 blob figure in [-1, 1]³: 3 spheres and 5 capsules joined by smooth
/// union. Mirrored in `mc_peers.py`.
pub fn blob_figure(p: [f32; 3]) -> f32 {
    let spheres = [([0.0, 0.62, 0.0], 0.17), ([0.0, 0.25, 0.0], 0.26), ([0.0, -0.1, 0.0], 0.22)];
    let capsules = [
        ([0.2, 0.35, 0.0], [0.62, -0.05, 0.05], 0.07),
        ([-0.2, 0.35, 0.0], [-0.62, -0.05, 0.05], 0.07),
        ([0.1, -0.2, 0.0], [0.18, -0.88, 0.02], 0.09),
        ([-0.1, -0.2, 0.0], [-0.18, -0.88, 0.02], 0.09),
        ([0.0, 0.4, 0.0], [0.0, 0.55, 0.0], 0.08),
    ];
    let mut d = f32::INFINITY;
    for (c, r) in spheres {
        let s = ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt() - r;
        d = if d.is_infinite() { s } else { smooth_min(d, s, 0.08) };
    }
    for (a, b, r) in capsules {
        d = smooth_min(d, capsule(p, a, b, r), 0.08);
    }
    d
}
