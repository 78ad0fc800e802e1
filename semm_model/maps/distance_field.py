"""The distance-field channel the network reads beside the displacement, exactly as the official model.

Euclidean distance to the nearest line pixel in pixels / 256, truncated at 0.05 (5 % of the width), divided
by 0.05, then (x - 1) / 10: line pixels are -0.1 and pixels 13 or more pixels away are 0.
"""

from __future__ import annotations

import numpy as np

from .detail_maps import MAP_SIZE
from .image_ops import distance_to

TRUNCATION = 0.05
LINE_VALUE = -0.1


def distance_field(lines) -> np.ndarray:
    """Distance-field channel (256, 256) float32 in [-0.1, 0] from a binary wrinkle-line map."""
    lines = np.asarray(lines, bool)  # checked where it entered (`DetailModel.encode`)
    if not lines.any():
        return np.zeros((MAP_SIZE, MAP_SIZE), np.float32)
    dist = distance_to(lines, limit=TRUNCATION * MAP_SIZE) / MAP_SIZE
    x = np.minimum(dist, TRUNCATION) / TRUNCATION
    return ((x - 1.0) / 10.0).astype(np.float32)


def lines_from_distance_field(field, tolerance: float = 1e-4) -> np.ndarray:
    """The line pixels of a distance-field channel: where it sits at -0.1."""
    field = np.asarray(field, np.float32)
    return field <= LINE_VALUE + tolerance
