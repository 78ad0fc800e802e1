"""High-pass filtering of displacement maps: keep wrinkles and pores, drop the face's broad shape.

The official preprocessing at 256 x 256: a bilateral filter removes scan noise while keeping wrinkle edges,
then a Gaussian blur with sigma 10 (the low frequencies) is subtracted.
"""

from __future__ import annotations

import numpy as np

from .detail_maps import MAP_SIZE, check_map
from .image_ops import bilateral, gaussian_blur

GAUSSIAN_SIGMA = 10.0


def high_pass(displacement, sigma: float = GAUSSIAN_SIGMA, bilateral_diameter: int = 5,
              bilateral_sigma_value: float = 0.05, bilateral_sigma_space: float = 2.0,
              mask: np.ndarray | None = None, size: int | None = MAP_SIZE, blur=None) -> np.ndarray:
    """Bilateral-denoise then subtract a Gaussian blur (sigma in pixels); float32 (size, size) model units.

    `bilateral_sigma_value` is in model units; 0 skips the bilateral step. With a `mask` (where the map has
    data, e.g. a scan's coverage) the blur averages inside it only, so the border does not read as a cliff,
    and the result is 0 outside it. `size` None takes a map of any MAP_SIZES; `blur(x, sigma)` replaces
    `gaussian_blur` (reflect borders) where a faster one is at hand, e.g. for a 4K scan.
    """

    d = check_map(displacement, size=size)
    if bilateral_sigma_value > 0 and bilateral_diameter > 0:
        d = bilateral(d, bilateral_diameter, bilateral_sigma_value, bilateral_sigma_space)

    def low(x):
        return blur(x, sigma) if blur else gaussian_blur(x, sigma, border="reflect")
    if mask is None:
        return (d - low(d)).astype(np.float32)
    m = np.asarray(mask, np.float32)
    return np.where(m > 0, d - low(d * m) / np.maximum(low(m), 1e-6), 0.0).astype(np.float32)
