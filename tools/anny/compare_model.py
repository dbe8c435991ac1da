"""Compares a regenerated compact Anny file with the committed one, member by member.

    python3 tools/anny/compare_model.py COMMITTED.npz REGENERATED.npz

The importer's SVD and matrix products run in numpy's BLAS/LAPACK, whose kernels are picked per
CPU (OpenBLAS: SkylakeX, Zen, Haswell, ...) and round differently: on another CPU the same wheel
gives the same file except for float members a few ulps off. This script accepts exactly that:
the same members in the same order, `meta.json` and every integer array (faces, the quantised
shape basis, bone indices, ...) identical, every float array of the same dtype and shape within
an absolute 1e-9 of the committed one (its values are metres or unit-scaled coefficients, and
the file quantises the shape basis to 1e-7 m). Prints the members that differ; exits 1 if any
difference is larger than that.

Needs only numpy.
"""

import io
import sys
import zipfile

import numpy as np

FLOAT_TOLERANCE = 1e-9


def main() -> int:
    committed, regenerated = (zipfile.ZipFile(path) for path in sys.argv[1:3])
    if committed.namelist() != regenerated.namelist():
        print(f"members differ: {committed.namelist()} vs {regenerated.namelist()}")
        return 1
    ok = True
    for name in committed.namelist():
        a, b = committed.read(name), regenerated.read(name)
        if a == b:
            continue
        if not name.endswith(".npy"):
            print(f"{name}: differs ({len(a)} vs {len(b)} bytes)")
            ok = False
            continue
        x, y = np.load(io.BytesIO(a)), np.load(io.BytesIO(b))
        if x.dtype != y.dtype or x.shape != y.shape:
            print(f"{name}: {x.dtype}{x.shape} vs {y.dtype}{y.shape}")
            ok = False
            continue
        if not np.issubdtype(x.dtype, np.floating):
            print(f"{name}: integer array differs in {int((x != y).sum())} entries")
            ok = False
            continue
        diff = np.abs(x.astype(np.float64) - y.astype(np.float64))
        within = bool(np.isfinite(diff).all() and diff.max() <= FLOAT_TOLERANCE)
        print(f"{name}: {int((diff > 0).sum())} of {diff.size} entries differ, max |diff| {diff.max():.3g}"
              f" ({'within' if within else 'over'} {FLOAT_TOLERANCE:g})")
        ok &= within
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
