//! Test and evaluation helpers: mesh topology, volume, area-uniform sampling and exact
//! point-to-triangle distances accelerated by a uniform grid (no dependencies).
#![allow(dead_code)]

use std::collections::HashMap;

/// Topology of a triangle mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct Topology {
    pub n_boundary_edges: usize,
    pub n_nonmanifold_edges: usize,
    /// Vertices whose incident triangles form more than one fan.
    pub n_nonmanifold_vertices: usize,
    /// Edges used twice in the same direction (inconsistent orientation).
    pub n_misoriented_edges: usize,
    pub n_components: usize,
    pub euler: i64,
    pub n_unreferenced_vertices: usize,
}

pub fn topology(n_vertices: usize, triangles: &[[u32; 3]]) -> Topology {
    let mut edges: HashMap<(u32, u32), (u32, u32)> = HashMap::new(); // (count, same-direction count a<b)
    for t in triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            let e = edges.entry((a.min(b), a.max(b))).or_insert((0, 0));
            e.0 += 1;
            if a < b {
                e.1 += 1;
            }
        }
    }
    let n_boundary_edges = edges.values().filter(|e| e.0 == 1).count();
    let n_nonmanifold_edges = edges.values().filter(|e| e.0 > 2).count();
    let n_misoriented_edges = edges.values().filter(|e| e.0 == 2 && e.1 != 1).count();
    // Components through edges (union-find on triangles via vertices is enough for closed meshes).
    let mut parent: Vec<u32> = (0..n_vertices as u32).collect();
    fn find(p: &mut [u32], mut x: u32) -> u32 {
        while p[x as usize] != x {
            p[x as usize] = p[p[x as usize] as usize];
            x = p[x as usize];
        }
        x
    }
    let mut used = vec![false; n_vertices];
    for t in triangles {
        for k in 0..3 {
            used[t[k] as usize] = true;
            let (a, b) = (find(&mut parent, t[k]), find(&mut parent, t[(k + 1) % 3]));
            if a != b {
                parent[a as usize] = b;
            }
        }
    }
    let mut roots = std::collections::HashSet::new();
    for v in 0..n_vertices as u32 {
        if used[v as usize] {
            roots.insert(find(&mut parent, v));
        }
    }
    // Vertex fans: around each vertex, link the incident triangles through shared edges.
    let mut incident: Vec<Vec<u32>> = vec![Vec::new(); n_vertices];
    for (ti, t) in triangles.iter().enumerate() {
        for &v in t {
            incident[v as usize].push(ti as u32);
        }
    }
    let mut n_nonmanifold_vertices = 0;
    for (v, tris) in incident.iter().enumerate() {
        if tris.is_empty() {
            continue;
        }
        // Each incident triangle contributes the two other vertices as an edge of the link.
        let mut link: HashMap<u32, Vec<u32>> = HashMap::new();
        for &ti in tris {
            let t = triangles[ti as usize];
            let others: Vec<u32> = t.iter().copied().filter(|&x| x != v as u32).collect();
            if others.len() == 2 {
                link.entry(others[0]).or_default().push(others[1]);
                link.entry(others[1]).or_default().push(others[0]);
            }
        }
        let start = *link.keys().next().unwrap();
        let mut seen = std::collections::HashSet::new();
        let mut stack = vec![start];
        while let Some(x) = stack.pop() {
            if seen.insert(x) {
                stack.extend(link[&x].iter().copied());
            }
        }
        if seen.len() != link.len() {
            n_nonmanifold_vertices += 1;
        }
    }
    let n_edges = edges.len() as i64;
    let n_used = used.iter().filter(|&&u| u).count();
    Topology {
        n_boundary_edges,
        n_nonmanifold_edges,
        n_nonmanifold_vertices,
        n_misoriented_edges,
        n_components: roots.len(),
        euler: n_used as i64 - n_edges + triangles.len() as i64,
        n_unreferenced_vertices: n_vertices - n_used,
    }
}

/// Signed volume (positive for outward-oriented closed meshes).
pub fn volume(positions: &[[f32; 3]], triangles: &[[u32; 3]]) -> f64 {
    triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| positions[i as usize].map(|x| x as f64));
            (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) + a[2] * (b[0] * c[1] - b[1] * c[0])) / 6.0
        })
        .sum()
}

