"""High-pass filtering of displacement maps: keep wrinkles and pores, drop the face's broad shape.

The official preprocessing at 256 x 256: a bilateral filter removes scan noise while keeping wrinkle edges,
then a Gaussian blur with sigma 10 (the low frequencies) is subtracted.
"""

from __future__ import annotations

import numpy as np

from .detail_maps import check_map
from .image_ops import bilateral, gaussian_blur

GAUSSIAN_SIGMA = 10.0


def high_pass(displacement, sigma: float = GAUSSIAN_SIGMA, bilateral_diameter: int = 5,
              bilateral_sigma_value: float = 0.05, bilateral_sigma_space: float = 2.0,
              mask: np.ndarray | None = None) -> np.ndarray:
    """Bilateral-denoise then subtract a Gaussian blur (sigma in pixels); float32 (256, 256) model units.

    `bilateral_sigma_value` is in model units; 0 skips the bilateral step. With a `mask` (where the map has
    data, e.g. a scan's coverage) the blur averages inside it only, so the border does not read as a cliff,
    and the result is 0 outside it.
    """

    d = check_map(displacement)
    if bilateral_sigma_value > 0 and bilateral_diameter > 0:
        d = bilateral(d, bilateral_diameter, bilateral_sigma_value, bilateral_sigma_space)

    def blur(x):
        return gaussian_blur(x, sigma, border="reflect")
    if mask is None:
        return (d - blur(d)).astype(np.float32)
    m = np.asarray(mask, np.float32)
    low = blur(d * m) / np.maximum(blur(m), 1e-6)
    return np.where(m > 0, d - low, 0.0).astype(np.float32)
