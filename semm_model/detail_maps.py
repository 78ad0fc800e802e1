"""Displacement maps in the canonical detail frame: validation and 16-bit PNG / EXR files.

Model units: d = (png16 - 32768) / 32768, positive outward along the normal. Array row 0 is the
top of the face. Every reader returns float32 in model units and every writer takes the same: the canonical
256 x 256 (what the networks see), or a face's own detail at any `MAP_SIZES` size (the identity above 256).
"""

from __future__ import annotations

import hashlib
import os
import struct
import tempfile
from pathlib import Path

import numpy as np
import OpenEXR

from . import png
from .errors import DetailMapError, InputError

MAP_SIZE = 256
MAP_SIZES = (256, 512, 1024, 2048, 4096)  # an identity's own detail: square powers of two, 256 to 4K
PNG_NEUTRAL = 32768
MM_PER_MODEL_UNIT = 3.0  # FaceScape's maps: a deep wrinkle of about 0.6 mm is about 0.2 model units
EXR_MAX_BYTES = 1 << 28  # an EXR's channels, decoded as float32, may take at most 256 MiB (RGBA at 4096)


def check_size(size: int, what: str = "a map size") -> int:
    """`size` when it is one of MAP_SIZES, else an InputError naming them."""
    if size not in MAP_SIZES:
        raise InputError(f"{what} must be one of {', '.join(map(str, MAP_SIZES))} pixels, not {size}")
    return int(size)


def check_map(array, name: str = "displacement map", size: int | None = MAP_SIZE,
              limit: float | None = None) -> np.ndarray:
    """Return `array` as float32 (size, size) or raise DetailMapError saying what is wrong with it; `size`
    None takes any of MAP_SIZES (a face's detail at its own resolution); `limit`: no value beyond +-it."""
    try:
        a = np.asarray(array)
    except Exception as exc:  # objects numpy cannot turn into an array
        raise DetailMapError(f"{name}: cannot be read as an array ({exc})") from None
    if a.dtype == bool or not np.issubdtype(a.dtype, np.number):
        raise DetailMapError(f"{name}: expected floats in model units, got dtype {a.dtype}")
    if a.ndim == 3 and a.shape[0] == 1:
        a = a[0]
    if a.ndim == 3 and a.shape[-1] == 1:
        a = a[..., 0]
    check_shape(a.shape, name, size)
    a = a.astype(np.float32, copy=False)
    if not np.isfinite(a).all():
        bad = int((~np.isfinite(a)).sum())
        raise DetailMapError(f"{name}: {bad} pixels are NaN or infinite; fix or fill them before use")
    if limit is not None and np.abs(a).max() > limit:
        bad = int((np.abs(a) > limit).sum())
        raise DetailMapError(f"{name}: {bad} pixels lie outside -{limit:g}..{limit:g} (up to {np.abs(a).max():g}), "
                             "more than its 16-bit image holds; scale it into that range first")
    return a


def check_shape(shape: tuple, name: str, size: int | None = MAP_SIZE) -> None:
    """DetailMapError unless `shape` is (size, size), or with `size` None a square of MAP_SIZES: `check_map`'s
    test, which readers apply to a file's header before decoding it."""
    if size is None:
        if len(shape) != 2 or shape[0] != shape[1] or shape[0] not in MAP_SIZES:
            raise DetailMapError(f"{name}: expected a square map of {', '.join(map(str, MAP_SIZES))} pixels in the "
                                 f"canonical frame, got shape {tuple(shape)}; resample it to one of those sizes first")
    elif tuple(shape) != (size, size):
        raise DetailMapError(f"{name}: expected shape ({size}, {size}) in the canonical frame, got {tuple(shape)}; "
                             f"resample it to the canonical {size} x {size} frame first")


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


def check_line_map(array, name: str = "line map") -> np.ndarray:
    """Return a binary line map as bool (256, 256); accepts bool, 0/1 or 0/255 arrays."""
    a = np.asarray(array)
    if a.ndim == 3 and a.shape[-1] in (3, 4):
        a = a[..., 0]
    if a.shape != (MAP_SIZE, MAP_SIZE):
        raise DetailMapError(f"{name}: expected shape (256, 256), got {a.shape}")
    if a.dtype == bool:
        return a
    if not np.issubdtype(a.dtype, np.number) or not np.isfinite(a).all():
        raise DetailMapError(f"{name}: expected a binary mask (0/1 or 0/255), got dtype {a.dtype}")
    return a > (127 if a.max() > 1 else 0.5)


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


