"""The forehead above the canonical frame: the frame's forehead band continued up to the hairline.

Why: the canonical frame (FaceScape's crop) ends 19-21 mm above the brows on real heads, while forehead lines
run up to the hairline, 50-60 mm above them (Farkas LG 1994, "Anthropometry of the head and face": forehead
height trichion-glabella about 60 mm in adults). Above the frame a head's `SEMM` layout goes on past v = 1, so
there the detail is read from the frame's own forehead band mirrored back and forth (a ping-pong): the face's
forehead lines and pores go on as more of the same, and whatever the change model does on the forehead (a brow
raise deepening its lines, age) goes on with them. The continuation fades out over 25-35 mm, its upper edge
staggered along the forehead so no line ends on one row. The rig's material does the same in nodes
(`semm_blender.rig`), an engine transcribes `frame_v` and `fade` (README).
"""

from __future__ import annotations

import numpy as np

SIZE = 256
BAND = (14.0, 36.0)  # rows of the frame whose forehead is continued: below the frame's faded top (0-12), above
#   the brows (row 40)
FADE_ROWS = (-30.0, -75.0)  # above the frame (negative rows) the continuation is whole to the first row and
#   gone at the second: on the template head that is 35 to about 62 mm above the brows (0.6 mm a row there)
STAGGER = ((7.0, 0.37, 0.3), (4.0, 0.16, 1.9))  # the fade's rows move by sum a sin(2 pi u / period + phase):
#   (rows, period in u, phase) twice, so the lines' upper ends are not on one row
SIDES = (0.482, 0.25, 0.37)  # above the band the continuation also fades towards the temples: whole within
#   the first half width of the frame's centre u (FACE_REGION's), gone beyond the second, so it never ends on
#   the side edge of the band's own support (the face region narrows there); the head's skin takes over
EDGE_FADE_PX = 25.0  # at the frame's sides and below the chin the detail fades over 25 px (21 mm), on top of
#   the maps' own 12 px fade at their region's edge, so wrinkles end over 20 mm or more wherever the map ends
SHIFT = 0.045  # u: every other band's copy lies this far to the side (about 10 mm), so nothing repeats straight up


def _rows(v) -> np.ndarray:
    return (1.0 - np.asarray(v, np.float64)) * SIZE


def frame_v(v: np.ndarray) -> np.ndarray:
    """The v the change's smooth fields are read at for a point at v of a head's `SEMM` layout: v itself below
    the band's upper edge, the band mirrored back and forth above it (continuous: the fields have no edges)."""
    top, bottom = (1.0 - np.float64(r) / SIZE for r in BAND)  # v of the band's upper and lower rows
    x = np.asarray(v, np.float64) - bottom
    height = top - bottom
    pingpong = np.abs((np.maximum(x, 0.0) + height) % (2 * height) - height)
    return (bottom + np.minimum(x, 0.0) + pingpong).astype(np.float32)


