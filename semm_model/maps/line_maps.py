"""Sketched strokes to an edited wrinkle-line map, with no Blender: the plain part of Grease Pencil sketching.

`sketch.py` finds, for every stroke point, the nearest point on the face and its UV on the `SEMM` layer;
everything after that lives here so tests call it directly: pixels from UVs, seam jumps dropped, "Draw"
strokes rasterised as 1-px centrelines (as the model's line maps are), "Erase" strokes clearing line pixels
within each point's radius, and the compact text form a line map takes inside a .blend.
"""

from __future__ import annotations

import base64
from dataclasses import dataclass

import numpy as np

from .detail_maps import MAP_SIZE
from ..errors import DetailMapError, InputError
from .image_ops import dilate, draw_line, open_, resize_area, resize_linear, thin

# A segment whose length in the map exceeds its length on the surface by this factor (plus SEAM_SLACK_PX)
# crosses a UV seam or leaves the face region: it is dropped rather than drawn across the frame.
SEAM_STRETCH = 3.0
SEAM_SLACK_PX = 3.0


@dataclass
class SurfaceStroke:
    """One stroke once it lies on the face: per point, its UV on the `SEMM` layer, its radius in map pixels,
    and its length on the surface to the next point, in map pixels (what that segment should measure)."""

    uv: np.ndarray  # (N, 2) float
    radius_px: np.ndarray  # (N,) float
    surface_step_px: np.ndarray  # (N - 1,) float

    def __post_init__(self) -> None:
        self.uv = _numbers(self.uv, "a stroke's uv", None)
        if self.uv.ndim != 2 or self.uv.shape[1:] != (2,) or not len(self.uv):
            raise InputError(f"a stroke's uv must be N (u, v) pairs, N >= 1, not shape {self.uv.shape}")
        n = len(self.uv)
        self.radius_px = _numbers(self.radius_px, "a stroke's radius_px", n)
        self.surface_step_px = _numbers(self.surface_step_px, "a stroke's surface_step_px", n - 1)


