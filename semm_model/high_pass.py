"""High-pass filtering of displacement maps: keep wrinkles and pores, drop the face's broad shape.

The official preprocessing at 256 x 256: a bilateral filter removes scan noise while keeping wrinkle edges,
then a Gaussian blur with sigma 10 (the low frequencies) is subtracted.
"""

from __future__ import annotations

import numpy as np

from .detail_maps import check_map

GAUSSIAN_SIGMA = 10.0


def high_pass(displacement, sigma: float = GAUSSIAN_SIGMA, bilateral_diameter: int = 5,
              bilateral_sigma_value: float = 0.05, bilateral_sigma_space: float = 2.0) -> np.ndarray:
    """Bilateral-denoise then subtract a Gaussian blur (sigma in pixels); float32 (256, 256) model units.

    `bilateral_sigma_value` is in model units; 0 skips the bilateral step.
    """
    import cv2

    d = check_map(displacement)
    if bilateral_sigma_value > 0 and bilateral_diameter > 0:
        d = cv2.bilateralFilter(d, bilateral_diameter, bilateral_sigma_value, bilateral_sigma_space)
    low = cv2.GaussianBlur(d, (0, 0), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT)
    return (d - low).astype(np.float32)
