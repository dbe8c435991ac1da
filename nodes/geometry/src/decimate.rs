//! Quadric-error decimation (Garland & Heckbert 1997) by edge collapse to a target face
//! count. Collapses that would break the link condition (and so the manifold), flip or
//! degenerate a face, or move boundary vertices are refused, so a closed 2-manifold stays a
//! closed 2-manifold of the same genus.
//!
//! How: every edge's cost once, in parallel, radix-sorted on (f32 cost, first vertex). Then
//! passes: each picks a matching in cost order among the cheapest edges (no two picks share
//! an end, so each planned cost is still exact when tried), tries the picks in vertex order
//! (nearby memory) against per-vertex face lists in one pool, plans only the edges at the
//! survivors (every other edge kept its ends, so its cost) and merges them into the sorted
//! list. A refused collapse waits until something in its one-rings changes. Every parallel
//! step ends in a total order, so the output is the same on any thread count. ECON_EX's
//! depth-10 Poisson mesh (2.42 M faces to 50k): see the crate README.

use std::cmp::Ordering;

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
    /// The minimiser `−A⁻¹b` when A is well conditioned (A⁻¹ from its adjugate).
    fn minimiser(&self) -> Option<V3> {
        let a = &self.a;
        let c00 = a[3] * a[5] - a[4] * a[4];
        let c01 = a[2] * a[4] - a[1] * a[5];
        let c02 = a[1] * a[4] - a[2] * a[3];
        let det = a[0] * c00 + a[1] * c01 + a[2] * c02;
        let trace = a[0] + a[3] + a[5];
        if !(trace > 0.0) || det.abs() <= 1e-9 * (trace / 3.0).powi(3) {
            return None;
        }
        let c11 = a[0] * a[5] - a[2] * a[2];
        let c12 = a[1] * a[2] - a[0] * a[4];
        let c22 = a[0] * a[3] - a[1] * a[1];
        let s = -1.0 / det;
        let b = self.b;
        Some([
            s * (c00 * b[0] + c01 * b[1] + c02 * b[2]),
            s * (c01 * b[0] + c11 * b[1] + c12 * b[2]),
            s * (c02 * b[0] + c12 * b[1] + c22 * b[2]),
        ])
    }
}

/// A candidate collapse of edge (u, v), u < v, into u.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    /// The quadric error as f32 bits (non-negative, so ordered as the numbers) above u.
    key: u64,
    v: u32,
    /// Refused (link condition or a flip) when last tried, and nothing near it changed since.
    refused: bool,
}

impl Candidate {
    fn new(cost: f64, u: u32, v: u32) -> Self {
        let cost = cost as f32;
        let bits = if cost > 0.0 { cost.to_bits() } else if cost.is_nan() { u32::MAX } else { 0 };
        Candidate { key: (bits as u64) << 32 | u as u64, v, refused: false }
    }
    fn u(&self) -> u32 {
        self.key as u32
    }
}

/// Cheapest first; ties by vertex ids, so the order is total and the same on any thread count.
fn candidate_order(a: &Candidate, b: &Candidate) -> Ordering {
    a.key.cmp(&b.key).then(a.v.cmp(&b.v))
}

/// Sorts by [`candidate_order`], given that entries with equal keys already come in
/// increasing `v` (a stable LSD radix sort on the key, 11 bits a round, skipping rounds whose
/// digit is the same everywhere).
fn sort_candidates(c: &mut Vec<Candidate>) {
    // Two halves at once, then one merge: the order is total, so the result does not depend
    // on the split.
    if c.len() >= 1 << 16 {
        let mut second = c.split_off(c.len() / 2);
        rayon::join(|| radix_sort_candidates(c), || radix_sort_candidates(&mut second));
        *c = merge_candidates(c, &second, |c| Some(*c));
        return;
    }
    radix_sort_candidates(c);
}

