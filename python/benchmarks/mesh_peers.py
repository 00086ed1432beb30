"""tricast's meshes against the peers users reach for: VTK SurfaceNets3D and flying edges +
windowed sinc (3D Slicer's default closed surface), on the same voxelized analytic shapes.

Not a test (it needs VTK from PyPI): ``pip install vtk`` beside the package, then
``python python/benchmarks/mesh_peers.py`` prints a Markdown table (BENCHMARKS.md, issue 15).
Errors are measured against the shape's exact signed distance, at the mesh vertices: position
``|sdf(v)|`` (voxels; mean and 95th percentile), normal (degrees between the vertex normal and
the distance gradient), and the enclosed volume against the exact one.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

import tricast

ROOT = Path(__file__).resolve().parents[2]
Points = npt.NDArray[np.float64]
Sdf = Callable[[Points], npt.NDArray[np.float64]]


@dataclass
class Shape:
    name: str
    mask: npt.NDArray[np.uint8]  # [x, y, z], voxel centres at integer index coordinates
    sdf: Sdf
    volume: float


@dataclass
class Mesh:
    vertices: Points
    normals: Points
    faces: npt.NDArray[np.int64]
    seconds: float


def sphere_sdf(c: Points, r: float) -> Sdf:
    return lambda p: np.linalg.norm(p - c, axis=1) - r


def torus_sdf(c: Points, big: float, small: float) -> Sdf:
    def f(p: Points) -> npt.NDArray[np.float64]:
        q = p - c
        ring = np.hypot(q[:, 0], q[:, 1]) - big
        return np.hypot(ring, q[:, 2]) - small

    return f


def capsule_sdf(a: Points, b: Points, r: float) -> Sdf:
    def f(p: Points) -> npt.NDArray[np.float64]:
        ab = b - a
        t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
        return np.linalg.norm(p - (a + t[:, None] * ab), axis=1) - r

    return f


def voxelize(dims: tuple[int, int, int], sdf: Sdf) -> npt.NDArray[np.uint8]:
    idx = np.indices(dims).reshape(3, -1).T.astype(np.float64)
    return (sdf(idx) <= 0.0).astype(np.uint8).reshape(dims)


def shared(name: str) -> Shape:
    meta = json.loads((ROOT / "tests/data" / f"{name}.json").read_text())
    c = np.array(meta["centre_voxel_coords"])
    if meta["shape"] == "sphere":
        sdf = sphere_sdf(c, meta["radius_voxels"])
    else:
        sdf = torus_sdf(c, meta["major_radius_R_voxels"], meta["minor_radius_r_voxels"])
    dims = tuple(meta["dims"])
    return Shape(name, voxelize(dims, sdf), sdf, meta["exact_volume_voxels"])  # type: ignore[arg-type]


def shapes() -> list[Shape]:
    out = [shared("analytic_sphere_64"), shared("analytic_torus_64")]
    c = np.array([24.31, 23.77, 24.58])
    out.append(
        Shape(
            "sphere R 5.6",
            voxelize((48, 48, 48), sphere_sdf(c, 5.6)),
            sphere_sdf(c, 5.6),
            4.0 / 3.0 * np.pi * 5.6**3,
        )
    )
    for r in (3.2, 2.2):
        a, b = np.array([10.37, 20.21, 19.62]), np.array([38.52, 27.43, 26.11])
        sdf = capsule_sdf(a, b, r)
        length = float(np.linalg.norm(b - a))
        vol = np.pi * r * r * length + 4.0 / 3.0 * np.pi * r**3
        out.append(Shape(f"capsule r {r}", voxelize((48, 48, 48), sdf), sdf, vol))
    return out


def tricast_mesh(shape: Shape, refine: int) -> Mesh:
    """The smooth field's mesh; its time includes the preprocessing."""
    vol = tricast.Volume(np.asfortranarray(shape.mask))
    t = time.perf_counter()
    m = tricast.mesh(vol, field="smooth", refine=refine)
    return Mesh(m["vertices"], m["normals"], m["faces"], time.perf_counter() - t)


