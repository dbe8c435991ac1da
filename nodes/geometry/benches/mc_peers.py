"""Times marching-cubes peers on the same blob-figure grid as benches/geometry.rs.

Setup: python3 -m venv /tmp/mcpeers && /tmp/mcpeers/bin/pip install numpy scikit-image pymcubes vtk
Run:   /tmp/mcpeers/bin/python nodes/geometry/benches/mc_peers.py 256 512
Timed: the extraction call only (VTK: Update() after building the vtkImageData), min of 3,
single thread (VTK's wheel uses its Sequential SMP backend by default).
"""
import sys
import time

import numpy as np


def smooth_min(a, b, k=0.08):
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b + (a - b) * h - k * h * (1.0 - h)


def capsule(x, y, z, a, b, r):
    pa = [x - a[0], y - a[1], z - a[2]]
    ba = [b[i] - a[i] for i in range(3)]
    bb = sum(c * c for c in ba)
    h = np.clip((pa[0] * ba[0] + pa[1] * ba[1] + pa[2] * ba[2]) / bb, 0.0, 1.0)
    d = [pa[i] - ba[i] * h for i in range(3)]
    return np.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2) - r


def blob_grid(n):
    """vol[k, j, i] = f(x_i, y_j, z_k): the same memory order as the Rust grid (x fastest)."""
    t = np.linspace(-1.0, 1.0, n, dtype=np.float32)
    z, y, x = np.meshgrid(t, t, t, indexing="ij")
    spheres = [((0.0, 0.62, 0.0), 0.17), ((0.0, 0.25, 0.0), 0.26), ((0.0, -0.1, 0.0), 0.22)]
    capsules = [
        ((0.2, 0.35, 0.0), (0.62, -0.05, 0.05), 0.07),
        ((-0.2, 0.35, 0.0), (-0.62, -0.05, 0.05), 0.07),
        ((0.1, -0.2, 0.0), (0.18, -0.88, 0.02), 0.09),
        ((-0.1, -0.2, 0.0), (-0.18, -0.88, 0.02), 0.09),
        ((0.0, 0.4, 0.0), (0.0, 0.55, 0.0), 0.08),
    ]
    d = None
    for c, r in spheres:
        s = np.sqrt((x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2) - r
        d = s if d is None else smooth_min(d, s)
    for a, b, r in capsules:
        d = smooth_min(d, capsule(x, y, z, a, b, r))
    return np.ascontiguousarray(d.astype(np.float32))


def best_of(f, repeats=3):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main():
    sizes = [int(s) for s in sys.argv[1:]] or [256]
    for n in sizes:
        vol = blob_grid(n)
        rows = []
        try:
            import mcubes

            t, (v, f) = best_of(lambda: mcubes.marching_cubes(vol, 0.0))
            rows.append(("PyMCubes", t, len(v), len(f)))
        except ImportError:
            pass
        try:
            from skimage import measure

            t, (v, f, _, _) = best_of(lambda: measure.marching_cubes(vol, 0.0, method="lewiner"))
            rows.append(("scikit-image lewiner", t, len(v), len(f)))
        except ImportError:
            pass
        try:
            import vtk
            from vtk.util import numpy_support

            image = vtk.vtkImageData()
            image.SetDimensions(n, n, n)  # x fastest, matching vol's C order [k, j, i]
            image.SetSpacing(2.0 / (n - 1), 2.0 / (n - 1), 2.0 / (n - 1))
            image.SetOrigin(-1.0, -1.0, -1.0)
            image.GetPointData().SetScalars(numpy_support.numpy_to_vtk(vol.ravel(), deep=True))
            fe = vtk.vtkFlyingEdges3D()
            fe.SetInputData(image)
            fe.SetValue(0, 0.0)
            fe.ComputeNormalsOff()
            fe.ComputeGradientsOff()
            fe.ComputeScalarsOff()

            def run():
                fe.Modified()
                fe.Update()
                return fe.GetOutput()

            t, out = best_of(run)
            rows.append(("VTK FlyingEdges3D", t, out.GetNumberOfPoints(), out.GetNumberOfCells()))
        except ImportError:
            pass
        for name, t, nv, nf in rows:
            print(f"{n}^3  {name:24s} {t:8.4f} s  {n**3 / t / 1e6:7.1f} Mvoxel/s  V={nv} F={nf}")


if __name__ == "__main__":
    main()