/// [`sort_candidates`] on one thread.
fn radix_sort_candidates(c: &mut Vec<Candidate>) {
    const BITS: usize = 11;
    const ROUNDS: usize = 64usize.div_ceil(BITS);
    let n = c.len();
    if n < 2048 {
        c.sort_unstable_by(candidate_order);
        return;
    }
    let digit = |key: u64, round: usize| ((key >> (round * BITS)) & ((1 << BITS) - 1)) as usize;
    let mut counts = vec![[0usize; 1 << BITS]; ROUNDS];
    for x in c.iter() {
        for (round, count) in counts.iter_mut().enumerate() {
            count[digit(x.key, round)] += 1;
        }
    }
    let mut other = c.clone();
    for (round, count) in counts.iter().enumerate() {
        if count.iter().any(|&k| k == n) {
            continue;
        }
        let mut offset = [0usize; 1 << BITS];
        let mut total = 0;
        for (o, &k) in offset.iter_mut().zip(count) {
            *o = total;
            total += k;
        }
        for x in c.iter() {
            let d = digit(x.key, round);
            other[offset[d]] = *x;
            offset[d] += 1;
        }
        std::mem::swap(c, &mut other);
    }
    debug_assert!(c.windows(2).all(|w| candidate_order(&w[0], &w[1]).is_lt()));
}

/// Where the faces of one vertex lie in [`Decimator::pool`].
#[derive(Debug, Clone, Copy, Default)]
struct Span {
    start: usize,
    len: u32,
    cap: u32,
}

/// Spare room after each vertex's face list, so that a collapse usually grows the survivor's
/// list in place (it gains the dead vertex's faces less the two shared ones: ~2 on average).
const FACE_LIST_SLACK: u32 = 4;

struct Decimator {
    positions: Vec<V3>,
    quadrics: Vec<Quadric>,
    faces: Vec<[u32; 3]>,
    face_alive: Vec<bool>,
    n_faces: usize,
    /// The alive faces of vertex `w` are `pool[spans[w].start..][..spans[w].len]`.
    spans: Vec<Span>,
    pool: Vec<u32>,
    frozen: Vec<bool>,
    /// Closed and consistently oriented: every edge has two faces, one each way (collapses
    /// keep that).
    oriented: bool,
    /// Scratch marks for the link condition: `mark[w] == tick` (or `tick + 1`) this test.
    mark: Vec<u32>,
    tick: u32,
}

impl Decimator {
    fn faces_of(&self, w: u32) -> &[u32] {
        let s = self.spans[w as usize];
        &self.pool[s.start..s.start + s.len as usize]
    }

    /// The one-ring of `w`, sorted, into `out` (reused to spare the allocation). On a closed,
    /// consistently oriented manifold each neighbour follows `w` in exactly one of its faces.
    fn neighbours_into(&self, w: u32, out: &mut Vec<u32>) {
        out.clear();
        if self.oriented {
            for &f in self.faces_of(w) {
                let t = self.faces[f as usize];
                out.push(if t[0] == w { t[1] } else if t[1] == w { t[2] } else { t[0] });
            }
            out.sort_unstable();
        } else {
            for &f in self.faces_of(w) {
                for x in self.faces[f as usize] {
                    if x != w {
                        out.push(x);
                    }
                }
            }
            out.sort_unstable();
            out.dedup();
        }
    }

    /// Best position and cost of collapsing edge (u, v): the quadric's minimiser when it is
    /// well posed and near the edge (A is a sum of n nᵀ, so that is the least error anywhere),
    /// else the best of the midpoint and the two ends.
    fn plan(&self, u: u32, v: u32) -> (f64, V3) {
        let q = self.quadrics[u as usize].add(&self.quadrics[v as usize]);
        let (pu, pv) = (self.positions[u as usize], self.positions[v as usize]);
        let mid = scale(add(pu, pv), 0.5);
        if let Some(x) = q.minimiser() {
            // Stay near the edge: an optimum far away means an ill-posed quadric.
            let (dx, de) = (sub(x, mid), sub(pu, pv));
            if dot(dx, dx) <= dot(de, de) {
                return (q.error(x), x);
            }
        }
        let mut best = (q.error(mid), mid);
        for p in [pu, pv] {
            let e = q.error(p);
            if e < best.0 {
                best = (e, p);
            }
        }
        best
    }

