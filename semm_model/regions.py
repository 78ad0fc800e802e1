"""Named regions of the canonical 256 x 256 frame: the feature band, the skin, cheeks and chin, the edge
fade, and the width of a wrinkle by region.

Why: FaceScape's maps carry the residue of its smooth base mesh at the lid, lip and nostril outlines (the
*feature band*); wrinkles live on the rest, the *skin*. Measures split the face this way, and the rig keeps
the residue apart from the skin so a mesh that models its own features does not get them engraved.
"""

from __future__ import annotations

import functools

import numpy as np

from .image_ops import distance_to, gaussian_blur
from .landmarks import LANDMARKS_RC

SIZE = 256
# iBUG polygons of the features whose outlines FaceScape's base mesh leaves in its maps.
FEATURE_POLYGONS: dict[str, tuple[int, ...]] = {
    "eye_r": tuple(range(36, 42)), "eye_l": tuple(range(42, 48)), "lips": tuple(range(48, 60)),
    "nose": tuple(range(30, 36))}
BAND_PX = 8.0  # the measures' feature band: the polygons dilated this far
FADE_PX = 12.0  # the detail fades to 0 over the outer 12 px (10 mm) of its region
MM_PER_PX = 214.0 / SIZE  # the frame is about 214 mm wide (canonical_frame.frame_mm)


def polygon_mask(points_rc: np.ndarray, size: int = SIZE) -> np.ndarray:
    """Bool (size, size): pixel centres inside the closed polygon `points_rc` ((N, 2) row/col, 256 px frame)."""
    p = np.asarray(points_rc, np.float64) * size / SIZE
    y, x = np.mgrid[0:size, 0:size] + 0.5
    inside = np.zeros((size, size), bool)
    for (r0, c0), (r1, c1) in zip(p, np.roll(p, -1, 0)):
        if r0 == r1:
            continue
        crosses = (y >= min(r0, r1)) & (y < max(r0, r1))
        at = c0 + (y - r0) * (c1 - c0) / (r1 - r0)
        inside ^= crosses & (x < at)
    return inside


@functools.lru_cache(maxsize=None)
def _distance_to_features(names: tuple[str, ...]) -> np.ndarray:
    inside = np.zeros((SIZE, SIZE), bool)
    for name in names:
        inside |= polygon_mask(LANDMARKS_RC[list(FEATURE_POLYGONS[name])])
    out = distance_to(inside)
    out.flags.writeable = False
    return out


def distance_to_features(names=tuple(FEATURE_POLYGONS)) -> np.ndarray:
    """(256, 256), read-only: px from each pixel to the nearest of the named feature polygons (0 inside)."""
    return _distance_to_features(tuple(names))


def feature_band(dilate: float = BAND_PX, names=tuple(FEATURE_POLYGONS)) -> np.ndarray:
    """Bool (256, 256): the eye, outer-lip and lower-nose polygons dilated `dilate` px."""
    return distance_to_features(names) <= dilate


def skin_ring(inner: float = 4.0, outer: float = 14.0, names=tuple(FEATURE_POLYGONS)) -> np.ndarray:
    """Bool (256, 256): the skin between `inner` and `outer` px from the named feature polygons."""
    d = distance_to_features(names)
    return (d > inner) & (d <= outer)


@functools.lru_cache(maxsize=1)
def cheeks_and_chin() -> np.ndarray:
    """Bool (256, 256): the cheeks (below the eyes, beside the nose and mouth) and the chin, clear of the
    feature band: where skin texture shows most on a close-up."""
    rows, cols = np.mgrid[0:SIZE, 0:SIZE] + 0.5
    eye_bottom = max(LANDMARKS_RC[40, 0], LANDMARKS_RC[47, 0]) + 10
    mouth_right, mouth_left = LANDMARKS_RC[48, 1], LANDMARKS_RC[54, 1]
    cheek_rows = (rows > eye_bottom) & (rows < LANDMARKS_RC[57, 0])
    cheeks = cheek_rows & (((cols > 30) & (cols < mouth_right - 10)) | ((cols > mouth_left + 10) & (cols < 226)))
    chin = (rows > LANDMARKS_RC[57, 0] + 10) & (rows < 246) & (np.abs(cols - LANDMARKS_RC[8, 1]) < 36)
    out = (cheeks | chin) & ~feature_band()
    out.flags.writeable = False
    return out


def edge_fade(support: np.ndarray, width: float = FADE_PX) -> np.ndarray:
    """Float32 weights 0..1: a smoothstep from 0 at the edge of `support` (bool; the frame's border counts as
    an edge) to 1 at `width` px inside it, 0 outside. Detail times this ends softly instead of in a line.
    The few supports in use are kept (a sketch keeps its face's support), read-only."""
    support = np.asarray(support, bool)
    return _edge_fade(np.packbits(support).tobytes(), support.shape, float(width))


