//! Exact point-to-triangle-mesh distances: a bounding-volume hierarchy over the triangles
//! and the closest point on a triangle (Voronoi-region test, Ericson, *Real-Time Collision
//! Detection* §5.1.5), all in f64.

use econ_types::Mesh;
use rayon::prelude::*;

use crate::error::{check_mesh, GeometryError};
use crate::vec3::{add, cross, dot, norm, scale, sub, to_f64, V3};

const LEAF_SIZE: usize = 4;

#[derive(Debug, Clone, Copy)]
struct BvhNode {
    min: V3,
    max: V3,
    /// Leaf: first triangle; inner: index of the second child (the first is `self + 1`).
    start_or_right: u32,
    /// Triangles in a leaf; 0 for inner nodes.
    count: u32,
}

/// Which distance a triangle contributes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TriangleDistance {
    /// Exact Euclidean distance to the (closed) triangle.
    Exact,
    /// PyTorch3D's `point_face_distance` as ECON calls it: triangles with area below
    /// `min_triangle_area` (world units²) count as their three edge segments only.
    EdgesBelowArea { min_triangle_area: f64 },
}

/// The nearest surface point found for a query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClosestPoint {
    pub distance: f64,
    pub point: [f64; 3],
    /// Index of the triangle in the input mesh.
    pub face_idx: u32,
}

/// A BVH over the triangles of a mesh for nearest-surface-point queries.
pub struct TriangleBvh {
    corners: Vec<[V3; 3]>,
    area: Vec<f64>,
    face_idx: Vec<u32>,
    /// Inverse of `face_idx`: where each input triangle sits in the leaf order.
    slot_of_face: Vec<u32>,
    nodes: Vec<BvhNode>,
}

impl TriangleBvh {
    /// Builds the hierarchy (median split on the longest centroid axis).
    pub fn new(mesh: &Mesh) -> Result<Self, GeometryError> {
        check_mesh(mesh)?;
        if mesh.triangles.is_empty() {
            return Err(GeometryError::InvalidMesh("the mesh has no triangles".into()));
        }
        let corners_in_order: Vec<[V3; 3]> =
            mesh.triangles.iter().map(|t| t.map(|v| to_f64(mesh.positions[v as usize]))).collect();
        let centroids: Vec<V3> =
            corners_in_order.iter().map(|c| scale(add(add(c[0], c[1]), c[2]), 1.0 / 3.0)).collect();
        let mut order: Vec<u32> = (0..mesh.triangles.len() as u32).collect();
        let mut nodes = Vec::with_capacity(2 * mesh.triangles.len() / LEAF_SIZE + 1);
        build(&corners_in_order, &centroids, &mut order, 0, &mut nodes);
        let corners: Vec<[V3; 3]> = order.iter().map(|&f| corners_in_order[f as usize]).collect();
        let area = corners.iter().map(|c| 0.5 * norm(cross(sub(c[1], c[0]), sub(c[2], c[0])))).collect();
        let mut slot_of_face = vec![0u32; order.len()];
        for (slot, &f) in order.iter().enumerate() {
            slot_of_face[f as usize] = slot as u32;
        }
        Ok(TriangleBvh { corners, area, face_idx: order, slot_of_face, nodes })
    }

    /// The nearest point of the surface to `query`.
    pub fn closest_point(&self, query: [f64; 3], mode: TriangleDistance) -> ClosestPoint {
        self.closest_point_near(query, mode, u32::MAX)
    }

    /// [`closest_point`](Self::closest_point), seeded with triangle `hint_face` (an input face
    /// index; out of range = no hint): for coherent queries — neighbouring grid samples — the
    /// previous answer is nearly the answer, so the traversal prunes almost every box at once.
    /// The result is the same as without the hint (ties may pick another face at equal distance).
    pub fn closest_point_near(&self, query: [f64; 3], mode: TriangleDistance, hint_face: u32) -> ClosestPoint {
        // Only a NaN query finds nothing: it gets an infinite distance and no face.
        self.search(query, mode, hint_face, f64::INFINITY).unwrap_or(ClosestPoint {
            distance: f64::INFINITY,
            point: [f64::NAN; 3],
            face_idx: u32::MAX,
        })
    }

    /// The nearest surface point if one lies closer than `max_distance`, else `None`; the
    /// bound prunes the traversal from the start. `hint_face` as for
    /// [`closest_point_near`](Self::closest_point_near).
    pub fn closest_point_within(&self, query: [f64; 3], mode: TriangleDistance, hint_face: u32, max_distance: f64) -> Option<ClosestPoint> {
        self.search(query, mode, hint_face, max_distance * max_distance)
    }