def copies(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where the face's own map (pores, lines) is read for a point at (u, v): two copies of the band moved up by
    whole and half bands (so pores and lines keep their slopes: a mirror would fold them into a seam), every
    other band's copy moved sideways by SHIFT (so nothing repeats straight up), and the first
    copy's weight, 0 where it jumps from the band's top to its bottom, where the second is whole. Below the
    band's middle the first copy is the point itself, whole. Returns (u, v of A, u, v of B, weight of A)."""
    start, height = BAND[0], BAND[1] - BAND[0]
    u, r = np.asarray(u, np.float64), _rows(v)
    t = (r - start) / height
    inside = r >= start + height / 2
    w = np.where(inside, 1.0, 1.0 - np.abs(2.0 * (t - np.floor(t)) - 1.0))
    ra = np.where(inside, r, start + height * (t - np.floor(t)))
    ua = np.where(inside, u, u + SHIFT * np.mod(np.floor(t), 2))
    rb = start + height * ((t + 0.5) - np.floor(t + 0.5))
    ub = u + SHIFT * np.mod(np.floor(t + 0.5) + 1, 2)
    f32 = lambda x: np.broadcast_to(x, np.broadcast(u, r).shape).astype(np.float32)  # noqa: E731
    return f32(ua), f32(1.0 - ra / SIZE), f32(ub), f32(1.0 - rb / SIZE), f32(w)


def blend(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Two copies of a zero-mean map mixed by `w` (A's weight) with their variance kept: (w a + (1 - w) b) /
    sqrt(w^2 + (1 - w)^2), so the mix shows as much detail as either (Heitz E, Neyret F 2018, "High-performance
    by-example noise using a histogram-preserving blending operator", Proc. ACM CGIT 1(2))."""
    return (w * a + (1 - w) * b) / np.sqrt(w * w + (1 - w) * (1 - w))


def fade_rows(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rows (256 px frame, negative above it) where the continuation starts to fade and where it is gone,
    at each `u`."""
    shift = sum(a * np.sin(2 * np.pi * np.asarray(u, np.float64) / p + phase) for a, p, phase in STAGGER)
    return FADE_ROWS[0] + shift, FADE_ROWS[1] + shift


def fade(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Float32 0..1: how much of the detail shows at (u, v): 1 up to `fade_rows`' first row, a smoothstep to 0
    at its second (the top of the continuation); towards the temples (SIDES) a smoothstep too, coming in
    from the band's middle row to its top, so it joins the frame's own side fade without a step; and a
    smoothstep over EDGE_FADE_PX at the frame's sides and bottom."""
    start, end = fade_rows(u)
    u, rows = np.asarray(u, np.float64), _rows(v)
    top = _smoothstep((rows - end) / (start - end))
    centre, whole, gone = SIDES
    side = _smoothstep((gone - np.abs(u - centre)) / (gone - whole))
    middle = BAND[0] + (BAND[1] - BAND[0]) / 2
    coming = _smoothstep((middle - rows) / (middle - BAND[0]))
    edge = _smoothstep(np.minimum(np.minimum(u, 1.0 - u), np.asarray(v, np.float64)) * SIZE / EDGE_FADE_PX)
    return (edge * top * (1 - (1 - side) * coming)).astype(np.float32)


def _smoothstep(t: np.ndarray) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _read(image: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """`image` (N x N, row 0 at v = 1) read at (u, v), bilinear, edges clamped (a texture's Linear, Extend)."""
    n = image.shape[0]
    y, x = (1.0 - v) * n - 0.5, u * n - 0.5
    r0, c0 = np.floor(y).astype(np.int64), np.floor(x).astype(np.int64)
    fy, fx = (y - r0).astype(np.float32), (x - c0).astype(np.float32)
    at = lambda r, c: image[np.clip(r, 0, n - 1), np.clip(c, 0, n - 1)]  # noqa: E731
    return ((at(r0, c0) * (1 - fx) + at(r0, c0 + 1) * fx) * (1 - fy)
            + (at(r0 + 1, c0) * (1 - fx) + at(r0 + 1, c0 + 1) * fx) * fy)


def own_map_at(image: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The face's own map (or its line weight) `image` (N x N) as the rig reads it at a head's (u, v): the two
    `copies` blended (`blend`), before the fade."""
    ua, va, ub, vb, w = copies(u, v)
    return blend(_read(image, ua, va), _read(image, ub, vb), w)


def frame_at(detail: np.ndarray, u: np.ndarray, v: np.ndarray, fields: np.ndarray | None = None,
             weight: np.ndarray | None = None) -> np.ndarray:
    """What the rig composes at a head's (u, v), before the fade: the face's own map `detail` (N x N) read by
    `own_map_at`, plus, with `fields` (3, M, M: the change, any size) and the line weight `weight` (N x N), the
    fields read at `frame_v`, composed as `change_model.compose`."""
    own = own_map_at(detail, u, v)
    if fields is None:
        return own
    smooth, per_line, per_own = (_read(f, u, frame_v(v)) for f in fields)
    return own + smooth + per_line * own_map_at(weight, u, v) + per_own * own


def continued(detail: np.ndarray, rows_above: int, fields: np.ndarray | None = None,
              weight: np.ndarray | None = None, faded: bool = True) -> np.ndarray:
    """What the rig shows with `rows_above` rows (of the 256 px frame) more on top of the frame: the face's own
    map `detail` (N x N, row 0 at the forehead) continued by `copies`, plus, with `fields` (3, N, N, the change
    upsampled) and the line weight `weight` (N x N), the change continued by `frame_v` (`frame_at`); faded
    out by `fade` unless not `faded`. (N + rows_above * N / 256, N) float32; below the band's middle, the frame."""
    detail = np.asarray(detail, np.float32)
    n = detail.shape[0]
    rows = np.arange(-int(rows_above * n / SIZE), n) + 0.5  # output pixel centres, N px
    u, v = np.meshgrid((np.arange(n) + 0.5) / n, 1.0 - rows / n)
    out = frame_at(detail, u, v, fields, weight)
    return (out * fade(u, v) if faded else out).astype(np.float32)