    /// Collapses v into u at the planned position if that keeps the manifold and flips or
    /// degenerates no face; returns whether it did.
    fn try_collapse(&mut self, u: u32, v: u32) -> bool {
        let (span_u, span_v) = (self.spans[u as usize], self.spans[v as usize]);
        let range_u = span_u.start..span_u.start + span_u.len as usize;
        let range_v = span_v.start..span_v.start + span_v.len as usize;
        let mut shared = [u32::MAX; 2];
        let mut n_shared = 0;
        for &f in &self.pool[range_u.clone()] {
            if self.faces[f as usize].contains(&v) {
                if n_shared == 2 {
                    return false;
                }
                shared[n_shared] = f;
                n_shared += 1;
            }
        }
        if n_shared != 2 {
            return false;
        }
        // Link condition (Dey et al. 1999: Lk(u) ∩ Lk(v) = Lk(uv) keeps the topology): the
        // common neighbours are exactly the two opposite vertices a and b, and edge ab is not
        // in both links, which happens only when u and v both have three neighbours (a
        // tetrahedron, which would fold flat).
        if self.tick >= u32::MAX - 2 {
            self.mark.fill(0);
            self.tick = 0;
        }
        self.tick += 2;
        let (tick_u, tick_v) = (self.tick, self.tick + 1);
        let mut n_ring_u = 0;
        for &f in &self.pool[range_u.clone()] {
            for w in self.faces[f as usize] {
                if w != u && self.mark[w as usize] != tick_u {
                    self.mark[w as usize] = tick_u;
                    n_ring_u += 1;
                }
            }
        }
        let (mut n_ring_v, mut n_common) = (0, 0);
        for &f in &self.pool[range_v.clone()] {
            for w in self.faces[f as usize] {
                if w == v {
                    continue;
                }
                let m = &mut self.mark[w as usize];
                if *m == tick_u {
                    n_common += 1;
                    n_ring_v += 1;
                    *m = tick_v;
                } else if *m != tick_v {
                    n_ring_v += 1;
                    *m = tick_v;
                }
            }
        }
        if n_common != 2 || n_ring_u < 3 || n_ring_v < 3 || (n_ring_u == 3 && n_ring_v == 3) {
            return false;
        }
        let (_, target) = self.plan(u, v);
        // No face around u or v may flip or degenerate.
        for &f in self.pool[range_u.clone()].iter().chain(&self.pool[range_v.clone()]) {
            if f == shared[0] || f == shared[1] {
                continue;
            }
            let t = self.faces[f as usize];
            let before = t.map(|i| self.positions[i as usize]);
            let after = t.map(|i| if i == u || i == v { target } else { self.positions[i as usize] });
            let n_before = cross(sub(before[1], before[0]), sub(before[2], before[0]));
            let n_after = cross(sub(after[1], after[0]), sub(after[2], after[0]));
            // Refused when |n_after| ≤ 1e-12 |n_before| (degenerate) or the normal turns by
            // more than acos 0.2 ≈ 78°, both in squares.
            let (lb2, la2, d) = (dot(n_before, n_before), dot(n_after, n_after), dot(n_before, n_after));
            if la2 <= 1e-24 * lb2 || la2 == 0.0 || d < 0.0 || d * d < 0.04 * lb2 * la2 {
                return false;
            }
        }
        // Apply: the shared faces die (and leave their opposite vertices' lists), v's other
        // faces go to u.
        for &s in &shared {
            self.face_alive[s as usize] = false;
            for w in self.faces[s as usize] {
                if w != u && w != v {
                    self.remove_face_of(w, s);
                }
            }
        }
        for i in range_v.clone() {
            let f = self.pool[i];
            if f != shared[0] && f != shared[1] {
                for x in self.faces[f as usize].iter_mut() {
                    if *x == v {
                        *x = u;
                    }
                }
            }
        }
        let mut k = range_u.start;
        for i in range_u.clone() {
            let f = self.pool[i];
            if f != shared[0] && f != shared[1] {
                self.pool[k] = f;
                k += 1;
            }
        }
        let new_len = (k - range_u.start) as u32 + span_v.len - 2;
        if new_len <= span_u.cap {
            for i in range_v {
                let f = self.pool[i];
                if f != shared[0] && f != shared[1] {
                    self.pool[k] = f;
                    k += 1;
                }
            }
            self.spans[u as usize].len = new_len;
        } else {
            let start = self.pool.len();
            self.pool.extend_from_within(range_u.start..k);
            for i in range_v {
                let f = self.pool[i];
                if f != shared[0] && f != shared[1] {
                    self.pool.push(f);
                }
            }
            let cap = new_len + FACE_LIST_SLACK;
            self.pool.resize(start + cap as usize, u32::MAX);
            self.spans[u as usize] = Span { start, len: new_len, cap };
        }
        self.spans[v as usize].len = 0;
        self.positions[u as usize] = target;
        self.quadrics[u as usize] = self.quadrics[u as usize].add(&self.quadrics[v as usize]);
        self.n_faces -= 2;
        true
    }

