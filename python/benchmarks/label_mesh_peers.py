"""A mesh per label against VTK SurfaceNets3D's multi-label meshes, on a voxelized ball cut by a
tilted plane into two labels (the shape of ``mesh::labels``'s test).

Not a test (it needs VTK from PyPI): ``pip install vtk`` beside the package, then
``python python/benchmarks/label_mesh_peers.py`` prints a Markdown table (BENCHMARKS.md,
issue 15). Errors at the vertices, in voxels: the interface's vertices against the plane (those
more than 2 voxels inside the rim, where the plane alone is the truth), the outer ones against
the sphere (more than 2 voxels from the plane); and each label's enclosed volume against the
exact one.
"""

from __future__ import annotations

import time

import numpy as np
import numpy.typing as npt

import tricast

R = 8.7
CENTRE = np.array([12.3, 11.8, 12.1])
NORMAL = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
OFFSET = 0.9
DIMS = (26, 25, 34)  # x, y, z


def label_map() -> npt.NDArray[np.uint8]:
    """[z, y, x], voxel centres at integer index coordinates: 1 below the plane, 2 above."""
    z, y, x = np.indices(DIMS[::-1]).astype(np.float64)
    p = np.stack([x, y, z], axis=-1) - CENTRE
    inside = np.linalg.norm(p, axis=-1) <= R
    above = p @ NORMAL > OFFSET
    return np.where(inside, np.where(above, 2, 1), 0).astype(np.uint8)


def exact_volumes() -> tuple[float, float]:
    h = R - OFFSET
    cap = np.pi * h * h * (3 * R - h) / 3
    return 4 / 3 * np.pi * R**3 - cap, cap


def volume(v: npt.NDArray[np.float64], f: npt.NDArray[np.int64]) -> float:
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6)


def errors(
    interface: npt.NDArray[np.float64], outer: npt.NDArray[np.float64]
) -> tuple[float, float]:
    q = interface - CENTRE
    axial = np.linalg.norm(q - np.outer(q @ NORMAL, NORMAL), axis=1)
    on_plane = np.abs(q @ NORMAL - OFFSET)[axial < R - 2]
    o = outer - CENTRE
    off_rim = np.abs(o @ NORMAL - OFFSET) > 2
    on_sphere = np.abs(np.linalg.norm(o, axis=1) - R)[off_rim]
    return float(on_plane.mean()), float(on_sphere.mean())


def tricast_row(labels: npt.NDArray[np.uint8]) -> list[str]:
    t = time.perf_counter()
    meshes = tricast.label_meshes(labels, refine=1)
    seconds = time.perf_counter() - t
    v1, v2 = (meshes[k]["vertices"] for k in (1, 2))
    s1, s2 = ({tuple(p) for p in v} for v in (v1, v2))
    shared = s1 & s2
    interface = np.array(sorted(shared))
    outer = np.array(sorted((s1 | s2) - shared))
    plane, sphere = errors(interface, outer)
    vols = [volume(meshes[k]["vertices"], meshes[k]["faces"]) for k in (1, 2)]
    return row("tricast --each-label (smooth)", plane, sphere, vols, seconds)


def vtk_row(labels: npt.NDArray[np.uint8], smoothing: bool) -> list[str]:
    import vtk
    from vtk.util import numpy_support

    img = vtk.vtkImageData()
    img.SetDimensions(*DIMS)
    scalars = numpy_support.numpy_to_vtk(labels.ravel(), deep=True)
    img.GetPointData().SetScalars(scalars)
    t = time.perf_counter()
    nets = vtk.vtkSurfaceNets3D()
    nets.SetInputData(img)
    nets.SetValue(0, 1)
    nets.SetValue(1, 2)
    nets.SetSmoothing(smoothing)
    nets.SetOutputMeshTypeToTriangles()
    nets.Update()
    seconds = time.perf_counter() - t
    out = nets.GetOutput()
    v = numpy_support.vtk_to_numpy(out.GetPoints().GetData()).astype(np.float64)
    polys = numpy_support.vtk_to_numpy(out.GetPolys().GetConnectivityArray()).reshape(-1, 3)
    sides = numpy_support.vtk_to_numpy(out.GetCellData().GetArray("BoundaryLabels"))
    sides = sides.reshape(-1, 2).astype(int)
    between = (sides.min(axis=1) == 1) & (sides.max(axis=1) == 2)
    interface_ids = np.unique(polys[between])
    outer_ids = np.setdiff1d(np.unique(polys[~between]), interface_ids)
    plane, sphere = errors(v[interface_ids], v[outer_ids])
    vols = []
    for k in (1, 2):
        mine = (sides == k).any(axis=1)
        f = polys[mine].astype(np.int64)
        # Turned outwards from label k: VTK's triangles face from the first label to the second.
        flip = sides[mine][:, 0] != k
        f[flip] = f[flip][:, ::-1]
        vols.append(abs(volume(v, f)))
    name = "VTK SurfaceNets3D" + ("" if smoothing else ", no smoothing")
    return row(name, plane, sphere, vols, seconds)


def row(name: str, plane: float, sphere: float, vols: list[float], seconds: float) -> list[str]:
    exact = exact_volumes()
    v = [f"{100 * (vols[k] / exact[k] - 1):+.2f} %" for k in (0, 1)]
    return [name, f"{plane:.3f}", f"{sphere:.3f}", v[0], v[1], f"{1e3 * seconds:.0f}"]


def main() -> None:
    labels = label_map()
    rows = [tricast_row(labels), vtk_row(labels, True), vtk_row(labels, False)]
    head = [
        "method",
        "interface (voxel)",
        "outer (voxel)",
        "label 1 volume",
        "label 2 volume",
        "ms",
    ]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in rows:
        print("| " + " | ".join(r) + " |")


if __name__ == "__main__":
    main()
