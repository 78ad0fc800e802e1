"""Measures of the look (DESIGN.md "The look") on maps of any size, shared by `scripts/bench/bench_look.py` and the tests.

Why: a close-up is judged by eye, but the next change needs numbers to compare: lumps between the lines,
straight axis-aligned edges (boxes), a cell grid in the change, line cross-sections, the forehead's fade.
Maps are in model units, N x N in the canonical frame; depths in mm are units x MM_PER_UNIT.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from ..errors import SEMMError
from ..maps.image_ops import distance_to, gaussian_blur
from ..landmarks import LANDMARKS_RC
from ..maps.detail_maps import MM_PER_MODEL_UNIT
from ..maps.regions import MM_PER_PX, cheeks_and_chin

MM_PER_PX_256 = 0.84  # the 256 frame's pixel on an average face (issue 29: 2-8 mm = 2.4-9.5 px at 256)
MM_PER_UNIT = 3.0  # the rig's default Depth: one model unit displaces 3 mm
LUMP_BAND_MM = (2.0, 8.0)  # neither pores (< 1 mm) nor wrinkle folds (> 8 mm): the "lumps" band of issue 29
LINE_CLEAR_MM = 3.0  # lump relief is measured this far from any line
WRINKLE_BAND_MM = (1.0, 4.0)  # the forehead's wrinkle energy band (issue 29, "How we will check")


class LookError(SEMMError):
    """A look measure was given a map it cannot measure (wrong shape, empty region)."""


def mm_per_px(size: int) -> float:
    """The pixel of an N x N map in mm."""
    return MM_PER_PX_256 * 256 / size


def band_pass(x: np.ndarray, band_mm: tuple[float, float], mm_px: float) -> np.ndarray:
    """`x` between wavelengths band_mm (difference of Gaussians, sigma = wavelength / 4 each: the band's
    half-power edges, near enough for a figure to compare)."""
    lo, hi = (w / 4.0 / mm_px for w in band_mm)
    x = np.asarray(x, np.float32)
    return gaussian_blur(x, lo) - gaussian_blur(x, hi)


def _at(mask: np.ndarray, size: int) -> np.ndarray:
    """A 256 bool mask at `size` (nearest)."""
    f = size // mask.shape[0]
    return np.repeat(np.repeat(mask, f, 0), f, 1) if f > 1 else mask


def lump_mask(lines: np.ndarray | None, support: np.ndarray, size: int) -> np.ndarray:
    """Bool (size, size): cheeks and chin, LINE_CLEAR_MM clear of `lines` (256 bool) and 8 mm inside the
    map's `support` (256 bool): where the skin should be smooth at 2-8 mm."""
    keep = cheeks_and_chin() & (distance_to(~np.pad(support, 1))[1:-1, 1:-1] > 8.0 / MM_PER_PX_256)
    if lines is not None and lines.any():
        keep &= distance_to(lines) > LINE_CLEAR_MM / MM_PER_PX_256
    return _at(keep, size)


def lump_relief_um(displacement: np.ndarray, lines: np.ndarray | None, support: np.ndarray) -> float:
    """RMS relief (um) of a map in LUMP_BAND_MM on the cheeks and chin away from its lines (`lump_mask`)."""
    d = np.asarray(displacement, np.float32)
    if d.ndim != 2 or d.shape[0] != d.shape[1] or d.shape[0] % 256:
        raise LookError(f"a look map must be N x N with N a multiple of 256, got {d.shape}")
    keep = lump_mask(lines, support, d.shape[0])
    if not keep.any():
        raise LookError("no cheek or chin skin clear of the lines to measure")
    bp = band_pass(d, LUMP_BAND_MM, mm_per_px(d.shape[0]))
    return float(np.sqrt(np.mean(bp[keep] ** 2)) * MM_PER_UNIT * 1000.0)


def straight_edge_coherence(x: np.ndarray, length: int) -> float:
    """How much of the slope jumps across rows (second difference down the columns) line up along rows over
    `length` px: mean square of their running mean along rows over their mean square (about 1/length for
    texture, near 1 for an edge straight along a row)."""
    d2 = np.diff(np.asarray(x, np.float64), 2, axis=0)
    coherent = ndimage.uniform_filter1d(d2, length, axis=1, mode="nearest")
    return float((coherent ** 2).mean() / max((d2 ** 2).mean(), 1e-30))


