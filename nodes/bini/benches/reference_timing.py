"""Times the official BiNI CPU code on the shared DiLiGenT objects (and MADE), for the README.

Usage (the official repository is fetched outside this repo; its code is not part of it):
    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 NUMBA_NUM_THREADS=1 \
    BINI_REPO=/tmp/bilateral_normal_integration python3 benches/reference_timing.py
"""
import os
import sys
import time

import cv2
import numpy as np

# The official module builds a pyvista mesh at the end; the reference timings exclude it
# (bini.md §4.1), so a stand-in module keeps vtk out of the measurement and the install.
import types  # noqa: E402

sys.modules["pyvista"] = types.SimpleNamespace(PolyData=lambda *a, **k: None)
sys.path.insert(0, os.environ["BINI_REPO"])
from bilateral_normal_integration_cpu import bilateral_normal_integration  # noqa: E402

DATA = os.path.join(os.path.dirname(__file__), "../../../../shared/data/diligent")


def load(obj):
    d = os.path.join(DATA, obj)
    n = cv2.cvtColor(cv2.imread(os.path.join(d, "normal_map.png"), cv2.IMREAD_UNCHANGED), cv2.COLOR_RGB2BGR)
    n = n / 65535.0 * 2 - 1 if n.dtype == np.uint16 else n / 255.0 * 2 - 1
    mask = cv2.imread(os.path.join(d, "mask.png"), cv2.IMREAD_GRAYSCALE).astype(bool)
    K = np.loadtxt(os.path.join(d, "K.txt"))
    gt = np.load(os.path.join(d, "depth_gt.npz"))["depth_gt"]
    return n, mask, K, gt


rounds = int(os.environ.get("ROUNDS", "3"))
total = 0.0
for obj in ["bear", "cat", "cow", "pot2"]:
    n, mask, K, gt = load(obj)
    best = float("inf")
    for _ in range(rounds):
        t = time.perf_counter()
        depth, *_ , energy = bilateral_normal_integration(n, mask, k=2, K=K, max_iter=150, tol=1e-4)
        best = min(best, time.perf_counter() - t)
    s = np.nanmedian(gt[mask] / depth[mask])
    made = np.nanmean(np.abs(s * depth[mask] - gt[mask]))
    total += best
    print(f"{obj}: {best:.3f} s (min of {rounds}), {len(energy)} IRLS, MADE {made:.4f} mm")
print(f"total {total:.3f} s")