    fn search(&self, query: [f64; 3], mode: TriangleDistance, hint_face: u32, bound_d2: f64) -> Option<ClosestPoint> {
        let mut best = ClosestPoint { distance: f64::INFINITY, point: [f64::NAN; 3], face_idx: u32::MAX };
        let mut best_d2 = bound_d2;
        if let Some(&slot) = self.slot_of_face.get(hint_face as usize) {
            let point = self.closest_on_slot(slot as usize, query, mode);
            let d = sub(point, query);
            let d2 = dot(d, d);
            if d2 < best_d2 {
                best_d2 = d2;
                best = ClosestPoint { distance: 0.0, point, face_idx: hint_face };
            }
        }
        let mut stack: Vec<u32> = Vec::with_capacity(64);
        stack.push(0);
        while let Some(n) = stack.pop() {
            let node = &self.nodes[n as usize];
            if box_distance2(node, query) >= best_d2 {
                continue;
            }
            if node.count > 0 {
                for t in node.start_or_right as usize..(node.start_or_right + node.count) as usize {
                    let point = self.closest_on_slot(t, query, mode);
                    let d = sub(point, query);
                    let d2 = dot(d, d);
                    if d2 < best_d2 {
                        best_d2 = d2;
                        best = ClosestPoint { distance: 0.0, point, face_idx: self.face_idx[t] };
                    }
                }
            } else {
                let (left, right) = (n + 1, node.start_or_right);
                let (dl, dr) = (box_distance2(&self.nodes[left as usize], query), box_distance2(&self.nodes[right as usize], query));
                // Push the farther child first so the nearer one is searched first.
                if dl < dr {
                    stack.push(right);
                    stack.push(left);
                } else {
                    stack.push(left);
                    stack.push(right);
                }
            }
        }
        if best.face_idx == u32::MAX {
            return None;
        }
        best.distance = best_d2.sqrt();
        Some(best)
    }

    #[inline]
    fn closest_on_slot(&self, t: usize, query: V3, mode: TriangleDistance) -> V3 {
        let c = &self.corners[t];
        match mode {
            TriangleDistance::EdgesBelowArea { min_triangle_area } if self.area[t] < min_triangle_area => {
                closest_point_on_edges(query, c)
            }
            _ => closest_point_on_triangle(query, c[0], c[1], c[2]),
        }
    }

    /// Unsigned distances of many points (in parallel), in the input order.
    pub fn distances(&self, points: &[[f64; 3]], mode: TriangleDistance) -> Vec<f64> {
        points.par_iter().with_min_len(256).map(|&p| self.closest_point(p, mode).distance).collect()
    }
}

fn build(corners: &[[V3; 3]], centroids: &[V3], order: &mut [u32], start: usize, nodes: &mut Vec<BvhNode>) -> u32 {
    let mut min = [f64::INFINITY; 3];
    let mut max = [f64::NEG_INFINITY; 3];
    for &f in order.iter() {
        for p in &corners[f as usize] {
            for a in 0..3 {
                min[a] = min[a].min(p[a]);
                max[a] = max[a].max(p[a]);
            }
        }
    }
    let node_idx = nodes.len() as u32;
    if order.len() <= LEAF_SIZE {
        nodes.push(BvhNode { min, max, start_or_right: start as u32, count: order.len() as u32 });
        return node_idx;
    }
    let mut cmin = [f64::INFINITY; 3];
    let mut cmax = [f64::NEG_INFINITY; 3];
    for &f in order.iter() {
        let c = centroids[f as usize];
        for a in 0..3 {
            cmin[a] = cmin[a].min(c[a]);
            cmax[a] = cmax[a].max(c[a]);
        }
    }
    let axis = (0..3).max_by(|&a, &b| (cmax[a] - cmin[a]).total_cmp(&(cmax[b] - cmin[b]))).unwrap_or(0);
    let mid = order.len() / 2;
    order.select_nth_unstable_by(mid, |&a, &b| centroids[a as usize][axis].total_cmp(&centroids[b as usize][axis]));
    nodes.push(BvhNode { min, max, start_or_right: 0, count: 0 });
    let (left, right) = order.split_at_mut(mid);
    build(corners, centroids, left, start, nodes);
    let right_idx = build(corners, centroids, right, start + mid, nodes);
    nodes[node_idx as usize].start_or_right = right_idx;
    node_idx
}

#[inline]
fn box_distance2(node: &BvhNode, p: V3) -> f64 {
    let mut d2 = 0.0;
    for a in 0..3 {
        let d = (node.min[a] - p[a]).max(p[a] - node.max[a]).max(0.0);
        d2 += d * d;
    }
    d2
}

