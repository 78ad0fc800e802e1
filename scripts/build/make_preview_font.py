"""Write `semm_model/io/preview_font.png`, the glyphs `preview.grid` captions with: printable ASCII in OpenCV's
Hershey Simplex (public domain) at scale 0.4, anti-aliased, one cell of CELL_W x CELL_H a glyph.

    .venv/bin/python scripts/build/make_preview_font.py

A row of the PNG is a glyph's coverage (0 to 255); the last row holds each glyph's advance in tenths of a pixel. Made
once with OpenCV so the runtime draws the same captions with numpy alone.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from semm_model.io import png  # noqa: E402
from semm_model.io.preview import BASELINE, CELL_H, CELL_W, FIRST, FONT_FILE, LAST  # noqa: E402


def main() -> int:
    chars = [chr(c) for c in range(FIRST, LAST + 1)]
    sheet = np.zeros((CELL_H + 1, CELL_W * len(chars)), np.uint8)
    for k, ch in enumerate(chars):
        canvas = np.full((CELL_H, CELL_W), 255, np.uint8)
        cv2.putText(canvas, ch, (0, BASELINE), cv2.FONT_HERSHEY_SIMPLEX, 0.4, 0, 1, cv2.LINE_AA)
        sheet[:CELL_H, k * CELL_W:(k + 1) * CELL_W] = 255 - canvas
        (width, _), _ = cv2.getTextSize(ch * 20, cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)  # one glyph's is padded
        sheet[CELL_H, k * CELL_W] = round(10 * width / 20)
    FONT_FILE.write_bytes(png.encode(sheet, level=9))
    print(f"wrote {FONT_FILE} ({FONT_FILE.stat().st_size} bytes, {len(chars)} glyphs)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
