"""Micro detail for generated faces at 512 to 4096 px: pores and the skin's microrelief (the network of
primary furrows), by region and age, from published skin measurements.

Why: at 256 px the canonical frame is 0.84 mm a pixel, so the teacher's maps cannot hold a pore; this layer
adds them at high resolution and carries nothing the 256 map has (its 256 block means are exactly 0), so the
256 maps the model trains on keep their fitted statistics.
"""

from __future__ import annotations

import functools

import numpy as np

from .detail_maps import MAP_SIZES, MM_PER_MODEL_UNIT, downsample, upsample, upsample_rows, upsample_smooth
from ..errors import InputError
from ..landmarks import LANDMARKS_RC
from ..input_checks import checked
from .regions import MM_PER_PX, SIZE, distance_to_features
from ..vocabulary import AGE_LIMITS

FRAME_MM = MM_PER_PX * SIZE  # 214 mm across the frame
REGIONS = ("forehead", "nose", "cheeks", "chin", "other")

# ---- pores: follicle openings ----------------------------------------------------------------------------
# Pagnoni A, Kligman AM et al. 1994, Br J Dermatol 131:862 "Determination of density of follicles on various
# regions of the face by cyanoacrylate biopsy": 455 follicles/cm2 on the lateral forehead, up to 1220/cm2 on
# the nose (figures as quoted by the sebaceous-gland literature), density falling from the centre outwards.
PORES_PER_CM2 = {"forehead": 455.0, "nose": 1220.0,
                 "cheeks": 400.0,  # Pagnoni 1994's cheek figure not retrieved: below the nose, near the forehead
                 "chin": 600.0,  # not retrieved: central face, between the lateral forehead and the nose
                 "other": 300.0}  # temples, jaw, upper lip: Otberg N et al. 2004, J Invest Dermatol 122:14,