/// The point of the closed triangle `abc` nearest to `p` (exact, including the interior).
pub fn closest_point_on_triangle(p: V3, a: V3, b: V3, c: V3) -> V3 {
    let ab = sub(b, a);
    let ac = sub(c, a);
    let ap = sub(p, a);
    let d1 = dot(ab, ap);
    let d2 = dot(ac, ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = sub(p, b);
    let d3 = dot(ab, bp);
    let d4 = dot(ac, bp);
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return add(a, scale(ab, v));
    }
    let cp = sub(p, c);
    let d5 = dot(ab, cp);
    let d6 = dot(ac, cp);
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return add(a, scale(ac, w));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return add(b, scale(sub(c, b), w));
    }
    let denominator = va + vb + vc;
    if denominator <= 0.0 {
        // Degenerate (zero-area) triangle: fall back to its edges.
        return closest_point_on_edges(p, &[a, b, c]);
    }
    let v = vb / denominator;
    let w = vc / denominator;
    add(a, add(scale(ab, v), scale(ac, w)))
}

/// The point of the segment `ab` nearest to `p`.
pub fn closest_point_on_segment(p: V3, a: V3, b: V3) -> V3 {
    let ab = sub(b, a);
    let len2 = dot(ab, ab);
    if len2 <= 0.0 {
        return a;
    }
    let t = (dot(sub(p, a), ab) / len2).clamp(0.0, 1.0);
    add(a, scale(ab, t))
}

fn closest_point_on_edges(p: V3, c: &[V3; 3]) -> V3 {
    let mut best = c[0];
    let mut best_d2 = f64::INFINITY;
    for k in 0..3 {
        let q = closest_point_on_segment(p, c[k], c[(k + 1) % 3]);
        let d = sub(q, p);
        let d2 = dot(d, d);
        if d2 < best_d2 {
            best_d2 = d2;
            best = q;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hints_do_not_change_distances_and_bounds_only_cut_off_farther_surfaces() {
        // Two unit squares, z = 0 and z = 1 (four triangles).
        let mesh = Mesh::new(
            vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 1.0], [0.0, 1.0, 1.0]],
            vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]],
        );
        let bvh = TriangleBvh::new(&mesh).unwrap();
        for q in [[0.3, 0.6, 0.2], [0.9, 0.1, 0.8], [2.0, -1.0, 0.5]] {
            let plain = bvh.closest_point(q, TriangleDistance::Exact);
            for hint in [0, 1, 2, 3, 99, u32::MAX] {
                let hinted = bvh.closest_point_near(q, TriangleDistance::Exact, hint);
                assert!((hinted.distance - plain.distance).abs() < 1e-15, "{q:?} hint {hint}");
            }
            assert_eq!(bvh.closest_point_within(q, TriangleDistance::Exact, 2, plain.distance * 0.999), None);
            let within = bvh.closest_point_within(q, TriangleDistance::Exact, 2, plain.distance * 1.001).unwrap();
            assert!((within.distance - plain.distance).abs() < 1e-15);
        }
        // A NaN query finds nothing and does not panic.
        let nan = bvh.closest_point([f64::NAN, 0.0, 0.0], TriangleDistance::Exact);
        assert!(nan.distance.is_infinite() && nan.face_idx == u32::MAX);
    }

    #[test]
    fn closest_point_on_a_triangle_matches_each_voronoi_region() {
        let (a, b, c) = ([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]);
        // Interior: straight down onto the plane.
        assert_eq!(closest_point_on_triangle([0.25, 0.25, 2.0], a, b, c), [0.25, 0.25, 0.0]);
        // Vertex regions.
        assert_eq!(closest_point_on_triangle([-1.0, -1.0, 0.5], a, b, c), a);
        assert_eq!(closest_point_on_triangle([2.0, -0.5, 0.0], a, b, c), b);
        assert_eq!(closest_point_on_triangle([-0.5, 3.0, 0.0], a, b, c), c);
        // Edge regions.
        assert_eq!(closest_point_on_triangle([0.5, -1.0, 1.0], a, b, c), [0.5, 0.0, 0.0]);
        assert_eq!(closest_point_on_triangle([-1.0, 0.5, 0.0], a, b, c), [0.0, 0.5, 0.0]);
        let q = closest_point_on_triangle([1.0, 1.0, 0.0], a, b, c);
        assert!((q[0] - 0.5).abs() < 1e-15 && (q[1] - 0.5).abs() < 1e-15);
    }
}
