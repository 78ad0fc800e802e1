"""Hostile-file helpers for tests: a valid EXR of zeros at any size in a few hundred kB, and a call run in a
child process whose address space is capped, so a reader that decodes it whole fails the test, not the host."""

import os
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np


def exr_of_zeros(path: Path, width: int, height: int, channels: str = "Y") -> Path:
    """Write a half-float, ZIP-compressed scanline EXR of zeros (`channels` one letter each), built by hand:
    OpenEXR's writer would need the whole image in memory."""
    def attribute(name, kind, value):
        return name.encode() + b"\0" + kind.encode() + b"\0" + struct.pack("<i", len(value)) + value
    chlist = b"".join(c.encode() + b"\0" + struct.pack("<iB3xii", 1, 0, 1, 1) for c in sorted(channels)) + b"\0"
    box = struct.pack("<4i", 0, 0, width - 1, height - 1)
    header = (b"\x76\x2f\x31\x01" + struct.pack("<i", 2) + attribute("channels", "chlist", chlist)
              + attribute("compression", "compression", b"\x03") + attribute("dataWindow", "box2i", box)
              + attribute("displayWindow", "box2i", box) + attribute("lineOrder", "lineOrder", b"\0")
              + attribute("pixelAspectRatio", "float", struct.pack("<f", 1))
              + attribute("screenWindowCenter", "v2f", struct.pack("<2f", 0, 0))
              + attribute("screenWindowWidth", "float", struct.pack("<f", 1)) + b"\0")
    rows = [min(16, height - y) for y in range(0, height, 16)]  # ZIP packs 16 scanlines a chunk
    # zeros after ZIP's predictor (each byte the difference from the one before, plus 128)
    packed = {n: zlib.compress(b"\0" + b"\x80" * (n * width * 2 * len(channels) - 1), 9) for n in set(rows)}
    chunks = [struct.pack("<ii", 16 * i, len(packed[n])) + packed[n] for i, n in enumerate(rows)]
    at = len(header) + 8 * len(rows) + np.cumsum([0] + [len(c) for c in chunks[:-1]])
    offsets = struct.pack(f"<{len(rows)}Q", *map(int, at))
    body = b"".join(chunks)
    Path(path).write_bytes(header + offsets + body)
    return Path(path)


def run_capped(code: str, limit: int = 1 << 30) -> subprocess.CompletedProcess:
    """Run Python `code` in a child process (in this checkout) limited to `limit` bytes of address space; its
    output comes back."""
    prelude = f"import resource; resource.setrlimit(resource.RLIMIT_AS, ({limit}, {limit}))\n"
    return subprocess.run([sys.executable, "-c", prelude + code], capture_output=True, text=True, timeout=60,
                          cwd=Path(__file__).resolve().parents[1], env={**os.environ, "OMP_NUM_THREADS": "1"})
