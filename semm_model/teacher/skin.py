"""The face outline (`face_mask`), its soft regions and skin texture, and the per-identity fields a render
caches (`identity_fields`: mask, texture, hair, rim, per-element response vectors)."""

from __future__ import annotations

import functools

import numpy as np

from ..maps.high_pass import GAUSSIAN_SIGMA
from ..maps.image_ops import distance_to, gaussian_blur
from ..maps.regions import edge_fade
from .anatomy import anatomy_curves
from .constants import (FACE_EDGE_LEFT, FACE_EDGE_RIGHT, FACE_EDGE_ROWS, MID_COL, SIZE, SKIN_KMIN, SKIN_ROLLOFF,
                        SMOOTH_TEXTURE_PX, TEXTURE_EDGE_PX, TEXTURE_EDGE_STD, TEXTURE_GAIN, TEXTURE_KURTOSIS,
                        TEXTURE_REGION_STD, landmark as _L)
from .drives import DRIVE_NAMES, STRETCHED
from .elements import Identity


def face_mask(edge_jitter: tuple[float, ...] = ()) -> np.ndarray:
    """Bool (256, 256) face support: between the fitted left/right edge curves, optionally jittered (px)."""
    rows = np.arange(SIZE) + 0.5
    left = np.interp(rows, FACE_EDGE_ROWS, FACE_EDGE_LEFT)
    right = np.interp(rows, FACE_EDGE_ROWS, FACE_EDGE_RIGHT)
    if edge_jitter:
        j = np.asarray(edge_jitter, np.float64)
        k = len(j) // 2
        left = left + np.interp(rows, np.linspace(0, SIZE, k), j[:k])
        right = right + np.interp(rows, np.linspace(0, SIZE, k), j[k:])
    cols = np.arange(SIZE)[None, :] + 0.5
    return (cols >= left[:, None]) & (cols <= right[:, None])


def _spectral_noise(rng: np.random.Generator, slope: float, kmin: float = 1.0) -> np.ndarray:
    """Unit-std Gaussian noise with radial power spectrum ~ k^-slope (k in cycles per map)."""
    white = rng.standard_normal((SIZE, SIZE))
    ky = np.fft.fftfreq(SIZE)[:, None] * SIZE
    kx = np.fft.rfftfreq(SIZE)[None, :] * SIZE
    k = np.sqrt(kx * kx + ky * ky)
    filt = np.where(k < kmin, 0.0, np.maximum(k, kmin) ** (-slope / 2)) * np.exp(-0.5 * (k / SKIN_ROLLOFF) ** 2)
    f = np.fft.irfft2(np.fft.rfft2(white) * filt, s=(SIZE, SIZE))
    return (f / (f.std() + 1e-12)).astype(np.float32)


def _soft_region(center, radii, angle: float = 0.0) -> np.ndarray:
    rr, cc = np.mgrid[0:SIZE, 0:SIZE].astype(np.float64) + 0.5
    y, x = rr - center[0], cc - center[1]
    ca, sa = np.cos(np.deg2rad(angle)), np.sin(np.deg2rad(angle))
    u, v = (x * ca - y * sa) / radii[1], (x * sa + y * ca) / radii[0]
    return np.exp(-0.5 * (u * u + v * v) ** 2).astype(np.float32)


@functools.lru_cache(maxsize=1)
def _region_fields() -> dict[str, np.ndarray]:
    """Smooth weights for brows, beard area and per-region skin texture strength."""
    brow_r = (_L(17) + _L(19) + _L(21)) / 3
    brow_l = (_L(22) + _L(24) + _L(26)) / 3
    brows = _soft_region(brow_r + [2, 0], (6, 28), -10) + _soft_region(brow_l + [2, 0], (6, 28), 10)
    beard = (_soft_region(_L(57) + [28, 0], (24, 48)) + _soft_region(_L(51) - [8, 0], (6, 30))
             + _soft_region((195, 60), (30, 22)) + _soft_region((195, 196), (30, 22)))
    # pores are strongest on nose and cheeks, weaker on the eyelids
    pores = (0.7 + 0.5 * _soft_region((125, 128), (30, 18)) + 0.3 * _soft_region((130, 70), (30, 30))
             + 0.3 * _soft_region((130, 186), (30, 30)) - 0.5 * _soft_region(_L(37) * 0.5 + _L(40) * 0.5, (6, 16))
             - 0.5 * _soft_region(_L(44) * 0.5 + _L(46) * 0.5, (6, 16)))
    weights = {"forehead": _soft_region((24, MID_COL), (22, 60)),
               "cheeks": _soft_region((135, 62), (28, 26)) + _soft_region((135, 194), (28, 26)),
               "nose": _soft_region((95, MID_COL), (28, 12)), "chin": _soft_region((222, MID_COL), (20, 40))}
    total = sum(weights.values())
    rest = np.clip(1 - total, 0, 1)
    texture = sum(TEXTURE_REGION_STD[k] * w for k, w in weights.items()) + TEXTURE_REGION_STD["other"] * rest
    texture = texture / np.maximum(total + rest, 1e-6)
    return {"brows": np.clip(brows, 0, 1), "beard": np.clip(beard, 0, 1), "pores": np.clip(pores, 0.2, 1.6),
            "texture": texture.astype(np.float32)}


