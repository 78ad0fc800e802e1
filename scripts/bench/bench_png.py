"""Benchmark `png.decode` on files whose rows use one filter each (or a random mix): seconds, the median of
`--runs`, with the machine and the commit printed.

    .venv/bin/python scripts/bench/bench_png.py [--size 2048] [--runs 5] [--cases rgb16-paeth,rgb16-average]

Target (issue 23): a 2048 x 2048 RGB 16-bit Paeth PNG well under 1 s, single-threaded (OMP_NUM_THREADS=1).
The files are built here with numpy (every row filtered with its filter against the true pixels), inflated
and unfiltered by png.decode; the decoded pixels are checked against the image.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from semm_model.io import png  # noqa: E402

FILTERS = {"none": 0, "sub": 1, "up": 2, "average": 3, "paeth": 4}
CHANNELS = {"grey": 1, "ga": 2, "rgb": 3, "rgba": 4}


def filtered(rows: np.ndarray, step: int, kinds: np.ndarray) -> np.ndarray:
    """Byte rows (H, N) PNG-filtered with filter kinds[r] on row r, plus the filter byte: (H, N + 1)."""
    cur = rows.astype(np.int16)
    up = np.zeros_like(cur)
    up[1:] = cur[:-1]
    left = np.zeros_like(cur)
    left[:, step:] = cur[:, :-step]
    corner = np.zeros_like(cur)
    corner[:, step:] = up[:, :-step]
    pa, pb, pc = np.abs(up - corner), np.abs(left - corner), np.abs(left + up - 2 * corner)
    paeth = np.where((pa <= pb) & (pa <= pc), left, np.where(pb <= pc, up, corner))
    preds = np.stack([np.zeros_like(cur), left, up, (left + up) >> 1, paeth])
    pred = preds[kinds, np.arange(len(rows))]
    return np.concatenate([kinds[:, None].astype(np.uint8), ((cur - pred) & 255).astype(np.uint8)], axis=1)


def png_file(image: np.ndarray, kinds: np.ndarray) -> bytes:
    h, w = image.shape[:2]
    channels = 1 if image.ndim == 2 else image.shape[2]
    depth = 8 * image.dtype.itemsize
    rows = image.astype(f">u{image.dtype.itemsize}").reshape(h, -1).view(np.uint8)
    raw = filtered(rows, channels * image.dtype.itemsize, kinds).tobytes()

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    header = struct.pack(">IIBBBBB", w, h, depth, {1: 0, 2: 4, 3: 2, 4: 6}[channels], 0, 0, 0)
    return png.SIGNATURE + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 1)) + chunk(b"IEND", b"")


def case(name: str, size: int) -> tuple[np.ndarray, bytes]:
    """`name` = '<grey|ga|rgb|rgba><8|16>-<filter|mixed>', e.g. rgb16-paeth: a smooth image plus noise."""
    kind, filt = name.split("-")
    colour, depth = kind.rstrip("0123456789"), int(kind[len(kind.rstrip("0123456789")):])
    rng = np.random.default_rng(1)
    y, x = np.mgrid[0:size, 0:size] / size
    top = (1 << depth) - 1
    layers = [np.sin(6 * x + 2 * c) * np.cos(4 * y - c) for c in range(CHANNELS[colour])]
    smooth = (np.stack(layers, -1) * 0.45 + 0.5) * top + rng.normal(0, top / 200, (size, size, len(layers)))
    image = np.clip(smooth, 0, top).astype(np.uint16 if depth == 16 else np.uint8).squeeze()
    kinds = rng.integers(0, 5, size) if filt == "mixed" else np.full(size, FILTERS[filt])
    return image, png_file(image, kinds)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", type=int, default=2048)
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--cases", default="rgb16-paeth,rgb16-average,rgb16-mixed,grey16-paeth,rgba8-paeth,rgb16-up,"
                                      "rgb16-sub")
    args = p.parse_args(argv)
    root = Path(__file__).resolve().parents[2]
    commit = subprocess.run(["git", "-C", str(root), "describe", "--always", "--dirty"], capture_output=True,
                            text=True).stdout.strip()
    cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")),
               platform.processor()) if Path("/proc/cpuinfo").exists() else platform.processor()
    print(f"png.decode, {args.size} x {args.size}, median of {args.runs}; commit {commit}; {cpu}; "
          f"numpy {np.__version__}, Python {platform.python_version()}")
    for name in args.cases.split(","):
        image, data = case(name, args.size)
        seconds = []
        for _ in range(args.runs):
            t = time.perf_counter()
            out = png.decode(data)
            seconds.append(time.perf_counter() - t)
        assert np.array_equal(out, image), name
        t = time.perf_counter()
        zlib.decompress(data[41:-16])  # the one IDAT chunk's data
        inflate = time.perf_counter() - t
        print(f"{name:>16}: {statistics.median(seconds):6.3f} s  (min {min(seconds):.3f}; inflating alone "
              f"{inflate:.3f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
