//! Quadric-error decimation (Garland & Heckbert 1997) by edge collapse to a target face
//! count. Collapses that would break the link condition (and so the manifold), flip or
//! degenerate a face, or move boundary vertices are refused, so a closed 2-manifold stays a
//! closed 2-manifold of the same genus.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use rayon::prelude::*;

use econ_types::Mesh;

use crate::error::{check_mesh, GeometryError};
use crate::topology::keep_faces;
use crate::vec3::{add, cross, dot, norm, scale, sub, to_f32, to_f64, V3};

/// `error(x) = xᵀAx + 2bᵀx + c`, A symmetric (stored as xx, xy, xz, yy, yz, zz).
#[derive(Debug, Clone, Copy, Default)]
struct Quadric {
    a: [f64; 6],
    b: V3,
    c: f64,
}

impl Quadric {
    fn from_plane(n: V3, d: f64, weight: f64) -> Self {
        let w = weight;
        Quadric {
            a: [w * n[0] * n[0], w * n[0] * n[1], w * n[0] * n[2], w * n[1] * n[1], w * n[1] * n[2], w * n[2] * n[2]],
            b: scale(n, w * d),
            c: w * d * d,
        }
    }
    fn add(&self, o: &Quadric) -> Quadric {
        Quadric { a: std::array::from_fn(|i| self.a[i] + o.a[i]), b: add(self.b, o.b), c: self.c + o.c }
    }
    fn error(&self, x: V3) -> f64 {
        let a = &self.a;
        let ax = [
            a[0] * x[0] + a[1] * x[1] + a[2] * x[2],
            a[1] * x[0] + a[3] * x[1] + a[4] * x[2],
            a[2] * x[0] + a[4] * x[1] + a[5] * x[2],
        ];
        (dot(x, ax) + 2.0 * dot(self.b, x) + self.c).max(0.0)
    }
    /// The minimiser `−A⁻¹b` when A is well conditioned.
    fn minimiser(&self) -> Option<V3> {
        let a = &self.a;
        let m = [[a[0], a[1], a[2]], [a[1], a[3], a[4]], [a[2], a[4], a[5]]];
        let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
        let trace = a[0] + a[3] + a[5];
        if !(trace > 0.0) || det.abs() <= 1e-9 * (trace / 3.0).powi(3) {
            return None;
        }
        let rhs = scale(self.b, -1.0);
        let col = |c: usize, r: V3| {
            let mut mm = m;
            for row in 0..3 {
                mm[row][c] = r[row];
            }
            mm[0][0] * (mm[1][1] * mm[2][2] - mm[1][2] * mm[2][1]) - mm[0][1] * (mm[1][0] * mm[2][2] - mm[1][2] * mm[2][0])
                + mm[0][2] * (mm[1][0] * mm[2][1] - mm[1][1] * mm[2][0])
        };
        Some([col(0, rhs) / det, col(1, rhs) / det, col(2, rhs) / det])
    }
}

#[derive(Debug, Clone, Copy)]
struct Candidate {
    cost: f64,
    u: u32,
    v: u32,
    stamp_u: u32,
    stamp_v: u32,
}

impl Candidate {
    fn new(cost: f64, u: u32, v: u32, stamp_u: u32, stamp_v: u32) -> Self {
        Candidate { cost, u, v, stamp_u, stamp_v }
    }
    fn u(&self) -> u32 {
        self.u
    }
    fn v(&self) -> u32 {
        self.v
    }
}
impl PartialEq for Candidate {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for Candidate {}
impl PartialOrd for Candidate {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Candidate {
    // Reversed so that BinaryHeap pops the cheapest collapse; ties by vertex ids.
    fn cmp(&self, o: &Self) -> Ordering {
        o.cost.total_cmp(&self.cost).then(o.u.cmp(&self.u)).then(o.v.cmp(&self.v))
    }
}

struct Decimator {
    positions: Vec<V3>,
    quadrics: Vec<Quadric>,
    faces: Vec<[u32; 3]>,
    face_alive: Vec<bool>,
    faces_of_vertex: Vec<Vec<u32>>,
    stamp: Vec<u32>,
    frozen: Vec<bool>,
    heap: BinaryHeap<Candidate>,
    /// Scratch one-rings of the edge being collapsed.
    ring_u: Vec<u32>,
    ring_v: Vec<u32>,
}

impl Decimator {
    fn neighbours(&self, v: u32) -> Vec<u32> {
        let mut out = Vec::new();
        self.neighbours_into(v, &mut out);
        out
    }

