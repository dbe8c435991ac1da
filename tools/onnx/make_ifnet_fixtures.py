"""Generates the IF-Nets+ (complete.ifnet) test fixtures of nodes/learned/tests/fixtures/ifnet:
a tiny IFGeoNet (every width /16, R = 32 voxels), an analytic sphere-occupancy model, a small
scene (an ellipsoid body, the front/back depth maps of a larger "clothed" ellipsoid) and the
expected outputs, computed with Python onnxruntime and an independent numpy implementation of
ECON's input preparation and coarse-to-fine evaluation (econ-reference §6.2).

Usage (repository root): python3 tools/onnx/make_ifnet_fixtures.py
Needs: pip install numpy onnx onnxruntime==1.24.4
"""

import json
import os
import sys

import numpy as np
import onnxruntime as ort

sys.path.insert(0, os.path.dirname(__file__))
import archs  # noqa: E402

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
OUT = os.path.join(ROOT, "nodes", "learned", "tests", "fixtures", "ifnet")
R = 32            # voxel resolution of the tiny model (ECON: 256)
DEPTH_SIDE = 2 * R
MCUBE = 128       # levels 33, 65, 129 (the last interpolated)
SAMPLE_STRIDE = 3  # the expected field is stored at every 3rd point of the 129³ grid


