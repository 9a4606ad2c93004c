"""Pixels and PNG bytes of a matplotlib Agg canvas (shared by the grid renderer and the KPI plots)."""

from __future__ import annotations

import io

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg


def canvas_pixels(canvas: FigureCanvasAgg) -> np.ndarray:
    """Return the pixels of what was last drawn into ``canvas``.

    Args:
        canvas: An Agg canvas, already drawn.

    Returns:
        ``(H, W, 3)`` uint8 RGB array (row 0 is the top of the image), a copy.
    """
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def png_bytes(pixels: np.ndarray) -> bytes:
    """Encode pixels as PNG (fast, lightly compressed).

    Args:
        pixels: ``(H, W, 3)`` uint8 RGB array.

    Returns:
        The PNG file's bytes.
    """
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(pixels).save(buf, format="png", compress_level=1)
    return buf.getvalue()
