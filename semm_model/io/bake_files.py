"""Baked image sequences on disk: frame file names, atomic writes, resuming, tangent-space normal maps.

Two layouts: full frames at the face's detail size (`semm_disp_0001.exr`, half-float EXR or 16-bit PNG, with
`semm_normal_0001.*` beside them), or *layered*, for a farm: the face's identity image once
(`semm_identity.png`, R map and G line weight, 16-bit) and the change's three 256 x 256 fields per frame
(`semm_fields_0001.exr`), which a material composes as the live rig does (`change_model.compose`).

Plain Python (no bpy). Every file is written to a temporary name and renamed, so a file with the final name
is always complete. A manifest beside the frames (`semm_bake.json`) records a digest of the inputs that
made each frame (model, identity, expression, age, settings), so a resumed bake skips exactly the frames
that are readable and still current, and redoes stale, missing or unreadable ones. A bake holds the folder
(`BakeFolder`): a second bake into it is refused, and only this tool's own temporaries are ever deleted.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import OpenEXR

from . import png
from ..maps.detail_maps import MAP_SIZE, MM_PER_MODEL_UNIT, check_map, frame_mm
from ..errors import InputError, SEMMError
from .map_files import atomic_write, identity_png, image_shape, read_map, write_exr_channels, write_map
from ..input_checks import FRAME_LIMIT

FORMATS = {"OPEN_EXR": ".exr", "PNG16": ".png"}
DISPLACEMENT_PREFIX = "semm_disp_"
NORMAL_PREFIX = "semm_normal_"
FIELDS_PREFIX = "semm_fields_"
IDENTITY_FILE = "semm_identity.png"
MANIFEST = "semm_bake.json"
LOCK = ".semm_bake.lock"
MAX_FRAMES = 100_000  # per bake: --end 1000000 is a typo far more often than a shot
MANIFEST_SAVE_SECONDS = 2.0  # the manifest is saved at most this often while baking (and at the end)
# the temporaries `atomic_write` and `write_exr_channels` leave when a bake is killed, and nothing else
_TEMPORARY = re.compile(r"\.(?:(?:semm_disp_|semm_normal_|semm_fields_)-?\d+\.(?:exr|png)|semm_identity\.png|semm_bake\.json"
                        r"|semm_write_test)\.[a-z0-9_]{8}(?:\.exr)?")


class BakeFolderError(InputError):
    """The bake folder cannot be used: another bake holds it, or a link stands where the bake writes."""


def frame_path(directory: str | os.PathLike, frame: int, file_format: str, normal: bool = False,
               fields: bool = False) -> Path:
    """`DIR/semm_disp_0001.exr` (Blender reads a sequence from the number at the end of the name); a layered
    bake's fields are always EXR."""
    if fields:
        return Path(directory) / f"{FIELDS_PREFIX}{frame:04d}.exr"
    prefix = NORMAL_PREFIX if normal else DISPLACEMENT_PREFIX
    return Path(directory) / f"{prefix}{frame:04d}{FORMATS[file_format]}"


def inputs_digest(*inputs) -> str:
    """A short hex digest of a frame's inputs (anything with a stable repr)."""
    return hashlib.blake2b(repr(inputs).encode(), digest_size=12).hexdigest()


def readable(path: Path, size: int | None = None) -> bool:
    """Whether a baked file exists, is `size` square (from its header, so a wrong or huge one costs no
    decoding; None: any) and decodes (a zero-byte or truncated file does not)."""
    if not path.is_file() or path.stat().st_size == 0:
        return False
    try:
        if size is not None and image_shape(path) != (size, size):
            return False
        if path.name.startswith(DISPLACEMENT_PREFIX):
            read_map(path, size=size)
        elif path.suffix == ".exr":
            with OpenEXR.File(str(path)) as f:
                f.channels()
        else:
            png.decode(path.read_bytes(), str(path))
    except (SEMMError, OSError, RuntimeError, ValueError):
        return False
    return True


