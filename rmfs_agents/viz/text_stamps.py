"""Small text labels stamped straight into a frame's pixels (robot, station and charger names, queue counts).

A matplotlib ``Text`` artist costs about a millisecond or more per frame to lay out and rasterise, so a
frame with twenty labels would draw at half the speed. Here each distinct string is rasterised once (with
matplotlib's own FreeType font, DejaVu Sans) into an alpha mask and cached; a frame only blends the masks
into its ``(H, W, 3)`` pixels with numpy. Used by :class:`rmfs_agents.viz.render.GridRenderer`.
"""

from __future__ import annotations

import functools
import threading

import numpy as np
from matplotlib import font_manager
from matplotlib.ft2font import FT2Font

_LOCK = threading.Lock()


@functools.lru_cache(maxsize=4)
def _font(bold: bool) -> FT2Font:
    path = font_manager.findfont(
        font_manager.FontProperties(family="DejaVu Sans", weight="bold" if bold else "normal")
    )
    return FT2Font(path)


@functools.lru_cache(maxsize=4096)
def text_mask(text: str, size_px: float, bold: bool = True) -> np.ndarray:
    """Return the alpha mask of ``text`` at a font size of ``size_px`` pixels.

    Args:
        text: The label.
        size_px: Font size in pixels (the em height).
        bold: Bold face.

    Returns:
        ``(h, w)`` float32 array in [0, 1] (read-only; cached per argument tuple).
    """
    with _LOCK:
        font = _font(bold)
        font.set_size(float(size_px), 72.0)  # at 72 dpi one point is one pixel
        font.set_text(text, 0.0)
        font.draw_glyphs_to_bitmap(antialiased=True)
        mask = np.asarray(font.get_image(), dtype=np.float32) / 255.0
    if mask.size and mask.any():  # trim the empty margins (not the spaces between words)
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        mask = mask[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]
    mask.setflags(write=False)
    return mask


def stamp(
    pixels: np.ndarray,
    text: str,
    row: float,
    col: float,
    colour: tuple[float, float, float] | np.ndarray,
    size_px: float,
    bold: bool = True,
    halo: tuple[float, float, float] | None = None,
) -> None:
    """Blend ``text`` into ``pixels`` (in place), centred at pixel ``(row, col)``; clipped at the borders.

    Args:
        pixels: ``(H, W, 3)`` uint8 array.
        text: The label.
        row: Pixel row of the centre (from the top).
        col: Pixel column of the centre.
        colour: RGB in [0, 1].
        size_px: Font size in pixels.
        bold: Bold face.
        halo: RGB in [0, 1] of a one-pixel outline drawn under the text (readable on any background).
    """
    mask = text_mask(text, float(size_px), bold)
    if not mask.size:
        return
    if halo is not None:
        _blend(pixels, halo_mask(text, float(size_px), bold), row, col, halo)
    _blend(pixels, mask, row, col, colour)


@functools.lru_cache(maxsize=4096)
def halo_mask(text: str, size_px: float, bold: bool = True) -> np.ndarray:
    """The mask of :func:`text_mask` grown by one pixel on every side (the outline under a label)."""
    mask = text_mask(text, size_px, bold)
    h, w = mask.shape
    grown = np.zeros((h + 2, w + 2), dtype=np.float32)
    for dy in range(3):
        for dx in range(3):
            np.maximum(grown[dy : dy + h, dx : dx + w], mask, out=grown[dy : dy + h, dx : dx + w])
    grown = np.minimum(1.0, grown * 1.5)
    grown.setflags(write=False)
    return grown


def _blend(
    pixels: np.ndarray,
    mask: np.ndarray,
    row: float,
    col: float,
    colour: tuple[float, float, float] | np.ndarray,
) -> None:
    """Blend ``colour`` through ``mask`` into ``pixels``, the mask centred at ``(row, col)``."""
    h, w = mask.shape
    top, left = int(round(row - h / 2.0)), int(round(col - w / 2.0))
    r0, c0 = max(0, top), max(0, left)
    r1, c1 = min(pixels.shape[0], top + h), min(pixels.shape[1], left + w)
    if r1 <= r0 or c1 <= c0:
        return
    alpha = mask[r0 - top : r1 - top, c0 - left : c1 - left, None]
    region = pixels[r0:r1, c0:c1].astype(np.float32)
    ink = np.asarray(colour, dtype=np.float32).reshape(1, 1, 3) * 255.0
    pixels[r0:r1, c0:c1] = np.round(region * (1.0 - alpha) + ink * alpha).astype(np.uint8)


def ink_for(fill: tuple[float, float, float] | np.ndarray) -> tuple[float, float, float]:
    """Black or white, whichever reads better on a background of colour ``fill`` (RGB in [0, 1])."""
    r, g, b = (float(v) for v in np.asarray(fill)[:3])
    luminance = 0.299 * r + 0.587 * g + 0.114 * b
    return (0.0, 0.0, 0.0) if luminance > 0.6 else (1.0, 1.0, 1.0)
