"""Named regions of the canonical 256 x 256 frame: the feature band, the skin, cheeks and chin, the edge
fade, and the width of a wrinkle by region.

Why: FaceScape's maps carry the residue of its smooth base mesh at the lid, lip and nostril outlines (the
*feature band*); wrinkles live on the rest, the *skin*. Measures split the face this way, and the rig keeps
the residue apart from the skin so a mesh that models its own features does not get them engraved.
"""

from __future__ import annotations

import functools

import numpy as np

from .detail_maps import upsample_smooth
from .image_ops import distance_to, gaussian_blur
from ..landmarks import LANDMARKS_RC

SIZE = 256
# iBUG polygons of the features whose outlines FaceScape's base mesh leaves in its maps.
FEATURE_POLYGONS: dict[str, tuple[int, ...]] = {
    "eye_r": tuple(range(36, 42)), "eye_l": tuple(range(42, 48)), "lips": tuple(range(48, 60)),
    "nose": tuple(range(30, 36))}
BAND_PX = 8.0  # the measures' feature band: the polygons dilated this far
FADE_PX = 12.0  # the detail fades to 0 over the outer 12 px (10 mm) of its region
MM_PER_PX = 214.0 / SIZE  # the frame is about 214 mm wide (detail_maps.frame_mm)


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


def _by_region(values: dict[str, float]) -> np.ndarray:
    """(256, 256) float64: a per-region value (`_zones`' names without their side) blended by the zones'
    Gaussian weights; far from all of them, the cheek's."""
    rows, cols = np.mgrid[0:SIZE, 0:SIZE] + 0.5
    total, weight = np.full((SIZE, SIZE), 1e-3 * values["cheek"]), np.full((SIZE, SIZE), 1e-3)
    for name, ((r, c), (sr, sc)) in _zones().items():
        w = np.exp(-0.5 * (((rows - r) / sr) ** 2 + ((cols - c) / sc) ** 2))
        total += w * values[name.rsplit("_", 1)[0] if name[-2:] in ("_r", "_l") else name]
        weight += w
    return total / weight


@functools.lru_cache(maxsize=1)
def wrinkle_sigma_px() -> np.ndarray:
    """Float32 (256, 256), read-only: the valley sigma (px) a wrinkle drawn there gets, blended between regions."""
    out = (_by_region(WRINKLE_SIGMA_MM) / MM_PER_PX).astype(np.float32)
    out.flags.writeable = False
    return out


# A drawn wrinkle's depth at rest (mm, at 30) by region. Lemperle G et al. 2001, Plast Reconstr Surg 108:1735
# "A classification of facial wrinkles" (profilometry of silicone replicas): a mild (grade 1) nasolabial
# wrinkle is under 0.2 mm deep. Akazaki S et al. 2002, Br J Dermatol 147:689: crow's feet stay shallow before
# 40, deepen fast from 40 and plateau at 60. Luebberding S et al. 2014, Dermatol Surg 40:22 (fringe
# projection, 200 people 20-70): glabellar lines do not show clinically before 40, periorbital lines first.
# The per-region values between are assumed: a young fold is a shadow, not a groove.
WRINKLE_DEPTH_MM = {"forehead": 0.15, "glabella": 0.10, "crow": 0.07, "undereye": 0.05, "nasolabial": 0.20,
                    "perioral": 0.06, "chin": 0.10, "cheek": 0.08}
WRINKLE_AGEING_PER_YEAR = 0.05  # a line's depth grows by this share of its depth at 30 a year: 2.5 times by 60,
#   Akazaki 2002's deep group against its young one (their curve is steeper from 40; linear here, so a frame's
#   ageing stays linear in years, as the shader rig's basis needs)
AGEING_REGIONS = ("forehead", "glabella", "crow", "undereye", "nasolabial", "perioral")  # where lines fold with
#   expression (Luebberding 2014's forehead, glabellar and periorbital lines); cheek and chin lines keep the
#   fitted ageing only: deepening them raised lumps between them by 70


@functools.lru_cache(maxsize=1)
def wrinkle_depth_mm() -> np.ndarray:
    """Float32 (256, 256), read-only: the depth (mm, at rest, at 30) a wrinkle drawn there gets."""
    out = _by_region(WRINKLE_DEPTH_MM).astype(np.float32)
    out.flags.writeable = False
    return out


