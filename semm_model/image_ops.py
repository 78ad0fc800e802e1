"""The image operations the runtime needs, in numpy alone, so a stock Blender runs the model without OpenCV,
SciPy or scikit-image: Gaussian blur, second derivatives, distance transforms, binary morphology,
connected components, hysteresis, thinning, line drawing and resizing.

Each follows the library call it replaces (named in its docstring), and `tests/test_image_ops.py` holds it
to that call: to float rounding or exactly, except `thin`, which is textbook Zhang-Suen and may end a
branch a pixel or two from where scikit-image's does.
"""

from __future__ import annotations

import functools

import numpy as np

BORDERS = {"reflect": "symmetric", "reflect101": "reflect"}  # OpenCV's names -> numpy.pad's


def gaussian_kernel(sigma: float) -> np.ndarray:
    """OpenCV's kernel for `GaussianBlur(ksize=(0, 0), sigma)` on float images: 8 sigma + 1 taps, odd."""
    n = int(np.floor(sigma * 8 + 1 + 0.5)) | 1
    x = np.arange(n) - (n - 1) / 2
    k = np.exp(-x * x / (2 * sigma * sigma))
    return k / k.sum()


@functools.lru_cache(maxsize=32)
def _filter_matrix(n: int, kernel: tuple[float, ...], border: str) -> np.ndarray:
    """(n, n): correlation with `kernel` along an axis of length n, the border rule folded in."""
    r = len(kernel) // 2
    source = np.pad(np.arange(n), r, mode=BORDERS[border])  # which pixel each padded position reads
    m = np.zeros((n, n))
    for t, k in enumerate(kernel):
        np.add.at(m, (np.arange(n), source[t:t + n]), k)
    return m


def correlate1d(x: np.ndarray, kernel: np.ndarray, axis: int, border: str = "reflect101") -> np.ndarray:
    """`x` (2-D) correlated with a 1-D kernel (odd length) along `axis`, padded by an OpenCV border rule."""
    x = np.asarray(x, np.float64)
    m = _filter_matrix(x.shape[axis], tuple(float(k) for k in kernel), border)
    return m @ x if axis == 0 else x @ m.T


def gaussian_blur(x: np.ndarray, sigma: float, border: str = "reflect101") -> np.ndarray:
    """`cv2.GaussianBlur(x, (0, 0), sigma, borderType=...)` (float32): separable, rows then columns."""
    k = gaussian_kernel(sigma)
    return correlate1d(correlate1d(x, k, 1, border), k, 0, border).astype(np.float32)


def bilateral(x: np.ndarray, diameter: int, sigma_value: float, sigma_space: float) -> np.ndarray:
    """`cv2.bilateralFilter(x, diameter, sigma_value, sigma_space)` on a float32 map: each pixel the mean of
    the pixels within `diameter / 2` of it (reflect-101 borders), weighted by closeness in space and in value;
    the value weight is read from a 4096-step table over the map's range, as OpenCV does."""
    x = np.asarray(x, np.float32)
    radius = diameter // 2
    lo, hi = float(x.min()), float(x.max())
    if hi - lo < 1.1920929e-07:  # a flat map
        return x.copy()
    bins = 1 << 12
    scale = bins / (hi - lo)
    table = np.exp((np.arange(bins + 2) / scale) ** 2 * (-0.5 / (sigma_value * sigma_value))).astype(np.float32)
    p = np.pad(x, radius, mode="reflect")
    h, w = x.shape
    total = np.zeros((h, w), np.float32)
    weight = np.zeros((h, w), np.float32)
    for i in range(-radius, radius + 1):
        for j in range(-radius, radius + 1):
            r = np.sqrt(i * i + j * j)
            if r > radius:
                continue
            v = p[radius + i:radius + i + h, radius + j:radius + j + w]
            a = np.abs(v - x) * np.float32(scale)
            k = a.astype(np.int64)
            a = a - k
            wv = np.float32(np.exp(r * r * (-0.5 / (sigma_space * sigma_space)))) * (
                table[k] + a * (table[k + 1] - table[k]))
            total += wv * v
            weight += wv
    return (total / weight).astype(np.float32)


