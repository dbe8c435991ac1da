"""Build the default Anny model (rig 'anny', topology 'anny') in float64 from the files of the anny 0.6.2 wheel.

Everything here is written from the published description of the model (see
../shared/reference/body-models.md); it reads MakeHuman/MPFB2 assets (CC0) and NAVER data (Apache-2.0).
"""
import gzip
import io
import json
import zipfile

import numpy as np

from pth_reader import load_pth

# Order of the 26 phenotype variations (race, gender, age, muscle, weight, height, proportions, cupsize, firmness).
VARIATIONS = [
    ("race", ["african", "asian", "caucasian"]),
    ("gender", ["male", "female"]),
    ("age", ["newborn", "baby", "child", "young", "old"]),
    ("muscle", ["minmuscle", "averagemuscle", "maxmuscle"]),
    ("weight", ["minweight", "averageweight", "maxweight"]),
    ("height", ["minheight", "maxheight"]),
    ("proportions", ["idealproportions", "uncommonproportions"]),
    ("cupsize", ["mincup", "averagecup", "maxcup"]),
    ("firmness", ["minfirmness", "averagefirmness", "maxfirmness"]),
]
VARIATION_NAMES = [name for _, names in VARIATIONS for name in names]
NEWBORN_SCALE = np.array([0.922, 0.922, 0.75])
NEWBORN_NORMALISER = 3.0
N_PHENOTYPE_TARGETS = 624

NUDITY_DISCARD = set(range(1778, 1794)) | set(range(8450, 8466))
NUDITY_CAPS = [
    [8437, 8438, 8439, 8440], [8436, 8437, 8440, 8441], [8435, 8436, 8441, 8442],
    [8434, 8435, 8442, 8443], [8449, 8434, 8443, 8444], [8448, 8449, 8444, 8445],
    [8447, 8448, 8445, 8446],
    [1762, 1771, 1770, 1763], [1763, 1770, 1769, 1764], [1764, 1769, 1768, 1765],
    [1765, 1768, 1767, 1766], [1762, 1777, 1772, 1771], [1777, 1776, 1773, 1772],
    [1776, 1775, 1774, 1773],
]


class Wheel:
    """Read-only access to the members of the anny wheel."""

    def __init__(self, path):
        self.zip = zipfile.ZipFile(path)

    def read(self, member):
        return self.zip.read("anny/" + member)

    def exists(self, member):
        try:
            self.zip.getinfo("anny/" + member)
            return True
        except KeyError:
            return False

    def pth(self, member):
        return load_pth(io.BytesIO(self.read(member)))


def makehuman_to_anny(points_dm):
    """MakeHuman decimetres, Y up -> Anny metres, Z up: (x, y, z) -> 0.1 (x, -z, y)."""
    p = np.asarray(points_dm, dtype=np.float64)
    return 0.1 * np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def parse_obj(text):
    """Vertices, texture coordinates and per-group (vertex idx, uv idx) faces of the first object."""
    vertices, uvs, groups = [], [], {}
    group = "noname"
    seen_vertices = False
    for line in text.splitlines():
        parts = line.strip().split(" ")
        if not parts or parts[0] == "" or parts[0].startswith("#"):
            continue
        tag = parts[0]
        if tag == "o":
            if seen_vertices:
                break
        elif tag == "v":
            vertices.append([float(x) for x in parts[1:4]])
            seen_vertices = True
        elif tag == "vt":
            uvs.append([float(x) for x in parts[1:3]])
        elif tag == "g":
            group = parts[1]
        elif tag == "f":
            vids, tids = [], []
            for corner in parts[1:]:
                fields = corner.split("/")
                vids.append(int(fields[0]) - 1)
                tids.append(int(fields[1]) - 1)
            groups.setdefault(group, []).append((vids, tids))
    return np.array(vertices), np.array(uvs), groups


def read_target(wheel, member, n_vertices):
    """A MakeHuman .target.gz file as a dense (n_vertices, 3) offset in Anny metres."""
    offsets_dm = np.zeros((n_vertices, 3))
    text = gzip.decompress(wheel.read(member)).decode()
    for line in text.splitlines():
        fields = line.split()
        if not fields or fields[0].startswith("#"):
            continue
        offsets_dm[int(fields[0])] = [float(x) for x in fields[1:4]]
    return makehuman_to_anny(offsets_dm)


def target_member(label):
    """Wheel member holding a phenotype target label such as 'height:male-baby-minmuscle-minweight-maxheight'."""
    block, combo = label.split(":")
    parts = combo.split("-")
    parts = ["baby" if p == "newborn" else p for p in parts]
    name = "-".join(parts)
    if block == "universal":
        return f"data/mpfb2/targets/macrodetails/universal-{name}.target.gz"
    if block == "race":
        return f"data/mpfb2/targets/macrodetails/{name}.target.gz"
    if block in ("height", "proportions"):
        return f"data/mpfb2/targets/macrodetails/{block}/{name}.target.gz"
    if block == "breast":
        return f"data/mpfb2/targets/breast/{name}.target.gz"
    raise ValueError(f"unknown target block in {label}")