@functools.lru_cache(maxsize=8)
def _edge_fade(bits: bytes, shape: tuple[int, int], width: float) -> np.ndarray:
    support = np.unpackbits(np.frombuffer(bits, np.uint8), count=shape[0] * shape[1]).reshape(shape).astype(bool)
    padded = np.pad(support, 1, constant_values=False)
    inside = distance_to(~padded, limit=width + 1)[1:-1, 1:-1] - 0.5
    t = np.clip(inside / width, 0.0, 1.0)
    out = np.where(support, t * t * (3 - 2 * t), 0.0).astype(np.float32)
    out.flags.writeable = False
    return out


# A wrinkle's valley (Gaussian sigma, mm) by region: the widths of the procedural teacher's wrinkle families
# (their px widths times MM_PER_PX), so a sketched line looks like the wrinkles the model makes there.
WRINKLE_SIGMA_MM = {"forehead": 1.4, "glabella": 1.3, "crow": 1.1, "undereye": 1.0, "nasolabial": 1.7,
                    "perioral": 0.9, "chin": 1.5, "cheek": 1.0}
WRINKLE_SHOULDER = 0.3  # the tissue beside a valley is raised: this fraction of its depth, 2.4 sigma out
LINE_BLUR_PX = 0.7  # a drawn line's valley is smoothed this much along and across it


def _zones() -> dict[str, tuple[tuple[float, float], tuple[float, float]]]:
    """Region centres (row, col) and spreads (rows, cols) in px; subject-right ones mirrored at the midline."""
    L, mid = LANDMARKS_RC, 127.7
    eye_r, eye_l = L[36:42].mean(0), L[42:48].mean(0)
    zones = {"forehead": ((22.0, mid), (18.0, 70.0)), "glabella": (((L[21] + L[22]) / 2 + [10, 0]), (12.0, 10.0)),
             "perioral": (L[48:60].mean(0), (16.0, 26.0)), "chin": (L[8] - [22, 0], (14.0, 30.0))}
    for side, eye, corner, mouth in (("r", eye_r, L[36], L[48]), ("l", eye_l, L[45], L[54])):
        out = -1.0 if side == "r" else 1.0
        zones[f"crow_{side}"] = (corner + [2, 14 * out], (12.0, 10.0))
        zones[f"undereye_{side}"] = (eye + [14, 0], (7.0, 18.0))
        zones[f"nasolabial_{side}"] = ((L[31 if side == "r" else 35] + mouth) / 2 + [0, 10 * out], (18.0, 8.0))
        zones[f"cheek_{side}"] = (eye + [45, 12 * out], (24.0, 22.0))
    return {k: (tuple(map(float, c)), s) for k, (c, s) in zones.items()}


@functools.lru_cache(maxsize=1)
def wrinkle_sigma_px() -> np.ndarray:
    """Float32 (256, 256): the valley sigma (px) a wrinkle drawn there gets, blended between regions."""
    rows, cols = np.mgrid[0:SIZE, 0:SIZE] + 0.5
    total, weight = np.zeros((SIZE, SIZE)), np.full((SIZE, SIZE), 1e-3)  # far from all: the cheek's width
    total += 1e-3 * WRINKLE_SIGMA_MM["cheek"]
    for name, ((r, c), (sr, sc)) in _zones().items():
        w = np.exp(-0.5 * (((rows - r) / sr) ** 2 + ((cols - c) / sc) ** 2))
        total += w * WRINKLE_SIGMA_MM[name.rsplit("_", 1)[0] if name[-2:] in ("_r", "_l") else name]
        weight += w
    out = (total / weight / MM_PER_PX).astype(np.float32)
    out.flags.writeable = False
    return out


def wrinkle_valley(lines: np.ndarray) -> np.ndarray:
    """Float32 (256, 256): the unit-depth profile of wrinkles along `lines` (bool), each with its region's
    width (`wrinkle_sigma_px`): 1 on the line, falling off as a Gaussian, the tissue beside it raised by
    WRINKLE_SHOULDER (negative values) before it flattens. Depth times this, subtracted, is a wrinkle."""
    lines = np.asarray(lines, bool)
    if not lines.any():
        return np.zeros((SIZE, SIZE), np.float32)
    sigma_map = wrinkle_sigma_px()
    dist, nearest = distance_to(lines, with_nearest=True, limit=6 * float(sigma_map.max()))
    sigma = sigma_map.ravel()[np.maximum(nearest, 0)].reshape(lines.shape)
    shoulder = lambda x: WRINKLE_SHOULDER * np.exp(-0.5 * ((x - 2.4 * sigma) / sigma) ** 2)  # noqa: E731
    profile = (np.exp(-0.5 * (dist / sigma) ** 2) - shoulder(dist)) / (1.0 - shoulder(0.0))  # 1 on the line
    profile = np.where(dist < 6 * sigma, profile, 0.0)
    # the 1-px line's steps would bead the valley's floor and shoulders: smoothed, then scaled back to 1 on
    # the line (each pixel by the smoothed value of its nearest line pixel)
    smooth = gaussian_blur(profile.astype(np.float32), LINE_BLUR_PX)
    scale = np.where(nearest >= 0, smooth.ravel()[np.maximum(nearest, 0)], 1.0).reshape(lines.shape)
    return np.where(scale > 1e-6, smooth / np.maximum(scale, 1e-6), 0.0).astype(np.float32)