def second_derivatives(g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(d2/dx2, d2/dy2, d2/dxdy) as `cv2.Sobel(g, CV_32F, 2, 0 | 0, 2 | 1, 1, ksize=3)` (reflect-101 borders)."""
    smooth, diff2, diff1 = np.array([1.0, 2.0, 1.0]), np.array([1.0, -2.0, 1.0]), np.array([-1.0, 0.0, 1.0])
    xx = correlate1d(correlate1d(g, diff2, 1), smooth, 0)
    yy = correlate1d(correlate1d(g, smooth, 1), diff2, 0)
    xy = correlate1d(correlate1d(g, diff1, 1), diff1, 0)
    return xx.astype(np.float32), yy.astype(np.float32), xy.astype(np.float32)


def _along_columns(features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel, the distance in rows to the nearest feature in its column and that feature's row (inf and
    -1 where the column has none): one scan down and one up."""
    h, w = features.shape
    rows = np.arange(h)
    above = np.full((h, w), -1)
    last = np.full(w, -1)
    for r in rows:
        last = np.where(features[r], r, last)
        above[r] = last
    below = np.full((h, w), -1)
    last = np.full(w, -1)
    for r in rows[::-1]:
        last = np.where(features[r], r, last)
        below[r] = last
    up = np.where(above >= 0, rows[:, None] - above, np.inf)
    down = np.where(below >= 0, below - rows[:, None], np.inf)
    return np.minimum(up, down), np.where(up <= down, above, below)


def distance_to(features: np.ndarray, with_nearest: bool = False, limit: float | None = None):
    """Exact Euclidean distance (float64) from every pixel to the nearest True pixel of `features`, as
    `scipy.ndimage.distance_transform_edt(~features)`; with `with_nearest`, also the flat index of a nearest
    such pixel. No features: all inf (and -1). Per row, the minimum over columns of the in-column distance;
    with a `limit` only columns that near are searched, so distances beyond it come out as some value
    above it (exact up to it)."""
    features = np.asarray(features, bool)
    h, w = features.shape
    g, feature_row = _along_columns(features)
    g2 = (g * g).astype(np.float32)  # squared distances are integers below 2^24: exact in float32
    reach = w if limit is None else min(w, int(np.ceil(limit)) + 1)
    full = 2 * reach - 1 >= w
    # the columns searched for each column: all of them, or a band around it clamped at the edges
    cols = np.arange(w)[None, :] if full else np.clip(np.arange(w)[:, None] + np.arange(1 - reach, reach), 0, w - 1)
    step = ((np.arange(w)[:, None] - np.broadcast_to(cols, (w, cols.shape[1]))) ** 2).astype(np.float32)
    best = np.empty((h, w), np.float32)
    arg = np.empty((h, w), np.int64)
    for r0 in range(0, h, 32):
        rows = g2[r0:r0 + 32]
        total = (rows[:, None, :] if full else rows[:, cols]) + step[None]  # g[k]^2 + (j - k)^2 over k
        pick = np.argmin(total, axis=2)
        best[r0:r0 + 32] = np.take_along_axis(total, pick[..., None], axis=2)[..., 0]
        arg[r0:r0 + 32] = pick if full else cols[np.arange(w)[None, :], pick]
    dist = np.sqrt(best.astype(np.float64))
    if not with_nearest:
        return dist
    nearest_row = np.take_along_axis(feature_row, arg, axis=1)
    return dist, np.where(np.isfinite(dist), nearest_row * w + arg, -1)


def _neighbourhoods(mask: np.ndarray, reduce, iterations: int) -> np.ndarray:
    """`reduce` (logical or / and) over each pixel's 3 x 3 square, `iterations` times; outside counts as False."""
    m = np.asarray(mask, bool)
    for _ in range(iterations):
        p = np.pad(m, 1)
        m = reduce.reduce([p[dr:dr + m.shape[0], dc:dc + m.shape[1]] for dr in range(3) for dc in range(3)])
    return m


def dilate(mask: np.ndarray, iterations: int = 1) -> np.ndarray:
    """`scipy.ndimage.binary_dilation` with a 3 x 3 square."""
    return _neighbourhoods(mask, np.logical_or, iterations)


def erode(mask: np.ndarray, iterations: int = 1) -> np.ndarray:
    """`scipy.ndimage.binary_erosion` with a 3 x 3 square (outside the image counts as False)."""
    return _neighbourhoods(mask, np.logical_and, iterations)


def open_(mask: np.ndarray) -> np.ndarray:
    """`scipy.ndimage.binary_opening` with a 3 x 3 square."""
    return dilate(erode(mask))


def hysteresis(values: np.ndarray, low: float, high: float) -> np.ndarray:
    """`skimage.filters.apply_hysteresis_threshold`: pixels above `low` 4-connected to one above `high`."""
    labels, count = components(values > low, eight=False)
    keep = np.zeros(count + 1, bool)
    keep[labels[values > high]] = True
    keep[0] = False
    return keep[labels]


def components(mask: np.ndarray, eight: bool = True) -> tuple[np.ndarray, int]:
    """Connected components as `scipy.ndimage.label(mask, np.ones((3, 3)))` (or its default cross, 4-connected,
    with `eight=False`): (labels, count), numbered 1.. in raster order of each component's first pixel. Every
    pixel takes the smallest index in its neighbourhood, then its pointer's, until nothing changes."""
    mask = np.asarray(mask, bool)
    h, w = mask.shape
    none = h * w
    index = np.where(mask, np.arange(none).reshape(h, w), none)
    flat = np.append(index.ravel(), none)  # pointer table, with a sink for the background
    while True:
        p = np.pad(flat[:-1].reshape(h, w), 1, constant_values=none)
        low = np.minimum.reduce([p[1 + dr:1 + dr + h, 1 + dc:1 + dc + w]
                                 for dr in (-1, 0, 1) for dc in (-1, 0, 1) if eight or not (dr and dc)])
        low = np.where(mask, low, none).ravel()
        new = np.append(low, none)
        new = new[new]  # pointer jumping: take the label of the pixel the label names
        if np.array_equal(new, flat):
            break
        flat = new
    roots = flat[:-1].reshape(h, w)
    first, labels = np.unique(roots[mask], return_inverse=True)
    out = np.zeros((h, w), np.int64)
    out[mask] = labels + 1
    return out, len(first)


# Neighbour weights for `thin`: north-west 1, north 2, north-east 4, east 8, south-east 16, south 32,
# south-west 64, west 128.
_OFFSETS = ((-1, -1), (-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1))


def _zhang_suen_table() -> np.ndarray:
    """For each of the 256 neighbourhoods: 1 removable in the first sub-pass, 2 in the second, 3 in both."""
    table = np.zeros(256, np.uint8)
    for n in range(256):
        nw, north, ne, east, se, south, sw, west = ((n >> k) & 1 for k in range(8))
        ring = [north, ne, east, se, south, sw, west, nw]
        count = sum(ring)
        transitions = sum(1 for i in range(8) if ring[i] == 0 and ring[(i + 1) % 8] == 1)
        if not (2 <= count <= 6 and transitions == 1):
            continue
        first = north * east * south == 0 and east * south * west == 0
        second = north * east * west == 0 and north * south * west == 0
        table[n] = first + 2 * second
    return table


_THIN_TABLE = _zhang_suen_table()


def thin(mask: np.ndarray) -> np.ndarray:
    """1-px centrelines of a binary image: Zhang and Suen's parallel thinning (as `skimage.morphology.
    skeletonize` does it, with the textbook removal conditions)."""
    s = np.pad(np.asarray(mask, bool), 1).astype(np.uint8)
    h, w = s.shape
    while True:
        removed = False
        for sub_pass in (1, 2):
            code = np.zeros((h - 2, w - 2), np.int64)
            for bit, (dr, dc) in enumerate(_OFFSETS):
                code |= s[1 + dr:h - 1 + dr, 1 + dc:w - 1 + dc].astype(np.int64) << bit
            kind = _THIN_TABLE[code]
            kill = (s[1:-1, 1:-1] == 1) & ((kind == 3) | (kind == sub_pass))
            if kill.any():
                s[1:-1, 1:-1][kill] = 0
                removed = True
        if not removed:
            return s[1:-1, 1:-1].astype(bool)


def draw_line(canvas: np.ndarray, start, end, value=1) -> None:
    """An 8-connected 1-px line between two points given in 1/16 px ((x, y) integers, as `cv2.line(..., LINE_8,
    shift=4)` takes them) into `canvas`: a fixed-point walk along the longer axis, one pixel per step, and the
    far end point itself; pixels off the canvas are skipped."""
    one = 1 << 16
    (x1, y1), (x2, y2) = ((int(v) << 12 for v in pt) for pt in (start, end))
    major_x = abs(x2 - x1) > abs(y2 - y1)
    if (x2 < x1) if major_x else (y2 < y1):
        x1, y1, x2, y2 = x2, y2, x1, y1
    dx, dy = x2 - x1, y2 - y1
    if major_x:
        step = int(dy * one / (dx | 1))  # truncated towards zero, as in C
        count = dx >> 16
    else:
        step = int(dx * one / (dy | 1))
        count = dy >> 16
    x1, y1 = x1 + one // 2, y1 + one // 2
    k = np.arange(count + 1, dtype=np.int64)
    if major_x:
        xs, ys = (x1 >> 16) + k, (y1 + k * step) >> 16
    else:
        xs, ys = (x1 + k * step) >> 16, (y1 >> 16) + k
    xs = np.append(xs, (x2 + one // 2) >> 16)
    ys = np.append(ys, (y2 + one // 2) >> 16)
    ok = (xs >= 0) & (xs < canvas.shape[1]) & (ys >= 0) & (ys < canvas.shape[0])
    canvas[ys[ok], xs[ok]] = value


def draw_polyline(canvas: np.ndarray, points, value=1) -> None:
    """Consecutive `draw_line`s through `points` ((N, 2) in 1/16 px), as `cv2.polylines(..., False, ...)`."""
    for a, b in zip(points[:-1], points[1:]):
        draw_line(canvas, a, b, value)


@functools.lru_cache(maxsize=8)
def _linear_matrix(n_in: int, size: int) -> np.ndarray:
    """(size, n_in): OpenCV's linear interpolation weights along one axis (pixel centres aligned, clamped)."""
    src = (np.arange(size) + 0.5) * n_in / size - 0.5
    i0 = np.floor(src).astype(np.int64)
    f = np.where(src < 0, 0.0, src - i0)
    m = np.zeros((size, n_in))
    np.add.at(m, (np.arange(size), np.clip(i0, 0, n_in - 1)), 1 - f)
    np.add.at(m, (np.arange(size), np.clip(i0 + 1, 0, n_in - 1)), f)
    return m


def resize_linear(image: np.ndarray, size: int) -> np.ndarray:
    """`cv2.resize(image, (size, size), interpolation=INTER_LINEAR)`: pixel centres aligned, edges clamped."""
    image = np.asarray(image, np.float64)
    rows, cols = _linear_matrix(image.shape[0], size), _linear_matrix(image.shape[1], size)
    return (rows @ image @ cols.T).astype(np.float32)


def resize_area(image: np.ndarray, size: int) -> np.ndarray:
    """`cv2.resize(image, (size, size), interpolation=INTER_AREA)` for shrinking: each output pixel the
    area-weighted mean of the input pixels it covers."""
    image = np.asarray(image, np.float64)

    def weights(n_in):
        edges = np.arange(size + 1) * n_in / size
        lo, hi = edges[:-1, None], edges[1:, None]
        cells = np.arange(n_in)[None, :]
        overlap = np.clip(np.minimum(hi, cells + 1) - np.maximum(lo, cells), 0, None)
        return overlap / overlap.sum(1, keepdims=True)

    return (weights(image.shape[0]) @ image @ weights(image.shape[1]).T).astype(np.float64)
