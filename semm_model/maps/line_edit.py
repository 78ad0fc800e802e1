"""The input a line-map edit is encoded with: the displacement, smoothed where the lines changed.

An edited line map says where wrinkles should be, while the displacement map still shows where they were.
Around the line pixels that were drawn or erased the displacement is blended into a blur of itself, so only
the line map says what belongs there, and the model (trained on such inputs, see `train.py`) fills the
region in from it: a drawn line becomes a valley, an erased one flattens.

The maps come checked (by `DetailModel` and `IdentityMaps`, where they enter the library): these steps only
take them as float32 maps and bool line maps.
"""

from __future__ import annotations

import numpy as np

from .detail_maps import MAP_SIZE, MM_PER_MODEL_UNIT, downsample, upsample, upsample_smooth
from .image_ops import distance_to, gaussian_blur
from .regions import wrinkle_ageing, wrinkle_depth_mm, wrinkle_valley
from ..vocabulary import REFERENCE_AGE

EDIT_RADIUS = 4.0  # pixels around a changed line pixel that are smoothed fully, fading out over as many again
EDIT_SIGMA = 3.0  # the blur that replaces them: wider than a wrinkle valley, narrower than the face's folds


def own_line_depth(displacement: np.ndarray, lines: np.ndarray) -> np.ndarray:
    """(256, 256) model units (>= 0): each line pixel's own depth (the map's local mean less the map there),
    spread smoothly along and across its line (no beads at the pixels' steps); zeros without lines."""
    if lines is None or not np.any(lines):
        return np.zeros((MAP_SIZE, MAP_SIZE), np.float32)
    d = np.asarray(displacement, np.float32)
    depth = np.where(lines, np.maximum(gaussian_blur(d, 3.0, border="reflect") - d, 0.0), 0.0)
    _, nearest = distance_to(np.asarray(lines, bool), with_nearest=True, limit=12)
    return gaussian_blur(depth.ravel()[np.maximum(nearest, 0)].reshape(d.shape).astype(np.float32), 2.5)


def edit_region(lines_before, lines_after, radius: float = EDIT_RADIUS) -> np.ndarray:
    """Soft mask (float32 0..1, 256 x 256): 1 within `radius` px of a line pixel that differs, 0 beyond 2x."""
    changed = np.asarray(lines_before, bool) ^ np.asarray(lines_after, bool)
    if not changed.any():
        return np.zeros(changed.shape, np.float32)
    dist = distance_to(changed, limit=2 * radius)
    return np.clip(2.0 - dist / radius, 0.0, 1.0).astype(np.float32)


def smooth_edited(displacement, lines_before, lines_after) -> np.ndarray:
    """`displacement` (256, or finer: any `MAP_SIZES`) with the region around the changed lines (256 x 256)
    replaced by its blur (see module doc); a finer map takes its 256 version's blur, upsampled."""
    d = np.asarray(displacement, np.float32)
    w = edit_region(lines_before, lines_after)
    if not w.any():
        return d.copy()
    blurred = gaussian_blur(downsample(d), EDIT_SIGMA, border="reflect")
    if d.shape[0] != MAP_SIZE:
        w, blurred = upsample(w, d.shape[0]), upsample(blurred, d.shape[0])
    return (d * (1.0 - w) + blurred * w).astype(np.float32)


def sketch_depth(age: float | None = None) -> np.ndarray:
    """(256, 256) model units: how deep a drawn line is at rest, by region and the face's age (None: 30), as
    published profilometry has it (`regions.wrinkle_depth_mm`, `regions.wrinkle_ageing`)."""
    ageing = wrinkle_ageing(REFERENCE_AGE if age is None else age)
    return wrinkle_depth_mm() * np.float32(ageing / MM_PER_MODEL_UNIT)


def edited_map(displacement, lines_before, lines_after, depth=None, age: float | None = None) -> np.ndarray:
    """The map a line edit shows at rest: `smooth_edited`, with a wrinkle along every drawn line, `depth`
    deep (model units, or a 256 map of them; default `sketch_depth(age)`), as wide as a real one of its region,
    the tissue beside it raised (`regions.wrinkle_valley`); erased lines are left smoothed flat. 0 stays 0
    outside the face. A finer map gets its valleys drawn at its size."""
    before, after = np.asarray(lines_before, bool), np.asarray(lines_after, bool)
    d = smooth_edited(displacement, before, after)
    drawn = after & ~before
    depth = np.broadcast_to(np.float32(sketch_depth(age) if depth is None else depth), (MAP_SIZE, MAP_SIZE))
    depth = upsample_smooth(np.ascontiguousarray(depth), d.shape[0])
    return np.where(d != 0, d - depth * wrinkle_valley(drawn, d.shape[0]), 0.0).astype(np.float32)


def upsampled(displacement, lines, size: int) -> np.ndarray:
    """A 256 map at `size`, smoothly upsampled, its own wrinkles' valleys drawn again at that size: each line
    pixel's depth (the map's local mean less the map there) times the crisp valley at `size` replaces the
    same depth times the 256 valley, upsampled. Lines the map does not show (yet) stay as they were."""
    d, lines = np.asarray(displacement, np.float32), np.asarray(lines, bool)
    out = upsample_smooth(d, size)
    if size == MAP_SIZE or not lines.any():
        return out
    depth = own_line_depth(d, lines)
    crisp = upsample_smooth(wrinkle_valley(lines), size) - wrinkle_valley(lines, size)
    return np.where(out != 0, out + upsample_smooth(depth, size) * crisp, 0.0).astype(np.float32)
