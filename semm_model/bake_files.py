"""Baked image sequences on disk: frame file names, atomic writes, resuming, tangent-space normal maps.

Plain Python (no bpy). Every file is written to a temporary name and renamed, so a file with the final name
is always complete. A manifest beside the frames (`semm_bake.json`) records a digest of the inputs that
made each frame (model, identity, expression, age, settings), so a resumed bake skips exactly the frames
that are readable and still current, and redoes stale, missing or unreadable ones.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import OpenEXR

from . import png
from .canonical_frame import frame_mm
from .detail_maps import MAP_SIZE, MM_PER_MODEL_UNIT, atomic_write, check_map, read_map, write_exr_channels, write_map
from .errors import InputError, SEMMError

FORMATS = {"OPEN_EXR": ".exr", "PNG16": ".png"}
DISPLACEMENT_PREFIX = "semm_disp_"
NORMAL_PREFIX = "semm_normal_"
MANIFEST = "semm_bake.json"


def frame_path(directory: str | os.PathLike, frame: int, file_format: str, normal: bool = False) -> Path:
    """`DIR/semm_disp_0001.exr` (Blender reads a sequence from the number at the end of the name)."""
    prefix = NORMAL_PREFIX if normal else DISPLACEMENT_PREFIX
    return Path(directory) / f"{prefix}{frame:04d}{FORMATS[file_format]}"


def inputs_digest(*inputs) -> str:
    """A short hex digest of a frame's inputs (anything with a stable repr)."""
    return hashlib.blake2b(repr(inputs).encode(), digest_size=12).hexdigest()


def readable(path: Path) -> bool:
    """Whether a baked file exists and decodes (a zero-byte or truncated file does not)."""
    if not path.is_file() or path.stat().st_size == 0:
        return False
    try:
        if path.name.startswith(DISPLACEMENT_PREFIX):
            read_map(path)
        elif path.suffix == ".exr":
            with OpenEXR.File(str(path)) as f:
                f.channels()
        else:
            png.decode(path.read_bytes(), str(path))
    except (SEMMError, OSError, RuntimeError, ValueError):
        return False
    return True


class BakeManifest:
    """The digest of the inputs that made each baked frame, read from and written to `DIR/semm_bake.json`."""

    def __init__(self, directory: str | os.PathLike):
        self.path = Path(directory) / MANIFEST
        try:
            self.frames: dict[str, str] = dict(json.loads(self.path.read_text())["frames"])
        except (OSError, ValueError, KeyError, TypeError):  # none yet, or unreadable: every frame is redone
            self.frames = {}

    def is_current(self, frame: int, digest: str, file_format: str, normals: bool) -> bool:
        """True when the frame's files decode and were made from exactly these inputs."""
        paths = [frame_path(self.path.parent, frame, file_format)]
        if normals:
            paths.append(frame_path(self.path.parent, frame, file_format, normal=True))
        return self.frames.get(str(frame)) == digest and all(readable(p) for p in paths)

    def record(self, frame: int, digest: str) -> None:
        """Note a frame as made from `digest` and save the manifest (atomically, so a kill keeps it whole)."""
        self.frames[str(frame)] = digest
        atomic_write(self.path, json.dumps({"version": 1, "frames": self.frames}, indent=0).encode())


def remove_stale_temporaries(directory: str | os.PathLike) -> list[Path]:
    """Delete the temporary files a killed bake left (`.semm_disp_0004.exr.x1b2.exr` and the like)."""
    stale = [p for p in Path(directory).glob(".semm_*") if p.is_file()]
    for p in stale:
        p.unlink()
    return stale


def normal_map(displacement: np.ndarray, depth_mm: float = MM_PER_MODEL_UNIT) -> np.ndarray:
    """Tangent-space normal map (256, 256, 3) in [0, 1] (OpenGL convention, +Y up) of a displacement map
    in model units shown `depth_mm` millimetres deep per unit, on an adult face (`frame_mm` across): in
    millimetres on both axes, so the normals are the same on any head."""
    height = check_map(displacement).astype(np.float64) * depth_mm
    dy, dx = np.gradient(height, frame_mm() / MAP_SIZE)  # rows grow downwards, so +v is -row
    n = np.stack([-dx, dy, np.ones_like(height)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return (n * 0.5 + 0.5).astype(np.float32)


def write_frame(directory, frame: int, displacement: np.ndarray, file_format: str,
                normals: bool = False, depth_mm: float = MM_PER_MODEL_UNIT) -> list[Path]:
    """Write one frame's displacement (model units) and optionally its normal map; returns the paths."""
    if file_format not in FORMATS:
        raise InputError(f"unknown bake format {file_format!r}; use one of {sorted(FORMATS)}")
    path = frame_path(directory, frame, file_format)
    write_map(path, displacement)  # by extension: float32 EXR or 16-bit PNG, both atomic
    written = [path]
    if normals:
        n_path = frame_path(directory, frame, file_format, normal=True)
        _write_rgb(n_path, normal_map(displacement, depth_mm), file_format)
        written.append(n_path)
    return written


def _write_rgb(path: Path, rgb: np.ndarray, file_format: str) -> None:
    if file_format == "PNG16":
        atomic_write(path, png.encode(np.rint(rgb * 65535).astype(np.uint16)))
        return
    write_exr_channels(path, {"RGB": rgb})


def check_writable(directory: str | os.PathLike) -> Path:
    """Create the bake folder if needed and prove it writable; raise OSError saying which folder failed."""
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        probe = directory / ".semm_write_test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OSError(f"cannot write to the bake folder {directory}: {exc.strerror or exc}") from None
    return directory
