"""Shaded-relief close-ups of `skin_micro.micro_detail`, to eyeball pores and fine lines.

    .venv/bin/python scripts/preview/preview_skin_micro.py [--out /tmp/micro_preview] [--size 2048] [--seed 3]

Writes cheek.png and nose.png (a 20 mm crop, each pixel shown 3 x 3) for ages 25 and 70 side by side,
Lambert-lit from the upper left at the true slope times --exaggerate.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from semm_model.io import png
from semm_model.maps.detail_maps import MM_PER_MODEL_UNIT
from semm_model.maps.regions import MM_PER_PX, SIZE
from semm_model.maps.skin_micro import micro_detail

CROPS = {"cheek": (135, 62), "nose": (100, 127.7), "forehead": (30, 128)}  # centres, 256 px frame


def shade(height_mm: np.ndarray, mm_px: float, exaggerate: float) -> np.ndarray:
    """uint8 Lambert shading of a height field (mm) lit from the upper left."""
    gy, gx = np.gradient(height_mm * exaggerate / mm_px)
    n = np.stack([-gx, gy, np.ones_like(gx)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    light = np.array([-0.55, 0.55, 0.63])
    return (np.clip(0.12 + 0.88 * (n @ (light / np.linalg.norm(light))), 0, 1) * 255).astype(np.uint8)


def main() -> None:
    """Render the crops for two ages and write one PNG per region."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="/tmp/micro_preview")
    ap.add_argument("--size", type=int, default=2048)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--crop-mm", type=float, default=20.0)
    ap.add_argument("--exaggerate", type=float, default=1.0)
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    mm_px = MM_PER_PX * SIZE / args.size
    maps = {age: micro_detail(args.seed, args.size, age) * MM_PER_MODEL_UNIT for age in (25, 70)}
    half = int(args.crop_mm / mm_px / 2)
    for name, (r, c) in CROPS.items():
        r, c = int(r * args.size / SIZE), int(c * args.size / SIZE)
        tiles = [shade(m[r - half:r + half, c - half:c + half], mm_px, args.exaggerate) for m in maps.values()]
        tiles = [np.repeat(np.repeat(t, 3, 0), 3, 1) for t in tiles]
        gap = np.full((tiles[0].shape[0], 12), 255, np.uint8)
        (out / f"{name}.png").write_bytes(png.encode(np.concatenate([tiles[0], gap, tiles[1]], 1)))
        print(out / f"{name}.png")


if __name__ == "__main__":
    main()