def vtk_meshes(shape: Shape) -> dict[str, Mesh]:
    import vtk
    from vtk.util import numpy_support

    img = vtk.vtkImageData()
    img.SetDimensions(*shape.mask.shape)
    img.GetPointData().SetScalars(
        numpy_support.numpy_to_vtk(shape.mask.ravel(order="F"), deep=True)
    )

    def finish(poly: vtk.vtkPolyData, started: float) -> Mesh:
        tri = vtk.vtkTriangleFilter()
        tri.SetInputData(poly)
        normals = vtk.vtkPolyDataNormals()
        normals.SetInputConnection(tri.GetOutputPort())
        normals.ComputePointNormalsOn()
        normals.SplittingOff()
        normals.ConsistencyOn()
        normals.AutoOrientNormalsOn()
        normals.Update()
        seconds = time.perf_counter() - started
        out = normals.GetOutput()
        v = numpy_support.vtk_to_numpy(out.GetPoints().GetData()).astype(np.float64)
        n = numpy_support.vtk_to_numpy(out.GetPointData().GetNormals()).astype(np.float64)
        cells = numpy_support.vtk_to_numpy(out.GetPolys().GetConnectivityArray())
        return Mesh(v, n, cells.reshape(-1, 3).astype(np.int64), seconds)

    t = time.perf_counter()
    nets = vtk.vtkSurfaceNets3D()
    nets.SetInputData(img)
    nets.SetValue(0, 1)
    nets.SetOutputMeshTypeToTriangles()
    nets.Update()
    surface_nets = finish(nets.GetOutput(), t)

    # 3D Slicer's default closed surface: discrete flying edges, then windowed sinc smoothing
    # with its default smoothing factor 0.5 (20 iterations, pass band 10^(-4 * 0.5)).
    t = time.perf_counter()
    edges = vtk.vtkDiscreteFlyingEdges3D()
    edges.SetInputData(img)
    edges.SetValue(0, 1)
    # (Normals from the smoothed surface, as Slicer computes them, not the binary image's.)
    edges.ComputeNormalsOff()
    edges.ComputeGradientsOff()
    sinc = vtk.vtkWindowedSincPolyDataFilter()
    sinc.SetInputConnection(edges.GetOutputPort())
    sinc.SetNumberOfIterations(20)
    sinc.SetPassBand(10.0 ** (-4.0 * 0.5))
    sinc.BoundarySmoothingOff()
    sinc.FeatureEdgeSmoothingOff()
    sinc.NonManifoldSmoothingOn()
    sinc.NormalizeCoordinatesOn()
    sinc.Update()
    slicer = finish(sinc.GetOutput(), t)
    return {"VTK SurfaceNets3D": surface_nets, "flying edges + windowed sinc (Slicer)": slicer}


def errors(shape: Shape, mesh: Mesh) -> tuple[float, float, float, float]:
    d = np.abs(shape.sdf(mesh.vertices))
    h = 1e-5
    grad = np.stack(
        [
            (shape.sdf(mesh.vertices + h * e) - shape.sdf(mesh.vertices - h * e)) / (2 * h)
            for e in np.eye(3)
        ],
        axis=1,
    )
    grad /= np.linalg.norm(grad, axis=1, keepdims=True)
    n = mesh.normals / np.linalg.norm(mesh.normals, axis=1, keepdims=True)
    angle = np.degrees(np.arccos(np.clip(np.sum(n * grad, axis=1), -1.0, 1.0)))
    a, b, c = (mesh.vertices[mesh.faces[:, k]] for k in range(3))
    volume = abs(float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum()) / 6.0)
    return (
        float(d.mean()),
        float(np.percentile(d, 95)),
        float(angle.mean()),
        volume / shape.volume - 1,
    )


def main() -> None:
    print(
        "| shape | method | triangles | position mean / p95 (voxel) | normal mean (°) "
        "| volume error | time (s; tricast's with its preprocessing) |"
    )
    print("|---|---|---:|---|---:|---:|---:|")
    for shape in shapes():
        meshes = {
            "tricast (smooth field, refine 1)": tricast_mesh(shape, 1),
            "tricast (refine 0)": tricast_mesh(shape, 0),
        } | vtk_meshes(shape)
        for method, mesh in meshes.items():
            mean, p95, normal, vol = errors(shape, mesh)
            print(
                f"| {shape.name} | {method} | {len(mesh.faces)} | {mean:.4f} / {p95:.4f} "
                f"| {normal:.2f} | {100 * vol:+.2f} % | {mesh.seconds:.3f} |"
            )


if __name__ == "__main__":
    main()
