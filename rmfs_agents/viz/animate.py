"""GIF export of a run: ``animate(model, "run.gif")`` (``rmfs run ... --animate out.gif --fps N --frames N``).

Frames come from :class:`rmfs_agents.viz.render.GridRenderer` (the same picture as the interactive app), are
quantised to one fixed palette (the warehouse, robot-state and battery colours plus a grey ramp for text),
so colours do not flicker between frames, and are written with Pillow::

    from rmfs_agents.viz.animate import animate
    from rmfs_agents.model import RMFSModel

    model = RMFSModel(seed=3)
    result = animate(model, "run.gif", fps=10, max_frames=200, every=10)
    print(result)  # AnimationResult(path=..., frames=200, steps=1990, ...)

The model is stepped in place: after ``animate`` it stands where the last frame shows it (the cycle is not
run to its end unless the frames reach it), so a caller may go on with ``model.run()`` and
``model.summary()``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.colors import to_rgb

from rmfs_agents.viz.palette import (
    BATTERY_CMAP,
    CATEGORY_COLOURS,
    EMPTY_SHELF_COLOUR,
    KIND_COLOURS,
    PARKING_COLOUR,
)
from rmfs_agents.viz.render import GridRenderer

if TYPE_CHECKING:
    from PIL import Image

    from rmfs_agents.model import RMFSModel


@dataclass(frozen=True)
class AnimationResult:
    """What :func:`animate` wrote.

    Attributes:
        path: The GIF file.
        frames: Frames written.
        steps: Model steps taken while recording.
        final_step: ``model.steps`` at the last frame.
        fps: Frames per second of the GIF.
        seconds: Wall time spent.
        size: ``(width, height)`` of the frames in pixels.
    """

    path: Path
    frames: int
    steps: int
    final_step: int
    fps: float
    seconds: float
    size: tuple[int, int]


def palette_image() -> Image.Image:
    """Return a ``P``-mode image whose 256-colour palette holds every colour the renderer uses.

    The palette: the cell-kind and robot-state colours, 48 battery-ring colours, and a 192-step grey ramp
    (white background, text, anti-aliasing).
    """
    from PIL import Image

    colours = [
        to_rgb(c)
        for c in (*KIND_COLOURS.values(), EMPTY_SHELF_COLOUR, PARKING_COLOUR, *CATEGORY_COLOURS.values())
    ]
    colours += [tuple(BATTERY_CMAP(v)[:3]) for v in np.linspace(0.0, 1.0, 48)]
    n_grey = 256 - len(colours)
    colours += [(g, g, g) for g in np.linspace(0.0, 1.0, n_grey)]
    flat = np.clip(np.round(np.asarray(colours[:256]) * 255), 0, 255).astype(np.uint8).ravel().tolist()
    pal = Image.new("P", (1, 1))
    pal.putpalette(flat)
    return pal


def animate(
    model: RMFSModel,
    out_path: str | os.PathLike[str],
    fps: float = 10.0,
    max_frames: int = 200,
    every: int = 1,
    *,
    width_px: int = 440,
    loop: int = 0,
    progress: Callable[[int, RMFSModel], Any] | None = None,
) -> AnimationResult:
    """Step ``model`` and write its grid, every ``every`` steps, as an animated GIF.

    The first frame shows the model as given; each further frame follows ``every`` more steps. Recording
    stops after ``max_frames`` frames or when the model stops running (cycle complete or ``max_ticks``),
    whichever comes first; the last frame then shows the final state.

    Args:
        model: The model to step (in place).
        out_path: The GIF file to write (parent folders are created).
        fps: Frames per second of the GIF (GIF stores delays in 10 ms units, so e.g. 30 plays at 33.3).
        max_frames: At most this many frames (at least 1).
        every: Model steps between frames (at least 1); e.g. ``every=10`` shows a 2200-step cycle in
            220 frames.
        width_px: Frame width in pixels.
        loop: GIF loop count, 0 = forever.
        progress: Optional callable ``progress(frame_index, model)`` after each frame.

    Returns:
        An :class:`AnimationResult`.

    Raises:
        ValueError: ``fps``, ``max_frames`` or ``every`` is not positive.
    """
    from PIL import Image

    if fps <= 0:
        raise ValueError(f"animate: fps must be > 0, got {fps}")
    if max_frames < 1:
        raise ValueError(f"animate: max_frames must be >= 1, got {max_frames}")
    if every < 1:
        raise ValueError(f"animate: every must be >= 1, got {every}")
    t0 = time.perf_counter()
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    renderer = GridRenderer(model, width_px=width_px)
    pal = palette_image()
    start_step = model.steps
    frames: list[Image.Image] = []

    def grab() -> None:
        rgb = Image.fromarray(renderer.update(model).to_array())
        frames.append(rgb.quantize(palette=pal, dither=Image.Dither.NONE))
        if progress is not None:
            progress(len(frames) - 1, model)

    grab()
    while len(frames) < max_frames and model.running:
        for _ in range(every):
            model.step()
            if not model.running:
                break
        grab()
    duration_ms = max(10, int(round(1000.0 / fps / 10.0)) * 10)
    frames[0].save(
        out,
        format="GIF",
        save_all=True,
        append_images=frames[1:],
        duration=duration_ms,
        loop=loop,
        optimize=False,
        disposal=1,
    )
    return AnimationResult(
        path=out,
        frames=len(frames),
        steps=model.steps - start_step,
        final_step=model.steps,
        fps=1000.0 / duration_ms,
        seconds=time.perf_counter() - t0,
        size=frames[0].size,
    )
