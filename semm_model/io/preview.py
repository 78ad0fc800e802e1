"""Pictures of displacement maps for people: shaded relief and labelled grids (PNG, 8-bit), numpy alone."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from . import png
from .map_files import atomic_write

FONT_FILE = Path(__file__).with_name("preview_font.png")  # scripts/build/make_preview_font.py: Hershey Simplex, 0.4
FIRST, LAST = 32, 126  # printable ASCII; anything else is drawn as "?"
CELL_W, CELL_H, BASELINE = 14, 16, 12  # a glyph's cell, and its baseline's row in it


def shade(displacement: np.ndarray, relief: float = 40.0, light=(-0.5, 0.6, 0.62)) -> np.ndarray:
    """Lambert-shaded relief of a map (model units) as uint8 greyscale, lit from the upper left,
    so wrinkles read as creases the way they will on a render."""
    d = np.asarray(displacement, np.float32) * relief
    gy, gx = np.gradient(d)
    n = np.stack([-gx, gy, np.ones_like(d)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    lit = np.clip(n @ np.asarray(light, np.float32) / np.linalg.norm(light), 0, 1)
    return (np.clip(0.15 + 0.85 * lit, 0, 1) * 255).astype(np.uint8)


def grey(displacement: np.ndarray, span: float = 0.25) -> np.ndarray:
    """Model units as uint8 greyscale: 0 is mid-grey, +-span is white / black."""
    return (np.clip(0.5 + np.asarray(displacement) / (2 * span), 0, 1) * 255).astype(np.uint8)


@functools.lru_cache(maxsize=1)
def _font() -> tuple[np.ndarray, np.ndarray]:
    """(coverage per glyph (n, CELL_H, CELL_W) in 0..1, advance per glyph in pixels (stored in tenths))."""
    sheet = png.decode(FONT_FILE.read_bytes(), FONT_FILE.name)
    n = sheet.shape[1] // CELL_W
    glyphs = sheet[:CELL_H].reshape(CELL_H, n, CELL_W).transpose(1, 0, 2).astype(np.float32) / 255
    return glyphs, sheet[CELL_H, ::CELL_W] / 10.0


def draw_text(image: np.ndarray, text: str, x: int, baseline: int) -> None:
    """Black anti-aliased `text` on a uint8 grey image, starting at column `x` on row `baseline` (as
    `cv2.putText(image, text, (x, baseline), FONT_HERSHEY_SIMPLEX, 0.4, 0, 1, LINE_AA)`); clipped to the image."""
    glyphs, advances = _font()
    top, start = baseline - BASELINE, x
    for ch in text:
        k = ord(ch) - FIRST if FIRST <= ord(ch) <= LAST else ord("?") - FIRST
        x = round(start)
        r0, r1, c0, c1 = max(top, 0), min(top + CELL_H, image.shape[0]), max(x, 0), min(x + CELL_W, image.shape[1])
        if r0 < r1 and c0 < c1:
            cover = glyphs[k, r0 - top:r1 - top, c0 - x:c1 - x]
            region = image[r0:r1, c0:c1]
            region[:] = np.round(region * (1 - cover)).astype(np.uint8)
        start += advances[k]


def grid(tiles: list[list[np.ndarray]], labels: list[list[str]] | None = None, pad: int = 4) -> np.ndarray:
    """Rows of equally sized uint8 tiles with an optional caption under each; returns one uint8 image."""

    h, w = tiles[0][0].shape[:2]
    caption = 18 if labels else 0
    rows, cols = len(tiles), max(len(r) for r in tiles)
    out = np.full((rows * (h + caption + pad) + pad, cols * (w + pad) + pad), 255, np.uint8)
    for i, row in enumerate(tiles):
        for j, tile in enumerate(row):
            y, x = pad + i * (h + caption + pad), pad + j * (w + pad)
            out[y:y + h, x:x + w] = tile
            if labels and labels[i][j]:
                draw_text(out, labels[i][j], x + 2, y + h + 13)
    return out


def write_png(path: str | Path, image: np.ndarray) -> Path:
    """An 8-bit grey or RGB image as a PNG file, written whole or not at all."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, png.encode(np.ascontiguousarray(image)))
    return path
