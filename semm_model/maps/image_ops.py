"""The image operations the runtime needs, in numpy alone, so a stock Blender runs the model without OpenCV,
SciPy or scikit-image: Gaussian blur, second derivatives, distance transforms, binary morphology,
connected components, hysteresis, thinning, line drawing and resizing.

Each follows the library call it replaces (named in its docstring), and `tests/model/test_image_ops.py` holds it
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


def _filter_matrix(n: int, kernel: tuple[float, ...], border: str) -> np.ndarray:
    """(n, n): correlation with `kernel` along an axis of length n, the border rule folded in."""
    r = len(kernel) // 2
    source = np.pad(np.arange(n), r, mode=BORDERS[border])  # which pixel each padded position reads
    m = np.zeros((n, n))
    for t, k in enumerate(kernel):
        np.add.at(m, (np.arange(n), source[t:t + n]), k)
    return m


@functools.lru_cache(maxsize=32)
def _filter_bands(n: int, kernel: tuple[float, ...], border: str, block: int = 64) -> tuple:
    """`_filter_matrix` cut into blocks of `block` output pixels, each with only the input columns it reads
    (a short kernel's matrix is a narrow band): ((first output, last output + 1, first input, last input + 1,
    the block), ...)."""
    m = _filter_matrix(n, kernel, border)
    bands = []
    for a in range(0, n, block):
        used = np.flatnonzero(m[a:a + block].any(axis=0))
        lo, hi = (int(used[0]), int(used[-1]) + 1) if len(used) else (0, 1)
        bands.append((a, min(a + block, n), lo, hi, np.ascontiguousarray(m[a:a + block, lo:hi])))
    return tuple(bands)


def correlate1d(x: np.ndarray, kernel: np.ndarray, axis: int, border: str = "reflect101") -> np.ndarray:
    """`x` (2-D) correlated with a 1-D kernel (odd length) along `axis`, padded by an OpenCV border rule: a
    product with the filter's matrix, block by block along its band."""
    x = np.asarray(x, np.float64)
    bands = _filter_bands(x.shape[axis], tuple(float(k) for k in kernel), border)
    out = np.empty(x.shape)
    for a, b, lo, hi, m in bands:
        if axis == 0:
            out[a:b] = m @ x[lo:hi]
        else:
            out[:, a:b] = x[:, lo:hi] @ m.T
    return out


def gaussian_blur(x: np.ndarray, sigma: float, border: str = "reflect101") -> np.ndarray:
    """`cv2.GaussianBlur(x, (0, 0), sigma, borderType=...)` (float32): separable, rows then columns."""
    k = gaussian_kernel(sigma)
    return correlate1d(correlate1d(x, k, 1, border), k, 0, border).astype(np.float32)


