"""The Python package's benchmark: what the binding adds over the library.

Prints a Markdown table: making a Volume from a 256³ array against a plain NumPy copy of it, and
``scene.render`` of the bundled bunny per mode against ``tricast bench``'s figure for the same
field, size, mode, backend and camera (medians of several runs; the binary is run for its figure).

    python python/benchmarks/bench_python.py [--runs 10] [--backend gpu] [--field gray]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

import tricast

REPO = Path(__file__).resolve().parents[2]
BUNNY = REPO / "assets" / "bunny_256.nii.gz"


def median_ms(f: Callable[[], object], runs: int) -> float:
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        f()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def bench_figures(binary: str, field: str, backend: str, size: str, runs: int) -> dict[str, float]:
    out = subprocess.run(
        [
            binary,
            "bench",
            str(BUNNY),
            "--size",
            size,
            "--backend",
            backend,
            "--field",
            field,
            "--frames",
            str(runs),
        ],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    figures = {}
    for line in out.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) > 4 and cells[0] == backend and cells[1] == size:
            figures[cells[2]] = float(cells[3])
    return figures


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--runs", type=int, default=10)
    p.add_argument("--backend", default="gpu", choices=["gpu", "cpu"])
    p.add_argument("--field", default="gray", choices=["smooth", "gray", "binary"])
    p.add_argument(
        "--tricast", default=shutil.which("tricast") or str(REPO / "target/release/tricast")
    )
    a = p.parse_args()

    print("| what | input | size | median ms | reference | reference ms | ratio |")
    print("|---|---|---|---:|---|---:|---:|")
    rng = np.random.default_rng(1)
    for dtype in (np.bool_, np.uint8, np.int16, np.float32):
        arr = (rng.random((256, 256, 256)) > 0.5).astype(dtype)
        ours = median_ms(lambda arr=arr: tricast.Volume(arr), a.runs)
        copy = median_ms(lambda arr=arr: arr.copy(), a.runs)
        print(
            f"| Volume(array) | 256³ {np.dtype(dtype).name} | 16.8 M voxels | {ours:.1f} | "
            f"numpy copy | {copy:.1f} | {ours / copy:.2f} |"
        )

    scene = tricast.Scene(tricast.load(BUNNY), field=a.field, backend=a.backend)
    size = (300, 300)
    figures = bench_figures(a.tricast, a.field, a.backend, "300x300", a.runs)
    for mode in ("full", "hit-interp", "hit-interp-edges", "coarse3", "step"):
        for _ in range(2):
            scene.render(size=size, mode=mode)
        ours = median_ms(lambda m=mode: scene.render(size=size, mode=m), a.runs)
        ref = figures.get(mode, float("nan"))
        print(
            f"| scene.render {a.backend} | bunny_256 {a.field} | 300x300 {mode} | {ours:.1f} | "
            f"tricast bench | {ref:.1f} | {ours / ref:.2f} |"
        )


if __name__ == "__main__":
    main()
