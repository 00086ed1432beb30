"""NumPy volumes in and out: :class:`Volume` (an array with its affine) and :func:`load`.

The argument types the package's signatures share are named here too. Axis order and units as
in the package's doc (``tricast``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from os import PathLike
from typing import Any, Union

import numpy as np
import numpy.typing as npt

from . import _tricast

Vec3 = tuple[float, float, float]
Progress = Callable[[str, int, int], object]
"""Called as ``progress(stage, done, total)`` on the calling thread while a scene is made."""
Colors = Union[str, "PathLike[str]", Mapping[int, Sequence[float]]]

# NumPy types stored as they are, and those converted on the way in (like the CLI's .npy reader).
_STORED = {np.dtype(t) for t in ("u1", "i2", "u2", "i4", "f4")}
_TO_INT32 = {np.dtype(t) for t in ("u4", "i8", "u8")}


def _storable(a: npt.NDArray[Any]) -> npt.NDArray[Any]:
    """The array in a value type the library stores, converting only where it must."""
    dt = a.dtype
    if dt == np.bool_:
        return a.view(np.uint8)
    if dt.newbyteorder("=") in _STORED:
        return a if dt.isnative else a.astype(dt.newbyteorder("="))
    if dt == np.int8:
        return a.astype(np.int16)
    if dt.newbyteorder("=") in _TO_INT32:
        lo, hi = (int(a.min()), int(a.max())) if a.size else (0, 0)
        info = np.iinfo(np.int32)
        if lo < info.min or hi > info.max:
            raise ValueError(
                f"{dt} values from {lo} to {hi} do not fit in int32 (the widest integer type "
                "tricast stores)"
            )
        return a.astype(np.int32)
    if dt.kind == "f":
        with np.errstate(over="ignore", invalid="ignore"):
            out = a.astype(np.float32)
        if dt.itemsize > 4:
            beyond = np.isinf(out) & np.isfinite(a)
            if beyond.any():
                raise ValueError("float64 data has values beyond the float32 range")
        return out
    raise ValueError(
        f"unsupported array type {dt} (expected bool, an integer type or a float type)"
    )


class Volume:
    """A 3-D grid of values with its voxel-to-world affine.

    ``Volume(array, spacing=None, affine=None)`` wraps a NumPy array: bool, any integer type that
    fits in int32, or float (stored as float32; NaN and infinity are refused). A C-order array is
    read as ``arr[z, y, x]`` and a Fortran-order one as ``arr[x, y, z]``: in both cases x is the
    axis that is fastest in memory, so neither needs reordering; other layouts (strided views) are
    made C-contiguous first. An array that is both (e.g. of shape (1, 1, n)) counts as C order.
    The values are copied once into tricast's storage.

    ``spacing`` is ``(sx, sy, sz)`` in world units per voxel, in x, y, z order (for a C-order
    array that is the reverse of its axes: ``arr[z, y, x]`` with napari's ``scale=(sz, sy, sx)``
    has ``spacing=(sx, sy, sz)``). ``affine`` is the 4x4 matrix from voxel index ``(i, j, k, 1)``
    (i along x) to world ``(x, y, z, 1)``. Give one of them or neither (spacing 1).
    """

    _inner: _tricast.Volume

    def __init__(
        self,
        array: npt.ArrayLike,
        spacing: Sequence[float] | None = None,
        affine: npt.ArrayLike | None = None,
    ) -> None:
        a = np.asarray(array)
        if a.ndim != 3:
            raise ValueError(f"expected a 3-D array, got shape {a.shape}")
        if a.size == 0:
            raise ValueError(f"the array of shape {a.shape} holds no voxel")
        if not (a.flags.c_contiguous or a.flags.f_contiguous):
            a = np.ascontiguousarray(a)
        a = _storable(a)
        if a.flags.c_contiguous:
            dims = (a.shape[2], a.shape[1], a.shape[0])
            flat = a.reshape(-1)
            order = "C order, arr[z, y, x]"
        else:
            dims = (a.shape[0], a.shape[1], a.shape[2])
            flat = a.reshape(-1, order="F")
            order = "Fortran order, arr[x, y, z]"
        m = _affine(spacing, affine)
        source = f"array of shape {np.asarray(array).shape} ({order})"
        self._inner = _tricast.Volume.from_values(
            flat, dims, [[float(v) for v in row] for row in m], source
        )

    @classmethod
    def _wrap(cls, inner: _tricast.Volume) -> Volume:
        v = cls.__new__(cls)
        v._inner = inner
        return v

    @property
    def dims(self) -> tuple[int, int, int]:
        """``(nx, ny, nz)``: x is the axis fastest in memory."""
        return self._inner.dims

    @property
    def spacing(self) -> Vec3:
        """World length of one voxel step along x, y and z."""
        return self._inner.spacing

    @property
    def affine(self) -> npt.NDArray[np.float64]:
        """4x4 voxel index ``(i, j, k, 1)`` → world ``(x, y, z, 1)``."""
        return np.array(self._inner.affine, dtype=np.float64)

    @property
    def dtype(self) -> np.dtype[Any]:
        """The value type as stored (uint8, int16, uint16, int32 or float32)."""
        return np.dtype(self._inner.dtype)

    @property
    def source(self) -> str:
        """The file it was read from, or a description of the array."""
        return self._inner.source

    def to_numpy(self) -> npt.NDArray[Any]:
        """The values as a C-order array indexed ``[z, y, x]`` (a copy)."""
        nx, ny, nz = self.dims
        values: npt.NDArray[Any] = self._inner.values()
        return values.reshape(nz, ny, nx)

    def label_counts(self) -> dict[int, int]:
        """Voxel count of every value, 0 (the background) included; integer data only."""
        return dict(self._inner.label_counts())

    def __repr__(self) -> str:
        nx, ny, nz = self.dims
        sx, sy, sz = self.spacing
        return (
            f"<tricast.Volume {nx}x{ny}x{nz} {self._inner.dtype}, spacing "
            f"{sx:g}x{sy:g}x{sz:g}, from {self.source}>"
        )


def _affine(spacing: Sequence[float] | None, affine: npt.ArrayLike | None) -> npt.NDArray[Any]:
    if spacing is not None and affine is not None:
        raise ValueError("give spacing or affine, not both")
    if affine is not None:
        m = np.asarray(affine, dtype=np.float64)
        if m.shape != (4, 4):
            raise ValueError(f"affine must be 4x4, got shape {m.shape}")
        return m
    m = np.eye(4)
    if spacing is not None:
        s = np.asarray(spacing, dtype=np.float64)
        if s.shape != (3,):
            raise ValueError(f"spacing must be three numbers (sx, sy, sz), got {spacing!r}")
        if not (np.isfinite(s).all() and (s > 0).all()):
            raise ValueError(f"spacing must be finite and positive, got {spacing!r}")
        m[0, 0], m[1, 1], m[2, 2] = s
    return m


def load(path: str | PathLike[str], level: int | None = None) -> Volume:
    """Read a volume file: .nii, .nii.gz, .nrrd, .nhdr, .mha, .mhd, .npy, .raw/.json, or a Zarr
    (v2, v3) / OME-Zarr directory (``level``: its resolution level, default 0, the finest).

    Raises ``FileNotFoundError`` for a missing file and ``OSError`` with the CLI's one-line message
    for one that cannot be read (truncated, lying header, unsupported type). Zarr chunks that are
    not stored (writers leave out those holding only the fill value) read as the fill value, with
    one ``UserWarning`` saying how many.
    """
    return Volume._wrap(_tricast.load(path, level))


def _volume(v: Volume | npt.ArrayLike) -> Volume:
    return v if isinstance(v, Volume) else Volume(v)