    fn remove_face_of(&mut self, w: u32, f: u32) {
        let span = &mut self.spans[w as usize];
        let list = &mut self.pool[span.start..span.start + span.len as usize];
        if let Some(i) = list.iter().position(|&g| g == f) {
            list.swap(i, span.len as usize - 1);
            span.len -= 1;
        }
    }

    /// Rewrites the pool without the room that relocated lists left behind, once that room is
    /// most of it.
    fn compact_if_sparse(&mut self) {
        let live: usize = 3 * self.n_faces + FACE_LIST_SLACK as usize * self.spans.len();
        if self.pool.len() <= 2 * live {
            return;
        }
        let mut pool = Vec::with_capacity(live);
        for span in &mut self.spans {
            let start = pool.len();
            pool.extend_from_slice(&self.pool[span.start..span.start + span.len as usize]);
            span.cap = span.len + FACE_LIST_SLACK;
            pool.resize(start + span.cap as usize, u32::MAX);
            span.start = start;
        }
        self.pool = pool;
    }

    /// The candidates of the edges (u, w), u < w, of `vertices` (each vertex's edges to
    /// larger neighbours when `only_larger`, else all but those to a vertex `skip` says the
    /// other end handles), neither end frozen, sorted by [`candidate_order`].
    fn candidates_of(&self, vertices: &[u32], skip: impl Fn(u32, u32) -> bool + Sync) -> Vec<Candidate> {
        let chunks: Vec<Vec<Candidate>> = vertices
            .par_chunks(4096)
            .map(|chunk| {
                let mut ring = Vec::new();
                let mut out = Vec::with_capacity(chunk.len() * 6);
                for &u in chunk {
                    if self.frozen[u as usize] {
                        continue;
                    }
                    self.neighbours_into(u, &mut ring);
                    for &w in &ring {
                        if self.frozen[w as usize] || skip(u, w) {
                            continue;
                        }
                        let (a, b) = (u.min(w), u.max(w));
                        out.push(Candidate::new(self.plan(a, b).0, a, b));
                    }
                }
                out
            })
            .collect();
        // Within a chunk the edges of each vertex come by increasing other end, and chunks
        // go by increasing vertex, so equal keys (same u and cost) come by increasing v.
        let mut all = chunks.concat();
        sort_candidates(&mut all);
        all
    }
}

/// `old` without the entries `keep` rejects (or as `keep` rewrites them), merged with
/// `fresh`; both sorted, and the result sorted. Long lists go as two halves at once, split
/// at a value, so the result does not depend on the thread count.
fn merge_candidates(old: &[Candidate], fresh: &[Candidate], keep: impl Fn(&Candidate) -> Option<Candidate> + Sync) -> Vec<Candidate> {
    if old.len() + fresh.len() < 1 << 16 {
        return merge_candidates_on_one_thread(old, fresh, &keep);
    }
    let (old_first, old_second) = old.split_at(old.len() / 2);
    let split = fresh.partition_point(|c| candidate_order(c, &old_second[0]) == Ordering::Less);
    let (fresh_first, fresh_second) = fresh.split_at(split);
    let (mut first, second) = rayon::join(
        || merge_candidates_on_one_thread(old_first, fresh_first, &keep),
        || merge_candidates_on_one_thread(old_second, fresh_second, &keep),
    );
    first.extend_from_slice(&second);
    first
}

