"""README's Python example runs as written (from the repository root), and gives what it says."""

from __future__ import annotations

import os
import re

import numpy as np
from conftest import REPO


def test_the_readme_example_runs(gpu: None) -> None:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    # The example of the "Python and napari" section (others, like the cluster one, need more).
    section = text.split("\n## Python and napari\n", 1)[1].split("\n## ", 1)[0]
    (example,) = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    here = os.getcwd()
    os.chdir(REPO)
    try:
        scope: dict[str, object] = {}
        exec(compile(example, "README.md", "exec"), scope)
    finally:
        os.chdir(here)
    image, g, both, front = (scope[k] for k in ("image", "g", "both", "front"))
    assert isinstance(image, np.ndarray) and image.shape == (480, 640, 4)
    assert isinstance(g, dict) and set(g) == {"hit", "position", "normal", "label", "depth"}
    assert 0.1 < g["hit"].mean() < 0.9
    assert isinstance(both, np.ndarray) and both.shape == (480, 640, 4)
    assert isinstance(front, np.ndarray) and front.shape == (300, 300, 4)
    assert (front[..., :3].max(axis=-1) > 60).mean() > 0.1  # the bunny fills the view
