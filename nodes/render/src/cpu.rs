//! CPU rasterizer: rayon over bands of rows, exact integer edge functions on a 1/256-pixel
//! grid with the top-left fill rule, a nearest-surface depth test, then deferred shading
//! (perspective-correct barycentric interpolation of vertex normals and depth).
//!
//! Coverage is exact and watertight: vertices are snapped to 1/256 pixel (8 sub-pixel bits,
//! like Direct3D/Vulkan rasterizers), edge functions are evaluated in 64-bit integers, and a
//! pixel centre that lies exactly on an edge belongs to the triangle for which that edge is a
//! top or left edge. So along every edge shared by two triangles each pixel centre is drawn by
//! exactly one of them (no cracks, no double hits). Attribute interpolation uses the unsnapped
//! `f64` screen positions, so the snapping never biases normals or depth.

use rayon::prelude::*;

use econ_types::{DepthMap, FaceIndexMap, Mask, Mesh, NormalMap};

use crate::Rendered;
use crate::view::{ScreenMap, ScreenVertex};

const SUBPIXEL_BITS: u32 = 8;
const SUBPIXEL_SCALE: f64 = (1u32 << SUBPIXEL_BITS) as f64;
/// Offset of a pixel centre from the pixel corner, in sub-pixel units.
const HALF_PIXEL: i64 = 1 << (SUBPIXEL_BITS - 1);
/// Vertices farther than this from the image (in pixels) would overflow the 64-bit edge
/// functions; triangles reaching that far are dropped (a guard band, like GPUs have).
const GUARD_BAND_PX: f64 = (1u64 << 22) as f64;
/// Rows per parallel work item.
const BAND_ROWS: u32 = 8;

/// A triangle ready for scan conversion: snapped vertices in positive orientation.
#[derive(Debug, Clone, Copy)]
struct SetupTriangle {
    face_idx: u32,
    fixed: [[i64; 2]; 3],
    /// 0 for a top or left edge, −1 otherwise; edge `k` is opposite vertex `k`.
    bias: [i64; 3],
    area2: i64,
    closeness: [f64; 3],
    row_min: u32,
    row_max: u32,
    col_min: u32,
    col_max: u32,
}

