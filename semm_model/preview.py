"""Pictures of displacement maps for people: shaded relief and labelled grids (PNG, 8-bit)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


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
                cv2.putText(out, labels[i][j], (x + 2, y + h + 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4, 0, 1,
                            cv2.LINE_AA)
    return out


def write_png(path: str | Path, image: np.ndarray) -> Path:

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image):
        raise OSError(f"could not write {path}")
    return path