# ------------------------------------------------------------------ scene
def icosphere(subdivisions):
    t = (1.0 + 5 ** 0.5) / 2.0
    verts = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
             [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]
    faces = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
             [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11],
             [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    verts = [np.array(v, dtype=np.float64) / np.linalg.norm(v) for v in verts]
    for _ in range(subdivisions):
        cache, new_faces = {}, []

        def midpoint(a, b):
            key = (min(a, b), max(a, b))
            if key not in cache:
                m = verts[a] + verts[b]
                verts.append(m / np.linalg.norm(m))
                cache[key] = len(verts) - 1
            return cache[key]

        for a, b, c in faces:
            ab, bc, ca = midpoint(a, b), midpoint(b, c), midpoint(c, a)
            new_faces += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        faces = new_faces
    return np.array(verts), np.array(faces, dtype=np.int64)


def body_mesh():
    """An ellipsoid 'body', slightly rotated about z so that no face is axis-aligned."""
    v, f = icosphere(2)
    v = v * np.array([0.35, 0.7, 0.22])
    a = 0.13
    rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    v = v @ rot.T + np.array([0.031, -0.047, 0.017])
    return v.astype(np.float32), f


def clothed_depth_maps():
    """Front/back world-Z maps of a larger ellipsoid at the pixel centres of a 64² crop."""
    axes = np.array([0.42, 0.78, 0.3])
    centre = np.array([0.02, -0.04, 0.01])
    j = np.arange(DEPTH_SIDE)
    x = (j + 0.5) * 2.0 / DEPTH_SIDE - 1.0
    y = 1.0 - (j + 0.5) * 2.0 / DEPTH_SIDE
    X, Y = np.meshgrid(x, y)  # [i, j]
    s = 1.0 - ((X - centre[0]) / axes[0]) ** 2 - ((Y - centre[1]) / axes[1]) ** 2
    half = axes[2] * np.sqrt(np.where(s > 0, s, np.nan))
    return (centre[2] + half).astype(np.float32), (centre[2] - half).astype(np.float32)


# ------------------------------------------------------------------ §6.2 input preparation
def depth_to_voxel(front, back):
    """TestDataset.depth_to_voxel: 2×2 average, soft one-hot along z, [k, i, j]."""
    def halve(d):
        return (d[0::2, 0::2] + d[0::2, 1::2] + d[1::2, 0::2] + d[1::2, 1::2]) / np.float32(4.0)
    f, b = halve(front), halve(back)
    valid = ~np.isnan(f)
    f = np.where(valid, f, 0).astype(np.float32)
    b = np.where(np.isnan(b) | ~valid, 0, b).astype(np.float32)
    grid = np.zeros((R, R, R), dtype=np.float32)
    idx_f = np.clip((f + np.float32(1)) * np.float32(0.5) * np.float32(R) - np.float32(1), 0, R - 1)
    idx_b = np.clip((b + np.float32(1)) * np.float32(0.5) * np.float32(R) - np.float32(1), 0, R - 1)
    keep = idx_f != np.float32(R / 2 - 1)
    ii, jj = np.nonzero(keep)
    for idx in (idx_f, idx_b):
        lo, hi = np.floor(idx), np.ceil(idx)
        frac = (idx - lo).astype(np.float32)
        np.add.at(grid, (lo[ii, jj].astype(int), ii, jj), (np.float32(1) - frac)[ii, jj])
        np.add.at(grid, (hi[ii, jj].astype(int), ii, jj), frac[ii, jj])
    return grid


def tri_box_overlap(tri):
    """Separating-axis test of a triangle (relative to the cell centre, voxel units) against
    the cell [−½, ½]³; touching counts as overlapping."""
    h = 0.5
    if (tri.min(axis=0) > h).any() or (tri.max(axis=0) < -h).any():
        return False
    edges = [tri[(e + 1) % 3] - tri[e] for e in range(3)]
    axes = [np.cross(edges[0], edges[1])]
    for e in edges:
        for a in range(3):
            unit = np.zeros(3)
            unit[a] = 1.0
            axes.append(np.cross(unit, e))
    for axis in axes:
        radius = h * np.abs(axis).sum()
        p = tri @ axis
        if p.min() > radius or p.max() < -radius:
            return False
    return True


def body_to_voxel(verts, faces):
    """ECON's VoxelGrid.from_mesh(mesh, R, loc=0, scale=2) without the random jitter: surface
    cells (triangle–box overlap) OR cells whose centre has an odd number of crossings of the
    vertical line both above and below; [x, y, z] → [z, y, x] → flip y."""
    cells = (verts.astype(np.float64) + 1.0) * (R / 2.0)
    occ = np.zeros((R, R, R), dtype=bool)  # [x, y, z]
    for f in faces:
        tri = cells[f]
        lo = np.clip(np.floor(tri.min(axis=0)).astype(int) - 1, 0, R - 1)
        hi = np.clip(np.floor(tri.max(axis=0)).astype(int) + 1, 0, R - 1)
        for x in range(lo[0], hi[0] + 1):
            for y in range(lo[1], hi[1] + 1):
                for z in range(lo[2], hi[2] + 1):
                    if tri_box_overlap(tri - np.array([x + 0.5, y + 0.5, z + 0.5])):
                        occ[x, y, z] = True
    crossings = {}
    for f in faces:
        tri = cells[f]
        p, depth = tri[:, :2].copy(), tri[:, 2].copy()

        def orient(a, b, q):
            return (b[0] - a[0]) * (q[1] - a[1]) - (b[1] - a[1]) * (q[0] - a[0])

        area = orient(p[0], p[1], p[2])
        if area == 0:
            continue
        if area < 0:
            p[[1, 2]] = p[[2, 1]]
            depth[[1, 2]] = depth[[2, 1]]
        x0 = max(int(np.ceil(p[:, 0].min() - 0.5)), 0)
        x1 = min(int(np.floor(p[:, 0].max() - 0.5)), R - 1)
        y0 = max(int(np.ceil(p[:, 1].min() - 0.5)), 0)
        y1 = min(int(np.floor(p[:, 1].max() - 0.5)), R - 1)
        for y in range(y0, y1 + 1):
            for x in range(x0, x1 + 1):
                q = (x + 0.5, y + 0.5)
                w = [orient(p[1], p[2], q), orient(p[2], p[0], q), orient(p[0], p[1], q)]
                edges = [(p[1], p[2]), (p[2], p[0]), (p[0], p[1])]

                def owns(a, b):
                    return b[1] < a[1] or (b[1] == a[1] and b[0] < a[0])

                if all(w[e] > 0 or (w[e] == 0 and owns(*edges[e])) for e in range(3)):
                    z = (w[0] * depth[0] + w[1] * depth[1] + w[2] * depth[2]) / (w[0] + w[1] + w[2])
                    crossings.setdefault((x, y), []).append(z)
    for (x, y), zs in crossings.items():
        zs = np.array(zs)
        for z in range(R):
            c = z + 0.5
            if (zs < c).sum() % 2 == 1 and (zs > c).sum() % 2 == 1:
                occ[x, y, z] = True
    return np.ascontiguousarray(np.flip(occ.transpose(2, 1, 0), axis=1), dtype=np.float32)


# ------------------------------------------------------------------ §6.2 coarse to fine
def level_sizes(mcube):
    return [2 ** e + 1 for e in range(5, int(np.log2(mcube)) + 1)]


def to_points(coords, n_final):
    """Integer (x, y, z) coords on the finest grid → grid_sample points, b_min (−1, 1, −1),
    b_max (1, −1, 1)."""
    t = coords.astype(np.float32) / np.float32(n_final - 1)
    b_min = np.array([-1, 1, -1], dtype=np.float32)
    b_max = np.array([1, -1, 1], dtype=np.float32)
    return t * (b_max - b_min) + b_min


def upsample(vol):
    """F.interpolate(trilinear, align_corners=True) from n to 2n − 1 per axis, [z, y, x]."""
    for axis in range(3):
        n = vol.shape[axis]
        shape = list(vol.shape)
        shape[axis] = 2 * n - 1
        out = np.zeros(shape, dtype=np.float32)
        even = [slice(None)] * 3
        even[axis] = slice(0, None, 2)
        odd = [slice(None)] * 3
        odd[axis] = slice(1, None, 2)
        a = [slice(None)] * 3
        a[axis] = slice(0, n - 1)
        b = [slice(None)] * 3
        b[axis] = slice(1, n)
        out[tuple(even)] = vol
        out[tuple(odd)] = np.float32(0.5) * vol[tuple(a)] + np.float32(0.5) * vol[tuple(b)]
        vol = out
    return vol


def box_dilate(mask, k):
    """conv3d with a k³ box, zero padding, > 0."""
    r = k // 2
    n = mask.shape[0]
    padded = np.zeros([s + 2 * r for s in mask.shape], dtype=np.int32)
    padded[r:r + n, r:r + n, r:r + n] = mask
    csum = padded.cumsum(0).cumsum(1).cumsum(2)
    csum = np.pad(csum, ((1, 0), (1, 0), (1, 0)))
    z, y, x = np.meshgrid(np.arange(n), np.arange(n), np.arange(n), indexing="ij")
    total = np.zeros_like(z)
    for dz, sz in ((k, 1), (0, -1)):
        for dy, sy in ((k, 1), (0, -1)):
            for dx, sx in ((k, 1), (0, -1)):
                total = total + sz * sy * sx * csum[z + dz, y + dy, x + dx]
    return total > 0


def coarse_to_fine(query, mcube):
    sizes = level_sizes(mcube)
    n_final = sizes[-1]
    queried = []
    occ = None
    accum = None  # evaluated coords at the current level, [M, 3] (x, y, z)
    for level, n in enumerate(sizes):
        stride = (n_final - 1) // (n - 1)
        if level == 0:
            zz, yy, xx = np.meshgrid(np.arange(n), np.arange(n), np.arange(n), indexing="ij")
            coords = np.stack([xx.ravel(), yy.ravel(), zz.ravel()], axis=1) * stride
            occ = query(to_points(coords, n_final)).reshape(n, n, n)
            assert (occ > 0.5).any()
            queried.append(len(coords))
            accum = coords // stride
            continue
        valid = upsample((occ > 0.5).astype(np.float32))
        occ = upsample(occ)
        if level == len(sizes) - 1:
            queried.append(0)
            break
        accum = accum * 2
        boundary = (valid > 0) & (valid < 1)
        boundary = box_dilate(boundary, 9 if level == 1 else 7 if level == 2 else 3)
        boundary[accum[:, 2], accum[:, 1], accum[:, 0]] = False
        zz, yy, xx = np.nonzero(boundary)
        coords = np.stack([xx, yy, zz], axis=1)
        queried.append(len(coords))
        if len(coords):
            occ[zz, yy, xx] = query(to_points(coords * stride, n_final))
            accum = np.unique(np.concatenate([accum, coords]), axis=0)
    return occ, queried


def main():
    os.makedirs(OUT, exist_ok=True)
    rng = np.random.default_rng(6202)
    verts, faces = body_mesh()
    front, back = clothed_depth_maps()
    np.save(os.path.join(OUT, "body_positions.npy"), verts)
    np.save(os.path.join(OUT, "body_triangles.npy"), faces.astype(np.uint32))
    np.save(os.path.join(OUT, "depth_front.npy"), front)
    np.save(os.path.join(OUT, "depth_back.npy"), back)
    depth_vox = depth_to_voxel(front, back)
    body_vox = body_to_voxel(verts, faces)
    np.save(os.path.join(OUT, "expected_depth_voxels.npy"), depth_vox)
    np.save(os.path.join(OUT, "expected_body_voxels.npy"), body_vox.astype(np.uint8))

    # Tiny IFGeoNet; fc_out's bias is chosen so that ~35 % of the coarsest grid is occupied.
    widths = archs.ifnet_widths(1.0 / 16.0)
    weights = archs.random_ifnet_weights(rng, widths, out_bias=0.0)
    path = os.path.join(OUT, "tiny_ifnet.onnx")
    feeds = {"depth_voxels": depth_vox[None], "body_voxels": body_vox[None]}

    def session():
        archs.onnx.save(archs.ifnet(weights, R, name="tiny_ifnet"), path)
        return ort.InferenceSession(path, providers=["CPUExecutionProvider"])

    sess = session()
    probe = to_points(np.stack(np.meshgrid(*[np.arange(33) * 4] * 3, indexing="ij"), -1).reshape(-1, 3), 129)
    raw = sess.run(None, {**feeds, "points": probe[None]})[0][0]
    weights["fc_out.bias"] = np.array([0.5 - np.quantile(raw, 0.65)], dtype=np.float32)
    sess = session()

    def query(points):
        return sess.run(None, {**feeds, "points": points[None].astype(np.float32)})[0][0]

    points = rng.uniform(-1.0, 1.0, size=(500, 3)).astype(np.float32)
    np.save(os.path.join(OUT, "query_points.npy"), points)
    np.save(os.path.join(OUT, "expected_query_occupancy.npy"), query(points).astype(np.float32))
    field, queried = coarse_to_fine(query, MCUBE)
    sampled = field[::SAMPLE_STRIDE, ::SAMPLE_STRIDE, ::SAMPLE_STRIDE]
    np.save(os.path.join(OUT, "expected_field_sampled.npy"), sampled.astype(np.float32))
    summary = {"voxel_resolution": R, "mcube_resolution": MCUBE, "sample_stride": SAMPLE_STRIDE,
               "n_queried_per_level": [int(q) for q in queried],
               "n_field_above_half": int((field > 0.5).sum()),
               "n_body_voxels": int(body_vox.sum())}
    with open(os.path.join(OUT, "expected.json"), "w") as f:
        json.dump(summary, f, indent=1)

    # Analytic field: a sphere in grid_sample's frame (y = −Y); R = 8 voxel inputs, unused.
    sphere = archs.sphere_occupancy_model(8, [0.2, 0.3, -0.1], 0.45, 0.02)
    archs.onnx.save(sphere, os.path.join(OUT, "sphere_occupancy.onnx"))

    sizes = {f: os.path.getsize(os.path.join(OUT, f)) for f in sorted(os.listdir(OUT))}
    print(json.dumps(summary), json.dumps(sizes, indent=1), "total", sum(sizes.values()))


if __name__ == "__main__":
    main()