    /// The one-ring of `v`, sorted, into `out` (reused to spare the allocation).
    fn neighbours_into(&self, v: u32, out: &mut Vec<u32>) {
        out.clear();
        out.extend(self.faces_of_vertex[v as usize].iter().flat_map(|&f| self.faces[f as usize]).filter(|&w| w != v));
        out.sort_unstable();
        out.dedup();
    }

    /// Best position and cost of collapsing edge (u, v).
    fn plan(&self, u: u32, v: u32) -> (f64, V3) {
        let q = self.quadrics[u as usize].add(&self.quadrics[v as usize]);
        let (pu, pv) = (self.positions[u as usize], self.positions[v as usize]);
        let mid = scale(add(pu, pv), 0.5);
        let mut best = (q.error(mid), mid);
        for p in [pu, pv] {
            let e = q.error(p);
            if e < best.0 {
                best = (e, p);
            }
        }
        if let Some(x) = q.minimiser() {
            // Stay near the edge: an optimum far away means an ill-posed quadric.
            if norm(sub(x, mid)) <= norm(sub(pu, pv)) {
                let e = q.error(x);
                if e <= best.0 {
                    best = (e, x);
                }
            }
        }
        best
    }

    fn push(&mut self, u: u32, v: u32) {
        if self.frozen[u as usize] || self.frozen[v as usize] {
            return;
        }
        let (cost, _) = self.plan(u, v);
        self.heap.push(Candidate::new(cost, u, v, self.stamp[u as usize], self.stamp[v as usize]));
    }

    /// Tries to collapse v into u; returns the number of faces removed. With `requeue`, the
    /// edges at u go back on the heap with their new costs.
    fn collapse(&mut self, u: u32, v: u32, requeue: bool) -> usize {
        let mut shared = [0u32; 2];
        let mut n_shared = 0;
        for &f in &self.faces_of_vertex[u as usize] {
            if self.faces[f as usize].contains(&v) {
                if n_shared == 2 {
                    return 0;
                }
                shared[n_shared] = f;
                n_shared += 1;
            }
        }
        if n_shared != 2 {
            return 0;
        }
        // Link condition: the common neighbours are exactly the two opposite vertices.
        let (mut nu, mut nv) = (std::mem::take(&mut self.ring_u), std::mem::take(&mut self.ring_v));
        self.neighbours_into(u, &mut nu);
        self.neighbours_into(v, &mut nv);
        let removed = self.collapse_checked(u, v, &shared, &nu, &nv, requeue);
        (self.ring_u, self.ring_v) = (nu, nv);
        removed
    }

