"""Shared fixtures: small analytic masks, the repository's assets, the GPU switch."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
BUNNY = REPO / "assets" / "bunny_256.nii.gz"

# GPU scenes run with the Khronos validation layer: a validation message fails the frame.
os.environ.setdefault("TRICAST_VALIDATION", "1")


def ball(
    n: int = 40, r: float = 12.3, centre: tuple[float, float, float] | None = None
) -> np.ndarray:
    """A C-order boolean ball, indexed [z, y, x]."""
    c = centre or ((n - 1) / 2 + 0.3, (n - 1) / 2 - 0.2, (n - 1) / 2 + 0.1)
    z, y, x = np.mgrid[:n, :n, :n]
    return (x - c[2]) ** 2 + (y - c[1]) ** 2 + (z - c[0]) ** 2 <= r * r


@pytest.fixture
def gpu() -> None:
    """A test that needs a Vulkan device: skipped (and shown so) with TRICAST_SKIP_GPU=1."""
    if os.environ.get("TRICAST_SKIP_GPU") == "1":
        pytest.skip("TRICAST_SKIP_GPU=1 is set")