def row_edge_ratio(x: np.ndarray, box: tuple[int, int, int, int], length: int = 16, angle: float = 30.0) -> float:
    """Straight edges along the rows in `box` (r0, r1, c0, c1 of `x`) against the same map turned by `angle`
    degrees: about 1 for skin and for lines that run any way; well above 1 where something ends on a row
    (a box's top or bottom, aligned line ends, a cell grid). `length` px of a row must line up."""
    r0, r1, c0, c1 = box
    h, w = r1 - r0, c1 - c0
    pad = int(np.ceil(0.5 * np.hypot(h, w)))  # the turned window must stay inside the crop
    crop = np.asarray(x, np.float64)[max(r0 - pad, 0):r1 + pad, max(c0 - pad, 0):c1 + pad]
    if crop.shape[0] < h + 2 * pad or crop.shape[1] < w + 2 * pad:
        crop = np.pad(crop, ((0, h + 2 * pad - crop.shape[0]), (0, w + 2 * pad - crop.shape[1])), mode="reflect")
    inner = (slice(pad, pad + h), slice(pad, pad + w))
    turned = ndimage.rotate(crop, angle, reshape=False, order=3, mode="reflect")
    return straight_edge_coherence(crop[inner], length) / max(straight_edge_coherence(turned[inner], length), 1e-30)


def glabella_box(size: int = 256) -> tuple[int, int, int, int]:
    """(r0, r1, c0, c1) at `size`: between the brows and down to the nose's root, where the frown's lines run
    up and down, so an edge along a row there is an artefact (issue 29's box)."""
    f = size / 256
    brow_in = 0.5 * (LANDMARKS_RC[21] + LANDMARKS_RC[22])
    r0, r1 = brow_in[0] + 4, LANDMARKS_RC[28][0] - 6  # below the brows' inner ends, above the bridge
    mid = brow_in[1]
    return int(r0 * f), int(r1 * f), int((mid - 16) * f), int((mid + 16) * f)


def cell_grid_ratio(field: np.ndarray, period: int = 4) -> float:
    """Second-difference energy at the strongest phase of `period` (rows and columns) over that at the
    weakest: 1 for a field that knows no grid; well above 1 for cells upsampled bilinearly (slope kinks at
    the cell centres, which shading shows as straight axis-aligned edges)."""
    x = np.asarray(field, np.float64)
    per_phase = []
    for axis in (0, 1):
        d2 = np.abs(np.diff(x, 2, axis=axis))
        idx = np.arange(d2.shape[axis]) % period
        per_phase.append([np.take(d2, np.flatnonzero(idx == k), axis=axis).mean() for k in range(period)])
    e = np.sum(per_phase, 0)
    return float(e.max() / max(e.min(), 1e-30))


# ---- line cross-sections ---------------------------------------------------------------------------------

def _region_boxes() -> dict[str, tuple[float, float, float, float]]:
    """Per region, (r0, r1, c0, c1) in 256 px of the subject-right side (image left) or the middle."""
    L = LANDMARKS_RC
    brow_top = min(L[17:27, 0])
    return {"forehead": (8.0, brow_top - 8, L[17][1], L[26][1]),
            "glabella": glabella_box(256),
            "crow": (L[36][0] - 14, L[36][0] + 14, L[0][1] - 2 if L[0][1] < L[36][1] - 30 else L[36][1] - 30, L[36][1] - 2),
            "nasolabial": (L[31][0] - 6, L[48][0] + 6, L[48][1] - 16, L[31][1] + 2)}


def cross_sections(displacement: np.ndarray, lines: np.ndarray, region: str) -> dict[str, float]:
    """The typical valley of the lines (256 bool) in `region` (forehead, glabella, crow, nasolabial) of a map
    at any size: depth (mm, below the local surface: the map's 3 mm Gaussian around), FWHM (mm: the area
    deeper than half that depth within 3 mm of the lines over their length) and depth/FWHM."""
    d = np.asarray(displacement, np.float32)
    size, mm = d.shape[0], mm_per_px(d.shape[0])
    r0, r1, c0, c1 = _region_boxes()[region]
    box = np.zeros((256, 256), bool)
    box[int(r0):int(r1), int(c0):int(c1)] = True
    own = lines & box
    if own.sum() < 4:
        return {"depth_mm": float("nan"), "fwhm_mm": float("nan"), "ratio": float("nan")}
    valley = (gaussian_blur(d, 3.0 / mm) - d) * MM_PER_UNIT  # mm below the local surface
    on = _at(own, size)
    depth = float(np.percentile(valley[on], 75))
    wide = _at(distance_to(own) <= 3.0 / MM_PER_PX_256, size) & _at(box, size)
    length_mm = own.sum() * MM_PER_PX_256  # 1-px centrelines at 256: about a pixel of length each
    fwhm = float((valley[wide] > depth / 2).sum() * mm * mm / max(length_mm, 1e-9)) if depth > 0 else float("nan")
    return {"depth_mm": depth, "fwhm_mm": fwhm, "ratio": depth / fwhm if fwhm and fwhm == fwhm else float("nan")}


# ---- the forehead's fade ---------------------------------------------------------------------------------