def write_exr_channels(path: str | os.PathLike, channels: dict[str, np.ndarray], half: bool = False) -> None:
    """Write image channels of any size (`"RGB"` may be H x W x 3) to a ZIP-compressed EXR, float32 or
    `half` floats; atomic."""

    path = Path(path)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    data = {k: np.ascontiguousarray(v, np.float16 if half else np.float32) for k, v in channels.items()}
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".exr")
    os.close(fd)
    try:
        with OpenEXR.File(header, data) as f:
            f.write(tmp)
        honour_umask(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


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


def downsample(displacement: np.ndarray, size: int = MAP_SIZE) -> np.ndarray:
    """A map at a smaller power-of-two `size`: each pixel the mean of the block it covers (what a texture's
    mip level holds); float32."""
    d = np.asarray(displacement, np.float32)
    f = d.shape[0] // size
    if f == 1:
        return d.copy()
    return d.reshape(size, f, size, f).mean((1, 3), dtype=np.float64).astype(np.float32)


def upsample(values: np.ndarray, size: int) -> np.ndarray:
    """A map at a larger power-of-two `size`, bilinear with pixel centres aligned and edges clamped, as a
    texture's Linear interpolation reads it (so a shader composing it matches); float32, O(pixels)."""
    x = np.asarray(values, np.float32)
    f = size // x.shape[0]
    if f == 1:
        return x.copy()
    cols = np.ascontiguousarray(upsample_rows(x.T, f).T)  # columns first: the second pass writes whole rows
    return upsample_rows(cols, f)


def upsample_smooth(values: np.ndarray, size: int, kernel: str = "catmull-rom") -> np.ndarray:
    """A map at a larger power-of-two `size`, cubic (centres aligned, edges clamped): smooth slopes, so its
    shading shows no grid of the smaller map's pixels; float32. "catmull-rom" passes through the pixels
    (a map's own detail); "b-spline" is smoother still, as a texture's Cubic interpolation reads it."""
    x = np.asarray(values, np.float32)
    f = size // x.shape[0]
    if f == 1:
        return x.copy()
    cols = np.ascontiguousarray(upsample_rows(x.T, f, kernel).T)
    return upsample_rows(cols, f, kernel)


CUBIC_KERNELS = {  # the weights of the four pixels around a point t (0..1) past the second one
    "catmull-rom": lambda t: (((-t + 2) * t - 1) * t / 2, ((3 * t - 5) * t * t + 2) / 2,
                              ((-3 * t + 4) * t + 1) * t / 2, (t - 1) * t * t / 2),
    "b-spline": lambda t: ((1 - t) ** 3 / 6, (3 * t ** 3 - 6 * t * t + 4) / 6, (-3 * t ** 3 + 3 * t * t + 3 * t + 1) / 6,
                           t ** 3 / 6)}


def upsample_rows(x: np.ndarray, f: int, kernel: str | None = None) -> np.ndarray:
    """The rows of `x` upsampled `f` times (bilinear, or a `CUBIC_KERNELS` kernel; centres aligned, clamped):
    output row f*i + k lies at input row i + (k + 0.5) / f - 0.5, between row i and its neighbour there."""
    n = x.shape[0]
    pad = np.concatenate([x[:1], x[:1], x, x[-1:], x[-1:]])  # row i of x is pad[i + 2]
    out = np.empty((n, f) + x.shape[1:], np.float32)
    for k in range(f):
        t = (k + 0.5) / f - 0.5
        if kernel:
            first = 1 + int(np.floor(t))  # the four rows around the point start at x's row i - 1 + floor(t)
            weights = CUBIC_KERNELS[kernel](t - np.floor(t))
            out[:, k] = sum(np.float32(w) * pad[first + j:first + j + n] for j, w in enumerate(weights))
            continue
        near, far = pad[2:n + 2], (pad[3:n + 3] if t >= 0 else pad[1:n + 1])
        np.multiply(far - near, np.float32(abs(t)), out=out[:, k])
        out[:, k] += near
    return out.reshape((n * f,) + x.shape[1:])


LINE_WEIGHT_SCALE = 2.0  # an identity image's G holds the line weight (-0.4 to 2) halved, to fit 16 bits


def to_png16(values: np.ndarray) -> np.ndarray:
    """Model units as 16-bit PNG values (neutral 32768), clipped to the PNG's range."""
    return np.clip(np.rint(np.asarray(values, np.float64) * PNG_NEUTRAL + PNG_NEUTRAL), 0, 65535).astype(np.uint16)


def from_png16(values: np.ndarray) -> np.ndarray:
    """Model units from 16-bit PNG values (or 0..1 floats as Blender reads them: rounded back to 16 bits)."""
    v = np.asarray(values)
    raw = np.rint(v * 65535.0) if v.dtype.kind == "f" else v.astype(np.float64)
    return ((raw - PNG_NEUTRAL) / PNG_NEUTRAL).astype(np.float32)


def quantised(values: np.ndarray) -> np.ndarray:
    """`values` as a 16-bit PNG holds them (so a live rig and its reopened file show the same map)."""
    return from_png16(to_png16(values))


def identity_png(detail: np.ndarray, line_weight: np.ndarray) -> bytes:
    """A face's identity image: a 16-bit RGB PNG, R its map, G its line weight / LINE_WEIGHT_SCALE (what a
    shader composing frames reads, `change_model.compose`), B 0."""
    d = check_map(detail, "the identity's map", size=None)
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


def read_line_map(path: str | os.PathLike) -> np.ndarray:
    """Read a wrinkle-line mask image (lines = 255, or any non-zero) as bool (256, 256)."""

    path = _require_file(Path(path), "line map")
    raw = png.decode(path.read_bytes(), str(path))
    if raw.ndim == 3:
        raw = raw[..., :3].max(axis=-1)
    return check_line_map(raw > 0, str(path))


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


def atomic_write(path: Path, data: bytes) -> None:
    """Write bytes to a temporary file beside `path`, then rename, so readers never see half a file."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        honour_umask(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
