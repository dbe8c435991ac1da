"""Turn the anny 0.6.2 wheel into the compact model file embedded by the econ-body crate.

Usage: python3 tools/anny/import_anny.py anny-0.6.2-py3-none-any.whl nodes/body/assets/anny_default.npz

Needs only numpy. The output is a zip of .npy members plus `meta.json`, written with fixed timestamps
and a fixed deflate level, so the same wheel gives the same bytes (given the same numpy/zlib).
See nodes/body/README.md for the layout, precision and licences.
"""
import io
import json
import struct
import sys
import zipfile
import zlib
from fractions import Fraction

import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
import anny_source  # noqa: E402

FORMAT_VERSION = 1
# Quantisation step of the scaled shape basis rows, metres. Worst-case error bound: 0.5 step per row.
BASIS_STEP_M = 1e-7
INT16_LIMIT = 32767
PHENOTYPES = [  # exposed parameters, in node order, with their anchor values
    ("gender", [0.0, 1.0]),
    ("age", [-1.0 / 3.0, 0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0]),
    ("muscle", [0.0, 0.5, 1.0]),
    ("weight", [0.0, 0.5, 1.0]),
    ("height", [0.0, 1.0]),
    ("proportions", [0.0, 1.0]),
]
REGION_NAMES = ["face", "head", "left_hand", "right_hand", "left_foot", "right_foot", "eyes", "mouth", "tongue"]
FIRST_EYE_VERTEX = 13574


def exact_world_transform(base_dm):
    """MakeHuman -> Anny as Anny computes it: 0.1*Rx(90 deg) built from a quaternion, applied with fused multiply-adds.

    The exact rounding matters: it decides the split diagonal of a few quads whose diagonals tie.
    """
    half = np.deg2rad(90.0) / 2.0
    qx, qw = np.sin(half), np.cos(half)
    rotation = np.array([[1.0, 0.0, 0.0], [0.0, 1 - 2 * qx * qx, -2 * qw * qx], [0.0, 2 * qw * qx, 1 - 2 * qx * qx]])
    linear = 0.1 * rotation
    rows = [[Fraction(float(m)) for m in row] for row in linear]
    out = np.zeros_like(base_dm)
    for v, point in enumerate(base_dm):
        p = [Fraction(float(x)) for x in point]
        for i in range(3):
            acc = 0.0
            for j in range(3):
                if rows[i][j] != 0:
                    acc = float(Fraction(acc) + p[j] * rows[i][j])
            out[v, i] = acc
    return out


def decode_png_rgba(data):
    """Minimal decoder for 8-bit, non-interlaced RGBA or RGB PNG files."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat = 8, b""
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + length]
        if kind == b"IHDR":
            width, height, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", body)
            assert depth == 8 and colour in (2, 6) and interlace == 0
        elif kind == b"IDAT":
            idat += body
        pos += 12 + length
    channels = 4 if colour == 6 else 3
    raw = zlib.decompress(idat)
    stride = width * channels
    image = bytearray(height * stride)
    previous = bytearray(stride)
    for y in range(height):
        filter_type = raw[y * (stride + 1)]
        row = bytearray(raw[y * (stride + 1) + 1 : (y + 1) * (stride + 1)])
        for x in range(stride):
            left = row[x - channels] if x >= channels else 0
            up = previous[x]
            up_left = previous[x - channels] if x >= channels else 0
            if filter_type == 1:
                row[x] = (row[x] + left) & 255
            elif filter_type == 2:
                row[x] = (row[x] + up) & 255
            elif filter_type == 3:
                row[x] = (row[x] + (left + up) // 2) & 255
            elif filter_type == 4:
                p = left + up - up_left
                pa, pb, pc = abs(p - left), abs(p - up), abs(p - up_left)
                pred = left if pa <= pb and pa <= pc else (up if pb <= pc else up_left)
                row[x] = (row[x] + pred) & 255
        image[y * stride : (y + 1) * stride] = row
        previous = row
    return np.frombuffer(bytes(image), dtype=np.uint8).reshape(height, width, channels)[:, :, :3]


def hat_weights(value, anchors):
    """Piecewise-linear weights of `value` over the anchors (clamped), as Anny's phenotype rule."""
    anchors = np.asarray(anchors)
    value = min(max(value, anchors[0]), anchors[-1])
    k = int(np.clip(np.searchsorted(anchors, value, side="left"), 1, len(anchors) - 1))
    alpha = (value - anchors[k - 1]) / (anchors[k] - anchors[k - 1])
    w = np.zeros(len(anchors))
    w[k - 1], w[k] = 1.0 - alpha, alpha
    return w