def bilateral(x: np.ndarray, diameter: int, sigma_value: float, sigma_space: float) -> np.ndarray:
    """`cv2.bilateralFilter(x, diameter, sigma_value, sigma_space)` on a float32 map: each pixel the mean of
    the pixels within `diameter / 2` of it (reflect-101 borders), weighted by closeness in space and in value;
    the value weight is read from a 4096-step table over the map's range, as OpenCV does. A pair of pixels
    weighs the same seen from either, so each offset's weights serve its opposite too."""
    x = np.asarray(x, np.float32)
    radius = diameter // 2
    lo, hi = float(x.min()), float(x.max())
    if hi - lo < 1.1920929e-07:  # a flat map
        return x.copy()
    bins = 1 << 12
    scale = np.float32(bins / (hi - lo))
    table = np.exp((np.arange(bins + 2) / scale) ** 2 * (-0.5 / (sigma_value * sigma_value))).astype(np.float32)
    slope = np.append(np.diff(table), np.float32(0))
    p = np.pad(x, radius, mode="reflect")
    h, w = x.shape
    total = x * table[0]  # the centre: value weight table[0], space weight 1
    weight = np.full((h, w), table[0], np.float32)
    for i in range(0, radius + 1):
        for j in range(-radius, radius + 1):
            r = np.sqrt(i * i + j * j)
            if r > radius or (i, j) <= (0, 0):  # the centre is done above; (i, j) also stands for (-i, -j)
                continue
            # pairs (u, u + (i, j)) for every u that is a pixel or a pixel's (-i, -j) neighbour
            r0, c0 = radius - i, radius - max(j, 0)
            a_ = p[r0:r0 + h + i, c0:c0 + w + abs(j)]
            b_ = p[r0 + i:r0 + i + h + i, c0 + j:c0 + j + w + abs(j)]
            a = np.abs(b_ - a_) * scale
            k = a.astype(np.int32)
            a -= k
            pair = np.float32(np.exp(r * r * (-0.5 / (sigma_space * sigma_space)))) * (table[k] + a * slope[k])
            ahead = (slice(i, i + h), slice(max(j, 0), max(j, 0) + w))  # u = q: pixel q, neighbour q + (i, j)
            behind = (slice(0, h), slice(max(-j, 0), max(-j, 0) + w))  # u = q - (i, j): neighbour q - (i, j)
            total += pair[ahead] * b_[ahead] + pair[behind] * a_[behind]
            weight += pair[ahead] + pair[behind]
    return (total / weight).astype(np.float32)