def triangulate(quads, vertices):
    """Split each quad along its shorter template diagonal."""
    triangles = []
    for a, b, c, d in quads:
        if np.linalg.norm(vertices[a] - vertices[c]) < np.linalg.norm(vertices[b] - vertices[d]):
            triangles += [[a, b, c], [c, d, a]]
        else:
            triangles += [[a, b, d], [d, b, c]]
    return np.array(triangles, dtype=np.int64)


def build(wheel_path):
    """Every array of the default Anny model, float64, with phenotype targets as dense rows."""
    wheel = Wheel(wheel_path)
    base_dm, uvs, groups = parse_obj(wheel.read("data/mpfb2/3dobjs/base.obj").decode())
    base_vertices = makehuman_to_anny(base_dm)
    n_base = len(base_vertices)

    # Topology: body + eyes + tongue quads, nudity edit, unattached vertices removed.
    quads = []
    for name in ["body", "helper-l-eye", "helper-r-eye", "helper-tongue"]:
        quads += [vids for vids, _ in groups[name]]
    quads = [q for q in quads if not (set(q) & NUDITY_DISCARD)] + NUDITY_CAPS
    base_idx = np.unique(np.array(quads).ravel())
    base_to_model = np.full(n_base, -1, dtype=np.int64)
    base_to_model[base_idx] = np.arange(len(base_idx))
    quads_model = base_to_model[np.array(quads)]
    template = base_vertices[base_idx]
    faces = triangulate(quads_model, template)

    # Rig: the 104 bones kept by anny.pth, parents = nearest kept ancestor, weights handed to it.
    cached = wheel.pth("data/cached/anny.pth")
    bone_labels = list(cached["bone_labels"])
    rig = json.loads(wheel.read("data/mpfb2/rigs/standard/rig.default.json"))
    rig = rig.get("bones", rig)
    kept = {label: i for i, label in enumerate(bone_labels)}

    def nearest_kept(label):
        while label and label not in kept:
            label = rig[label].get("parent", "")
        return label

    bone_parents = []
    for label in bone_labels:
        parent = nearest_kept(rig[label].get("parent", ""))
        bone_parents.append(kept[parent] if parent else -1)
    bone_parents = np.array(bone_parents, dtype=np.int64)
    assert all(p < i for i, p in enumerate(bone_parents))

    weights_json = json.loads(wheel.read("data/mpfb2/rigs/standard/weights.default.json"))["weights"]
    dense_weights = np.zeros((n_base, len(bone_labels)))
    raw_total = np.zeros(n_base)
    for label, pairs in weights_json.items():
        target = nearest_kept(label)
        if not target:
            raise ValueError(f"bone {label} has no kept ancestor")
        for vertex, weight in pairs:
            dense_weights[vertex, kept[target]] += weight
            raw_total[vertex] += weight
    dense_weights /= raw_total[:, None]
    dense_weights = dense_weights[base_idx]

    # Phenotype targets, ordered as anny.pth's blendshape labels.
    target_labels = list(cached["blendshape_labels"][:N_PHENOTYPE_TARGETS])
    mask = np.zeros((N_PHENOTYPE_TARGETS, len(VARIATION_NAMES)))
    targets = np.zeros((N_PHENOTYPE_TARGETS, len(base_idx), 3))
    template_full = base_vertices
    for k, label in enumerate(target_labels):
        for component in label.split(":")[1].split("-"):
            mask[k, VARIATION_NAMES.index(component)] = 1.0
        offsets = read_target(wheel, target_member(label), n_base)
        if "-newborn" in label:
            offsets = NEWBORN_SCALE * offsets + (NEWBORN_SCALE - 1) / NEWBORN_NORMALISER * template_full
        targets[k] = offsets[base_idx]

    coco = wheel.pth("data/keypoints/coco.pth")
    keypoint_names = list(coco.keys())
    coco_regressor = np.stack([np.asarray(coco[name], dtype=np.float64)[base_idx] for name in keypoint_names])

    return dict(
        template_vertices=template,
        faces=faces,
        base_mesh_vertex_indices=base_idx,
        bone_labels=bone_labels,
        bone_parents=bone_parents,
        skinning_weights=dense_weights,
        target_labels=target_labels,
        target_variation_mask=mask,
        targets=targets,
        template_bone_heads=cached["template_bone_heads"],
        bone_heads_targets=cached["bone_heads_blendshapes"][:N_PHENOTYPE_TARGETS],
        bone_template_orientation_matrices=cached["bone_template_orientation_matrices"],
        bone_orientation_targets=cached["bone_orientation_blendshapes"][:N_PHENOTYPE_TARGETS],
        reference_bone_orientations=cached["reference_bone_orientations"],
        keypoint_names=keypoint_names,
        coco_regressor=coco_regressor,
        uvs=uvs,
        groups=groups,
        wheel=wheel,
    )