#                                   found 292 follicles/cm2 on the forehead, the face's lower reading
# Opening diameter (mm, median of a lognormal): no regional table was retrieved. Flament F et al. 2015, Clin
# Cosmet Investig Dermatol 8:85 "Facial skin pores: a multiethnic study" counts a pore as visible above
# 250 um (their detection threshold); at 20 years these medians put 7 % of the forehead's openings above it,
# 5 % of the cheek's and 3 % of the nose's: 34, 20 and 40 visible pores a cm2, more dilated pores on the nose
# and forehead than on the cheek (Jung HJ et al. 2014, Korean J Dermatol 52:851). Assumed: most openings are
# the small vellus ones, the visible pores their tail.
PORE_DIAMETER_MM = {"forehead": 0.14, "nose": 0.12, "cheeks": 0.13, "chin": 0.13, "other": 0.12}
PORE_DIAMETER_LOG_SD = 0.4  # lognormal spread (assumed)
VISIBLE_PORE_MM = 0.25  # Flament 2015's threshold
PORE_DEPTH_AT_VISIBLE_MM = 0.125  # depth not retrieved: openings are funnels (Roh M et al. 2006, Br J Dermatol
#   155:890); assumed half as deep as wide at the visible size, depth growing with the opening's area, so the
#   small vellus openings stay shallow
PORE_DEPTH_MAX_MM = 0.2  # assumed cap for the largest openings
PORE_GROWTH_PER_YEAR = 0.005  # Roh 2006: pore size grows with age; Flament 2015: it plateaus -> +0.5 %/year
PORE_GROWTH_AGES = (20.0, 60.0)  # from 20 to 60, flat after (assumed span)
PORE_ELONGATION_AT_60 = 1.4  # aspect: "pores deformed from a circular to a long elliptic shape" in the 40s
#                              and 60s (Skin Res Technol 2018;24:304, PMID 29383766); value assumed
# ---- microrelief: primary furrows --------------------------------------------------------------------------
# The primary lines cross where the follicles open (a common textbook description, not checked against one
# source here), so the network links each follicle to its nearest neighbours: 0.3-0.6 mm polygons from the
# densities above, in the textbook 0.1-1 mm range. Depth 20-200 um (Bibb R, "Medical Modelling", Woodhead
# 2006, sec. 6.17.3). Corcuff P, de Rigal J, Leveque JL et al. 1983, J Soc Cosmet Chem 34:177 "Skin relief
# and aging" (forearm replicas, 2-98 years): furrow depth unchanged to 40, deepening from 50 to over 100 um
# after 80; the secondary direction fades between 50 and 80.
FURROW_DEPTH_MM = 0.040  # adult, before 40 (Corcuff 1983's adults)
FURROW_DEEPENING_MM_PER_YEAR = 0.00133  # after 40: 40 um -> 100 um at 85
FURROW_WIDTH_MM = 0.10  # at half depth: assumed
FURROW_DEPTH_SCALE = {"forehead": 1.0, "nose": 0.6, "cheeks": 1.0, "chin": 0.9, "other": 0.9}  # assumed: the
#   nose's sebaceous skin is smoother
FURROW_NEIGHBOURS = 4  # each follicle joins its 4 nearest (about 5 furrows meet at a node)
FURROW_DEPTH_LOG_SD = 0.3  # furrow-to-furrow spread (assumed)
FURROW_JOIN = 1.5  # crossing furrows deepen by 1 - exp(-1.5 n) (n furrows), not n-fold
FURROW_SHOULDER = (3.0, 0.35)  # width (x the furrow's) and share of depth of a soft shoulder: the plateaus
#   between furrows are domed, not flat (assumed)
SECONDARY_WEIGHT = (0.85, 0.02, 0.15)  # depth of furrows across the principal direction: young value, loss
#   a year after 35, floor. Lagarde JM, Rouvrais C, Black D 2005, Skin Res Technol 11:110 "Topography and
#   anisotropy of the skin surface with ageing": anisotropy rises, furrow density falls; rates assumed
LINE_ANGLE_DEG = {"forehead": 0.0, "nose": 0.0, "cheeks": 60.0, "chin": 0.0, "other": 0.0}  # principal
#   direction (counter-clockwise from the columns axis, image-left cheek; mirrored on the right): relaxed skin
#   tension lines, across the brow, nose and chin, along the nasolabial fold on the cheeks, radial at the outer
#   eye corners (crow's feet: Corcuff P, Leveque JL et al. 1987, J Soc Cosmet Chem 38:145) and round the lips
FOLLICLE_GAP = 1.0  # follicles nearer than this x the mean spacing are pushed apart (assumed hard core)
FOLLICLE_SPREAD_STEPS = 3  # relaxation steps
SIGMA_MIN_PX = 0.55  # pits and furrows narrower than this are widened at constant volume (no aliasing)
MAX_RADIUS_PX = 12  # pit stamps reach 2.5 sigma, at most this far
MICRO_STRENGTH = 0.5  # the micro layer at half its measured relief: shaded without the skin's translucency
# (subsurface scattering softens it), the full depths read as stucco on a close-up


def _soft(center, radii) -> np.ndarray:
    """(256, 256) float64: 1 inside an axis-aligned ellipse (row, col radii), falling off softly outside."""
    rr, cc = np.mgrid[0:SIZE, 0:SIZE] + 0.5
    u, v = (rr - center[0]) / radii[0], (cc - center[1]) / radii[1]
    return np.exp(-0.5 * (u * u + v * v) ** 2)


@functools.lru_cache(maxsize=1)
def region_weights() -> dict[str, np.ndarray]:
    """(256, 256) soft weights of the five regions (summing to 1) and of the eyelids and lips (0..1)."""
    mid = LANDMARKS_RC[27:31, 1].mean()
    w = {"forehead": _soft((24, mid), (22, 60)), "nose": _soft((LANDMARKS_RC[[27, 30], 0].mean(), mid), (26, 13)),
         "cheeks": _soft((135, 62), (28, 26)) + _soft((135, 2 * mid - 62), (28, 26)),  # as the teacher's
         "chin": _soft((222, mid), (20, 40))}
    total = sum(w.values())
    w = {k: v / np.maximum(total, 1) for k, v in w.items()}
    w["other"] = 1 - sum(w.values())
    eyes = [LANDMARKS_RC[36:42].mean(0), LANDMARKS_RC[42:48].mean(0)]
    w["lids"] = np.clip(sum(_soft(c, (13, 21)) for c in eyes), 0, 1)
    w["lips"] = np.clip(1 - distance_to_features(("lips",)) / 3, 0, 1)
    return {k: v.astype(np.float32) for k, v in w.items()}