def _numbers(values, what: str, count: int | None) -> np.ndarray:
    """`values` as finite float64 (and, with `count`, one number or `count` of them, none negative); else
    InputError naming `what`: strings, wrong lengths and NaN never reach the rasteriser."""
    try:
        a = np.array(values, np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be numbers, not {type(values).__name__} {str(values)[:40]!r}") from None
    if not np.isfinite(a).all():
        raise InputError(f"{what} must be finite numbers")
    if count is None:
        return a
    if a.ndim > 1 or (a.ndim == 1 and len(a) != count) or (a < 0).any():
        raise InputError(f"{what} must be one number or {count} of them, none negative, not shape {a.shape}")
    return np.broadcast_to(a, (count,)).copy()


def check_strokes(strokes, what: str) -> list[SurfaceStroke]:
    """`strokes` (None for none) as a list of `SurfaceStroke`s; else InputError naming `what`."""
    if strokes is None:
        return []
    if isinstance(strokes, SurfaceStroke):
        return [strokes]
    try:
        strokes = list(strokes)
    except TypeError:
        raise InputError(f"{what} must be a list of line_maps.SurfaceStroke, not {type(strokes).__name__}") from None
    bad = next((s for s in strokes if not isinstance(s, SurfaceStroke)), None)
    if bad is not None:
        raise InputError(f"{what} must hold line_maps.SurfaceStroke objects (made with SurfaceStroke(uv, "
                         f"radius_px, surface_step_px)), not a {type(bad).__name__}")
    return strokes


def barycentric(points: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Barycentric weights (N, 3) of `points` (N, 3) in the triangles (a, b, c), each (N, 3)."""
    v0, v1, v2 = b - a, c - a, points - a
    d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
    d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
    denom = d00 * d11 - d01 * d01
    denom = np.where(np.abs(denom) < 1e-30, 1e-30, denom)  # a degenerate triangle: weight its first corner
    w1 = (d11 * d20 - d01 * d21) / denom
    w2 = (d00 * d21 - d01 * d20) / denom
    return np.stack([1.0 - w1 - w2, w1, w2], axis=1)


def pixels_per_unit(xyz: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """For triangles given as corners xyz (T, 3, 3) and uv (T, 3, 2): map pixels per unit of surface length."""
    area3 = 0.5 * np.linalg.norm(np.cross(xyz[:, 1] - xyz[:, 0], xyz[:, 2] - xyz[:, 0]), axis=1)
    e1, e2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    area2 = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    return np.sqrt(area2 / np.maximum(area3, 1e-30)) * MAP_SIZE


def stroke_on_surface(points: np.ndarray, triangles: np.ndarray, corners: np.ndarray, corner_uv: np.ndarray,
                      radii: np.ndarray) -> SurfaceStroke:
    """A run of stroke points found on the face -> its `SurfaceStroke`: `points` (N, 3) lie on `triangles`
    (N,) of a mesh whose triangles have corners (T, 3, 3) and SEMM UVs (T, 3, 2); `radii` in the same units."""
    c, uv = corners[triangles], corner_uv[triangles]
    w = barycentric(points, *c.transpose(1, 0, 2))
    ppu = pixels_per_unit(c, uv)
    step = np.linalg.norm(np.diff(points, axis=0), axis=1) * 0.5 * (ppu[1:] + ppu[:-1])
    return SurfaceStroke(np.einsum("nk,nkd->nd", w, uv), radii * ppu, step)


def uv_to_pixels(uv: np.ndarray) -> np.ndarray:
    """(u, v) -> (x, y) in map pixels, pixel centres at integers, row 0 at the top of the frame (v = 1)."""
    uv = np.asarray(uv, np.float64).reshape(-1, 2)
    return np.stack([uv[:, 0] * MAP_SIZE - 0.5, (1.0 - uv[:, 1]) * MAP_SIZE - 0.5], axis=1)


def kept_segments(stroke: SurfaceStroke) -> np.ndarray:
    """Which of the stroke's N - 1 segments to draw: not those that jump across a seam (see SEAM_STRETCH)."""
    xy = uv_to_pixels(stroke.uv)
    in_map = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    return in_map <= SEAM_STRETCH * stroke.surface_step_px + SEAM_SLACK_PX


def draw_lines(lines: np.ndarray, strokes: list[SurfaceStroke]) -> np.ndarray:
    """`lines` with every stroke added as a 1-px, 8-connected centreline (seam-jumping segments dropped)."""

    canvas = np.zeros((MAP_SIZE, MAP_SIZE), np.uint8)
    for stroke in strokes:
        xy = uv_to_pixels(stroke.uv)
        if len(xy) == 1:
            x, y = np.round(xy[0]).astype(int)
            if 0 <= x < MAP_SIZE and 0 <= y < MAP_SIZE:
                canvas[y, x] = 1
            continue
        fixed = np.round(xy * 16).astype(np.int64)  # 1/16 px: 4 fractional bits
        for i in np.flatnonzero(kept_segments(stroke)):
            p, q = fixed[i], fixed[i + 1]
            if np.abs(np.concatenate([p, q])).max() < 2 ** 28:  # skip absurd coordinates off the frame
                draw_line(canvas, p, q)
    return np.asarray(lines, bool) | (canvas > 0)


def erase_lines(lines: np.ndarray, strokes: list[SurfaceStroke]) -> np.ndarray:
    """`lines` with the pixels within each stroke point's radius (and along its kept segments) cleared."""
    yy, xx = np.mgrid[0:MAP_SIZE, 0:MAP_SIZE]
    grid = np.stack([xx.ravel(), yy.ravel()], axis=1).astype(np.float64)
    out = np.asarray(lines, bool).copy()
    candidates = np.flatnonzero(out.ravel())
    if not candidates.size:
        return out
    pts = grid[candidates]
    hit = np.zeros(len(candidates), bool)
    for stroke in strokes:
        xy, r = uv_to_pixels(stroke.uv), np.maximum(stroke.radius_px, 0.5)
        keep = kept_segments(stroke) if len(xy) > 1 else np.zeros(0, bool)
        for i in range(len(xy)):
            hit |= np.linalg.norm(pts - xy[i], axis=1) <= r[i]
        for i in np.flatnonzero(keep):  # a capsule per segment, its radius the larger of its two ends
            p, d = xy[i], xy[i + 1] - xy[i]
            t = np.clip(((pts - p) @ d) / max(float(d @ d), 1e-12), 0.0, 1.0)
            hit |= np.linalg.norm(pts - (p + t[:, None] * d), axis=1) <= max(r[i], r[i + 1])
    out.ravel()[candidates[hit]] = False
    return out


def apply_sketch(lines: np.ndarray, draw: list[SurfaceStroke], erase: list[SurfaceStroke]) -> np.ndarray:
    """The edited line map: erase first, then draw (so a line drawn over an erased one stays)."""
    return draw_lines(erase_lines(lines, check_strokes(erase, "erase")), check_strokes(draw, "draw"))


# ----------------------------------------------------------------------------- storage and images

def pack_lines(lines: np.ndarray) -> str:
    """A 256 x 256 line map as text (base64 of the packed bits, 11 kB) for a string property in the .blend."""
    lines = np.asarray(lines, bool)
    if lines.shape != (MAP_SIZE, MAP_SIZE):
        raise DetailMapError(f"a line map is {MAP_SIZE} x {MAP_SIZE}, not {lines.shape}")
    return base64.b64encode(np.packbits(lines).tobytes()).decode("ascii")


def unpack_lines(text: str) -> np.ndarray:
    """The inverse of `pack_lines`."""
    try:
        bits = np.frombuffer(base64.b64decode(text, validate=True), np.uint8)
    except ValueError:  # binascii.Error included
        raise DetailMapError("a stored line map is not valid base64 text (the file is damaged)") from None
    if bits.size * 8 != MAP_SIZE * MAP_SIZE:
        raise DetailMapError(f"a stored line map holds {bits.size * 8} bits, not {MAP_SIZE * MAP_SIZE}")
    return np.unpackbits(bits).astype(bool).reshape(MAP_SIZE, MAP_SIZE)


MIN_LINE_IMAGE = 32  # pixels a side: a smaller image cannot carry a face's lines


def lines_from_gray(gray: np.ndarray) -> np.ndarray:
    """A painted line-map image (H x W grey or RGB(A), any range; white lines on black) -> bool line map.

    Any square image of at least MIN_LINE_IMAGE px is resampled to 256 x 256; lines are the pixels brighter
    than half the image's range, brightness counted through the alpha channel where there is one (lines
    painted on a transparent image, or in its alpha alone, count). Brush strokes thicker than 2 px are thinned
    to centrelines (a thick brush means the same as a thin one); thin lines stay as they are, so an exported
    line map comes back unchanged.
    """

    g = np.asarray(gray, np.float64)
    if g.ndim == 3 and g.shape[2] in (2, 4):  # grey or colour with alpha: what shows over black
        alpha = g[..., -1]
        colour = g[..., :3].mean(axis=2) if g.shape[2] == 4 else g[..., 0]
        if np.ptp(colour) < 1e-6 and colour.max() <= 0:  # black paint on a transparent image: alpha alone
            colour = np.ones_like(colour)
        g = colour * (alpha / alpha.max() if alpha.max() > 0 else alpha)
    elif g.ndim == 3:
        g = g[..., :3].mean(axis=2) if g.shape[2] >= 3 else g[..., 0]
    if g.ndim != 2 or g.size == 0:
        raise DetailMapError(f"a line-map image must be a 2-D grey or colour image, not shape {np.shape(gray)}")
    h, w = g.shape
    if min(h, w) < MIN_LINE_IMAGE or abs(h - w) > 0.01 * max(h, w):
        raise DetailMapError(f"the line-map image is {w} x {h} pixels; paint the lines on a square image of at "
                             f"least {MIN_LINE_IMAGE} x {MIN_LINE_IMAGE} (the map is {MAP_SIZE} x {MAP_SIZE}) laid "
                             "out in the canonical frame, such as one Export Line Map wrote")
    if not np.isfinite(g).all():
        raise DetailMapError("the line-map image holds NaN or infinite pixels")
    if g.shape != (MAP_SIZE, MAP_SIZE):
        g = resize_area(g, MAP_SIZE) if min(g.shape) >= MAP_SIZE else resize_linear(g, MAP_SIZE)
    lo, hi = float(g.min()), float(g.max())
    if hi - lo < 1e-6:
        return np.zeros((MAP_SIZE, MAP_SIZE), bool)
    mask = g > (lo + hi) / 2
    thick = dilate(open_(mask))
    return np.where(thick, thin(mask), mask)
