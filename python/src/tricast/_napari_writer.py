"""napari writer for Surface layers: File ▸ Save Selected Layers as ``.ply``, ``.stl`` or ``.obj``
through tricast's mesh writers (:func:`tricast.write_mesh`: binary PLY and STL, OBJ text, written
atomically).

The file holds the layer's world coordinates as ``x, y, z`` (napari's world is ``z, y, x``): the
vertices scaled and translated as the layer shows them, each triangle's corners reversed with
the axes so that it stays counter-clockwise seen from outside — the meshes of *Add mesh layers*
come back as ``tricast mesh`` writes them, up to the normals, which a Surface layer does not keep
(they are the area-weighted normals of the triangles around each vertex).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from . import write_mesh


def vertex_normals(
    vertices: npt.NDArray[np.float64], faces: npt.NDArray[np.int64]
) -> npt.NDArray[np.float64]:
    """Unit normals per vertex: the sum of its triangles' (area-weighted) normals; zero where a
    vertex has no triangle or they cancel."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    face = np.cross(b - a, c - a)
    normals = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(normals, faces[:, k], face)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    unit: npt.NDArray[np.float64] = np.divide(
        normals, length, out=np.zeros_like(normals), where=length > 0
    )
    return unit


def surface_mesh(data: Any, meta: dict[str, Any]) -> dict[str, npt.NDArray[Any]]:
    """A Surface layer's ``data`` (vertices ``z, y, x``, faces[, values]) and ``meta`` (its
    ``scale`` and ``translate``) as a mesh dict in world ``x, y, z``."""
    vertices = np.asarray(data[0], dtype=np.float64)
    faces = np.asarray(data[1], dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(
            f"only 3D triangle surfaces can be saved as meshes, not vertices of shape "
            f"{vertices.shape} and faces of shape {faces.shape}"
        )
    identity = {"rotate": np.eye(3), "shear": np.zeros(3), "affine": np.eye(4)}
    for key, none in identity.items():
        value = meta.get(key)
        if value is not None and not np.allclose(np.asarray(value, dtype=np.float64), none):
            raise ValueError(
                f"the layer has a {key} transform: only scale and translate are written to meshes"
            )
    scale = np.asarray(meta.get("scale", (1.0, 1.0, 1.0)), dtype=np.float64)
    translate = np.asarray(meta.get("translate", (0.0, 0.0, 0.0)), dtype=np.float64)
    xyz = np.ascontiguousarray((vertices * scale + translate)[:, ::-1])
    turned = np.ascontiguousarray(faces[:, ::-1])
    return {"vertices": xyz, "normals": vertex_normals(xyz, turned), "faces": turned}


def write_surface(path: str, data: Any, meta: dict[str, Any]) -> list[str]:
    """npe2 writer of one Surface layer (napari asks before replacing a file)."""
    write_mesh(path, surface_mesh(data, meta), overwrite=True)
    return [path]
