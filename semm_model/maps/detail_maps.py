"""Displacement maps in the canonical detail frame: their conventions (sizes, model units, the 16-bit
encoding) and the checks a map passes where it enters the library; resampling between sizes. Files: `map_files`.

Model units: d = (png16 - 32768) / 32768, positive outward along the normal. Array row 0 is the
top of the face. Every reader returns float32 in model units and every writer takes the same: the canonical
256 x 256 (what the networks see), or a face's own detail at any `MAP_SIZES` size (the identity above 256).
"""

from __future__ import annotations

import numpy as np

from ..errors import DetailMapError, InputError
from ..landmarks import LANDMARKS_UV

MAP_SIZE = 256
MAP_SIZES = (256, 512, 1024, 2048, 4096)  # an identity's own detail: square powers of two, 256 to 4K
PNG_NEUTRAL = 32768
MM_PER_MODEL_UNIT = 3.0  # FaceScape's maps: a deep wrinkle of about 0.6 mm is about 0.2 model units
EYE_CORNERS_MM = 90.0  # an adult's outer eye-corner distance (36 to 45): the ruler for faces of unknown units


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


def frame_mm() -> float:
    """The canonical frame's width on an adult face in millimetres (about 214): its eye corners are 90 mm apart."""
    return EYE_CORNERS_MM / float(np.linalg.norm(LANDMARKS_UV[45] - LANDMARKS_UV[36]))