def _mix(values: dict[str, float]) -> np.ndarray:
    """(256, 256): a per-region constant blended by the region weights."""
    w = region_weights()
    return sum(w[k] * values[k] for k in REGIONS)


@functools.lru_cache(maxsize=1)
def _line_angles() -> np.ndarray:
    """(2, 256, 256) float32: the furrows' principal direction a as a doubled-angle unit vector (cos 2a,
    sin 2a): the regions' directions blended, then radial round the outer eye corners and the mouth."""
    w = region_weights()
    rr, cc = np.mgrid[0:SIZE, 0:SIZE] + 0.5
    side = np.where(cc < SIZE / 2, 1, -1)  # the image-right cheek mirrors the left
    a = {k: np.deg2rad(LINE_ANGLE_DEG[k]) * (side if k == "cheeks" else 1) for k in REGIONS}
    vec = np.stack([sum(w[k] * np.cos(2 * a[k]) for k in REGIONS), sum(w[k] * np.sin(2 * a[k]) for k in REGIONS)])
    mouth = LANDMARKS_RC[[62, 66]].mean(0)
    for centre, shift, radii, pull in ((LANDMARKS_RC[36], (0, -14), (18, 16), 1.0),
                                       (LANDMARKS_RC[45], (0, 14), (18, 16), 1.0),
                                       (mouth, (0, 0), (24, 42), 1 - w["chin"])):
        radial = 2 * np.arctan2(-(rr - centre[0]), cc - centre[1])
        vec += _soft(centre + shift, radii) * pull * (np.stack([np.cos(radial), np.sin(radial)]) - vec)
    return (vec / (np.hypot(*vec) + 1e-9)).astype(np.float32)