class BakeManifest:
    """The digest of the inputs that made each baked frame, read from and written to `DIR/semm_bake.json`.
    Saved every MANIFEST_SAVE_SECONDS and by `save` (a 100k-frame manifest costs tens of ms to write): a
    frame whose entry a kill lost is only redone."""

    def __init__(self, directory: str | os.PathLike):
        self.path = Path(directory) / MANIFEST
        self._saved = time.monotonic()
        self._dirty = False
        try:
            self.frames: dict[str, str] = {str(k): str(v) for k, v in
                                           dict(json.loads(self.path.read_text())["frames"]).items()}
        except (OSError, ValueError, KeyError, TypeError, AttributeError):  # none yet, or unreadable: all redone
            self.frames = {}

    def is_current(self, frame: int, digest: str, file_format: str, normals: bool, layered: bool = False,
                   size: int = MAP_SIZE) -> bool:
        """True when the frame's files were made from exactly these inputs, are the bake's size (`size` square,
        a layered bake's fields 256) and decode; a frame of another size is redone."""
        paths = [frame_path(self.path.parent, frame, file_format, fields=layered)]
        if normals and not layered:
            paths.append(frame_path(self.path.parent, frame, file_format, normal=True))
        size = MAP_SIZE if layered else size
        return self.frames.get(str(frame)) == digest and all(readable(p, size) for p in paths)

    def record(self, frame: int, digest: str) -> None:
        """Note a frame as made from `digest`; saved when MANIFEST_SAVE_SECONDS have passed since the last save."""
        self.frames[str(frame)] = digest
        self._dirty = True
        if time.monotonic() - self._saved >= MANIFEST_SAVE_SECONDS:
            self.save()

    def save(self) -> None:
        """Write the manifest now if anything changed (atomically, so a kill keeps it whole)."""
        if self._dirty:
            atomic_write(self.path, json.dumps({"version": 1, "frames": self.frames}, indent=0).encode())
            self._dirty, self._saved = False, time.monotonic()


def remove_stale_temporaries(directory: str | os.PathLike) -> list[Path]:
    """Delete the temporary files a killed bake left (`.semm_disp_0004.exr.x1b2.exr` and the like): only
    regular files named as this tool names its temporaries. Call it only while holding the folder
    (`BakeFolder`), so no other bake's files in flight are among them."""
    stale = []
    with os.scandir(directory) as entries:
        for entry in entries:
            if _TEMPORARY.fullmatch(entry.name) and entry.is_file(follow_symlinks=False):
                stale.append(Path(entry.path))
    for p in stale:
        p.unlink()
    return stale


class BakeFolder:
    """Hold a bake folder for one bake (a context manager): creates it, proves it writable without following
    links, and takes `DIR/.semm_bake.lock`, an OS lock the system drops when the process dies (kill -9
    included). A second bake (or engine export: `what`) into the same folder, from this or another process,
    is refused."""

    def __init__(self, directory: str | os.PathLike, what: str = "bake"):
        self.path = check_writable(directory, what)
        self.what = what
        self._fd = None

    def __enter__(self) -> "BakeFolder":
        lock = self.path / LOCK
        for _ in range(3):  # the lock file may be removed by the bake before us between open and lock
            try:
                fd = os.open(lock, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o644)
            except OSError as exc:
                if os.path.islink(lock):
                    raise BakeFolderError(f"{lock} is a link, not this tool's lock file; remove it and "
                                          f"{self.what} again") from None
                raise OSError(f"cannot write to the {self.what} folder {self.path}: {exc.strerror or exc}") from None
            if not _try_lock(fd):
                try:  # what the holder wrote there (Windows' byte lock refuses the read: a bake, then)
                    holder = "engine export" if b"engine export" in os.read(fd, 64) else "bake"
                except OSError:
                    holder = "bake"
                os.close(fd)
                raise BakeFolderError(f"another {holder} is writing into {self.path}; wait for it to finish or "
                                      f"{self.what} into another folder")
            try:
                current = os.stat(lock, follow_symlinks=False).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                current = False
            if current:
                self._fd = fd
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()} {self.what}\n".encode())
                return self
            os.close(fd)
        raise BakeFolderError(f"the bake folder {self.path} keeps changing under this bake; try again")

    def __exit__(self, *exc) -> None:
        if self._fd is not None:  # remove the lock file, then drop the lock (a bake that opened it meanwhile
            try:                  # finds it gone and tries again)
                os.unlink(self.path / LOCK)
            except OSError:
                pass
            os.close(self._fd)
            self._fd = None


def _try_lock(fd: int) -> bool:
    """An exclusive, non-blocking lock on an open file: flock (POSIX), or msvcrt's byte lock (Windows)."""
    try:
        import fcntl
    except ImportError:  # Windows
        import msvcrt
        try:
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
        except OSError:
            return False
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    return True