@functools.lru_cache(maxsize=1)
def ageing_weight() -> np.ndarray:
    """Float32 (256, 256) 0..1, read-only: where lines deepen with age as published (AGEING_REGIONS)."""
    out = _by_region({k: float(k in AGEING_REGIONS) for k in WRINKLE_DEPTH_MM}).astype(np.float32)
    out.flags.writeable = False
    return out


def wrinkle_ageing(age: float) -> float:
    """How deep a face's lines are at rest at `age` (years) against at 30: WRINKLE_AGEING_PER_YEAR a year,
    never below a quarter."""
    return max(1.0 + WRINKLE_AGEING_PER_YEAR * (float(age) - 30.0), 0.25)


def wrinkle_valley(lines: np.ndarray, size: int = SIZE) -> np.ndarray:
    """Float32 (size, size): the unit-depth profile of wrinkles along `lines` (bool, 256 x 256), each with its
    region's width (`wrinkle_sigma_px`): 1 on the line, falling off as a Gaussian, the tissue beside it raised
    by WRINKLE_SHOULDER (negative values) before it flattens. Depth times this, subtracted, is a wrinkle.
    Above 256 the valleys are drawn at `size` (`valleys_at`), so they stay crisp."""
    lines = np.asarray(lines, bool)
    if not lines.any():
        return np.zeros((size, size), np.float32)
    if size != SIZE:
        return valleys_at(lines, size)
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


# Above 256 a valley is drawn at the map's own size: the line pixels' centres, smoothed along the line, are
# splatted at N as a line density and blurred once per width, so a line keeps its width in mm and its
# path between the 256 pixels' steps instead of the blur an upsampled 256 valley would bring. A wrinkle is a
# fold, not a cut: its floor is as round as its width (no crease narrower than the valley: replica
# profiles of crow's feet and forehead lines are V-to-U shaped valleys 0.5-3 mm wide, Akazaki S et al. 2002,
# Br J Dermatol 147:689), and the tissue beside it bulges low and wide (SHOULDER_*), never as a bright rim.
SHOULDER_WIDTH, SHOULDER_SHARE = 3.0, 0.15  # the raised tissue: a Gaussian 3x as wide, 0.15 of the valley's
#   peak, so about a tenth of the depth is raised 3-4 mm beside it (assumed)
NASOLABIAL_SHIFT = 1.6  # the nasolabial fold is the cheek folding over the lip: its raised side lies this many
#   sigmas towards the cheek (away from the midline), none on the lip's side (assumed, from the fold's anatomy)
SIGMA_LEVELS_MM = (0.8, 1.05, 1.35, 1.75)  # the widths the valleys are drawn at (WRINKLE_SIGMA_MM between)
VALLEY_CAP, SHOULDER_CAP = 2.0, 0.4  # where lines meet, their valleys and raised sides add up to about this
WIDE_SIZE = 512  # the valleys are drawn at this size (2.6 px a sigma or more) and upsampled smoothly