def second_derivatives(g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(d2/dx2, d2/dy2, d2/dxdy) as `cv2.Sobel(g, CV_32F, 2, 0 | 0, 2 | 1, 1, ksize=3)` (reflect-101 borders):
    3-tap stencils on shifted views of the padded image."""
    p = np.pad(np.asarray(g, np.float64), 1, mode="reflect")
    up, mid, down = p[:-2], p[1:-1], p[2:]  # rows r - 1, r, r + 1
    smooth_rows = up + 2 * mid + down  # [1, 2, 1] down the columns
    diff2_rows = up - 2 * mid + down
    diff1_rows = down - up
    xx = smooth_rows[:, :-2] - 2 * smooth_rows[:, 1:-1] + smooth_rows[:, 2:]
    yy = diff2_rows[:, :-2] + 2 * diff2_rows[:, 1:-1] + diff2_rows[:, 2:]
    xy = diff1_rows[:, 2:] - diff1_rows[:, :-2]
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


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(row, start, end) of each run of True along the rows of a 2-D bool mask, in raster order (end exclusive)."""
    h, w = mask.shape
    flat = np.zeros((h, w + 2), np.int8)  # a False column either side, so no run crosses a row's end
    flat[:, 1:-1] = mask
    step = np.diff(flat.ravel())
    starts, ends = np.flatnonzero(step == 1), np.flatnonzero(step == -1)
    row = starts // (w + 2)
    return row, starts - row * (w + 2), ends - row * (w + 2)


def _run_roots(row: np.ndarray, start: np.ndarray, end: np.ndarray, eight: bool) -> np.ndarray:
    """Per run, the index of the first run of its component: the runs of adjacent rows that touch (columns
    overlap, or overlap once widened by one column when 8-connected) joined by vectorised union-find."""
    n = len(row)
    parent = np.arange(n)
    if n < 2:
        return parent
    width = int(end.max()) + 3  # keys row * width + column + 1 keep every row's runs apart, one column to spare
    start_key, end_key = row * width + start + 1, row * width + end + 1
    # the runs of the next row that touch a run form a contiguous range of the (sorted) run list
    below = (row + 1) * width + 1
    first = np.searchsorted(end_key, below + start - eight, side="right")  # first with end > start (- 1)
    stop = np.searchsorted(start_key, below + end + eight, side="left")  # past the last with start < end (+ 1)
    count = np.maximum(stop - first, 0)
    a = np.repeat(np.arange(n), count)
    b = np.arange(len(a)) - np.repeat(np.cumsum(count) - count, count) + np.repeat(first, count)
    while len(a):
        ra, rb = parent[a], parent[b]  # roots: `parent` is fully compressed here
        apart = ra != rb
        a, b, ra, rb = a[apart], b[apart], ra[apart], rb[apart]
        if not len(a):
            break
        parent[np.maximum(ra, rb)] = np.minimum(ra, rb)  # hook the later root under the earlier (any, if several)
        while True:  # pointer jumping until every run points at its root
            grand = parent[parent]
            if np.array_equal(grand, parent):
                break
            parent = grand
    return parent


def hysteresis(values: np.ndarray, low: float, high: float) -> np.ndarray:
    """`skimage.filters.apply_hysteresis_threshold`: pixels above `low` (clipped to `high`) 4-connected to one
    above `high`; the runs of `values > low` are joined and kept whole, no labels image made."""
    values = np.asarray(values)
    above_low = values > min(low, high)
    row, start, end = _runs(above_low)
    out = np.zeros(values.shape, bool)
    if not len(row):
        return out
    root = _run_roots(row, start, end, eight=False)
    w = values.shape[1]
    strong = np.flatnonzero(values > high)  # each lies in the last run starting at or before it
    keep = np.zeros(len(row), bool)
    keep[root[np.searchsorted(row * w + start, strong, side="right") - 1]] = True
    out.ravel()[np.flatnonzero(above_low)] = np.repeat(keep[root], end - start)
    return out


def components(mask: np.ndarray, eight: bool = True) -> tuple[np.ndarray, int]:
    """Connected components as `scipy.ndimage.label(mask, np.ones((3, 3)))` (or its default cross, 4-connected,
    with `eight=False`): (labels, count), numbered 1.. in raster order of each component's first pixel; union-find
    over the rows' runs of True."""
    mask = np.asarray(mask, bool)
    out = np.zeros(mask.shape, np.int64)
    row, start, end = _runs(mask)
    if not len(row):
        return out, 0
    root = _run_roots(row, start, end, eight)
    is_root = root == np.arange(len(root))  # a component's first run, in raster order, is its root
    number = np.cumsum(is_root)
    out.ravel()[np.flatnonzero(mask)] = np.repeat(number[root], end - start)
    return out, int(number[-1])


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
    skeletonize` does it, with the textbook removal conditions), each sub-pass over the remaining pixels only."""
    mask = np.asarray(mask, bool)
    h, w = mask.shape
    s = np.pad(mask, 1).astype(np.uint8).ravel()
    offsets = [dr * (w + 2) + dc for dr, dc in _OFFSETS]
    live = np.flatnonzero(s)  # flat indices in the padded image of the pixels still set
    while True:
        removed = False
        for sub_pass in (1, 2):
            code = np.zeros(len(live), np.uint8)  # the 8 neighbours' bits
            for bit, offset in enumerate(offsets):
                code |= s[live + offset] << np.uint8(bit)
            kind = _THIN_TABLE[code]
            kill = (kind == 3) | (kind == sub_pass)
            if kill.any():
                s[live[kill]] = 0
                live = live[~kill]
                removed = True
        if not removed:
            return s.reshape(h + 2, w + 2)[1:-1, 1:-1].astype(bool)


def draw_line(canvas: np.ndarray, start, end, value=1) -> None:
    """An 8-connected 1-px line between two points given in 1/16 px ((x, y) integers, as `cv2.line(..., LINE_8,
    shift=4)` takes them) into `canvas`: a fixed-point walk along the longer axis, one pixel per step, and the
    far end point itself; steps off the canvas are never walked, so a segment 10^6 px long costs its visible part."""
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
    first = (x1 if major_x else y1) >> 16  # the walk's pixel along its major axis at k = 0
    side = canvas.shape[1] if major_x else canvas.shape[0]
    k = np.arange(max(0, -first), min(count, side - 1 - first) + 1, dtype=np.int64)  # only steps on the canvas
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