def check_frame_range(frame_start: int, frame_end: int, bytes_per_frame: int, directory: Path) -> int:
    """The number of frames from `frame_start` to `frame_end`; an error, before anything is written, for a
    range Blender cannot play, more than MAX_FRAMES, or more frames than the disk has room for."""
    for name, frame in (("start", frame_start), ("end", frame_end)):
        if not -FRAME_LIMIT <= frame <= FRAME_LIMIT:
            raise InputError(f"the {name} frame {frame} is outside Blender's frames "
                             f"(-{FRAME_LIMIT} to {FRAME_LIMIT}); bake a shorter range")
    if frame_end < frame_start:
        raise InputError(f"the end frame {frame_end} is before the start frame {frame_start}")
    count = frame_end - frame_start + 1
    if count > MAX_FRAMES:
        raise InputError(f"{count} frames is more than one bake takes ({MAX_FRAMES}, over an hour of film at "
                         "24 fps); bake the range in parts (each resumes and skips finished frames)")
    free = shutil.disk_usage(directory).free
    if count * bytes_per_frame > free:
        raise InputError(f"{count} frames need about {count * bytes_per_frame / 2**30:.1f} GiB, but {directory} "
                         f"has {free / 2**30:.1f} GiB free; bake a shorter range or free some space")
    return count


NORMAL_BLOCK_ROWS = 64  # rows a normal map is computed in at a time: a block's float32 scratch stays in cache
NORMAL_EXR_COMPRESSION = OpenEXR.PIZ_COMPRESSION  # lossless; half the time of ZIP on a 2048 normal map, no larger
NORMAL_ENCODINGS = (np.float32, np.float16, np.uint16)  # [0, 1] floats, half floats (EXR), rint(65535 x) (PNG)


def normal_map(displacement: np.ndarray, depth_mm: float = MM_PER_MODEL_UNIT, dtype=np.float32) -> np.ndarray:
    """Tangent-space normal map (N, N, 3) in [0, 1] (OpenGL convention, +Y up) of a displacement map (any
    MAP_SIZES) in model units shown `depth_mm` millimetres deep per unit, on an adult face (`frame_mm`
    across): in millimetres on both axes, so the normals are the same on any head and at any size. `dtype`
    (NORMAL_ENCODINGS): float32, or straight into what a file stores (float16 for EXR, uint16 `rint(65535 n)`
    for PNG). Central differences as `np.gradient`'s, in float32 throughout, NORMAL_BLOCK_ROWS rows at a time:
    the same values as `np.gradient` and `np.linalg.norm` over whole arrays give, at a fifth of the time."""
    dtype = np.dtype(dtype)
    if dtype not in NORMAL_ENCODINGS:
        raise InputError(f"a normal map is stored as float32, float16 or uint16, not {dtype}")
    disp = np.asarray(displacement, np.float32)  # a frame of the model's: checked
    rows, cols = disp.shape
    if rows < 2 or cols < 2:
        raise InputError(f"a normal map needs a displacement map of at least 2 x 2 pixels, not {rows} x {cols}")
    depth, step = np.float32(depth_mm), np.float32(frame_mm() / rows)
    twice = np.float32(2.0 * step)
    out = np.empty((rows, cols, 3), dtype)
    block = min(NORMAL_BLOCK_ROWS, rows)
    height = np.empty((block + 2, cols), np.float32)
    dx, dy, norm, tmp = (np.empty((block, cols), np.float32) for _ in range(4))
    for r0 in range(0, rows, block):
        r1 = min(r0 + block, rows)
        n = r1 - r0
        lo, hi = max(r0 - 1, 0), min(r1 + 1, rows)  # the block and a row either side, where there is one
        h = height[:hi - lo]
        np.multiply(disp[lo:hi], depth, out=h)
        h_rows = h[r0 - lo:r0 - lo + n]
        gx, gy, nrm, t = dx[:n], dy[:n], norm[:n], tmp[:n]
        np.subtract(h_rows[:, 2:], h_rows[:, :-2], out=gx[:, 1:-1])  # along a row: +u is +column
        np.divide(gx[:, 1:-1], twice, out=gx[:, 1:-1])
        np.subtract(h_rows[:, 1], h_rows[:, 0], out=gx[:, 0])
        np.subtract(h_rows[:, -1], h_rows[:, -2], out=gx[:, -1])
        np.divide(gx[:, 0], step, out=gx[:, 0])
        np.divide(gx[:, -1], step, out=gx[:, -1])
        first = 1 if r0 == 0 else 0  # the map's top and bottom rows: one-sided differences
        last = n - 1 if r1 == rows else n
        below, above = h[r0 - lo + first + 1:r0 - lo + last + 1], h[r0 - lo + first - 1:r0 - lo + last - 1]
        np.subtract(below, above, out=gy[first:last])  # rows grow downwards: +v is -row
        np.divide(gy[first:last], twice, out=gy[first:last])
        if first:
            np.divide(np.subtract(h[1], h[0], out=gy[0]), step, out=gy[0])
        if last < n:
            np.divide(np.subtract(h[-1], h[-2], out=gy[-1]), step, out=gy[-1])
        np.multiply(gx, gx, out=nrm)  # |(-dx, dy, 1)|, summed in the order np.linalg.norm sums it
        np.add(nrm, np.multiply(gy, gy, out=t), out=nrm)
        np.add(nrm, np.float32(1), out=nrm)
        np.sqrt(nrm, out=nrm)
        for channel, value, sign in ((0, gx, -1), (1, gy, 1), (2, None, 1)):
            if value is None:
                np.divide(np.float32(1), nrm, out=t)
            else:
                np.divide(value, nrm, out=t)
            np.multiply(t, np.float32(0.5), out=t)  # n / 2 + 1 / 2 (exact: -x / 2 + 1 / 2 is 1 / 2 - x / 2)
            (np.subtract if sign < 0 else np.add)(np.float32(0.5), t, out=t)
            if dtype == np.uint16:
                np.rint(np.multiply(t, np.float32(65535), out=t), out=t)
            np.copyto(out[r0:r1, :, channel], t, casting="unsafe")
    return out


