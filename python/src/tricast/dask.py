"""Chunked preprocessing and batch rendering on a Dask cluster (``dask.distributed``).

:func:`preprocess` cuts a Zarr mask's padded grid into chunks (as ``tricast preprocess --chunk``
does), computes each chunk's field on the cluster's workers — a worker reads only its chunk and a
halo around it from the Zarr, so every worker must be able to read the Zarr (a shared file system)
— and writes the store on the client, chunk by chunk in order, as the results come back: the store
is the one ``tricast preprocess --chunk`` writes, bit for bit. The gray and binary fields are
chunked; the smooth field is solved over the whole surface and is not.

With ``client=None`` a ``LocalCluster`` of worker processes is started for the call. Any other Dask
cluster works unchanged: pass its ``Client`` — dask-jobqueue's ``SLURMCluster``, dask-kubernetes'
``KubeCluster``, a ``dask scheduler`` started by hand. A worker that dies mid-run has its chunks
recomputed by Dask elsewhere; the store is the same.

:func:`render_many` renders many masks (paths or arrays), one task per mask. :func:`render` draws
one frame of a store on several workers: a band of rows each (each worker holds only the bricks
that its band sees on its device, through a brick pool, ``gpu_memory=``, when they are more than
it has; the frame is the one a single process draws, bit for bit), or a slab of the bricks each,
depth-composited (each worker reads, and its device holds, only the bricks near its slab,
whatever the view).
"""

from __future__ import annotations

import warnings
from collections import deque
from collections.abc import Iterable, Sequence
from os import PathLike
from typing import Any

import numpy as np
import numpy.typing as npt

from . import _tricast

__all__ = ["preprocess", "render_many"]

_Blocks = tuple[
    npt.NDArray[np.int64], npt.NDArray[np.float32], npt.NDArray[np.bool_], npt.NDArray[np.float32]
]


def _chunk(
    path: str, field: str, chunk: int, level: int | None, threshold: float | None, c: int
) -> tuple[_Blocks, int]:
    """One chunk's blocks and the worker's peak resident memory while it made them, in bytes
    (runs on a worker)."""
    _reset_peak_memory()
    blocks = _tricast.chunk_field(path, field, chunk, level, threshold, c)
    return blocks, _peak_memory()


def _reset_peak_memory() -> None:
    """Start the process's resident-memory high-water mark afresh (Linux; elsewhere the peak
    since the process started is what :func:`_peak_memory` reports)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


def _peak_memory() -> int:
    """The process's resident-memory high-water mark in bytes."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    import resource
    import sys

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(peak) if sys.platform == "darwin" else int(peak) * 1024


def _local_client(workers: int) -> Any:
    from distributed import Client, LocalCluster

    cluster = LocalCluster(  # type: ignore[no-untyped-call]
        n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
    )
    return Client(cluster)  # type: ignore[no-untyped-call]


def preprocess(
    zarr_path: str | PathLike[str],
    out: str | PathLike[str],
    client: Any = None,
    chunks: int = 256,
    field: str = "gray",
    level: int | None = None,
    threshold: float | None = None,
    overwrite: bool = False,
    workers: int = 2,
    window: int | None = None,
) -> dict[str, Any]:
    """Preprocess the Zarr (or OME-Zarr ``level``) at ``zarr_path`` into the store ``out`` on a
    Dask cluster; returns the plan (``count`` chunks of ``chunk`` voxels, ``halo``) and
    ``worker_peak_mib``, the largest resident memory of a worker process while it made one
    chunk (its high-water mark reset before each chunk on Linux). Zarr
    chunks that are not stored read as the fill value, with one ``UserWarning`` saying how many.

    ``chunks`` bounds a chunk's edge in voxels (each task holds about 16 bytes per voxel of its
    chunk and halo). Inside is ``value > 0``, or ``value > threshold``. ``client``: a
    ``distributed.Client``; ``None`` starts a ``LocalCluster`` of ``workers`` processes for the
    call. At most ``window`` chunks (default four per worker) are in flight or waiting to be
    written, which bounds the memory the results hold. The store is written as
    :func:`tricast.preprocess` writes one (``FileExistsError`` unless ``overwrite``).
    """
    path = str(zarr_path)
    plan: dict[str, Any] = _tricast.chunk_plan(path, field, int(chunks), level, threshold)
    for warning in plan.pop("warnings"):
        warnings.warn(warning, UserWarning, stacklevel=2)
    own = client is None
    if own:
        client = _local_client(workers)
    try:
        n_workers = max(1, len(client.scheduler_info().get("workers", {})))
        ahead = window if window is not None else 4 * n_workers
        store = _tricast.ChunkedStore(out, path, field, int(chunks), level, threshold, overwrite)
        count = int(plan["count"])
        pending: deque[Any] = deque()
        submitted = 0
        worker_peak = 0
        for _ in range(count):
            while submitted < count and len(pending) < max(1, ahead):
                pending.append(
                    client.submit(
                        _chunk, path, field, int(chunks), level, threshold, submitted, pure=False
                    )
                )
                submitted += 1
            blocks, peak = pending.popleft().result()
            store.add(*blocks)
            worker_peak = max(worker_peak, peak)
        store.finish()
    finally:
        if own:
            cluster = client.cluster
            client.close()
            cluster.close()
    plan["worker_peak_mib"] = worker_peak / 2**20
    return plan


