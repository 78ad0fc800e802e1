"""Map files: 16-bit PNG and EXR displacement maps, identity images and line-map images read and written
(atomically), image headers read before decoding, and file hashes. The maps' conventions are `detail_maps`."""

from __future__ import annotations

import contextlib
import hashlib
import os
import struct
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import OpenEXR

from . import png
from ..maps.detail_maps import (LINE_WEIGHT_SCALE, MAP_SIZE, MAP_SIZES, PNG_NEUTRAL, check_line_map, check_map, check_shape,
                          from_png16, to_png16)
from ..errors import DetailMapError
from ..maps.line_maps import lines_from_gray

EXR_MAX_BYTES = 1 << 28  # an EXR's channels, decoded as float32, may take at most 256 MiB (RGBA at 4096)


def image_shape(path: str | os.PathLike, max_bytes: int = EXR_MAX_BYTES) -> tuple[int, int]:
    """(height, width) of a PNG or EXR file from its header alone (IHDR, dataWindow), so a wrong size costs no
    decoding; DetailMapError for an unreadable header, or an EXR whose channels in all its parts would take
    more than `max_bytes` as float32."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(24)
        if head.startswith(png.SIGNATURE):
            if head[12:16] != b"IHDR":
                raise ValueError("no IHDR")
            width, height = struct.unpack(">II", head[16:24])
            return height, width
        with OpenEXR.File(str(path), header_only=True) as f:  # (its headers empty once it is closed)
            windows = [(part.header["dataWindow"], len(part.header["channels"])) for part in f.parts]
        shapes = [(int(high[0]) - int(low[0]) + 1, int(high[1]) - int(low[1]) + 1) for (low, high), _ in windows]
        samples = sum(w * h * n for (w, h), (_, n) in zip(shapes, windows))
    except (OSError, RuntimeError, ValueError, KeyError, TypeError, struct.error):
        raise DetailMapError(f"{path}: not a readable PNG or EXR image (truncated or another format?)") from None
    if not shapes or min(min(s) for s in shapes) <= 0:
        raise DetailMapError(f"{path}: its EXR header gives it no pixels; choose a map with some")
    if 4 * samples > max_bytes:
        raise DetailMapError(f"{path}: its {shapes[0][0]} x {shapes[0][1]} pixels would take "
                             f"{4 * samples / 2**20:.0f} MiB to read, more than the {max_bytes / 2**20:g} MiB a "
                             f"map may take; resample it to at most {MAP_SIZES[-1]} x {MAP_SIZES[-1]}")
    return shapes[0][1], shapes[0][0]


def _require_file(path: Path, what: str) -> Path:
    path = Path(path)
    if not path.is_file():
        raise DetailMapError(f"{what} not found: {path}")
    return path


def read_png16(path: str | os.PathLike, size: int | None = MAP_SIZE) -> np.ndarray:
    """Read a 16-bit greyscale PNG displacement map (neutral 32768) into model units (`check_map`'s `size`)."""

    path = _require_file(Path(path), "displacement map")
    check_shape(image_shape(path), str(path), size)
    try:
        raw = png.decode(path.read_bytes(), str(path))
    except DetailMapError as exc:
        raise DetailMapError(f"{exc}: not a readable PNG image (truncated or another format?)") from None
    if raw.dtype != np.uint16:
        raise DetailMapError(
            f"{path}: is {raw.dtype} but displacement maps are 16-bit PNG (neutral 32768); "
            "an 8-bit image has too little depth for wrinkles"
        )
    if raw.ndim == 3:
        if not (raw[..., :1] == raw[..., :3]).all():
            raise DetailMapError(f"{path}: has colour channels; a displacement map is greyscale")
        raw = raw[..., 0]
    return check_map((raw.astype(np.float32) - PNG_NEUTRAL) / PNG_NEUTRAL, str(path), size)


def write_png16(path: str | os.PathLike, displacement) -> None:
    """Write model units to a 16-bit PNG (neutral 32768), clipping to the PNG range; atomic; any MAP_SIZES."""

    atomic_write(Path(path), png.encode(to_png16(check_map(displacement, size=None)), level=1, up=True))


def read_exr(path: str | os.PathLike, size: int | None = MAP_SIZE) -> np.ndarray:
    """Read a single-channel (or first channel of an RGB) EXR displacement map in model units."""

    path = _require_file(Path(path), "displacement map")
    check_shape(image_shape(path), str(path), size)
    try:
        with OpenEXR.File(str(path)) as f:
            channels = f.channels()
            for name in ("Y", "R", "displacement", *channels.keys()):
                if name in channels:
                    pixels = np.array(channels[name].pixels)
                    break
    except Exception as exc:
        raise DetailMapError(f"{path}: not a readable EXR file ({exc})") from None
    if pixels.ndim == 3:  # interleaved RGB(A) channel
        pixels = pixels[..., 0]
    return check_map(pixels, str(path), size)


def write_exr(path: str | os.PathLike, displacement, channel: str = "Y") -> None:
    """Write model units to a float32 single-channel EXR (ZIP compressed); atomic; any MAP_SIZES."""
    write_exr_channels(path, {channel: check_map(displacement, size=None)})


def write_exr_channels(path: str | os.PathLike, channels: dict[str, np.ndarray], half: bool = False,
                       compression=OpenEXR.ZIP_COMPRESSION) -> None:
    """Write image channels of any size (`"RGB"` may be H x W x 3) to an EXR (ZIP-compressed, or another
    lossless `compression`), float32 or `half` floats; atomic."""

    header = {"compression": compression, "type": OpenEXR.scanlineimage}
    data = {k: np.ascontiguousarray(v, np.float16 if half else np.float32) for k, v in channels.items()}
    with atomic_path(Path(path), suffix=".exr") as tmp, OpenEXR.File(header, data) as f:
        f.write(tmp)


def read_map(path: str | os.PathLike, size: int | None = MAP_SIZE) -> np.ndarray:
    """Read a displacement map by extension: .png (16-bit) or .exr; `size` as `check_map`'s (None: any)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".png":
        return read_png16(path, size)
    if suffix == ".exr":
        return read_exr(path, size)
    raise DetailMapError(f"{path}: unknown displacement map format {suffix!r}; use .png (16-bit) or .exr")


def write_map(path: str | os.PathLike, displacement) -> None:
    """Write a displacement map by extension: .png (16-bit) or .exr."""
    suffix = Path(path).suffix.lower()
    if suffix == ".png":
        write_png16(path, displacement)
    elif suffix == ".exr":
        write_exr(path, displacement)
    else:
        raise DetailMapError(f"{path}: unknown displacement map format {suffix!r}; use .png or .exr")


def identity_png(detail: np.ndarray, line_weight: np.ndarray) -> bytes:
    """A face's identity image: a 16-bit RGB PNG, R its map, G its line weight / LINE_WEIGHT_SCALE (what a
    shader composing frames reads, `change_model.compose`), B 0. The map comes checked (an identity's)."""
    d = np.asarray(detail, np.float32)
    rgb = np.zeros(d.shape + (3,), np.uint16)
    rgb[..., 0], rgb[..., 1] = to_png16(d), to_png16(np.asarray(line_weight) / LINE_WEIGHT_SCALE)
    return png.encode(rgb, level=1, up=True)


def read_identity_png(path: str | os.PathLike, size: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(map, line weight) from an identity image written by `identity_png`, `size` square (None: any of
    MAP_SIZES), checked from its header before it is decoded."""
    path = _require_file(Path(path), "identity image")
    check_shape(image_shape(path), str(path), size)
    raw = png.decode(path.read_bytes(), str(path))
    if raw.dtype != np.uint16 or raw.ndim != 3:
        raise DetailMapError(f"{path}: not an identity image (a 16-bit RGB PNG)")
    return check_map(from_png16(raw[..., 0]), str(path), size), from_png16(raw[..., 1]) * LINE_WEIGHT_SCALE


def read_line_image(path: str | os.PathLike, exact: bool = False) -> np.ndarray:
    """A line-map PNG file as a bool (256, 256) line map: a painted image (any size, grey or colour, white lines
    on black: `line_maps.lines_from_gray`), or with `exact` a mask as stored (256 x 256, lines any non-zero
    pixel: FaceScape's masks). The one reader of line-map files."""
    path = _require_file(Path(path), "line map" if exact else "line-map image")
    if exact:
        raw = png.decode(path.read_bytes(), str(path))
        if raw.ndim == 3:
            raw = raw[..., :3].max(axis=-1)
        return check_line_map(raw > 0, str(path))
    try:
        return lines_from_gray(png.decode(path.read_bytes(), str(path)))
    except DetailMapError as exc:
        raise DetailMapError(f"{exc}; save the line map as a PNG") from None


def file_sha256(path: str | os.PathLike) -> str:
    """The SHA-256 of a file, read a MiB at a time (model files are checked against it when loaded)."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def honour_umask(path: str | os.PathLike) -> None:
    """Give a file the mode a plain `open` would (0666 less the umask): `mkstemp` makes it 0600, which a
    render node running as another user cannot read."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


@contextlib.contextmanager
def atomic_path(path: Path, suffix: str = "") -> Iterator[str]:
    """A temporary file beside `path` for the block to write; renamed onto `path` when the block ends (removed
    if it fails), so readers never see half a file. The one atomic writer: `atomic_write` and the EXR writer."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    os.close(fd)
    try:
        yield tmp
        honour_umask(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write(path: Path, data: bytes) -> None:
    """Write bytes to a temporary file beside `path`, then rename, so readers never see half a file."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(data)