def identity_fields(ident: Identity) -> dict[str, np.ndarray]:
    """Cached per-identity fields: face mask, normaliser, young/old skin texture, hair noise, rim."""
    c = ident._cache
    if "drive_idx" not in c:
        c.update(_element_arrays(ident))
    if "young" in c:
        return c

    rng = np.random.default_rng(ident.texture_seed)
    mask = face_mask(ident.edge_jitter)
    mf = mask.astype(np.float32)
    regions = _region_fields()
    fine = _spectral_noise(rng, ident.noise_slope, kmin=SKIN_KMIN)
    fine = fine * (1 + TEXTURE_KURTOSIS * fine * fine)
    fine /= (fine - gaussian_blur(fine, 1.5)).std() + 1e-9
    inside = distance_to(~mask.astype(bool), limit=TEXTURE_EDGE_PX[-1]).astype(np.float32)
    edge = np.interp(inside, TEXTURE_EDGE_PX, TEXTURE_EDGE_STD)
    strength = np.where(inside < TEXTURE_EDGE_PX[2], edge, np.maximum(edge, regions["texture"]))
    n = int(ident.pore_density * mask.sum())
    pr, pc = rng.integers(0, SIZE, n), rng.integers(0, SIZE, n)
    depths = rng.uniform(0.4, 1.0, n) * ident.pore_depth
    imp = np.zeros((SIZE, SIZE), np.float32)
    np.add.at(imp, (pr, pc), -depths.astype(np.float32))
    pores = {}
    for key, s in (("young", ident.pore_size), ("old", ident.pore_size * 1.2)):
        pores[key] = gaussian_blur(imp, s) * (2 * np.pi * s * s)
    hair = _spectral_noise(rng, 0.6, kmin=20.0)
    c["mask"] = mask
    fam = [f for _, f, _, _ in anatomy_curves()]
    c["anatomy_gain"] = np.array([ident.anatomy_gains.get(f, 1.0) for f in fam], np.float32)
    c["norm"] = gaussian_blur(mf, GAUSSIAN_SIGMA) + 1e-6
    texture = ident.noise_amp * TEXTURE_GAIN * strength * fine
    c["young"] = (texture + pores["young"] * regions["pores"]).astype(np.float32)
    c["old"] = (1.15 * texture + 1.2 * pores["old"] * regions["pores"]).astype(np.float32)  # no blotches: finer, deeper
    c["hair"] = (hair * (ident.brow_hair * regions["brows"] + ident.beard * regions["beard"])).astype(np.float32)
    for key in ("young", "old"):  # the display texture: nothing finer than about 2 px (see render's `fine`)
        c[key + "_smooth"] = gaussian_blur(c[key] + c["hair"], SMOOTH_TEXTURE_PX).astype(np.float32)
    c["fade"] = edge_fade(mask)
    c["rim"] = (ident.rim * np.exp(-0.5 * ((inside - 2.0) / 1.5) ** 2) * mask).astype(np.float32)
    return c


def _element_arrays(ident: Identity) -> dict[str, np.ndarray]:
    """Per-element response parameters as vectors, for a vectorised amplitude computation."""
    els = ident.elements
    fam_gain = np.array([ident.gains.get(e.family, 1.0) for e in els], np.float32)
    return {
        "drive_idx": np.array([DRIVE_NAMES.index(e.drive) for e in els], np.int64),
        "depth": np.array([e.sign * e.depth for e in els], np.float32) * fam_gain,
        "rest0": np.array([e.rest0 for e in els], np.float32),
        "rest_max": np.array([e.rest_max for e in els], np.float32),
        "onset": np.array([e.onset for e in els], np.float32),
        "dyn": np.array([e.dyn for e in els], np.float32),
        "thr": np.array([e.threshold for e in els], np.float32),
        "stretched": np.array([e.family in STRETCHED for e in els], np.float32),
    }