def _render_one(item: Any, kwargs: dict[str, Any]) -> npt.NDArray[np.uint8]:
    """One image (runs on a worker)."""
    from . import load, render

    source = load(item) if isinstance(item, (str, PathLike)) else item
    return render(source, **kwargs)


def render_many(
    items: Iterable[str | PathLike[str] | npt.ArrayLike],
    client: Any = None,
    workers: int = 2,
    **render_kw: Any,
) -> list[npt.NDArray[np.uint8]]:
    """``tricast.render(item, **render_kw)`` for every item (a file path or an array), one task
    each on the cluster (``client``, or a ``LocalCluster`` of ``workers`` processes); the images
    in the order of ``items``."""
    listed: Sequence[Any] = list(items)
    own = client is None
    if own:
        client = _local_client(workers)
    try:
        futures = [client.submit(_render_one, it, render_kw, pure=False) for it in listed]
        return [f.result() for f in futures]
    finally:
        if own:
            cluster = client.cluster
            client.close()
            cluster.close()


# Per worker process: the scenes its bands and shares were drawn from, by what opened them.
# (path, backend, device, gpu_memory, field, share)
_SceneKey = tuple[str, str, str | None, int | None, str | None, tuple[int, int] | None]
_SCENES: dict[_SceneKey, Any] = {}


def _scene(path: str, opened: dict[str, Any], share: tuple[int, int] | None = None) -> Any:
    """The worker's scene of the store at ``path`` (opened once per worker and kept)."""
    from . import Scene

    key = (
        path,
        opened["backend"],
        opened["device"],
        opened["gpu_memory"],
        opened["field"],
        share,
    )
    scene = _SCENES.get(key)
    if scene is None:
        scene = Scene.open(path, share=share, **opened)
        _SCENES[key] = scene
    return scene


def _render_band(
    path: str,
    opened: dict[str, Any],
    rows: tuple[int, int],
    view: dict[str, Any],
) -> npt.NDArray[np.uint8]:
    """Rows ``rows`` of the frame, drawn with a halo of ``ROWS_HALO`` rows (runs on a worker)."""
    from . import ROWS_HALO

    height = int(view["size"][1])
    start, end = rows
    drawn = (max(0, start - ROWS_HALO), min(height, end + ROWS_HALO))
    image: npt.NDArray[np.uint8] = _scene(path, opened).render(rows=drawn, **view)
    return image[start:end]


def _render_share(
    path: str,
    opened: dict[str, Any],
    share: tuple[int, int],
    view: dict[str, Any],
) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float64]]:
    """The frame of share ``share`` of the bricks, and each pixel's depth (runs on a worker)."""
    layer: tuple[npt.NDArray[np.uint8], npt.NDArray[np.float64]] = _scene(
        path, opened, share
    )._depth_layer(**view)
    return layer