def corner_coefficients(mask):
    """624 target weights at every corner of the 6-parameter anchor grid (race 1/3 each, cup/firmness average)."""
    names = anny_source.VARIATION_NAMES
    corners = np.stack(np.meshgrid(*[np.arange(len(a)) for _, a in PHENOTYPES], indexing="ij"), -1).reshape(-1, 6)
    coefficients = np.zeros((len(corners), mask.shape[0]))
    fixed = {"african": 1 / 3, "asian": 1 / 3, "caucasian": 1 / 3, "mincup": 0.0, "averagecup": 1.0,
             "maxcup": 0.0, "minfirmness": 0.0, "averagefirmness": 1.0, "maxfirmness": 0.0}
    groups = dict(anny_source.VARIATIONS)
    for c, corner in enumerate(corners):
        phi = np.array([fixed.get(n, 0.0) for n in names])
        for (param, _), idx in zip(PHENOTYPES, corner):
            phi[names.index(groups[param][idx])] = 1.0
        coefficients[c] = np.prod(np.where(mask > 0, phi[None, :], 1.0), axis=1)
    return corners, coefficients


def npy_bytes(array):
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, np.ascontiguousarray(array), allow_pickle=False)
    return buffer.getvalue()


def main(wheel_path, out_path):
    m = anny_source.build(wheel_path)
    wheel, groups = m["wheel"], m["groups"]
    base_dm, uvs, _ = anny_source.parse_obj(wheel.read("data/mpfb2/3dobjs/base.obj").decode())
    base_idx = m["base_mesh_vertex_indices"]
    template = exact_world_transform(base_dm)[base_idx]
    quads = []
    uv_quads = []
    for name in ["body", "helper-l-eye", "helper-r-eye", "helper-tongue"]:
        quads += [v for v, _ in groups[name]]
        uv_quads += [t for _, t in groups[name]]
    keep = [not (set(q) & anny_source.NUDITY_DISCARD) for q in quads]
    uv_of_vertex = {}
    for q, t, k in zip(quads, uv_quads, keep):
        if not k:
            for v, u in zip(q, t):
                uv_of_vertex[v] = u
    uv_quads = [t for t, k in zip(uv_quads, keep) if k] + [[uv_of_vertex[v] for v in q] for q in anny_source.NUDITY_CAPS]
    quads = [q for q, k in zip(quads, keep) if k] + anny_source.NUDITY_CAPS
    base_to_model = np.full(len(base_dm), -1, dtype=np.int64)
    base_to_model[base_idx] = np.arange(len(base_idx))
    faces = anny_source.triangulate(base_to_model[np.array(quads)], template)
    uv_tris = []
    for q, t in zip(base_to_model[np.array(quads)], uv_quads):
        a, b, c, d = q
        split_ac = np.linalg.norm(template[a] - template[c]) < np.linalg.norm(template[b] - template[d])
        uv_tris += [[t[0], t[1], t[2]], [t[2], t[3], t[0]]] if split_ac else [[t[0], t[1], t[3]], [t[3], t[1], t[2]]]
    uv_tris = np.array(uv_tris)

    # Shape: corners of the anchor grid -> orthogonal basis of the reachable rest-vertex offsets.
    corners, corner_c624 = corner_coefficients(m["target_variation_mask"])
    targets = m["targets"].reshape(len(m["targets"]), -1)
    corner_offsets = corner_c624 @ targets
    left, singular, right = np.linalg.svd(corner_offsets, full_matrices=False)
    rank = int((singular > 1e-10 * singular[0]).sum())
    basis = right[:rank].copy()
    coords = left[:, :rank] * singular[None, :rank]  # corner offsets = coords @ basis
    # Fix each direction's sign so that its largest-magnitude entry is positive.
    flip = np.sign(basis[np.arange(rank), np.abs(basis).argmax(axis=1)])
    basis *= flip[:, None]
    coords *= flip[None, :]
    row_scale = np.abs(coords).max(axis=0)
    corner_coords = coords / row_scale[None, :]
    scaled_basis = basis * row_scale[:, None]
    quantised = np.rint(scaled_basis / BASIS_STEP_M).astype(np.int64)
    small = np.abs(quantised).max(axis=1) <= INT16_LIMIT
    reconstructed = (corner_coords @ (quantised * BASIS_STEP_M)) - corner_offsets
    print(f"shape rank {rank}, int16 rows {small.sum()}, int32 rows {(~small).sum()}, "
          f"max corner error {np.abs(reconstructed).max():.3g} m", file=sys.stderr)

    corner_heads = (corner_c624 @ m["bone_heads_targets"].reshape(624, -1)).reshape(-1, 104, 3)
    corner_orient = (corner_c624 @ m["bone_orientation_targets"].reshape(624, -1)).reshape(-1, 104, 3, 3)

    # Skinning: at most 9 influences per vertex, sorted by bone index.
    w = m["skinning_weights"]
    n_slots = int((w > 0).sum(axis=1).max())
    bone_idx = np.zeros((len(w), n_slots), dtype=np.uint8)
    bone_w = np.zeros((len(w), n_slots), dtype=np.float32)
    for v in range(len(w)):
        nz = np.nonzero(w[v] > 0)[0]
        bone_idx[v, : len(nz)] = nz
        bone_w[v, : len(nz)] = w[v, nz]

    # Regions: Anny's UV segmentation per face, face-front from the 52 faceunits targets.
    seg = decode_png_rgba(wheel.read("data/segmentation/body_parts_segmentation.png"))
    colours = {}
    for line in wheel.read("data/segmentation/body_parts_segmentation.yaml").decode().splitlines():
        if ":" in line and "[" in line:
            name, rgb = line.split(":", 1)
            colours[name.strip()] = [int(x) for x in rgb.strip().strip("[]").split(",")]
    centre = uvs[uv_tris].mean(axis=1)
    height, width, _ = seg.shape
    px = np.minimum(np.rint(centre[:, 0] * width).astype(np.int64), height - 1)
    py = np.minimum(np.rint((1 - centre[:, 1]) * height).astype(np.int64), width - 1)
    face_rgb = seg[py, px]

    def vertices_of(labels):
        face_mask = np.zeros(len(faces), dtype=bool)
        for label in labels:
            face_mask |= (face_rgb == np.array(colours[label])).all(axis=1)
        vm = np.zeros(len(template), dtype=bool)
        vm[faces[face_mask].ravel()] = True
        return vm

    moved = np.zeros(len(base_dm), dtype=bool)
    for member in sorted(n for n in wheel.zip.namelist() if n.startswith("anny/data/faceunits01/targets/faceunits/")):
        for line in wheel.zip.read(member).decode().splitlines():
            f = line.split()
            if f and not f[0].startswith("#") and any(float(x) != 0.0 for x in f[1:4]):
                moved[int(f[0])] = True
    head = vertices_of(["head"])
    eyes = np.arange(len(template)) >= FIRST_EYE_VERTEX
    regions = {
        "face": head & moved[base_idx],
        "head": head,
        "left_hand": vertices_of(["hand.L"]),
        "right_hand": vertices_of(["hand.R"]),
        "left_foot": vertices_of(["foot.L"]),
        "right_foot": vertices_of(["foot.R"]),
        "eyes": eyes,
        "mouth": vertices_of(["mouth_cavity"]),
        "tongue": vertices_of(["tongue"]),
    }
    region_masks = np.stack([regions[n] for n in REGION_NAMES]).astype(np.uint8)
    print("region vertex counts", {n: int(regions[n].sum()) for n in REGION_NAMES}, file=sys.stderr)

    meta = {
        "format_version": FORMAT_VERSION,
        "source": "anny 0.6.2 wheel (NAVER, Apache-2.0; MakeHuman/MPFB2 assets CC0), default model: rig 'anny', topology 'anny'",
        "frame": "metres, +Z up, face toward -Y, +X = character's left",
        "phenotypes": [{"name": n, "anchors": a} for n, a in PHENOTYPES],
        "bone_labels": m["bone_labels"],
        "bone_parents": [int(p) for p in m["bone_parents"]],
        "keypoint_names": m["keypoint_names"],
        "region_names": REGION_NAMES,
        "basis_step_m": BASIS_STEP_M,
        "shape_rank": rank,
    }
    arrays = {
        "template_vertices": template.astype(np.float64),
        "faces": faces.astype(np.uint16),
        "corner_anchor_indices": corners.astype(np.uint8),
        "corner_basis_coords": corner_coords.astype(np.float64),
        "basis_rows_i16": np.nonzero(small)[0].astype(np.uint16),
        "basis_i16": quantised[small].astype(np.int16),
        "basis_rows_i32": np.nonzero(~small)[0].astype(np.uint16),
        "basis_i32": quantised[~small].astype(np.int32),
        "template_bone_heads": m["template_bone_heads"].astype(np.float64),
        "corner_bone_head_offsets": corner_heads.astype(np.float32),
        "bone_template_orientation_matrices": m["bone_template_orientation_matrices"].astype(np.float64),
        "corner_bone_orientation_offsets": corner_orient.astype(np.float32),
        "reference_bone_orientations": m["reference_bone_orientations"].astype(np.float64),
        "vertex_bone_indices": bone_idx,
        "vertex_bone_weights": bone_w,
        "coco_regressor": m["coco_regressor"].astype(np.float32),
        "region_masks": region_masks,
    }
    with zipfile.ZipFile(out_path, "w") as out:
        def put(name, payload):
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            out.writestr(info, payload, compresslevel=9)

        put("meta.json", json.dumps(meta, indent=1, sort_keys=True).encode())
        for name in sorted(arrays):
            put(name + ".npy", npy_bytes(arrays[name]))


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