def write_frame(directory, frame: int, displacement: np.ndarray, file_format: str,
                normals: bool = False, depth_mm: float = MM_PER_MODEL_UNIT) -> list[Path]:
    """Write one frame's displacement (model units) and optionally its normal map; returns the paths."""
    if file_format not in FORMATS:
        raise InputError(f"unknown bake format {file_format!r}; use one of {sorted(FORMATS)}")
    path = frame_path(directory, frame, file_format)
    if file_format == "PNG16":
        write_map(path, displacement)  # atomic
    else:  # half floats: 1e-4 model units (0.3 um) near a deep wrinkle, half the disk of float32
        write_exr_channels(path, {"Y": check_map(displacement, size=None)}, half=True)
    written = [path]
    if normals:
        n_path = frame_path(directory, frame, file_format, normal=True)
        write_normal_map(n_path, displacement, file_format, depth_mm)
        written.append(n_path)
    return written


def write_fields(directory, frame: int, fields: np.ndarray) -> Path:
    """A layered bake's frame: the change's three fields (3, 256, 256) as a half-float RGB EXR; atomic."""
    path = frame_path(directory, frame, "OPEN_EXR", fields=True)
    write_exr_channels(path, {"RGB": np.asarray(fields, np.float32).transpose(1, 2, 0)}, half=True)
    return path


def write_identity(directory, detail: np.ndarray, line_weight: np.ndarray) -> Path:
    """A layered bake's identity image (`map_files.identity_png`), written once; atomic."""
    path = Path(directory) / IDENTITY_FILE
    atomic_write(path, identity_png(detail, line_weight))
    return path


def write_normal_map(path: Path, displacement: np.ndarray, file_format: str,
                     depth_mm: float = MM_PER_MODEL_UNIT) -> None:
    """A frame's normal map (`normal_map`) as a 16-bit RGB PNG (zlib level 1, Up filter, run-length matches)
    or a half-float RGB EXR (NORMAL_EXR_COMPRESSION), encoded as it is computed; atomic."""
    if file_format == "PNG16":
        atomic_write(path, png.encode(normal_map(displacement, depth_mm, np.uint16), level=1, up=True, rle=True))
        return
    write_exr_channels(path, {"RGB": normal_map(displacement, depth_mm, np.float16)}, half=True,
                       compression=NORMAL_EXR_COMPRESSION)


def check_writable(directory: str | os.PathLike, what: str = "bake") -> Path:
    """Create the bake (or `what`) folder if needed and prove it writable (with a new file of a fresh random
    name, so no user's file or link is touched); raise OSError saying which folder failed."""
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=directory, prefix=".semm_write_test.")  # O_EXCL: never follows a link
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OSError(f"cannot write to the {what} folder {directory}: {exc.strerror or exc}") from None
    return directory


def frame_bytes(file_format: str, normals: bool, size: int = MAP_SIZE, layered: bool = False) -> int:
    """An upper bound of one baked frame's size on disk (uncompressed half-float EXR or 16-bit PNG): a
    `size` square map (and its normals), or for a layered bake three 256 x 256 fields."""
    if layered:
        return MAP_SIZE * MAP_SIZE * 3 * 2
    return size * size * 2 * (4 if normals else 1)