def nearest_of(
    layers: Sequence[tuple[npt.NDArray[np.uint8], npt.NDArray[np.float64]]],
) -> npt.NDArray[np.uint8]:
    """The depth composite of frames of one view, each ``(rgba, depth)`` (depth infinite where
    nothing was hit): per pixel the colour of the nearest hit, the first frame's on a tie and
    where none hit (the background). The rule of the library's ``render::nearest_of``."""
    if not layers:
        raise ValueError("no frames to composite")
    rgba = np.stack([c for c, _ in layers])
    depth = np.stack([d for _, d in layers])
    if rgba.shape[:3] != depth.shape:
        raise ValueError(f"colours of shape {rgba.shape} and depths of shape {depth.shape}")
    nearest = np.argmin(depth, axis=0)
    out: npt.NDArray[np.uint8] = np.take_along_axis(rgba, nearest[None, :, :, None], axis=0)[0]
    return out


def render(
    path: str | PathLike[str],
    client: Any = None,
    workers: int = 2,
    bands: int | None = None,
    backend: str = "gpu",
    device: int | str | None = None,
    gpu_memory: int | None = None,
    field: str | None = None,
    split: str = "rows",
    **view: Any,
) -> npt.NDArray[np.uint8]:
    """One frame of the store at ``path`` (:func:`preprocess`, ``tricast preprocess``) drawn on
    the cluster (``client``, or a ``LocalCluster`` of ``workers`` processes) in ``bands`` tasks
    (default: two per worker with ``split="rows"``, one with ``"bricks"``); ``view`` holds
    :meth:`Scene.render`'s arguments (``size``, ``eye``, ``mode``, ...). Each worker opens the
    store once and keeps it for later frames. Every worker must be able to read the store (a
    shared file system).

    ``split="rows"`` (sort-first): each task draws a band of rows, with ``ROWS_HALO`` rows more
    on each side, so the frame equals :meth:`Scene.render` of one process bit for bit, in every
    mode, with translucent labels and clipping planes; on the GPU a worker's device holds only
    the bricks its bands see (``gpu_memory``: the MiB they may take there before they stream
    through a pool).

    ``split="bricks"`` (sort-last): each task draws the whole frame from its slab of the field's
    bricks (``Scene.open(share=...)``), reading from the store and holding on its device only
    the bricks near that slab, and
    the client keeps each pixel's nearest hit (:func:`nearest_of`): the frame of one process
    within the root finder's tolerance (a colour step of at most 1 in a few pixels). For views
    of stores whose bricks no one device holds: mode ``"full"``, gradient normals, no clipping
    planes, from outside the volume's box (``ValueError`` otherwise)."""
    size = view.get("size", (640, 480))
    width, height = int(size[0]), int(size[1])
    if width < 1 or height < 1:
        raise ValueError(f"image size {width}x{height} must be at least 1x1")
    if split not in ("rows", "bricks"):
        raise ValueError(f'split must be "rows" or "bricks", not {split!r}')
    if split == "bricks":
        drawn = (view.get("mode", "full"), view.get("normals", "gradient"), view.get("clip"))
        if drawn[:2] != ("full", "gradient") or drawn[2]:
            raise ValueError(
                "a frame split by bricks is drawn in mode full with gradient normals and no "
                f"clipping planes, not mode {drawn[0]!r}, normals {drawn[1]!r}"
                + (", clipping planes" if drawn[2] else "")
            )
    view["size"] = (width, height)
    own = client is None
    if own:
        client = _local_client(workers)
    try:
        present = len(client.scheduler_info().get("workers", {})) or workers
        opened = {"backend": backend, "device": device, "gpu_memory": gpu_memory, "field": field}
        if split == "bricks":
            shares = max(1, int(bands) if bands is not None else present)
            futures = [
                client.submit(_render_share, str(path), opened, (k, shares), view, pure=False)
                for k in range(shares)
            ]
            return nearest_of([f.result() for f in futures])
        bands = max(1, min(int(bands) if bands is not None else 2 * present, height))
        edges = [round(k * height / bands) for k in range(bands + 1)]
        futures = [
            client.submit(
                _render_band, str(path), opened, (edges[k], edges[k + 1]), view, pure=False
            )
            for k in range(bands)
        ]
        return np.concatenate([f.result() for f in futures], axis=0)
    finally:
        if own:
            cluster = client.cluster
            client.close()
            cluster.close()