fn merge_candidates_on_one_thread(old: &[Candidate], fresh: &[Candidate], keep: &impl Fn(&Candidate) -> Option<Candidate>) -> Vec<Candidate> {
    let mut out = Vec::with_capacity(old.len() + fresh.len());
    let mut j = 0;
    for c in old.iter().filter_map(keep) {
        while j < fresh.len() && candidate_order(&fresh[j], &c) == Ordering::Less {
            out.push(fresh[j]);
            j += 1;
        }
        out.push(c);
    }
    out.extend_from_slice(&fresh[j..]);
    out
}

/// Collapses edges of least quadric error until at most `target_faces` triangles remain
/// (or no allowed collapse is left). Vertex normals are dropped (recompute them); colours
/// and labels follow the surviving vertex of each collapse.
pub fn decimate(mesh: &Mesh, target_faces: usize) -> Result<Mesh, GeometryError> {
    check_mesh(mesh)?;
    if mesh.triangles.len() <= target_faces {
        return Ok(mesh.clone());
    }
    let positions: Vec<V3> = mesh.positions.par_iter().map(|&p| to_f64(p)).collect();
    let n = positions.len();
    let face_alive: Vec<bool> = mesh.triangles.par_iter().map(|t| t[0] != t[1] && t[1] != t[2] && t[0] != t[2]).collect();
    // Vertex → alive faces, ascending face ids, with spare room after each list.
    let mut spans = vec![Span::default(); n];
    for (t, _) in mesh.triangles.iter().zip(&face_alive).filter(|(_, alive)| **alive) {
        for &i in t {
            spans[i as usize].len += 1;
        }
    }
    let mut total = 0;
    for span in &mut spans {
        span.start = total;
        span.cap = span.len + FACE_LIST_SLACK;
        total += span.cap as usize;
        span.len = 0;
    }
    let mut pool = vec![u32::MAX; total];
    for (f, t) in mesh.triangles.iter().enumerate() {
        if face_alive[f] {
            for &i in t {
                let span = &mut spans[i as usize];
                pool[span.start + span.len as usize] = f as u32;
                span.len += 1;
            }
        }
    }
    let n_faces = face_alive.iter().filter(|a| **a).count();
    let mut d = Decimator {
        positions,
        quadrics: Vec::new(),
        faces: mesh.triangles.clone(),
        face_alive,
        n_faces,
        spans,
        pool,
        frozen: Vec::new(),
        oriented: false,
        mark: vec![0; n],
        tick: 0,
    };
    // Each vertex sums its faces' plane quadrics (area-weighted) in face order, and is frozen
    // when one of its edges is on the boundary or non-manifold (not exactly two faces). Where
    // the neighbours that follow it in its faces are those that precede it, each once, its
    // edges have two faces, one each way.
    let setup: Vec<(Quadric, bool, bool)> = (0..n as u32)
        .into_par_iter()
        .map_init(
            || (Vec::new(), Vec::new()),
            |(next, prev), w| {
                let mut q = Quadric::default();
                next.clear();
                prev.clear();
                for &f in d.faces_of(w) {
                    let t = d.faces[f as usize];
                    let k = if t[0] == w { 0 } else if t[1] == w { 1 } else { 2 };
                    next.push(t[(k + 1) % 3]);
                    prev.push(t[(k + 2) % 3]);
                    let p = t.map(|i| d.positions[i as usize]);
                    let c = cross(sub(p[1], p[0]), sub(p[2], p[0]));
                    let double_area = norm(c);
                    if double_area > 0.0 {
                        let normal = scale(c, 1.0 / double_area);
                        q = q.add(&Quadric::from_plane(normal, -dot(normal, p[0]), 0.5 * double_area));
                    }
                }
                next.sort_unstable();
                prev.sort_unstable();
                let oriented_here = next == prev && next.windows(2).all(|p| p[0] != p[1]);
                let frozen = !oriented_here && {
                    next.append(prev);
                    next.sort_unstable();
                    next.chunk_by(|a, b| a == b).any(|run| run.len() != 2)
                };
                (q, frozen, oriented_here || next.is_empty())
            },
        )
        .collect();
    d.oriented = setup.iter().all(|s| s.2);
    d.quadrics = setup.iter().map(|s| s.0).collect();
    d.frozen = setup.iter().map(|s| s.1).collect();
    drop(setup);
    let all_vertices: Vec<u32> = (0..n as u32).collect();
    let mut candidates = d.candidates_of(&all_vertices, |u, w| w < u);
    // Passes over the candidates, cheapest first. A pass picks a matching in cost order: the
    // cheapest candidates whose ends no earlier pick of the pass has, at most as many as it
    // takes to remove half of the faces over the target and only among the cheapest twice
    // that many, so it never takes an edge much dearer than the greedy order would (going
    // 3/4 of the way a pass, or looking at 1.5 times the picks, measured the same). No two
    // picks share an end, so each planned cost is exact when its collapse is
    // tried; the picks are tried in vertex order, which keeps the memory they touch close.
    // The edges at the survivors then get their new costs and are merged into the list.
    // `picked[w] == pass`: w is an end of a pick; `changed`: of a done collapse; `near`: in
    // the one-ring of a survivor (so a refused collapse there may now be allowed).
    let (mut picked, mut changed, mut near) = (vec![0u32; n], vec![0u32; n], vec![0u32; n]);
    let mut pass = 0u32;
    let mut picks: Vec<usize> = Vec::new();
    let mut survivors: Vec<u32> = Vec::new();
    while d.n_faces > target_faces {
        pass += 1;
        let excess = d.n_faces - target_faces;
        let goal_faces = d.n_faces - (excess.div_ceil(2)).clamp(1, excess);
        let wanted = (d.n_faces - goal_faces).div_ceil(2);
        let n_look = 2 * wanted;
        picks.clear();
        let mut n_looked = 0;
        for (i, c) in candidates.iter().enumerate() {
            if picks.len() >= wanted || n_looked >= n_look {
                break;
            }
            if c.refused {
                continue;
            }
            n_looked += 1;
            if picked[c.u() as usize] == pass || picked[c.v as usize] == pass {
                continue;
            }
            picked[c.u() as usize] = pass;
            picked[c.v as usize] = pass;
            picks.push(i);
        }
        if picks.is_empty() {
            break;
        }
        picks.sort_unstable_by_key(|&i| candidates[i].u());
        survivors.clear();
        for &i in &picks {
            let (u, v) = (candidates[i].u(), candidates[i].v);
            if d.try_collapse(u, v) {
                changed[u as usize] = pass;
                changed[v as usize] = pass;
                survivors.push(u);
                for &f in d.faces_of(u) {
                    for w in d.faces[f as usize] {
                        near[w as usize] = pass;
                    }
                }
            } else {
                candidates[i].refused = true;
            }
        }
        let changed = &changed;
        let near = &near;
        // An edge between two survivors is listed by its smaller end.
        let fresh = d.candidates_of(&survivors, |u, w| changed[w as usize] == pass && w < u);
        candidates = merge_candidates(&candidates, &fresh, |c| {
            if changed[c.u() as usize] == pass || changed[c.v as usize] == pass {
                return None;
            }
            let mut c = *c;
            if c.refused && (near[c.u() as usize] == pass || near[c.v as usize] == pass) {
                c.refused = false;
            }
            Some(c)
        });
        d.compact_if_sparse();
    }
    let mut out = mesh.clone();
    out.positions = d.positions.iter().map(|&p| to_f32(p)).collect();
    out.triangles = d.faces;
    out.normals = None;
    Ok(keep_faces(&out, &d.face_alive))
}
