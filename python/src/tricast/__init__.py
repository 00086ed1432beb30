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

from collections.abc import Callable, Mapping, Sequence
from os import PathLike
from typing import TYPE_CHECKING, Any, Union

import numpy as np
import numpy.typing as npt

from . import _tricast
from ._tricast import COMPARE_THRESHOLDS, CancelledError, __version__

if TYPE_CHECKING:
    import threading

__all__ = [
    "COMPARE_THRESHOLDS",
    "CancelledError",
    "Scene",
    "Volume",
    "__version__",
    "load",
    "mesh",
    "preprocess",
    "render",
]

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


def _label_arg(labels: str | Sequence[int] | None) -> str | list[int] | None:
    return labels if labels is None or isinstance(labels, str) else [int(v) for v in labels]


def _colour_arg(colors: Colors | None) -> str | dict[int, tuple[float, ...]] | None:
    if colors is None or isinstance(colors, str):
        return colors
    if isinstance(colors, Mapping):
        return {int(k): tuple(float(c) for c in v) for k, v in colors.items()}
    return str(colors)


class Scene:
    """A volume preprocessed once and held by a renderer, ready for any number of frames.

    ``field`` is ``"smooth"`` (the sign-constrained smooth surface; default), ``"gray"`` (the
    paper's distance + neighbour-count field; ``h_weight``/``h_offset`` tune it) or ``"binary"``.
    Inside is ``value > 0``, or ``value > threshold``; ``labels`` (``"all"`` or a list of values)
    draws the surface of those labels' union, each hit coloured by its label, with ``colors`` a
    colour table file (FreeSurfer / Slicer LUT, ITK-SNAP) or a dict ``{label: (r, g, b)}`` in
    [0, 1]. ``backend`` is ``"gpu"`` (Vulkan; the field stays on the device between frames;
    ``device`` picks one by index or name) or ``"cpu"`` (the f64 reference renderer).

    The preprocessing runs with the GIL released. ``progress(stage, done, total)`` is called on
    the calling thread as it goes; Ctrl-C, a set ``cancel`` event (e.g. ``threading.Event``) or an
    exception raised by ``progress`` stop it within a fraction of a second (``KeyboardInterrupt``,
    ``CancelledError``, or that exception). Bad input raises ``ValueError``, too little memory
    ``MemoryError``, no usable Vulkan device ``RuntimeError``.

    ``editable=True`` keeps the mask (and with ``labels`` the label map) for
    :meth:`update_region`: a byte per voxel (three with labels) and the field's values more.
    """

    def __init__(
        self,
        volume: Volume | npt.ArrayLike,
        field: str = "smooth",
        labels: str | Sequence[int] | None = None,
        threshold: float | None = None,
        colors: Colors | None = None,
        backend: str = "gpu",
        device: int | str | None = None,
        progress: Progress | None = None,
        cancel: threading.Event | None = None,
        h_weight: float | None = None,
        h_offset: float | None = None,
        editable: bool = False,
    ) -> None:
        vol = _volume(volume)
        self._inner = _tricast.Scene(
            vol._inner,
            field,
            _label_arg(labels),
            threshold,
            _colour_arg(colors),
            backend,
            None if device is None else str(device),
            h_weight,
            h_offset,
            progress,
            cancel,
            editable,
        )
        # The scene keeps only the field (in the renderer), not the volume's values.
        self._described = repr(vol)

    @classmethod
    def open(
        cls,
        path: str | PathLike[str],
        field: str | None = None,
        backend: str = "gpu",
        device: int | str | None = None,
        editable: bool = False,
        progress: Progress | None = None,
        cancel: threading.Event | None = None,
    ) -> Scene:
        """A scene from a store that :func:`preprocess` (or ``tricast preprocess``) wrote, without
        preprocessing again: its own field, labels and colours. ``field`` naming another kind
        preprocesses the stored mask into it. ``FileNotFoundError`` when there is no store at
        ``path``, ``OSError`` for a broken or incomplete one, ``MemoryError`` for one larger than
        the memory there is."""
        scene = cls.__new__(cls)
        scene._inner = _tricast.Scene.open(
            path,
            field,
            backend,
            None if device is None else str(device),
            editable,
            progress,
            cancel,
        )
        scene._described = f"the store {str(path)!r}"
        return scene

    def update_region(self, start: Sequence[int], mask: npt.ArrayLike) -> tuple[float, float]:
        """Replace the mask inside a box by ``mask`` (a 3-D array, nonzero = inside; the scene's
        ``threshold`` does not apply; with ``labels``, the label values, 0 outside: a value the
        scene has not seen becomes a label of its own when it shows ``"all"`` labels and is
        outside when it shows a list) and bring the field and the renderer up to date: the gray
        and binary fields are recomputed only near the box (the result equals a scene made
        from the edited volume), the smooth field is solved again within 16 voxels of it (within
        a few hundredths of a voxel of a scene made from the edited volume). The axes are read as
        :class:`Volume` reads an array: C order ``mask[z, y, x]`` with ``start = (z, y, x)``,
        Fortran order ``mask[x, y, z]`` with ``start = (x, y, z)``. Needs ``editable=True``.
        Returns the seconds spent on the field and on the renderer. ``ValueError`` for a box
        outside the volume, an edit that leaves no surface, or a scene not made editable."""
        a = np.asarray(mask)
        if a.ndim != 3 or a.size == 0:
            raise ValueError(f"the mask must be a non-empty 3-D array, got shape {a.shape}")
        s = tuple(int(v) for v in start)
        if len(s) != 3 or min(s) < 0:
            raise ValueError(f"start must be three voxel indices >= 0, got {tuple(start)!r}")
        labelled = self._inner.labelled
        if labelled:
            if not (np.issubdtype(a.dtype, np.integer) or a.dtype == np.bool_):
                raise ValueError(f"label values must be integers, got {a.dtype}")
            values = a.astype(np.int64, copy=False)
        else:
            values = a if a.dtype == np.bool_ else a != 0
        if values.flags.f_contiguous and not values.flags.c_contiguous:
            size = [values.shape[0], values.shape[1], values.shape[2]]
            origin = [s[0], s[1], s[2]]
            flat = values.reshape(-1, order="F")
        else:
            values = np.ascontiguousarray(values)
            size = [values.shape[2], values.shape[1], values.shape[0]]
            origin = [s[2], s[1], s[0]]
            flat = values.reshape(-1)
        if labelled:
            return self._inner.update_labels(origin, size, flat.astype(np.int64, copy=False))
        return self._inner.update_region(origin, size, flat.astype(np.bool_, copy=False))

    def set_colors(self, colors: Mapping[int, Sequence[float]]) -> None:
        """New colours ``{label: (r, g, b)}`` in [0, 1] for some of the selected labels; the others
        keep theirs. Nothing is preprocessed or uploaded again. ``ValueError`` for a label outside
        the selection or a scene made without ``labels``."""
        items = []
        for k, v in colors.items():
            rgb = tuple(float(c) for c in v)
            if len(rgb) != 3:
                raise ValueError(f"colors[{k}] must be (r, g, b), got {v!r}")
            items.append((int(k), (rgb[0], rgb[1], rgb[2])))
        self._inner.set_colors(items)

    @property
    def colors(self) -> dict[int, tuple[float, float, float]]:
        """The selected labels and their colours (empty without ``labels``)."""
        return {k: (v[0], v[1], v[2]) for k, v in self._inner.colors}

    @property
    def backend(self) -> str:
        """``"gpu"`` or ``"cpu"``."""
        return self._inner.backend

    @property
    def renderer(self) -> str:
        """What draws the frames: ``"cpu reference"`` or the GPU's name."""
        return self._inner.renderer

    @property
    def field(self) -> str:
        """``"smooth"``, ``"gray"`` or ``"binary"``."""
        return self._inner.field

    @property
    def bounds(self) -> tuple[Vec3, Vec3]:
        """World ``(min, max)`` of the centres of the voxels inside the mask."""
        return self._inner.bounds

    def _frame(
        self,
        size: tuple[int, int],
        eye: Sequence[float] | None,
        target: Sequence[float] | None,
        up: Sequence[float] | None,
        fov: float,
        mode: str,
        normals: str,
        filter: str,
        light: Sequence[float] | None,
        color: Sequence[float] | None,
        background: Sequence[float] | None,
        gbuffer: bool,
        clip: Sequence[Sequence[float]] | None = None,
    ) -> dict[str, npt.NDArray[Any]]:
        w, h = (int(v) for v in size)
        planes: list[list[float]] = []
        for plane in clip or []:
            values = [float(x) for x in plane]
            if len(values) != 4:
                raise ValueError(f"a clipping plane is (nx, ny, nz, d), not {plane!r}")
            planes.append(values)

        def v3(v: Sequence[float] | None) -> list[float] | None:
            if v is None:
                return None
            out = [float(x) for x in v]
            if len(out) != 3:
                raise ValueError(f"expected three numbers, got {v!r}")
            return out

        return self._inner.frame(
            w,
            h,
            v3(eye),
            v3(target),
            v3(up),
            float(fov),
            mode,
            normals,
            filter,
            v3(light),
            v3(color),
            v3(background),
            gbuffer,
            planes,
        )

    def render(
        self,
        size: tuple[int, int] = (640, 480),
        eye: Sequence[float] | None = None,
        target: Sequence[float] | None = None,
        up: Sequence[float] | None = None,
        fov: float = 30.0,
        mode: str = "full",
        normals: str = "gradient",
        filter: str = "tricubic",
        light: Sequence[float] | None = None,
        color: Sequence[float] | None = None,
        background: Sequence[float] | None = None,
        colors: Mapping[int, Sequence[float]] | None = None,
        clip: Sequence[Sequence[float]] | None = None,
    ) -> npt.NDArray[np.uint8]:
        """One frame as an ``(height, width, 4)`` uint8 RGBA array, row 0 at the top.

        ``size`` is ``(width, height)``. The camera (world coordinates) frames the mask as the CLI
        does (from the front-right and above, +z up) where ``eye``, ``target`` or ``up`` are not
        given; ``fov`` is the vertical field of view in degrees. ``mode``: ``"full"``, ``"step"``,
        ``"hit-interp"``, ``"hit-interp-edges"``, ``"coarse3"``; ``normals``: ``"gradient"`` or
        ``"image"``; ``filter``: ``"tricubic"`` or ``"trilinear"``. ``light`` is the direction
        towards the light (default: a headlight); ``color`` the surface colour and ``background``
        the background, RGB in [0, 1]; ``colors`` is :meth:`set_colors` first (it stays).
        ``clip`` holds up to six planes ``(nx, ny, nz, d)`` (world) each keeping
        ``nx*x + ny*y + nz*z <= d``; where one cuts the inside, the cut face is drawn flat,
        coloured by the label there (as the CLI's ``--clip``). The field is never uploaded again.
        """
        if colors is not None:
            self.set_colors(colors)
        rgba: npt.NDArray[np.uint8] = self._frame(
            size, eye, target, up, fov, mode, normals, filter, light, color, background, False, clip
        )["rgba"]
        return rgba

    def gbuffer(
        self,
        size: tuple[int, int] = (640, 480),
        eye: Sequence[float] | None = None,
        target: Sequence[float] | None = None,
        up: Sequence[float] | None = None,
        fov: float = 30.0,
        mode: str = "full",
        normals: str = "gradient",
        filter: str = "tricubic",
        clip: Sequence[Sequence[float]] | None = None,
    ) -> dict[str, npt.NDArray[Any]]:
        """The G-buffer of a frame, as the CLI's ``--gbuffer`` writes it, as arrays.

        ``hit`` (H, W) bool; ``position`` (H, W, 3) float64, the world hit point; ``normal``
        (H, W, 3) float64, the unit outward world normal; ``label`` (H, W) int64, the label of the
        hit with ``labels`` (0 for a miss or without labels). Misses have zero position and
        normal. Arguments as for :meth:`render`.
        """
        out = self._frame(
            size, eye, target, up, fov, mode, normals, filter, None, None, None, True, clip
        )
        del out["rgba"]
        return out

    def __repr__(self) -> str:
        return f"<tricast.Scene {self.field} field on {self.renderer}, of {self._described}>"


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
    progress: Progress | None = None,
    cancel: threading.Event | None = None,
) -> dict[str, npt.NDArray[Any]]:
    """A closed triangle mesh of the surface, as ``tricast mesh`` writes it.

    Returns ``vertices`` and ``normals`` (N, 3) float64 in world ``(x, y, z)`` and ``faces``
    (M, 3) int64, counter-clockwise seen from outside. Vertices lie on the tricubic interpolant's
    zero set; ``refine`` splits every triangle in four that many times. For napari's Surface layer
    (axes ``z, y, x``) pass ``(vertices[:, ::-1], faces)``. Preprocessing as for :class:`Scene`.
    """
    vol = _volume(volume)
    return _tricast.mesh(
        vol._inner, field, _label_arg(labels), threshold, int(refine), progress, cancel
    )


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
)


def render(volume: Volume | npt.ArrayLike, **kwargs: Any) -> npt.NDArray[np.uint8]:
    """One-off: ``Scene(volume, **scene_args).render(**render_args)`` in one call.

    Takes every argument of :class:`Scene` and of :meth:`Scene.render`.
    """
    scene_kw = {k: kwargs.pop(k) for k in _SCENE_KEYS if k in kwargs}
    return Scene(volume, **scene_kw).render(**kwargs)