    /// The rest of [`Decimator::collapse`] once the shared faces and the one-rings are known.
    fn collapse_checked(&mut self, u: u32, v: u32, shared: &[u32; 2], nu: &[u32], nv: &[u32], requeue: bool) -> usize {
        let n_common = nu.iter().filter(|w| nv.binary_search(w).is_ok()).count();
        if n_common != 2 || nu.len() <= 3 || nv.len() <= 3 {
            return 0;
        }
        let (_, target) = self.plan(u, v);
        // No face around u or v may flip or degenerate.
        for &w in &[u, v] {
            for &f in &self.faces_of_vertex[w as usize] {
                let t = self.faces[f as usize];
                if t.contains(&u) && t.contains(&v) {
                    continue;
                }
                let before = t.map(|i| self.positions[i as usize]);
                let after = t.map(|i| if i == u || i == v { target } else { self.positions[i as usize] });
                let n_before = cross(sub(before[1], before[0]), sub(before[2], before[0]));
                let n_after = cross(sub(after[1], after[0]), sub(after[2], after[0]));
                let (lb, la) = (norm(n_before), norm(n_after));
                if la <= 1e-12 * lb.max(f64::MIN_POSITIVE) || dot(n_before, n_after) < 0.2 * lb * la {
                    return 0;
                }
            }
        }
        for &f in shared {
            self.face_alive[f as usize] = false;
        }
        let moved: Vec<u32> = std::mem::take(&mut self.faces_of_vertex[v as usize]);
        for f in moved {
            if !self.face_alive[f as usize] {
                continue;
            }
            for i in self.faces[f as usize].iter_mut() {
                if *i == v {
                    *i = u;
                }
            }
            self.faces_of_vertex[u as usize].push(f);
        }
        let alive = &self.face_alive;
        self.faces_of_vertex[u as usize].retain(|&f| alive[f as usize]);
        for w in nv.iter().chain(nu) {
            let alive = &self.face_alive;
            self.faces_of_vertex[*w as usize].retain(|&f| alive[f as usize]);
        }
        self.positions[u as usize] = target;
        self.quadrics[u as usize] = self.quadrics[u as usize].add(&self.quadrics[v as usize]);
        // Only u moved and only u's quadric changed, so only the edges at u get new costs:
        // re-stamping u and v invalidates their queued edges, the rest stay valid.
        self.stamp[u as usize] += 1;
        self.stamp[v as usize] += 1;
        if requeue {
            for w in self.neighbours(u) {
                self.push(u.min(w), u.max(w));
            }
        }
        shared.len()
    }
}

/// Below this many faces over the target, the greedy heap finishes on its own.
const BATCH_MIN_EXCESS: usize = 20_000;

/// The distinct edges (a < b) of the alive faces. On a consistently oriented closed manifold
/// every edge is the a → b side of exactly one face, so taking those lists each once with no
/// sort (collapses keep the orientation); otherwise they are sorted and deduplicated.
fn alive_edges(faces: &[[u32; 3]], face_alive: &[bool], oriented: bool) -> Vec<(u32, u32)> {
    if oriented {
        return faces
            .par_iter()
            .zip(face_alive)
            .filter(|(_, alive)| **alive)
            .flat_map_iter(|(t, _)| (0..3).map(move |k| (t[k], t[(k + 1) % 3])).filter(|(a, b)| a < b))
            .collect();
    }
    let mut edges: Vec<(u32, u32)> = faces
        .iter()
        .zip(face_alive)
        .filter(|(_, alive)| **alive)
        .flat_map(|(t, _)| (0..3).map(move |k| (t[k].min(t[(k + 1) % 3]), t[k].max(t[(k + 1) % 3]))))
        .collect();
    edges.par_sort_unstable();
    edges.dedup();
    edges
}

/// Collapses edges of least quadric error until at most `target_faces` triangles remain
/// (or no allowed collapse is left). Vertex normals are dropped (recompute them); colours
/// and labels follow the surviving vertex of each collapse.
pub fn decimate(mesh: &Mesh, target_faces: usize) -> Result<Mesh, GeometryError> {
    check_mesh(mesh)?;
    if mesh.triangles.len() <= target_faces {
        return Ok(mesh.clone());
    }
    let positions: Vec<V3> = mesh.positions.iter().map(|&p| to_f64(p)).collect();
    let n = positions.len();
    let mut quadrics = vec![Quadric::default(); n];
    let mut faces_of_vertex: Vec<Vec<u32>> = vec![Vec::new(); n];
    let mut face_alive = vec![true; mesh.triangles.len()];
    for (f, t) in mesh.triangles.iter().enumerate() {
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
            face_alive[f] = false;
            continue;
        }
        let p = t.map(|i| positions[i as usize]);
        let c = cross(sub(p[1], p[0]), sub(p[2], p[0]));
        let double_area = norm(c);
        for &i in t {
            faces_of_vertex[i as usize].push(f as u32);
        }
        if double_area > 0.0 {
            let normal = scale(c, 1.0 / double_area);
            let q = Quadric::from_plane(normal, -dot(normal, p[0]), 0.5 * double_area);
            for &i in t {
                quadrics[i as usize] = quadrics[i as usize].add(&q);
            }
        }
    }
    // Boundary and non-manifold edges freeze their vertices. Each edge is listed with its
    // direction in the face (a < b or not): closed and consistently oriented means every edge
    // occurs exactly twice, once each way.
    let mut edges: Vec<(u32, u32, bool)> = Vec::with_capacity(mesh.triangles.len() * 3);
    for (f, t) in mesh.triangles.iter().enumerate() {
        if face_alive[f] {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                edges.push((a.min(b), a.max(b), a < b));
            }
        }
    }
    edges.par_sort_unstable();
    let mut frozen = vec![false; n];
    let mut oriented = true;
    let mut unique_edges = Vec::with_capacity(edges.len() / 2);
    let mut i = 0;
    while i < edges.len() {
        let mut j = i;
        while j < edges.len() && (edges[j].0, edges[j].1) == (edges[i].0, edges[i].1) {
            j += 1;
        }
        if j - i != 2 {
            frozen[edges[i].0 as usize] = true;
            frozen[edges[i].1 as usize] = true;
            oriented = false;
        } else if edges[i].2 == edges[i + 1].2 {
            oriented = false;
        }
        unique_edges.push((edges[i].0, edges[i].1));
        i = j;
    }
    let mut d = Decimator {
        positions,
        quadrics,
        faces: mesh.triangles.clone(),
        face_alive,
        faces_of_vertex,
        stamp: vec![0; n],
        frozen,
        heap: BinaryHeap::with_capacity(unique_edges.len()),
        ring_u: Vec::new(),
        ring_v: Vec::new(),
    };
    let mut n_faces = d.face_alive.iter().filter(|a| **a).count();
    // Phase 1, while far from the target: passes over all edges sorted by cost (costs in
    // parallel), collapsing the cheapest whose endpoints no earlier collapse of the pass has
    // touched — each accepted cost is therefore exact, as in the greedy order — and locking
    // the survivor's one-ring. A pass goes at most halfway to the target so cheap edges in
    // locked areas get their turn in the next pass rather than losing it to dearer ones.
    // Phase 2 finishes greedily with the heap. (One heap for all of it: 7.1 s on ECON_EX's
    // 747k-face Poisson mesh, most of it in heap pops.)
    let mut locked = vec![false; n];
    let mut touched: Vec<u32> = Vec::new();
    let mut edges = unique_edges;
    while n_faces > target_faces + BATCH_MIN_EXCESS {
        let goal_faces = n_faces - (n_faces - target_faces).div_ceil(2);
        let mut candidates: Vec<(f64, u32, u32)> = edges
            .par_iter()
            .filter(|&&(a, b)| !d.frozen[a as usize] && !d.frozen[b as usize])
            .map(|&(a, b)| (d.plan(a, b).0, a, b))
            .collect();
        let order = |x: &(f64, u32, u32), y: &(f64, u32, u32)| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2));
        // Only the cheapest few times the collapses this pass wants can be reached before the
        // goal (each collapse locks ~7 vertices): partition them off and sort just those.
        let wanted = 4 * (n_faces - goal_faces).div_ceil(2);
        if wanted < candidates.len() {
            candidates.select_nth_unstable_by(wanted, order);
            candidates.truncate(wanted);
        }
        candidates.par_sort_unstable_by(order);
        let n_before = n_faces;
        for &(_, u, v) in &candidates {
            if n_faces <= goal_faces {
                break;
            }
            if locked[u as usize] || locked[v as usize] {
                continue;
            }
            let removed = d.collapse(u, v, false);
            if removed > 0 {
                n_faces -= removed;
                for w in std::iter::once(u).chain(d.neighbours(u)) {
                    locked[w as usize] = true;
                    touched.push(w);
                }
            }
        }
        for w in touched.drain(..) {
            locked[w as usize] = false;
        }
        if n_faces == n_before {
            break;
        }
        edges = alive_edges(&d.faces, &d.face_alive, oriented);
    }
    for (a, b) in edges {
        d.push(a, b);
    }
    // A collapse refused now (link condition, a flip) may become legal once its
    // neighbourhood changes: refused edges wait in `deferred` and are queued again whenever
    // the heap runs dry, until a full round collapses nothing.
    let mut deferred: Vec<Candidate> = Vec::new();
    loop {
        let n_faces_before_round = n_faces;
        while n_faces > target_faces {
            let Some(c) = d.heap.pop() else { break };
            let (u, v) = (c.u(), c.v());
            if c.stamp_u != d.stamp[u as usize] || c.stamp_v != d.stamp[v as usize] {
                continue;
            }
            let removed = d.collapse(u, v, true);
            if removed == 0 {
                deferred.push(c);
            }
            n_faces -= removed;
        }
        if n_faces <= target_faces || n_faces == n_faces_before_round || deferred.is_empty() {
            break;
        }
        for c in deferred.drain(..) {
            if c.stamp_u == d.stamp[c.u() as usize] && c.stamp_v == d.stamp[c.v() as usize] {
                d.heap.push(c);
            }
        }
    }
    let mut out = mesh.clone();
    out.positions = d.positions.iter().map(|&p| to_f32(p)).collect();
    out.triangles = d.faces;
    out.normals = None;
    Ok(keep_faces(&out, &d.face_alive))
}
