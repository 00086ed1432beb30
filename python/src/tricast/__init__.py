"""tricast: smooth C1 surfaces of binary volumes and label maps, by tricubic ray casting.

Segmentation masks, label maps and voxelized models are drawn as smooth surfaces without meshing
(Kadosh, Cohen-Or & Yagel, IEEE TVCG 2003, and a sign-constrained smooth field), on a Vulkan GPU or
with the f64 CPU reference renderer. The Python package is a thin layer over the Rust library that
the ``tricast`` command uses: the same readers, fields, renderers and error messages.

>>> import numpy as np, tricast
>>> z, y, x = np.mgrid[:48, :48, :48]
>>> ball = (x - 23.5) ** 2 + (y - 23.5) ** 2 + (z - 23.5) ** 2 < 15**2
>>> image = tricast.render(ball, size=(320, 240), backend="cpu")   # (240, 320, 4) uint8

Axis order: an array in C order (NumPy's default) is read as ``arr[z, y, x]`` (x is its last axis,
as napari and most NumPy code index volumes); an array in Fortran order as ``arr[x, y, z]`` (as
nibabel's ``get_fdata()`` returns it). World coordinates are those of the affine (RAS for files).
"""

from __future__ import annotations

from collections.abc import Sequence
from os import PathLike
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from . import _tricast
from ._scene import Scene, _clip_arg, _colour_arg, _label_arg
from ._tricast import COMPARE_THRESHOLDS, ROWS_HALO, CancelledError, __version__
from ._volume import Colors, Progress, Vec3, Volume, _volume, load

if TYPE_CHECKING:
    import threading

__all__ = [
    "COMPARE_THRESHOLDS",
    "ROWS_HALO",
    "CancelledError",
    "Colors",
    "Progress",
    "Scene",
    "Vec3",
    "Volume",
    "__version__",
    "label_meshes",
    "load",
    "mesh",
    "preprocess",
    "render",
    "write_mesh",
]


def preprocess(
    volume: Volume | npt.ArrayLike,
    path: str | PathLike[str],
    field: str = "smooth",
    labels: str | Sequence[int] | None = None,
    threshold: float | None = None,
    colors: Colors | None = None,
    overwrite: bool = False,
    progress: Progress | None = None,
    cancel: threading.Event | None = None,
    h_weight: float | None = None,
    h_offset: float | None = None,
) -> None:
    """Preprocess ``volume`` once and write the field, the mask and the labels as a store at
    ``path`` (a directory: a Zarr v3 group, see README), which :meth:`Scene.open` and every
    ``tricast`` command open without preprocessing again.

    The arguments select and preprocess as :class:`Scene` does. The store is written under a
    temporary name and renamed into place once complete, so an interrupted run leaves nothing
    that looks like a store. An existing ``path`` raises ``FileExistsError`` unless ``overwrite``
    is set, and even then only a tricast store (or an empty directory) is replaced.
    """
    vol = _volume(volume)
    _tricast.preprocess(
        vol._inner,
        path,
        field,
        _label_arg(labels),
        threshold,
        _colour_arg(colors),
        h_weight,
        h_offset,
        overwrite,
        progress,
        cancel,
    )


def mesh(
    volume: Volume | npt.ArrayLike,
    field: str = "smooth",
    labels: str | Sequence[int] | None = None,
    threshold: float | None = None,
    refine: int = 1,
    clip: Sequence[Sequence[float]] | None = None,
    decimate: int | None = None,
    max_error: float = 0.05,
    progress: Progress | None = None,
    cancel: threading.Event | None = None,
) -> dict[str, npt.NDArray[Any]]:
    """A closed triangle mesh of the surface, as ``tricast mesh`` writes it.

    Returns ``vertices`` and ``normals`` (N, 3) float64 in world ``(x, y, z)`` and ``faces``
    (M, 3) int64, counter-clockwise seen from outside. Vertices lie on the tricubic interpolant's
    zero set; ``refine`` splits every triangle in four that many times. ``clip`` holds up to six
    planes ``(nx, ny, nz, d)`` (world) each keeping ``nx·x + ny·y + nz·z ≤ d``, as ``--clip``:
    the mesh is then of what they keep, closed by flat caps where they cut the inside (the cap's
    vertices on the plane with its normal). ``decimate=N`` then
    simplifies to at most N triangles (``--decimate``: meshoptimizer's edge collapses, the kept
    vertices still on the surface) unless that would move the surface more than ``max_error``
    voxels (of the smallest spacing). For napari's Surface layer (axes ``z, y, x``) pass
    ``(vertices[:, ::-1], faces)``. Preprocessing as for :class:`Scene`.
    """
    vol = _volume(volume)
    return _tricast.mesh(
        vol._inner,
        field,
        _label_arg(labels),
        threshold,
        int(refine),
        _clip_arg(clip),
        None if decimate is None else int(decimate),
        float(max_error),
        progress,
        cancel,
    )


def label_meshes(
    volume: Volume | npt.ArrayLike,
    labels: str | Sequence[int] = "all",
    field: str = "smooth",
    refine: int = 1,
    progress: Progress | None = None,
    cancel: threading.Event | None = None,
) -> dict[int, dict[str, npt.NDArray[Any]]]:
    """A mesh per label, as ``tricast mesh --each-label`` writes them: by label value, each a
    dict like :func:`mesh` returns, closed and turned outwards from its label.

    Where two labels touch, the interface is the same triangles in both meshes (turned the other
    way), on vertices with the same coordinates: vertices between two labels lie where their two
    fields agree, those on the outside on the surface of the labels' union.
    """
    vol = _volume(volume)
    return _tricast.label_meshes(
        vol._inner, field, _label_arg(labels), int(refine), progress, cancel
    )


def write_mesh(
    path: str | PathLike[str],
    mesh: dict[str, npt.NDArray[Any]],
    overwrite: bool = False,
) -> None:
    """Write a mesh as :func:`mesh` returns it (``vertices``, ``normals``, ``faces``) to ``path``
    with ``tricast mesh``'s writers: binary PLY, binary STL or OBJ text by the extension, in the
    mesh's world coordinates.

    The file is written under a temporary name and renamed into place, so an interrupted write
    leaves no partial file. An existing ``path`` raises ``FileExistsError`` unless ``overwrite``
    is set; an unknown extension, mismatched arrays or a face index that is not a vertex raise
    ``ValueError``.
    """
    vertices = np.ascontiguousarray(mesh["vertices"], dtype=np.float64)
    normals = np.ascontiguousarray(mesh["normals"], dtype=np.float64)
    faces = np.ascontiguousarray(mesh["faces"], dtype=np.int64)
    for name, a in (("vertices", vertices), ("normals", normals), ("faces", faces)):
        if a.ndim != 2:
            raise ValueError(f"{name} must be an (N, 3) array, not of shape {a.shape}")
    _tricast.write_mesh(path, vertices, normals, faces, overwrite)


_SCENE_KEYS = (
    "field",
    "labels",
    "threshold",
    "colors",
    "backend",
    "device",
    "progress",
    "cancel",
    "h_weight",
    "h_offset",
    "opacity",
    "gpu_memory",
)


def render(volume: Volume | npt.ArrayLike, **kwargs: Any) -> npt.NDArray[np.uint8]:
    """One-off: ``Scene(volume, **scene_args).render(**render_args)`` in one call.

    Takes every argument of :class:`Scene` and of :meth:`Scene.render`.
    """
    scene_kw = {k: kwargs.pop(k) for k in _SCENE_KEYS if k in kwargs}
    return Scene(volume, **scene_kw).render(**kwargs)