def line_samples(lines: np.ndarray, passes: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 1-px line map (256 x 256) as a path: the ends (row, col, px) of each link between neighbouring line
    pixels, every pixel moved `passes` times to the mean of itself and its neighbours (the staircase of a
    slanted line becomes the line), and each link's length. Diagonal links that cut an L corner are left out."""
    rows, cols = np.nonzero(lines)
    index = -np.ones((SIZE + 2, SIZE + 2), np.int64)
    index[rows + 1, cols + 1] = np.arange(rows.size)
    links = []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        other = index[rows + 1 + dr, cols + 1 + dc]
        keep = other >= 0
        if dr and dc:  # a diagonal link only where no pixel joins the two already
            keep &= (index[rows + 1 + dr, cols + 1] < 0) & (index[rows + 1, cols + 1 + dc] < 0)
        links.append(np.stack([np.flatnonzero(keep), other[keep]], 1))
    links = np.concatenate(links)
    pos = np.stack([rows, cols], 1).astype(np.float64) + 0.5
    degree = np.bincount(links.ravel(), minlength=rows.size) + 1.0
    for _ in range(passes):
        total = pos.copy()
        np.add.at(total, links[:, 0], pos[links[:, 1]])
        np.add.at(total, links[:, 1], pos[links[:, 0]])
        pos = total / degree[:, None]
    a, b = pos[links[:, 0]], pos[links[:, 1]]
    return a, b, np.linalg.norm(b - a, axis=1)


def valleys_at(lines: np.ndarray, size: int) -> np.ndarray:
    """`wrinkle_valley` drawn at `size` (> 256): each link of `line_samples` splatted as a line density and
    blurred by its region's width (`wrinkle_sigma_px`, in mm; at WIDE_SIZE, which holds it, then upsampled),
    the tissue beside it raised low and wide (SHOULDER_*; on the cheek's side of a nasolabial fold): 1 on a
    straight line."""
    a, b, length = line_samples(lines)
    f = size / SIZE
    steps = np.maximum(np.ceil(length * f * 2), 1).astype(np.int64)  # samples half an output pixel apart
    link = np.repeat(np.arange(len(a)), steps)
    t = (np.arange(steps.sum()) - np.repeat(np.cumsum(steps) - steps, steps) + 0.5) / steps[link]
    points = a[link] + t[:, None] * (b[link] - a[link])  # in 256 px
    weight = length[link] / steps[link]  # 256 px of line per sample
    cell = np.clip(points.astype(int), 0, SIZE - 1)
    levels = np.log(SIGMA_LEVELS_MM)
    sigma_mm = wrinkle_sigma_px()[cell[:, 0], cell[:, 1]] * MM_PER_PX
    at = np.clip(np.interp(np.log(sigma_mm), levels, np.arange(len(levels))), 0, len(levels) - 1)
    low = np.minimum(at.astype(int), len(levels) - 2)
    share = at - low  # each sample's weight split between the two widths around its own
    lateral = nasolabial_share()[cell[:, 0], cell[:, 1]]
    outward = np.where(points[:, 1] < SIZE / 2, -1.0, 1.0)  # towards the cheek: away from the midline
    wide_size = min(size, WIDE_SIZE)
    wide = np.zeros((wide_size, wide_size))
    scale = wide_size / SIZE
    for k, level_mm in enumerate(SIGMA_LEVELS_MM):
        w = weight * (np.where(low == k, 1 - share, 0.0) + np.where(low + 1 == k, share, 0.0))
        if w.any():
            sigma = np.hypot(level_mm, LINE_BLUR_PX * MM_PER_PX) / MM_PER_PX  # 256 px, as at 256
            at_wide = points * scale - 0.5
            wide += _line_blur(_splat(at_wide, w * scale, wide_size), sigma * scale)
            raised = at_wide.copy()
            raised[:, 1] += lateral * outward * NASOLABIAL_SHIFT * sigma * scale
            wide -= SHOULDER_SHARE * _line_blur(_splat(raised, w * scale, wide_size), SHOULDER_WIDTH * sigma * scale)
    v = upsample_smooth(wide.astype(np.float32), size) / (1 - SHOULDER_SHARE)
    v = np.where(v > 0, v / (1 + (v / VALLEY_CAP) ** 4) ** 0.25,  # where lines meet: smooth minima
                 -v / (1 + (v / SHOULDER_CAP) ** 4) ** 0.25 * -1)
    return v.astype(np.float32)


@functools.lru_cache(maxsize=1)
def nasolabial_share() -> np.ndarray:
    """Float32 (256, 256), read-only: how much of a line's region weight there is the nasolabial folds'
    (0..1), so their raised side moves onto the cheek."""
    out = _by_region({k: float(k == "nasolabial") for k in WRINKLE_SIGMA_MM}).astype(np.float32)
    out.flags.writeable = False
    return out


def _line_blur(density: np.ndarray, sigma: float) -> np.ndarray:
    """A line density blurred by a Gaussian of `sigma` px, scaled so a straight line of unit density peaks at
    1 (the blur's cross-section); separable, edges zero."""
    radius = int(np.ceil(3.5 * sigma))
    x = np.arange(-radius, radius + 1)
    kernel = np.exp(-0.5 * (x / sigma) ** 2)
    kernel /= kernel.sum()
    out = density
    for axis in (0, 1):
        padded = np.pad(out, [(radius, radius) if a == axis else (0, 0) for a in (0, 1)])
        n = out.shape[axis]
        acc = np.zeros_like(out)
        for k, w in enumerate(kernel):
            acc += w * (padded[k:k + n] if axis == 0 else padded[:, k:k + n])
        out = acc
    return out * np.sqrt(2 * np.pi) * sigma


def _splat(points: np.ndarray, weight: np.ndarray, n: int) -> np.ndarray:
    """Weights added bilinearly at sub-pixel `points` (row, col; pixel centres at integers) of an (n, n)
    float32 canvas."""
    r0, c0 = np.floor(points[:, 0]).astype(np.int64), np.floor(points[:, 1]).astype(np.int64)
    fr, fc = points[:, 0] - r0, points[:, 1] - c0
    index, weights = [], []
    for dr, wr in ((0, 1 - fr), (1, fr)):
        for dc, wc in ((0, 1 - fc), (1, fc)):
            index.append(np.clip(r0 + dr, 0, n - 1) * n + np.clip(c0 + dc, 0, n - 1))
            weights.append(weight * wr * wc)
    out = np.bincount(np.concatenate(index), weights=np.concatenate(weights), minlength=n * n)
    return out.reshape(n, n).astype(np.float32)


# The regions an animator shapes the change by (`region_strengths.RegionStrengths`): `_zones`' regions under
# the names animators use (Reallusion's CC Blender Tools' wrinkle regions), plus the nose and the neck the
# frame's lower edge covers. Subject-right is the frame's left half (iBUG's 36 is the right eye's outer corner).
STRENGTH_REGIONS: dict[str, str | None] = {
    "forehead": "forehead", "glabella": "glabella", "crow_right": "crow_r", "crow_left": "crow_l",
    "lower_lid_right": "undereye_r", "lower_lid_left": "undereye_l", "nose": None, "cheek_right": "cheek_r",
    "cheek_left": "cheek_l", "nasolabial_right": "nasolabial_r", "nasolabial_left": "nasolabial_l",
    "mouth": "perioral", "chin": "chin", "neck": None}
REGION_SHARPNESS = 3.0  # the zones' Gaussians to this power before they are normalised: regions that meet
#   over a few mm (assumed) instead of the wide blends `_by_region` uses for widths and depths


def _strength_zones() -> dict[str, tuple[tuple[float, float], tuple[float, float]]]:
    """STRENGTH_REGIONS' centres and spreads (px): `_zones` (unchanged: widths and depths keep them), the nose
    along the bridge to the tip, the neck beside and below the chin at the frame's lower edge."""
    zones, L = _zones(), LANDMARKS_RC
    extra = {"nose": (tuple(map(float, L[27:36].mean(0))), (22.0, 10.0)),
             "neck": ((266.0, float(L[8, 1])), (14.0, 90.0))}
    return {name: zones[zone] if zone else extra[name] for name, zone in STRENGTH_REGIONS.items()}


def _unshaped_zones() -> dict[str, tuple[tuple[float, float], tuple[float, float]]]:
    """Zones no region strength covers, which hold their pixels against the regions around them: the eyes
    and upper lids (no region of STRENGTH_REGIONS; without them the wide cheek zone took the upper lids)."""
    L = LANDMARKS_RC
    return {f"eye_{side}": (tuple(map(float, L[a:a + 6].mean(0) - [4, 0])), (7.0, 16.0))
            for side, a in (("r", 36), ("l", 42))}


@functools.lru_cache(maxsize=1)
def region_masks() -> np.ndarray:
    """Float32 (len(STRENGTH_REGIONS), 256, 256), read-only: each region's smooth share of every pixel, 0..1,
    summing to at most 1 (the zones' sharpened Gaussians normalised, with `_unshaped_zones`' among them: the
    eyes belong to none): no hard box edges, so a region's strength changes the change without a seam."""
    rows, cols = np.mgrid[0:SIZE, 0:SIZE] + 0.5
    g = np.stack([np.exp(-0.5 * REGION_SHARPNESS * (((rows - r) / sr) ** 2 + ((cols - c) / sc) ** 2))
                  for (r, c), (sr, sc) in (*_strength_zones().values(), *_unshaped_zones().values())])
    out = (g / (g.sum(0) + 1e-12))[:len(STRENGTH_REGIONS)].astype(np.float32)
    out /= np.maximum(out.sum(0), 1.0)  # float32 rounding never lifts the sum past 1
    out.flags.writeable = False
    return out