/// A small deterministic PRNG (splitmix64) so tests need no dependencies.
pub struct Rng(pub u64);
impl Rng {
    pub fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot3(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// `n` area-uniform samples on a mesh.
pub fn sample_surface(positions: &[[f32; 3]], triangles: &[[u32; 3]], n: usize, seed: u64) -> Vec<[f64; 3]> {
    let tri = |t: &[u32; 3]| t.map(|i| positions[i as usize].map(|x| x as f64));
    let mut cum = Vec::with_capacity(triangles.len());
    let mut total = 0.0;
    for t in triangles {
        let [a, b, c] = tri(t);
        let cr = cross(sub(b, a), sub(c, a));
        total += 0.5 * dot3(cr, cr).sqrt();
        cum.push(total);
    }
    let mut rng = Rng(seed);
    (0..n)
        .map(|_| {
            let r = rng.next_f64() * total;
            let ti = cum.partition_point(|&c| c < r).min(triangles.len() - 1);
            let [a, b, c] = tri(&triangles[ti]);
            let (mut u, mut v) = (rng.next_f64(), rng.next_f64());
            if u + v > 1.0 {
                u = 1.0 - u;
                v = 1.0 - v;
            }
            std::array::from_fn(|k| a[k] + u * (b[k] - a[k]) + v * (c[k] - a[k]))
        })
        .collect()
}

/// Exact distance from `p` to triangle `abc` (Voronoi-region case analysis).
pub fn point_triangle_distance(p: [f64; 3], a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> f64 {
    let ab = sub(b, a);
    let ac = sub(c, a);
    let ap = sub(p, a);
    let d1 = dot3(ab, ap);
    let d2 = dot3(ac, ap);
    let closest = if d1 <= 0.0 && d2 <= 0.0 {
        a
    } else {
        let bp = sub(p, b);
        let d3 = dot3(ab, bp);
        let d4 = dot3(ac, bp);
        if d3 >= 0.0 && d4 <= d3 {
            b
        } else {
            let vc = d1 * d4 - d3 * d2;
            if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
                let v = d1 / (d1 - d3);
                std::array::from_fn(|k| a[k] + v * ab[k])
            } else {
                let cp = sub(p, c);
                let d5 = dot3(ab, cp);
                let d6 = dot3(ac, cp);
                if d6 >= 0.0 && d5 <= d6 {
                    c
                } else {
                    let vb = d5 * d2 - d1 * d6;
                    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
                        let w = d2 / (d2 - d6);
                        std::array::from_fn(|k| a[k] + w * ac[k])
                    } else {
                        let va = d3 * d6 - d5 * d4;
                        if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
                            let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
                            std::array::from_fn(|k| b[k] + w * (c[k] - b[k]))
                        } else {
                            let denom = 1.0 / (va + vb + vc);
                            let v = vb * denom;
                            let w = vc * denom;
                            std::array::from_fn(|k| a[k] + ab[k] * v + ac[k] * w)
                        }
                    }
                }
            }
        }
    };
    let d = sub(p, closest);
    dot3(d, d).sqrt()
}

/// Exact nearest-triangle distances through a uniform grid of triangle bounding boxes,
/// searched in growing shells until the best distance is certain.
pub struct TriangleGrid {
    tris: Vec<[[f64; 3]; 3]>,
    lo: [f64; 3],
    cell: f64,
    dims: [i64; 3],
    cells: HashMap<[i64; 3], Vec<u32>>,
}

impl TriangleGrid {
    pub fn new(positions: &[[f32; 3]], triangles: &[[u32; 3]]) -> Self {
        let tris: Vec<[[f64; 3]; 3]> = triangles.iter().map(|t| t.map(|i| positions[i as usize].map(|x| x as f64))).collect();
        let mut lo = [f64::MAX; 3];
        let mut hi = [f64::MIN; 3];
        for t in &tris {
            for p in t {
                for a in 0..3 {
                    lo[a] = lo[a].min(p[a]);
                    hi[a] = hi[a].max(p[a]);
                }
            }
        }
        let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f64::max).max(1e-9);
        let cell = extent / (tris.len() as f64).cbrt().clamp(4.0, 400.0);
        let dims = std::array::from_fn(|a| ((hi[a] - lo[a]) / cell).floor() as i64 + 1);
        let mut cells: HashMap<[i64; 3], Vec<u32>> = HashMap::new();
        for (ti, t) in tris.iter().enumerate() {
            let mut a0 = [0i64; 3];
            let mut a1 = [0i64; 3];
            for a in 0..3 {
                let mn = t.iter().map(|p| p[a]).fold(f64::MAX, f64::min);
                let mx = t.iter().map(|p| p[a]).fold(f64::MIN, f64::max);
                a0[a] = ((mn - lo[a]) / cell).floor() as i64;
                a1[a] = ((mx - lo[a]) / cell).floor() as i64;
            }
            for z in a0[2]..=a1[2] {
                for y in a0[1]..=a1[1] {
                    for x in a0[0]..=a1[0] {
                        cells.entry([x, y, z]).or_default().push(ti as u32);
                    }
                }
            }
        }
        TriangleGrid { tris, lo, cell, dims, cells }
    }

    pub fn distance(&self, p: [f64; 3]) -> f64 {
        let c: [i64; 3] = std::array::from_fn(|a| (((p[a] - self.lo[a]) / self.cell).floor() as i64).clamp(0, self.dims[a] - 1));
        let mut best = f64::MAX;
        let max_r = self.dims.iter().copied().max().unwrap_or(1);
        for r in 0..=max_r {
            // Points outside shell r are at least (r - 1) cells away... plus the offset from the clamp.
            let outside: f64 = (0..3)
                .map(|a| {
                    let lo = self.lo[a] + c[a] as f64 * self.cell;
                    (lo - p[a]).max(p[a] - (lo + self.cell)).max(0.0)
                })
                .fold(0.0, f64::max);
            if best <= (r as f64 - 1.0).max(0.0) * self.cell + outside && r > 0 {
                break;
            }
            for z in c[2] - r..=c[2] + r {
                for y in c[1] - r..=c[1] + r {
                    for x in c[0] - r..=c[0] + r {
                        if (x - c[0]).abs() != r && (y - c[1]).abs() != r && (z - c[2]).abs() != r {
                            continue;
                        }
                        if let Some(list) = self.cells.get(&[x, y, z]) {
                            for &ti in list {
                                let [a, b, cc] = self.tris[ti as usize];
                                best = best.min(point_triangle_distance(p, a, b, cc));
                            }
                        }
                    }
                }
            }
        }
        best
    }
}