@functools.lru_cache(maxsize=1)
def _hilbert(g: int) -> tuple[np.ndarray, np.ndarray]:
    """The g x g cells (row-major index) in the order a Hilbert curve visits them, and the flat 256 px cell
    each lies in: neighbours along the curve are neighbours in the plane, so a running sum along it keeps
    cells evenly spread (blue noise)."""
    n = 1 << int(np.ceil(np.log2(g)))
    y, x = np.divmod(np.arange(g * g), g)
    d = np.zeros(g * g, np.int64)
    s = n // 2
    while s:
        rx, ry = (x & s) > 0, (y & s) > 0
        d += s * s * ((3 * rx) ^ ry)
        flip = ~ry & rx
        x, y = np.where(flip, n - 1 - x, x), np.where(flip, n - 1 - y, y)
        x, y = np.where(ry, x, y), np.where(ry, y, x)
        s //= 2
    order = np.argsort(d)
    r, c = np.divmod(order, g)
    return order, ((2 * r + 1) * SIZE // (2 * g)) * SIZE + (2 * c + 1) * SIZE // (2 * g)


def _follicles(rng: np.random.Generator, mask: np.ndarray | None):
    """Follicle openings in frame units (0..1, row/col), the cells of a grid at the nose's density that
    hold them, and two standard normals each (pore size, furrow depth). Cells are kept by a running sum of
    the local density along a Hilbert curve (evenly spread, as follicles keep apart), each point anywhere in
    its cell; the same person whatever the size or mask, which only drops the follicles outside it."""
    w = region_weights()
    density = _mix(PORES_PER_CM2) / 100 * (1 - w["lids"]) * (1 - w["lips"])  # per mm2
    g = int(np.ceil(FRAME_MM * np.sqrt(PORES_PER_CM2["nose"] / 100)))
    order, at = _hilbert(g)
    total = np.cumsum(density.ravel()[at] * (FRAME_MM / g) ** 2) + rng.random()
    cells = np.sort(order[np.diff(np.floor(total), prepend=0) > 0])
    pts = (np.stack(np.divmod(cells, g), -1) + rng.random((len(cells), 2))) / g
    z = rng.standard_normal((len(cells), 2))
    if mask is not None:
        keep = mask[tuple((pts * SIZE).astype(np.int64).T)]
        pts, cells, z = pts[keep], cells[keep], z[keep]
    return pts, cells, g, z


def _network(pts: np.ndarray, cells: np.ndarray, g: int) -> tuple[np.ndarray, np.ndarray]:
    """Furrows as pairs of follicle indices: each follicle joined to its nearest neighbours (within 2 cells)."""
    n, side = len(pts), g + 4  # cells padded by 2 empty ones; index n is "nobody", far away
    lut = np.full(side * side, n, np.int32)
    held = (cells // g + 2) * side + cells % g + 2
    lut[held] = np.arange(n)
    rows, cols = (np.append(x, np.float32(1e3)) for x in pts.T.astype(np.float32))
    off = [i * side + j for i in range(-2, 3) for j in range(-2, 3) if 0 < i * i + j * j < 8]  # 20 cells
    cand = np.stack([lut[held + o] for o in off], 1)  # (n, 20): the follicle in each, or nobody
    dist = (rows[cand] - rows[:n, None]) ** 2 + (cols[cand] - cols[:n, None]) ** 2
    who = np.take_along_axis(cand, np.argpartition(dist, FURROW_NEIGHBOURS, 1)[:, :FURROW_NEIGHBOURS], 1).T
    mine, who = np.tile(np.arange(n), FURROW_NEIGHBOURS), who.ravel()
    ok = who < n
    pair = np.unique(np.minimum(mine, who)[ok] * n + np.maximum(mine, who)[ok])
    return pair // n, pair % n


def _spread(pts: np.ndarray, ends: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """`pts` pushed apart along their links where closer than FOLLICLE_GAP of the local mean spacing
    (follicles keep a distance from each other), a few relaxation steps; the density is unchanged."""
    at = np.minimum((pts * SIZE).astype(np.int64), SIZE - 1)
    gap = FOLLICLE_GAP / np.sqrt(_mix(PORES_PER_CM2)[at[:, 0], at[:, 1]] / 100) / FRAME_MM  # frame units
    a, b = ends
    gap = (gap[a] + gap[b]) / 2
    pts = pts.copy()
    for _ in range(FOLLICLE_SPREAD_STEPS):
        d = pts[b] - pts[a]
        dist = np.hypot(d[:, 0], d[:, 1]) + 1e-12
        push = d * (np.maximum(gap - dist, 0) / dist / 4)[:, None]  # each end moves a quarter of the overlap
        for k in (0, 1):
            pts[:, k] += np.bincount(b, push[:, k], len(pts)) - np.bincount(a, push[:, k], len(pts))
    return np.clip(pts, 0, 1 - 1e-9)


def _directions(at: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cos, sin of the principal line direction at 256 px cells `at` ((n, 2) row/col)."""
    cos2, sin2 = _line_angles()[:, at[:, 0], at[:, 1]]
    return np.sqrt((1 + cos2) / 2), np.where(sin2 < 0, -1, 1) * np.sqrt((1 - cos2) / 2)


def _pits(pts: np.ndarray, z: np.ndarray, size: int, age: float) -> np.ndarray:
    """Pores (mm, <= 0): a Gaussian pit at each follicle whose half-depth width is the opening's diameter
    (lognormal by region, growing with age), stretched along the principal direction with age."""
    at = np.minimum((pts * SIZE).astype(np.int64), SIZE - 1)
    d, depth = _pore_sizes(_mix(PORE_DIAMETER_MM)[at[:, 0], at[:, 1]], z, age)
    aspect = 1 + (PORE_ELONGATION_AT_60 - 1) * np.clip((age - 30) / 30, 0, 1)
    sigma = d / 2.355 / (FRAME_MM / size)  # px
    s_along = np.maximum(sigma * np.sqrt(aspect), SIGMA_MIN_PX)
    s_across = np.maximum(sigma / np.sqrt(aspect), SIGMA_MIN_PX)
    depth = (depth * sigma ** 2 / (s_along * s_across)).astype(np.float32)  # same volume where widened
    ca, sa = _directions(at)
    ia, ic = 1 / s_along ** 2, 1 / s_across ** 2  # Q = ia u^2 + ic v^2, u along (ca, -sa) in (col, row)
    qa, qb, qc = (x.astype(np.float32) for x in (ia * ca ** 2 + ic * sa ** 2, 2 * (ic - ia) * ca * sa,
                                                 ia * sa ** 2 + ic * ca ** 2))
    xy = pts * size
    corner = np.floor(xy).astype(np.int64)
    frac = (xy - corner - 0.5).astype(np.float32)  # the centre's offset from its pixel's centre
    radius = np.minimum(np.ceil(2.5 * s_along).astype(int), MAX_RADIUS_PX)
    side = size + 2 * MAX_RADIUS_PX  # a padded canvas: stamps never fall off it
    base = (corner[:, 0] + MAX_RADIUS_PX) * side + corner[:, 1] + MAX_RADIUS_PX
    index, value = [np.zeros(0, np.int64)], [np.zeros(0, np.float32)]  # (none when the mask is empty)
    for r in np.unique(radius):
        sel = radius == r
        dy, dx = (o.reshape(1, -1) for o in np.mgrid[-r:r + 1, -r:r + 1])
        oy, ox = dy.astype(np.float32) - frac[sel, :1], dx.astype(np.float32) - frac[sel, 1:]
        q = qa[sel, None] * ox * ox + qb[sel, None] * ox * oy + qc[sel, None] * oy * oy
        value.append((np.exp(np.float32(-0.5) * q) * -depth[sel, None]).ravel())
        index.append((base[sel, None] + (dy * side + dx)).ravel())
    out = np.bincount(np.concatenate(index), np.concatenate(value), side * side).reshape(side, side)
    return out[MAX_RADIUS_PX:-MAX_RADIUS_PX, MAX_RADIUS_PX:-MAX_RADIUS_PX]


def _pore_sizes(median_mm, z: np.ndarray, age: float) -> tuple[np.ndarray, np.ndarray]:
    """Openings' diameters (mm: lognormal about `median_mm` by the standard normals `z`, growing with age) and
    their depths (mm: growing with the opening's area, capped)."""
    grow = 1 + PORE_GROWTH_PER_YEAR * (np.clip(age, *PORE_GROWTH_AGES) - PORE_GROWTH_AGES[0])
    diameter = median_mm * grow * np.exp(PORE_DIAMETER_LOG_SD * z)
    return diameter, np.minimum(PORE_DEPTH_AT_VISIBLE_MM * (diameter / VISIBLE_PORE_MM) ** 2, PORE_DEPTH_MAX_MM)


def furrow_depth_mm(age: float) -> float:
    """A primary furrow's depth at `age` (Corcuff 1983): unchanged to 40, deepening after."""
    return FURROW_DEPTH_MM + FURROW_DEEPENING_MM_PER_YEAR * max(age - 40, 0)


def _blur(x: np.ndarray, sigma: float) -> np.ndarray:
    """`x` Gaussian-blurred by `sigma` px (separable, zero outside), float32."""
    r = int(np.ceil(2.5 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k = (k / k.sum()).astype(np.float32)
    pad = np.pad(x, r)
    rows = sum(kv * pad[o:o + x.shape[0]] for o, kv in enumerate(k))
    return sum(kv * rows[:, o:o + x.shape[1]] for o, kv in enumerate(k))


def _furrows(pts: np.ndarray, ends: tuple[np.ndarray, np.ndarray], z: np.ndarray, size: int,
             age: float) -> np.ndarray:
    """Furrows (mm, <= 0): each link drawn as a line of samples, blurred to the furrow's width; those across
    the principal direction shallower with age; crossings deepen by union, not sum."""
    pa, pb = pts[ends[0]] * size, pts[ends[1]] * size
    at = np.minimum(((pa + pb) / (2 * size) * SIZE).astype(np.int64), SIZE - 1)
    ca, sa = _directions(at)
    step = pb - pa
    length = np.hypot(step[:, 0], step[:, 1])
    along = (step[:, 1] * ca - step[:, 0] * sa) / np.maximum(length, 1e-9)  # cos of the angle to the principal
    young, loss, floor = SECONDARY_WEIGHT
    cross = max(young - loss * max(age - 35, 0), floor)
    depth = furrow_depth_mm(age)
    weight = (_mix(FURROW_DEPTH_SCALE)[at[:, 0], at[:, 1]] * (cross + (1 - cross) * along ** 4)
              * np.exp(FURROW_DEPTH_LOG_SD * (z[ends[0]] + z[ends[1]]) / np.sqrt(2)))
    n = np.ceil(length / 1.5).astype(np.int64) + 1  # samples a link, at most 1.5 px apart
    link = np.repeat(np.arange(len(n)), n)
    start = np.cumsum(n) - n
    t = ((np.arange(n.sum()) - start[link]) / (n - 1)[link]).astype(np.float32)
    p = pa.astype(np.float32)[link] - np.float32(0.5) + t[:, None] * step.astype(np.float32)[link]  # px centres
    w = (weight * length / (n - 1)).astype(np.float32)[link]  # the line integral each sample carries
    w[start] /= 2
    w[start + n - 1] /= 2
    corner = np.floor(p).astype(np.int64)
    fr, fc = (p - corner).T
    side = size + 2
    idx = (corner[:, 0] + 1) * side + corner[:, 1] + 1
    wr = w * fr
    lines = np.bincount(np.concatenate([idx, idx + 1, idx + side, idx + side + 1]),
                        np.concatenate([(w - wr) * (1 - fc), (w - wr) * fc, wr * (1 - fc), wr * fc]), side * side)
    lines = lines.reshape(side, side)[1:-1, 1:-1].astype(np.float32)
    sigma = FURROW_WIDTH_MM / 2.355 / (FRAME_MM / size)
    wide = max(sigma, SIGMA_MIN_PX)  # the bilinear splat has spread the lines by 1/6 px2 already
    scale = np.float32(np.sqrt(2 * np.pi) * sigma)  # a lone line peaks at 1
    narrow = _blur(lines, np.sqrt(wide ** 2 - 1 / 6)) * scale
    times, share = FURROW_SHOULDER  # the shoulder, blurred at half size (it is smooth), peaks at 1 too
    broad = upsample(_blur(downsample(lines, size // 2), times * wide / 2), size) * (scale * np.float32(times))
    join = np.float32(FURROW_JOIN)
    out = np.float32(1 - share) * (1 - np.exp(-join * narrow)) + np.float32(share) * (1 - np.exp(-join * broad))
    return np.float32(-depth / (1 - np.exp(-FURROW_JOIN))) * out


@functools.lru_cache(maxsize=4)
def _block_inverse(size: int) -> np.ndarray:
    """(256, 256): the inverse, along one axis, of `downsample(upsample_smooth(., size), 256)`."""
    spread = upsample_rows(np.eye(SIZE, dtype=np.float32), size // SIZE, "catmull-rom")  # (size, 256)
    taps = spread.reshape(SIZE, size // SIZE, SIZE).mean(1, dtype=np.float64)
    return np.linalg.inv(taps)


def _without_256(x: np.ndarray) -> np.ndarray:
    """`x` less the smooth (Catmull-Rom: no creases for light to catch) field whose 256 block means are x's:
    its 256 version is 0."""
    inv = _block_inverse(x.shape[0])
    e = (inv @ downsample(x, SIZE).astype(np.float64) @ inv.T).astype(np.float32)
    return x - upsample_smooth(e, x.shape[0])


def micro_detail(seed: int, size: int, age: float = 30.0, mask: np.ndarray | None = None) -> np.ndarray:
    """Float32 (size, size) displacement in model units (+ outward): one person's pores and fine skin lines
    by region and age, with no content at 256 px (`downsample(.., 256)` is 0); 0 outside `mask`."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed must be a whole number of at least 0, not {seed!r}")
    if isinstance(size, (bool, np.bool_)) or not isinstance(size, (int, np.integer)) or size not in MAP_SIZES[1:]:
        raise InputError(f"micro detail size must be one of {', '.join(map(str, MAP_SIZES[1:]))}, not {size!r}")
    age, size = checked(age, "age", *AGE_LIMITS), int(size)
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != (SIZE, SIZE) or mask.dtype != bool:
            raise InputError(f"mask must be a bool (256, 256) array, not {mask.dtype} {mask.shape}")
    pts, cells, g, z = _follicles(np.random.default_rng(seed), mask)
    ends = _network(pts, cells, g)
    pts = _spread(pts, ends)
    relief = _pits(pts, z[:, 0], size, age) + _furrows(pts, ends, z[:, 1], size, age)
    micro = _without_256(relief.astype(np.float32) / np.float32(MM_PER_MODEL_UNIT))
    if mask is not None:
        f = size // SIZE
        micro.reshape(SIZE, f, SIZE, f)[...] *= mask[:, None, :, None]
    return micro


# ---- a seamless tile of the same skin, for the rest of the head --------------------------------------------
TILE_MM = 12.8  # the tile's side: 470 follicles at the "other" density, so repeats are 13 mm apart
TILE_PX = 512  # 25 um a pixel: a 0.13 mm pore is 5 px across, a furrow 4 px


def skin_tile(age: float = 30.0, seed: int = 0, size: int = TILE_PX, mm: float = TILE_MM) -> np.ndarray:
    """Float32 (size, size) displacement in model units (<= 0 mostly, zero mean), periodic in both axes: pores
    and the primary furrow network of the skin outside the face's regions (PORES_PER_CM2["other"]), at `age`,
    at MICRO_STRENGTH's display strength as a generated face's micro detail. For the material's box-projected
    skin over the head (`semm_blender.skin_nodes`)."""
    age = checked(age, "age", *AGE_LIMITS)
    rng = np.random.default_rng(seed)
    g = max(int(round(mm * np.sqrt(PORES_PER_CM2["other"] / 100))), 2)  # a jittered grid: follicles keep apart
    cell = (np.stack(np.meshgrid(np.arange(g), np.arange(g), indexing="ij"), -1).reshape(-1, 2) + 0.5
            + rng.uniform(-0.4, 0.4, (g * g, 2))) / g  # tile units 0..1
    d = (cell[:, None, :] - cell[None, :, :] + 0.5) % 1.0 - 0.5  # periodic offsets
    dist = np.hypot(d[..., 0], d[..., 1]) + np.eye(len(cell)) * 9
    near = np.argsort(dist, 1)[:, :FURROW_NEIGHBOURS]
    a, b = np.repeat(np.arange(len(cell)), FURROW_NEIGHBOURS), near.ravel()
    keep = a < b
    a, b = a[keep], b[keep]
    px = mm / size  # mm a pixel
    z = rng.standard_normal((len(cell), 2))
    # pores: a Gaussian pit each, diameter lognormal about the region's median, depth growing with its area
    diameter, depth = _pore_sizes(PORE_DIAMETER_MM["other"], z[:, 0], age)
    sigma = np.maximum(diameter / 2.355 / px, SIGMA_MIN_PX)
    pits = np.zeros((size, size))
    centre = cell * size - 0.5  # pixel-centre units
    for (r, c), s, depth_k in zip(centre, sigma, depth):  # each pit stamped whole, wrapping round the tile
        reach = int(np.ceil(3 * s))
        rows, cols = np.arange(int(r) - reach, int(r) + reach + 2), np.arange(int(c) - reach, int(c) + reach + 2)
        pits[np.ix_(rows % size, cols % size)] += depth_k * np.exp(-0.5 * (((rows - r) / s)[:, None] ** 2
                                                                         + ((cols - c) / s)[None, :] ** 2))
    # furrows: each link's samples splatted (wrapped), blurred to the furrow's width, crossings by union
    step = -d[a, b]  # from a to b, the short way round
    n = 64
    t = (np.arange(n) + 0.5) / n
    points = (cell[a, None, :] + t[None, :, None] * step[:, None, :]) % 1.0
    weight = np.repeat(np.hypot(step[:, 0], step[:, 1]) * size / n
                       * np.exp(FURROW_DEPTH_LOG_SD * (z[a, 1] + z[b, 1]) / np.sqrt(2)), n)
    lines = np.zeros((size, size))
    idx = np.floor(points.reshape(-1, 2) * size).astype(np.int64) % size
    np.add.at(lines, (idx[:, 0], idx[:, 1]), weight)
    furrow_sigma = max(FURROW_WIDTH_MM / 2.355 / px, SIGMA_MIN_PX)
    narrow = _periodic_blur(lines, furrow_sigma) * np.sqrt(2 * np.pi) * furrow_sigma  # a lone line peaks at 1
    furrows = furrow_depth_mm(age) * (1 - np.exp(-FURROW_JOIN * narrow)) / (1 - np.exp(-FURROW_JOIN))
    relief = -(pits + furrows) / MM_PER_MODEL_UNIT * MICRO_STRENGTH
    return (relief - relief.mean()).astype(np.float32)


def _periodic_blur(x: np.ndarray, sigma: float) -> np.ndarray:
    """`x` blurred by a Gaussian of `sigma` px, wrapping round (FFT): a seamless tile stays seamless."""
    f = np.fft.fftfreq(x.shape[0])
    k = np.exp(-2 * (np.pi * sigma) ** 2 * (f[:, None] ** 2 + f[None, :] ** 2))
    return np.real(np.fft.ifft2(np.fft.fft2(x) * k))
