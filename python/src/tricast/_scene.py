"""A volume preprocessed once and held by a renderer: :class:`Scene`."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from os import PathLike
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from . import _tricast
from ._volume import Colors, Progress, Vec3, Volume, _volume

if TYPE_CHECKING:
    import threading


def _label_arg(labels: str | Sequence[int] | None) -> str | list[int] | None:
    return labels if labels is None or isinstance(labels, str) else [int(v) for v in labels]


def _colour_arg(colors: Colors | None) -> str | dict[int, tuple[float, ...]] | None:
    if colors is None or isinstance(colors, str):
        return colors
    if isinstance(colors, Mapping):
        return {int(k): tuple(float(c) for c in v) for k, v in colors.items()}
    return str(colors)


def _clip_arg(clip: Sequence[Sequence[float]] | None) -> list[list[float]]:
    planes: list[list[float]] = []
    for plane in clip or []:
        values = [float(x) for x in plane]
        if len(values) != 4:
            raise ValueError(f"a clipping plane is (nx, ny, nz, d), not {plane!r}")
        planes.append(values)
    return planes


def _opacity_arg(opacity: float | Mapping[int, float] | None) -> float | dict[int, float] | None:
    if opacity is None or isinstance(opacity, (int, float)):
        return opacity
    return {int(k): float(v) for k, v in opacity.items()}


class Scene:
    """A volume preprocessed once and held by a renderer, ready for any number of frames.

    ``field`` is ``"smooth"`` (the sign-constrained smooth surface; default), ``"gray"`` (the
    paper's distance + neighbour-count field; ``h_weight``/``h_offset`` tune it) or ``"binary"``.
    Inside is ``value > 0``, or ``value > threshold``; ``labels`` (``"all"`` or a list of values)
    draws the surface of those labels' union, each hit coloured by its label, with ``colors`` a
    colour table file (FreeSurfer / Slicer LUT, ITK-SNAP) or a dict ``{label: (r, g, b)}`` in
    [0, 1]. ``backend`` is ``"gpu"`` (Vulkan; the field stays on the device between frames;
    ``device`` picks one by index or name; ``gpu_memory`` is the device memory in MiB the
    bricks may take, default half the device's: beyond it they are streamed through a pool of
    that size, tile by tile, with the same frames) or ``"cpu"`` (the f64 reference renderer).

    The preprocessing runs with the GIL released. ``progress(stage, done, total)`` is called on
    the calling thread as it goes; Ctrl-C, a set ``cancel`` event (e.g. ``threading.Event``) or an
    exception raised by ``progress`` stop it within a fraction of a second (``KeyboardInterrupt``,
    ``CancelledError``, or that exception). Bad input raises ``ValueError``, too little memory
    ``MemoryError``, no usable Vulkan device ``RuntimeError``.

    ``opacity`` (with ``labels``) makes labels translucent: a number for every label, or a dict
    ``{label: opacity}`` (the labels it lacks stay opaque), each in [0, 1]; 0 hides a label. A
    translucent label gets a field of its own and lets the labels behind and inside it show
    through, its surfaces composited front to back (on the CPU, over either backend's frame of
    the opaque labels); where two labels touch, their interface is drawn once.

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
        opacity: float | Mapping[int, float] | None = None,
        gpu_memory: int | None = None,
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
            _opacity_arg(opacity),
            gpu_memory,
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
        gpu_memory: int | None = None,
        share: tuple[int, int] | None = None,
    ) -> Scene:
        """A scene from a store that :func:`preprocess` (or ``tricast preprocess``) wrote, without
        preprocessing again: its own field, labels and colours. ``field`` naming another kind
        preprocesses the stored mask into it (the stored field is then not read). ``share=(k, n)``
        draws only the surface in slab ``k`` of ``n`` of the field's bricks (cut across the longest
        axis): only the values of the blocks near it (and near the grid's border) are read from the
        store, and on the GPU only the bricks near it are uploaded, for a frame depth-composited
        from ``n`` such scenes (:func:`tricast.dask.render` with ``split="bricks"``); such a scene
        draws mode ``"full"`` with gradient normals, without clipping planes, from outside the
        volume's box, and is not editable. ``FileNotFoundError`` when there is no store at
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
            gpu_memory,
            share,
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

    def mesh(
        self,
        refine: int = 1,
        clip: Sequence[Sequence[float]] | None = None,
        decimate: int | None = None,
        max_error: float = 0.05,
        progress: Progress | None = None,
        cancel: threading.Event | None = None,
    ) -> dict[str, npt.NDArray[Any]]:
        """A closed triangle mesh of the surface the scene draws, as :func:`tricast.mesh` returns
        it (``vertices``, ``normals``, ``faces``, world ``(x, y, z)``), from the field the scene
        holds: nothing is preprocessed again, and after :meth:`update_region` it is the edited
        surface. With translucent labels it is the surface of every visible label (a field of
        them is made, since the one drawn holds the opaque labels only); hidden labels are left
        out. ``clip``, ``decimate`` and ``max_error`` cut and simplify it as :func:`tricast.mesh`
        does. For a mesh per label use :func:`tricast.label_meshes`. ``ValueError`` when there
        is no surface."""
        return self._inner.mesh(
            int(refine),
            _clip_arg(clip),
            None if decimate is None else int(decimate),
            float(max_error),
            progress,
            cancel,
        )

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
    def translucent(self) -> dict[int, float]:
        """The labels drawn translucent and their opacities (empty when all are opaque)."""
        return dict(self._inner.translucent)

    @property
    def backend(self) -> str:
        """``"gpu"`` or ``"cpu"``."""
        return self._inner.backend

    @property
    def renderer(self) -> str:
        """What draws the frames: ``"cpu reference"`` or the GPU's name."""
        return self._inner.renderer

    @property
    def pool_mib(self) -> float | None:
        """MiB of the device's brick pool when the bricks exceed ``gpu_memory`` and stream
        through one, tile by tile; ``None`` when they are all on the device (or on the CPU)."""
        return self._inner.pool_mib

    @property
    def field_mib(self) -> float | None:
        """MiB of the field's bricks the device holds (with ``share``, those near its slab);
        ``None`` on the CPU."""
        return self._inner.field_mib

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
        gbuffer: bool = False,
        clip: Sequence[Sequence[float]] | None = None,
        rows: tuple[int, int] | None = None,
    ) -> dict[str, npt.NDArray[Any]]:
        w, h = (int(v) for v in size)
        planes = _clip_arg(clip)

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
            None if rows is None else (int(rows[0]), int(rows[1])),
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
        rows: tuple[int, int] | None = None,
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
        ``rows=(start, end)`` draws only those rows (the rest is background): each is the whole
        frame's except within ``ROWS_HALO`` rows of the ends, where the interpolating modes and
        image normals read neighbours that were not drawn (:func:`tricast.dask.render` draws a
        frame in bands so, one per task).
        """
        if colors is not None:
            self.set_colors(colors)
        rgba: npt.NDArray[np.uint8] = self._frame(
            size,
            eye,
            target,
            up,
            fov,
            mode,
            normals,
            filter,
            light,
            color,
            background,
            False,
            clip,
            rows,
        )["rgba"]
        return rgba

    def _depth_layer(
        self, colors: Mapping[int, Sequence[float]] | None = None, **view: Any
    ) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float64]]:
        """:meth:`render`'s frame (``view``: its arguments) and each pixel's depth (the hit's
        distance from the eye, infinite for a miss): what a sort-last task of
        :func:`tricast.dask.render` returns."""
        if colors is not None:
            self.set_colors(colors)
        out = self._frame(gbuffer=True, **view)
        return out["rgba"], out["depth"]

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
        hit with ``labels`` (0 for a miss or without labels); ``depth`` (H, W) float64, the hit's
        distance from the eye (infinite for a miss). Misses have zero position and normal.
        Arguments as for :meth:`render`.
        """
        out = self._frame(
            size, eye, target, up, fov, mode, normals, filter, None, None, None, True, clip
        )
        del out["rgba"]
        return out

    def __repr__(self) -> str:
        return f"<tricast.Scene {self.field} field on {self.renderer}, of {self._described}>"