/// Edge function of the directed edge a→b at p (positive on the inner side of a positively
/// oriented triangle, y down).
#[inline]
fn edge(a: [i64; 2], b: [i64; 2], p: [i64; 2]) -> i64 {
    (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
}

/// Top edge (horizontal, interior below) or left edge (going up) of a positively oriented
/// triangle on a y-down screen.
#[inline]
fn is_top_left(a: [i64; 2], b: [i64; 2]) -> bool {
    (a[1] == b[1] && b[0] > a[0]) || b[1] < a[1]
}

fn snap(v: &ScreenVertex) -> Option<[i64; 2]> {
    let ok = |s: f64| s.is_finite() && s.abs() < GUARD_BAND_PX;
    if !v.in_front || !ok(v.sx) || !ok(v.sy) || !v.closeness.is_finite() || !v.depth.is_finite() {
        return None;
    }
    Some([round_half_away(v.sx * SUBPIXEL_SCALE), round_half_away(v.sy * SUBPIXEL_SCALE)])
}

/// `t.round() as i64` (halves away from zero) for `|t| < 2^52`, without the libm call that
/// `f64::round` is on baseline x86-64: `t as i64` truncates in one instruction, and `t − trunc`
/// is exact in that range.
#[inline]
fn round_half_away(t: f64) -> i64 {
    let truncated = t as i64;
    let fraction = t - truncated as f64;
    if fraction >= 0.5 {
        truncated + 1
    } else if fraction <= -0.5 {
        truncated - 1
    } else {
        truncated
    }
}

/// First pixel index whose centre is at or after `fixed` (sub-pixel units), and the last one
/// at or before `fixed_max`, clamped to `[0, n)`; `None` when empty.
fn pixel_span(fixed_min: i64, fixed_max: i64, n: u32) -> Option<(u32, u32)> {
    let scale = 1i64 << SUBPIXEL_BITS;
    // centre of pixel k is at k·scale + HALF_PIXEL.
    let first = (fixed_min - HALF_PIXEL).div_euclid(scale) + i64::from((fixed_min - HALF_PIXEL).rem_euclid(scale) != 0);
    let last = (fixed_max - HALF_PIXEL).div_euclid(scale);
    let first = first.max(0);
    let last = last.min(n as i64 - 1);
    (first <= last).then_some((first as u32, last as u32))
}

/// A vertex snapped to the sub-pixel grid, with its closeness; `x == INVALID` when [`snap`]
/// rejects it. Snapped once per vertex, not once per triangle corner.
#[derive(Debug, Clone, Copy)]
struct SnappedVertex {
    x: i64,
    y: i64,
    closeness: f64,
}

const INVALID: i64 = i64::MIN;

fn snap_vertices(screen: &[ScreenVertex]) -> Vec<SnappedVertex> {
    screen
        .par_iter()
        .map(|v| match snap(v) {
            Some([x, y]) => SnappedVertex { x, y, closeness: v.closeness },
            None => SnappedVertex { x: INVALID, y: INVALID, closeness: f64::NAN },
        })
        .collect()
}

fn setup(face_idx: u32, tri: [u32; 3], snapped: &[SnappedVertex], width: u32, height: u32) -> Option<SetupTriangle> {
    let [a, b, c] = [snapped.get(tri[0] as usize)?, snapped.get(tri[1] as usize)?, snapped.get(tri[2] as usize)?];
    if a.x == INVALID || b.x == INVALID || c.x == INVALID {
        return None;
    }
    // Most of a body's triangles at the fit's 256² hold no pixel centre: reject those first.
    let (col_min, col_max) = pixel_span(a.x.min(b.x).min(c.x), a.x.max(b.x).max(c.x), width)?;
    let (row_min, row_max) = pixel_span(a.y.min(b.y).min(c.y), a.y.max(b.y).max(c.y), height)?;
    let mut fixed = [[a.x, a.y], [b.x, b.y], [c.x, c.y]];
    let mut closeness = [a.closeness, b.closeness, c.closeness];
    let mut area2 = edge(fixed[0], fixed[1], fixed[2]);
    if area2 == 0 {
        return None;
    }
    if area2 < 0 {
        fixed.swap(1, 2);
        closeness.swap(1, 2);
        area2 = -area2;
    }
    let bias = [
        if is_top_left(fixed[1], fixed[2]) { 0 } else { -1 },
        if is_top_left(fixed[2], fixed[0]) { 0 } else { -1 },
        if is_top_left(fixed[0], fixed[1]) { 0 } else { -1 },
    ];
    Some(SetupTriangle { face_idx, fixed, bias, area2, closeness, row_min, row_max, col_min, col_max })
}

/// Calls `hit(row, col, closeness)` for every pixel centre the triangle covers within rows
/// `[row_begin, row_end)`.
#[inline]
fn scan(tri: &SetupTriangle, row_begin: u32, row_end: u32, mut hit: impl FnMut(u32, u32, f64)) {
    let rows = tri.row_min.max(row_begin)..=tri.row_max.min(row_end.saturating_sub(1));
    let [v0, v1, v2] = tri.fixed;
    let step = 1i64 << SUBPIXEL_BITS;
    // Edge k is opposite vertex k: (v1→v2), (v2→v0), (v0→v1).
    let edges = [(v1, v2), (v2, v0), (v0, v1)];
    let dx = edges.map(|(a, b)| -(b[1] - a[1]) * step);
    let inv_area2 = 1.0 / tri.area2 as f64;
    for row in rows {
        let p = [tri.col_min as i64 * step + HALF_PIXEL, row as i64 * step + HALF_PIXEL];
        let mut w = [0i64; 3];
        for k in 0..3 {
            w[k] = edge(edges[k].0, edges[k].1, p) + tri.bias[k];
        }
        for col in tri.col_min..=tri.col_max {
            if (w[0] | w[1] | w[2]) >= 0 {
                // Undo the bias for the barycentric weights.
                let b = [w[0] - tri.bias[0], w[1] - tri.bias[1], w[2] - tri.bias[2]];
                let closeness =
                    (b[0] as f64 * tri.closeness[0] + b[1] as f64 * tri.closeness[1] + b[2] as f64 * tri.closeness[2])
                        * inv_area2;
                hit(row, col, closeness);
            }
            for k in 0..3 {
                w[k] += dx[k];
            }
        }
    }
}

/// Faces per set-up work item: each item bins its own triangles, so no list of all triangles
/// is ever concatenated (that copy cost as much as the set-up on a 28k-face body).
const CHUNK_FACES: usize = 4096;

/// Triangles set up for scan conversion, per chunk of consecutive faces (chunks in face
/// order): the chunk's set-up triangles in face order and, per band of rows, the indices of
/// those touching it (a counting sort, so no list grows). Walking the chunks in order visits
/// a band's triangles in face order.
struct Prepared {
    chunks: Vec<PreparedChunk>,
}

struct PreparedChunk {
    triangles: Vec<SetupTriangle>,
    /// `entries[band_start[b]..band_start[b + 1]]` index `triangles` for band `b`.
    band_start: Vec<u32>,
    entries: Vec<u32>,
}

impl Prepared {
    /// The triangles touching `band`, in face order.
    fn band(&self, band: usize) -> impl Iterator<Item = &SetupTriangle> {
        self.chunks.iter().flat_map(move |chunk| {
            let range = chunk.band_start[band] as usize..chunk.band_start[band + 1] as usize;
            chunk.entries[range].iter().map(|&i| &chunk.triangles[i as usize])
        })
    }
}

fn prepare(mesh: &Mesh, screen: &[ScreenVertex], width: u32, height: u32) -> Prepared {
    let snapped = snap_vertices(screen);
    let n_bands = height.div_ceil(BAND_ROWS) as usize;
    let chunks = mesh
        .triangles
        .par_chunks(CHUNK_FACES)
        .enumerate()
        .map(|(chunk, faces)| {
            let mut triangles = Vec::with_capacity(faces.len());
            for (k, &tri) in faces.iter().enumerate() {
                if let Some(t) = setup((chunk * CHUNK_FACES + k) as u32, tri, &snapped, width, height) {
                    triangles.push(t);
                }
            }
            let bands = |t: &SetupTriangle| (t.row_min / BAND_ROWS) as usize..=(t.row_max / BAND_ROWS) as usize;
            let mut band_start = vec![0u32; n_bands + 1];
            for t in &triangles {
                for band in bands(t) {
                    band_start[band + 1] += 1;
                }
            }
            for band in 0..n_bands {
                band_start[band + 1] += band_start[band];
            }
            let mut next = band_start.clone();
            let mut entries = vec![0u32; band_start[n_bands] as usize];
            for (i, t) in triangles.iter().enumerate() {
                for band in bands(t) {
                    entries[next[band] as usize] = i as u32;
                    next[band] += 1;
                }
            }
            PreparedChunk { triangles, band_start, entries }
        })
        .collect();
    Prepared { chunks }
}

/// The nearest triangle at every pixel centre ([`FaceIndexMap::BACKGROUND`] where none is),
/// rows in parallel bands; ties go to the lower face index.
fn rasterize_faces(prepared: &Prepared, width: u32, height: u32) -> Vec<u32> {
    let mut face = vec![FaceIndexMap::BACKGROUND; width as usize * height as usize];
    let band_len = (BAND_ROWS * width) as usize;
    face.par_chunks_mut(band_len).enumerate().for_each(|(band, face_band)| {
        let row_begin = band as u32 * BAND_ROWS;
        let row_end = (row_begin + BAND_ROWS).min(height);
        let mut nearest = vec![f64::NEG_INFINITY; face_band.len()];
        for tri in prepared.band(band) {
            scan(tri, row_begin, row_end, |row, col, closeness| {
                let i = ((row - row_begin) * width + col) as usize;
                if closeness > nearest[i] {
                    nearest[i] = closeness;
                    face_band[i] = tri.face_idx;
                }
            });
        }
    });
    face
}

/// The face-index maps of the orthographic front view and of the back view mirrored onto its
/// grid, from one set-up and one scan: the back view's screen positions are the front's
/// exactly (`(−a)·(−x) = a·x`) and its closeness is the front's negated, so the back view's
/// nearest surface is the front rays' farthest, with the same coverage and tie rules. Bit-equal
/// to two [`render_faces`] calls. `map` must be an orthographic front map.
pub(crate) fn render_front_back_faces(mesh: &Mesh, map: &ScreenMap) -> [FaceIndexMap; 2] {
    let (width, height) = (map.width, map.height);
    let screen = project_vertices(mesh, map);
    let prepared = prepare(mesh, &screen, width, height);
    let n_pixels = width as usize * height as usize;
    let mut front = vec![FaceIndexMap::BACKGROUND; n_pixels];
    let mut back = vec![FaceIndexMap::BACKGROUND; n_pixels];
    let band_len = (BAND_ROWS * width) as usize;
    front.par_chunks_mut(band_len).zip(back.par_chunks_mut(band_len)).enumerate().for_each(|(band, (front_band, back_band))| {
        let row_begin = band as u32 * BAND_ROWS;
        let row_end = (row_begin + BAND_ROWS).min(height);
        let mut nearest = vec![f64::NEG_INFINITY; front_band.len()];
        let mut farthest = vec![f64::INFINITY; back_band.len()];
        for tri in prepared.band(band) {
            scan(tri, row_begin, row_end, |row, col, closeness| {
                let i = ((row - row_begin) * width + col) as usize;
                if closeness > nearest[i] {
                    nearest[i] = closeness;
                    front_band[i] = tri.face_idx;
                }
                // −closeness > −farthest: the back view's own test, exactly.
                if closeness < farthest[i] {
                    farthest[i] = closeness;
                    back_band[i] = tri.face_idx;
                }
            });
        }
    });
    [FaceIndexMap { width, height, face: front }, FaceIndexMap { width, height, face: back }]
}

/// Only the face-index map of a view (no shading): what visibility tests need.
pub(crate) fn render_faces(mesh: &Mesh, map: &ScreenMap) -> FaceIndexMap {
    let screen = project_vertices(mesh, map);
    let prepared = prepare(mesh, &screen, map.width, map.height);
    FaceIndexMap { width: map.width, height: map.height, face: rasterize_faces(&prepared, map.width, map.height) }
}

/// Projects every vertex.
pub(crate) fn project_vertices(mesh: &Mesh, map: &ScreenMap) -> Vec<ScreenVertex> {
    mesh.positions.par_iter().map(|&p| map.project(p)).collect()
}

/// Renders with precomputed unit vertex normals (one per position).
pub(crate) fn render_with_normals(mesh: &Mesh, map: &ScreenMap, vertex_normals: &[[f64; 3]], depth_kind: econ_types::DepthKind) -> Rendered {
    let (width, height) = (map.width, map.height);
    let screen = project_vertices(mesh, map);
    let prepared = prepare(mesh, &screen, width, height);
    let face = rasterize_faces(&prepared, width, height);
    let n_pixels = width as usize * height as usize;
    let mut normal_in_world = vec![[0.0f32; 3]; n_pixels];
    let mut depth = vec![f32::NAN; n_pixels];
    let row_len = width as usize;
    normal_in_world
        .par_chunks_mut(row_len)
        .zip(depth.par_chunks_mut(row_len))
        .zip(face.par_chunks(row_len))
        .enumerate()
        .for_each(|(row, ((normal_row, depth_row), face_row))| {
            for (col, &f) in face_row.iter().enumerate() {
                if f == FaceIndexMap::BACKGROUND {
                    continue;
                }
                let (n, d) = shade(mesh.triangles[f as usize], &screen, vertex_normals, row as u32, col as u32);
                normal_row[col] = n;
                depth_row[col] = d;
            }
        });
    let mask: Vec<bool> = face.iter().map(|&f| f != FaceIndexMap::BACKGROUND).collect();

    Rendered {
        normal: NormalMap { width, height, normal_in_world, mask: mask.clone() },
        depth: DepthMap { width, height, kind: depth_kind, depth },
        mask: Mask { width, height, data: mask },
        face: FaceIndexMap { width, height, face },
    }
}

/// Perspective-correct interpolation at the centre of pixel (row, col); the normal is
/// renormalised to unit length.
fn shade(tri: [u32; 3], screen: &[ScreenVertex], vertex_normals: &[[f64; 3]], row: u32, col: u32) -> ([f32; 3], f32) {
    let v = tri.map(|i| &screen[i as usize]);
    let (px, py) = (col as f64 + 0.5, row as f64 + 0.5);
    let e = |a: &ScreenVertex, b: &ScreenVertex| (b.sx - a.sx) * (py - a.sy) - (b.sy - a.sy) * (px - a.sx);
    let mut lambda = [e(v[1], v[2]), e(v[2], v[0]), e(v[0], v[1])];
    let area2: f64 = lambda.iter().sum();
    if area2 != 0.0 && area2.is_finite() {
        lambda = lambda.map(|l| l / area2);
    } else {
        lambda = [1.0 / 3.0; 3];
    }
    // Perspective-correct weights (inv_w = 1 for orthographic cameras).
    let mut w = [lambda[0] * v[0].inv_w, lambda[1] * v[1].inv_w, lambda[2] * v[2].inv_w];
    let w_sum: f64 = w.iter().sum();
    w = w.map(|x| x / w_sum);
    let mut n = [0.0f64; 3];
    let mut depth = 0.0f64;
    for k in 0..3 {
        let vn = vertex_normals[tri[k] as usize];
        for c in 0..3 {
            n[c] += w[k] * vn[c];
        }
        depth += w[k] * v[k].depth;
    }
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    if len > 0.0 {
        n = n.map(|x| x / len);
    }
    (n.map(|x| x as f32), depth as f32)
}

/// How often each pixel centre is covered, over all triangles and without a depth test.
#[derive(Debug, Clone, PartialEq)]
pub struct CoverageCounts {
    pub width: u32,
    pub height: u32,
    /// Triangles covering each pixel centre.
    pub hits: Vec<u32>,
    /// Sum over those triangles of their screen orientation (+1 or −1).
    pub signed_hits: Vec<i32>,
}

/// Counts triangle hits per pixel centre. For a closed, consistently oriented mesh every
/// pixel has an even hit count and a zero signed count (each ray enters as often as it
/// leaves), so any crack or double hit along a shared edge shows up here.
pub fn coverage_counts(mesh: &Mesh, map: &ScreenMap) -> CoverageCounts {
    let (width, height) = (map.width, map.height);
    let screen = project_vertices(mesh, map);
    let prepared = prepare(mesh, &screen, width, height);
    let n_pixels = width as usize * height as usize;
    let mut hits = vec![0u32; n_pixels];
    let mut signed_hits = vec![0i32; n_pixels];
    for band in 0..height.div_ceil(BAND_ROWS) {
        let (row_begin, row_end) = (band * BAND_ROWS, ((band + 1) * BAND_ROWS).min(height));
        for tri in prepared.band(band as usize) {
            let t = mesh.triangles[tri.face_idx as usize];
            let orientation = {
                let v = t.map(|i| snap(&screen[i as usize]).unwrap_or([0, 0]));
                edge(v[0], v[1], v[2]).signum() as i32
            };
            scan(tri, row_begin, row_end, |row, col, _| {
                let i = (row * width + col) as usize;
                hits[i] += 1;
                signed_hits[i] += orientation;
            });
        }
    }
    CoverageCounts { width, height, hits, signed_hits }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vertex(sx: f64, sy: f64) -> ScreenVertex {
        ScreenVertex { sx, sy, inv_w: 1.0, closeness: 0.0, depth: 0.0, in_front: true }
    }

    /// Counts, per pixel, how many triangles cover its centre.
    fn coverage(screen: &[ScreenVertex], triangles: &[[u32; 3]], width: u32, height: u32) -> Vec<u32> {
        let mut count = vec![0u32; (width * height) as usize];
        for (f, &t) in triangles.iter().enumerate() {
            if let Some(tri) = setup(f as u32, t, &snap_vertices(screen), width, height) {
                scan(&tri, 0, height, |row, col, _| count[(row * width + col) as usize] += 1);
            }
        }
        count
    }

    #[test]
    fn a_jittered_triangle_fan_covers_every_pixel_centre_exactly_once() {
        // A 9×9 grid of vertices over the whole 32×32 image, interior vertices jittered by a
        // deterministic pattern and some snapped exactly onto pixel centres and pixel rows, so
        // that many pixel centres lie exactly on shared edges and vertices. Tolerance: none —
        // the top-left rule must assign each centre to exactly one triangle.
        let (width, height) = (32u32, 32u32);
        let n = 9usize;
        let mut screen = Vec::new();
        for gy in 0..n {
            for gx in 0..n {
                let (mut x, mut y) = (gx as f64 * 4.0, gy as f64 * 4.0);
                if gx > 0 && gx < n - 1 && gy > 0 && gy < n - 1 {
                    let h = ((gx * 7 + gy * 13) % 5) as f64;
                    x += 0.5 + (h - 2.0) * 0.37;
                    y += if h as usize % 2 == 0 { 0.5 } else { (h - 2.0) * 0.29 };
                }
                screen.push(vertex(x, y));
            }
        }
        let mut triangles = Vec::new();
        for gy in 0..n - 1 {
            for gx in 0..n - 1 {
                let i = (gy * n + gx) as u32;
                let (a, b, c, d) = (i, i + 1, i + n as u32, i + n as u32 + 1);
                // Alternate the diagonal and the winding.
                if (gx + gy) % 2 == 0 {
                    triangles.push([a, b, d]);
                    triangles.push([a, c, d]);
                } else {
                    triangles.push([a, b, c]);
                    triangles.push([b, d, c]);
                }
            }
        }
        let count = coverage(&screen, &triangles, width, height);
        assert!(count.iter().all(|&c| c == 1), "coverage counts: {:?}", count.iter().filter(|&&c| c != 1).count());
    }

    #[test]
    fn a_pixel_centre_on_a_shared_horizontal_or_vertical_edge_goes_to_one_triangle() {
        // Two triangles sharing the diagonal, axis-aligned square from (0.5,0.5) to (2.5,2.5):
        // centres on the square's top and left edges are in, bottom and right edges out.
        let screen = [vertex(0.5, 0.5), vertex(2.5, 0.5), vertex(2.5, 2.5), vertex(0.5, 2.5)];
        let count = coverage(&screen, &[[0, 1, 2], [0, 2, 3]], 4, 4);
        #[rustfmt::skip]
        let expected = [
            1, 1, 0, 0,
            1, 1, 0, 0,
            0, 0, 0, 0,
            0, 0, 0, 0,
        ];
        assert_eq!(count, expected);
    }

    #[test]
    fn round_half_away_is_f64_round() {
        let mut values = vec![0.0, -0.0, 0.5, -0.5, 1.5, -1.5, 2.5, -2.5, 0.49999999999999994, -0.49999999999999994, 1e15 + 0.5, -1e15 - 0.5];
        // A deterministic spread of magnitudes and fractions, halves included.
        let mut x = 0.123456789f64;
        for k in 0..20_000 {
            x = (x * 3.987654321 + 0.1).fract();
            let magnitude = 10f64.powi(k % 12);
            values.push((x - 0.5) * magnitude);
            values.push(((x * 1000.0).floor() + 0.5) * if k % 2 == 0 { 1.0 } else { -1.0 });
        }
        for v in values {
            assert_eq!(round_half_away(v), v.round() as i64, "{v:e}");
        }
    }

    #[test]
    fn pixel_span_includes_centres_on_the_boundary() {
        // centre of pixel k is at 256k + 128.
        assert_eq!(pixel_span(128, 128, 10), Some((0, 0)));
        assert_eq!(pixel_span(129, 383, 10), None);
        assert_eq!(pixel_span(129, 384, 10), Some((1, 1)));
        assert_eq!(pixel_span(-1000, 100_000, 10), Some((0, 9)));
    }
}
