"""The teacher's shared numbers: the map size and midline, the constants fitted to the FaceScape sample
(`training/calibrate_teacher.py`), and lookups of a canonical landmark and a channel by name."""

from __future__ import annotations

import numpy as np

from ..key_names import channel_index
from ..landmarks import LANDMARKS_RC


SIZE = 256
MID_COL = 127.7  # facial midline (landmarks 27-30, 51, 57, 8)

# ---- fitted constants (training/calibrate_teacher.py, FaceScape sample, 8 subjects x 20 expressions) ----
# Face support: left/right edge column at these rows (median over subjects of the nonzero support).
FACE_EDGE_ROWS = (0, 16, 32, 48, 64, 80, 96, 112, 128, 144, 160, 176, 192, 208, 224, 240, 256)
FACE_EDGE_LEFT = (66, 49, 34, 20, 9, 6, 5, 3, 5, 7, 6, 7, 12, 22, 26, 36, 38)
FACE_EDGE_RIGHT = (190, 206, 219, 228, 240, 241, 242, 242, 241, 239, 238, 235, 230, 227, 218, 210, 209)
# Real neutral maps: std of d over the face 0.049..0.108 (median ~0.057); target band for the identities.
SKIN_NOISE_AMP = (0.6, 1.4)  # per-identity scale of the fitted texture strength (TEXTURE_*_STD)
SKIN_SLOPE = (0.8, 1.5)  # power-spectrum slope of the fine noise (P ~ k^-slope); real maps: 1.44 on k 8..90
SKIN_ROLLOFF = 110.0  # Gaussian roll-off (cycles/map) standing in for the real bilateral denoising
SKIN_KMIN = 10.0  # real high-passed maps carry little power below ~10 cycles/map
PORE_DENSITY = (0.08, 0.18)  # pores per face pixel
PORE_DEPTH = (0.01, 0.025)
WRINKLE_DEPTH = 0.22  # typical valley depth of a fully expressed dynamic wrinkle, model units
VISIBLE_DEPTH = 0.035  # a centreline pixel counts as a visible line when its valley is at least this deep
RIM_AMP = (0.0, 0.0)  # no scan-edge rim: real maps are flat over the outer 6 px (std 0.004)
# Skin texture strength: std of the fine texture (what a 1.5 px high-pass keeps), medians over the real
# neutrals. By distance inside the face edge (px): the scan's outer rim is smooth, a band 6-24 px inside it
# (sideburns, hairline, jaw) is rough; inside that, by region.
TEXTURE_EDGE_PX = (0.0, 3.0, 6.0, 14.0, 24.0, 34.0)
TEXTURE_EDGE_STD = (0.004, 0.02, 0.052, 0.056, 0.045, 0.0)
TEXTURE_REGION_STD = {"forehead": 0.038, "cheeks": 0.019, "nose": 0.022, "chin": 0.030, "other": 0.025}
TEXTURE_GAIN = 0.6  # the real texture's strength reads as noise in LPIPS when drawn as random noise: 0.6 x
TEXTURE_KURTOSIS = 0.35  # g * (1 + k g^2): real fine texture is heavy-tailed (kurtosis 4-7)
SMOOTH_TEXTURE_PX = 1.5  # the display texture (`render(..., fine=0)`) is the scan texture blurred this much

OLDEST = 80.0  # the teacher's lines stop deepening here: FaceScape's oldest, past the network's vocabulary.AGE_MAX


def landmark(i: int) -> np.ndarray:
    return np.array(LANDMARKS_RC[i], np.float64)


def channel_number(name: str) -> int:
    i = channel_index(name)
    assert i is not None, name
    return i
