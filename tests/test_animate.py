"""GIF export (rmfs_agents.viz.animate)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from PIL import Image

from rmfs_agents.model import RMFSModel
from rmfs_agents.viz import KIND_COLOURS
from rmfs_agents.viz.animate import AnimationResult, animate
from rmfs_agents.warehouse.layout import SHELF


def _frames(path: Path) -> list[np.ndarray]:
    out = []
    with Image.open(path) as im:
        for i in range(im.n_frames):
            im.seek(i)
            out.append(np.asarray(im.convert("RGB"), dtype=np.int16))
    return out


def test_animate_writes_frames(tmp_path: Path) -> None:
    model = RMFSModel(policy="greedy", seed=3)
    out = tmp_path / "sub" / "run.gif"
    seen: list[int] = []
    result = animate(model, out, fps=10, max_frames=12, every=3, progress=lambda i, m: seen.append(m.steps))
    assert isinstance(result, AnimationResult)
    assert result.path == out and out.is_file()
    assert result.frames == 12 and result.steps == 33 and model.steps == 33 == result.final_step
    assert seen == [3 * i for i in range(12)]
    with Image.open(out) as im:
        assert im.format == "GIF" and im.n_frames == 12
        assert im.info["duration"] == 100 and im.info.get("loop") == 0
        assert im.size == result.size
    frames = _frames(out)
    assert np.abs(frames[0] - frames[-1]).mean() > 0.1, "the robots did not move between first and last frame"
    shelf = np.round(np.asarray(to_rgb(KIND_COLOURS[SHELF])) * 255).astype(np.int16)
    assert (np.abs(frames[0] - shelf).max(axis=2) <= 8).mean() > 0.2, "shelves missing from the frame"


def test_animate_stops_with_the_model(tmp_path: Path) -> None:
    model = RMFSModel(policy="greedy", seed=1, n_tasks=6, n_robots=4)
    result = animate(model, tmp_path / "short.gif", fps=25, max_frames=10_000, every=50)
    assert not model.running
    assert 1 < result.frames < 10_000
    assert result.fps == pytest.approx(25.0)
    with Image.open(result.path) as im:
        assert im.n_frames == result.frames


def test_animate_is_deterministic(tmp_path: Path) -> None:
    a = animate(RMFSModel(policy="greedy", seed=7), tmp_path / "a.gif", max_frames=5, every=7)
    b = animate(RMFSModel(policy="greedy", seed=7), tmp_path / "b.gif", max_frames=5, every=7)
    assert a.path.read_bytes() == b.path.read_bytes()


@pytest.mark.parametrize("kwargs", [{"fps": 0}, {"max_frames": 0}, {"every": 0}])
def test_animate_rejects_bad_arguments(tmp_path: Path, kwargs: dict) -> None:
    with pytest.raises(ValueError, match="animate"):
        animate(RMFSModel(policy="greedy", seed=0), tmp_path / "x.gif", **kwargs)
