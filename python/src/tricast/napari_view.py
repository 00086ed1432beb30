"""napari's layers and 3-D camera in tricast's terms, without Qt (the dock widget uses these).

napari orders the displayed axes ``(z, y, x)``, tricast's world is ``(x, y, z)``: a napari world
point ``(z, y, x)`` is the tricast point ``(x, y, z)``. A layer's array ``data[z, y, x]`` with
``scale`` and ``translate`` (napari order) becomes a :class:`tricast.Volume` whose affine maps
voxel ``(i, j, k) = (x, y, z)`` to ``translate[::-1] + scale[::-1] * (i, j, k)``.

napari's default 3-D orientation (depth towards the viewer, y down, x right) is right-handed in
napari's axis order, which is left-handed in ``(x, y, z)``: seen with the same eye, target and
up, napari's picture is tricast's mirrored left to right. :func:`camera_view` says when to flip.

napari's ``zoom`` is canvas pixels per world unit across the smaller side of the canvas (vispy's
``scale_factor``); its ``perspective`` is the vertical field of view in degrees, 0 for an
orthographic view, which tricast (a perspective camera) approximates with a 1° view from far away.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from . import Volume

#: The field of view (degrees) that stands in for napari's orthographic camera.
ORTHOGRAPHIC_FOV = 1.0


@dataclass(frozen=True)
class CameraView:
    """A tricast camera (world ``(x, y, z)``) and whether to mirror its image to match napari."""

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float]
    fov: float
    mirror: bool

    def render_args(self) -> dict[str, Any]:
        """Keyword arguments for :meth:`tricast.Scene.render` (without the size)."""
        return {"eye": self.eye, "target": self.target, "up": self.up, "fov": self.fov}


def _xyz(v: Sequence[float]) -> tuple[float, float, float]:
    z, y, x = (float(c) for c in v)
    return (x, y, z)


def camera_view(
    center: Sequence[float],
    view_direction: Sequence[float],
    up_direction: Sequence[float],
    zoom: float,
    perspective: float,
    canvas_size: tuple[int, int],
    image_size: tuple[int, int],
    right_handed: bool = True,
) -> CameraView:
    """The tricast camera showing what napari's 3-D camera shows.

    ``center``, ``view_direction`` and ``up_direction`` are napari's (world, ``(z, y, x)``);
    ``canvas_size`` is napari's canvas ``(height, width)``; ``image_size`` tricast's image
    ``(width, height)``. The image shows as many world units across its smaller side as the
    canvas does across its smaller side.
    """
    if not zoom > 0:
        raise ValueError(f"zoom must be positive, got {zoom}")
    ch, cw = canvas_size
    w, h = image_size
    across_smaller = min(cw, ch) / zoom
    vertical = across_smaller * h / min(w, h)
    fov = float(perspective) if perspective >= ORTHOGRAPHIC_FOV else ORTHOGRAPHIC_FOV
    distance = vertical / (2.0 * math.tan(math.radians(fov) / 2.0))
    target = np.array(_xyz(center))
    forward = np.array(_xyz(view_direction))
    forward /= np.linalg.norm(forward)
    eye = target - forward * distance
    return CameraView(
        eye=(float(eye[0]), float(eye[1]), float(eye[2])),
        target=_xyz(center),
        up=_xyz(up_direction),
        fov=fov,
        mirror=right_handed,
    )


def layer_volume(
    data: npt.ArrayLike,
    scale: Sequence[float] | None = None,
    translate: Sequence[float] | None = None,
) -> Volume:
    """A :class:`tricast.Volume` of a 3-D napari layer's data with its scale and translate."""
    a = np.asarray(data)
    if a.ndim != 3:
        raise ValueError(f"tricast shows 3-D layers; this one has {a.ndim} dimensions")
    s = np.ones(3) if scale is None else np.asarray(scale, dtype=np.float64)[-3:]
    t = np.zeros(3) if translate is None else np.asarray(translate, dtype=np.float64)[-3:]
    m = np.eye(4)
    m[0, 0], m[1, 1], m[2, 2] = s[::-1]
    m[:3, 3] = t[::-1]
    return Volume(np.ascontiguousarray(a), affine=m)


def label_colours(layer: Any, labels: Sequence[int]) -> dict[int, tuple[float, float, float]]:
    """The RGB colour (in [0, 1]) napari's Labels layer gives each of ``labels``."""
    out: dict[int, tuple[float, float, float]] = {}
    for v in labels:
        c = layer.get_color(int(v))
        if c is None:
            continue
        rgb = np.clip(np.asarray(c, dtype=np.float64).ravel()[:3], 0.0, 1.0)
        out[int(v)] = (float(rgb[0]), float(rgb[1]), float(rgb[2]))
    return out