def forehead_energy_profile(displacement: np.ndarray, mm_per_row: float, support: np.ndarray | None = None,
                            cols: tuple[int, int] | None = None, step_mm: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The forehead's wrinkle energy (RMS in WRINKLE_BAND_MM, model units) against the distance (mm) from the
    top edge of the detail, per `step_mm` of distance: rows of any 2-D map (the canonical frame, or a forehead
    continued above it) with `mm_per_row`, over `cols` (default the middle half) and `support` (bool, the
    map's own non-zero pixels by default). The top edge is the first row with support."""
    d = np.asarray(displacement, np.float32)
    support = d != 0 if support is None else np.asarray(support, bool)
    c0, c1 = cols if cols is not None else (d.shape[1] // 4, 3 * d.shape[1] // 4)
    bp = band_pass(d, WRINKLE_BAND_MM, mm_per_row) ** 2
    rows = np.flatnonzero(support[:, c0:c1].any(1))
    if rows.size == 0:
        raise LookError("the forehead map has no support")
    dist = (np.arange(d.shape[0]) - rows[0]) * mm_per_row
    bins = np.floor(dist / step_mm).astype(int)
    out_d, out_e = [], []
    for b in range(0, bins.max() + 1):
        sel = bins == b
        m = support[sel, c0:c1]
        if m.any():
            out_d.append((b + 0.5) * step_mm)
            out_e.append(float(np.sqrt(bp[sel, c0:c1][m].mean())))
    return np.array(out_d), np.array(out_e)


def max_rise(distance_mm: np.ndarray, energy: np.ndarray, over_mm: float = 4.0, inner_mm: float = 20.0) -> float:
    """The largest rise of `energy` over any `over_mm` of distance, as a share of its inner level (the median
    beyond `inner_mm`): issue 29 asks for at most 0.3 (a fade, not a seam)."""
    inner = np.median(energy[distance_mm >= inner_mm]) if (distance_mm >= inner_mm).any() else energy.max()
    steps = int(round(over_mm / max(np.median(np.diff(distance_mm)), 1e-9)))
    rises = energy[steps:] - energy[:-steps] if steps < energy.size else np.zeros(1)
    return float(max(rises.max(), 0.0) / max(inner, 1e-12))


SKETCHED_CROW = (80, 48, 67)  # row, first and last column (256 px): a crow's foot where the demo sketches one
TEMPLATE_MM_PER_ROW = 0.6  # the template head's forehead above the frame, mm a 256 row (from its SEMM layout)


def sketched_crow(model, identity, poses: dict[str, tuple[dict | None, float]]) -> dict[str, float]:
    """Depth (mm), FWHM (mm) and depth/FWHM across a crow's foot sketched at SKETCHED_CROW on `identity` (an
    `IdentityMaps` at its detail size), for each pose name -> (expression, age): measured down the column at
    its middle, below the median 4.5-6.7 mm either side, in mm at the rig's default Depth."""
    row, c0, c1 = SKETCHED_CROW
    after = identity.lines.copy()
    after[row, c0:c1] = True
    code = model.encode_identity(identity, after)
    f, col = code.size // 256, (c0 + c1) // 2
    out = {}
    for name, (expression, age) in poses.items():
        frame = model.frame(code, expression, age, features=0.0)
        prof = frame[(row - 8) * f:(row + 9) * f, col * f:(col + 1) * f].mean(1) * MM_PER_MODEL_UNIT
        mm = ((np.arange(len(prof)) + 0.5) / f - 8.0) * MM_PER_PX
        base = np.median(prof[np.abs(mm) > 4.5])
        i = int(np.argmin(np.where(np.abs(mm) < 2.5, prof, np.inf)))
        depth = base - prof[i]
        below = prof < base - depth / 2
        a, b = i, i
        while a > 0 and below[a - 1]:
            a -= 1
        while b < len(prof) - 1 and below[b + 1]:
            b += 1
        width = (b - a + 1) / f * MM_PER_PX
        out.update({f"{name}.depth_mm": depth, f"{name}.fwhm_mm": width, f"{name}.ratio": depth / width})
    return out


def continued_fade_rise(model, code, expression=None, age=None, rows_above: int = 90) -> float:
    """`max_rise` of what the forehead's continuation (`semm_model.maps.continuation`) keeps of the face's own
    1-4 mm wrinkle energy, against the distance from its top, on the template head's scale: a fade, not a seam."""
    from semm_model.maps import continuation as C
    from semm_model.maps.detail_maps import upsample_smooth
    fields = np.stack([upsample_smooth(x, code.size, "b-spline") for x in model.fields(code, expression, age, 0.0)])
    top = (rows_above + int(C.BAND[0])) * code.size // 256
    whole = C.continued(code.detail, rows_above, fields, code.detail_line_weight, faded=False)[:top]
    faded = C.continued(code.detail, rows_above, fields, code.detail_line_weight)[:top]
    mm = TEMPLATE_MM_PER_ROW * 256 / code.size
    distance, energy = forehead_energy_profile(faded, mm, support=whole != 0)
    _, unfaded = forehead_energy_profile(whole, mm)
    return max_rise(distance, energy / np.maximum(unfaded, 1e-9) * np.median(unfaded))
