"""The evaluation's metrics: numbers that compare maps (L1, the change and contrast correlations and their
leave-one-out references, wrinkle energy), with no model and no data folder."""

from __future__ import annotations

import cv2
import numpy as np

from ..maps.high_pass import high_pass
from ..maps.regions import BAND_PX, feature_band

NEUTRAL = "1_neutral"
CHANGE_SIGMA = 3.0  # px, the smoothing of the change and contrast correlations
CONTRAST_REGIONS = ("overall", "feature_band", "skin")


def l1(prediction: np.ndarray, target: np.ndarray) -> float:
    """Mean absolute difference over the face region (pixels where `target` is non-zero)."""
    face = target != 0
    return float(np.abs(prediction - target)[face].mean()) if face.any() else float("nan")


def smoothed_change(after: np.ndarray, before: np.ndarray, face: np.ndarray, sigma: float = CHANGE_SIGMA) -> np.ndarray:
    """gauss(sigma px) of (after - before) * face: a change as position-aware signal, scan noise smoothed."""

    return cv2.GaussianBlur(((after - before) * face).astype(np.float32), (0, 0), sigma)


def pearson(a: np.ndarray, b: np.ndarray, where: np.ndarray) -> float:
    """Pearson r of `a` and `b` over `where`; 0 when either is constant there (no change scores 0)."""
    a, b = a[where].astype(np.float64), b[where].astype(np.float64)
    a, b = a - a.mean(), b - b.mean()
    denom = np.sqrt((a * a).sum() * (b * b).sum())
    return float((a * b).sum() / denom) if denom > 1e-20 else 0.0


def change_correlation(prediction: np.ndarray, prediction_neutral: np.ndarray, target: np.ndarray,
                       neutral: np.ndarray) -> float:
    """The change correlation: Pearson r over face = (neutral != 0) & (target != 0) of the smoothed real
    change (target - neutral) and the smoothed predicted change (prediction - prediction_neutral, both from
    one code). Using the model's own neutral means forgetting the input earns nothing."""
    face = (neutral != 0) & (target != 0)
    real = smoothed_change(target, neutral, face)
    return pearson(real, smoothed_change(prediction, prediction_neutral, face), face)


def contrasts(maps: np.ndarray) -> np.ndarray:
    """Each map (E, H, W) minus the mean of all E: what one expression adds to the subject's own mean
    expression. A neutral scan's noise, in every `target - neutral`, cancels here."""
    maps = np.asarray(maps, np.float64)  # exact for equal maps: their contrasts are exactly 0
    return maps - maps.mean(0, keepdims=True)


def contrast_regions(face: np.ndarray) -> dict[str, np.ndarray]:
    """The measure's pixel sets: the face, its feature band (FaceScape's base-mesh residue) and its skin."""
    band = feature_band(BAND_PX)
    return {"overall": face, "feature_band": face & band, "skin": face & ~band}


def contrast_correlation(predictions: np.ndarray, targets: np.ndarray, face: np.ndarray | None = None
                         ) -> dict[str, list[float]]:
    """Per region (`contrast_regions`), per expression: Pearson r of the smoothed contrasts (gauss
    CHANGE_SIGMA px of `contrasts` times the face) of the predicted and the real maps (E, H, W) of one
    subject's key expressions. `face`: the pixels non-zero in every real map (default)."""
    face = (np.asarray(targets) != 0).all(0) if face is None else face
    smooth = lambda c: np.stack([cv2.GaussianBlur((x * face).astype(np.float32), (0, 0), CHANGE_SIGMA)  # noqa: E731
                                 for x in c])
    real, pred = smooth(contrasts(targets)), smooth(contrasts(predictions))
    return {name: [pearson(p, r, where) for p, r in zip(pred, real)]
            for name, where in contrast_regions(face).items()}


def leave_one_out_contrast(maps: dict, ids: list[str], expressions: list[str]) -> dict[str, dict[str, list[float]]]:
    """Per subject, `contrast_correlation` of the other subjects' mean contrast as the prediction: what
    knowing only "where this expression changes faces, against their mean" scores. `maps`: {(s, e): map}."""
    faces = {s: np.all([maps[(s, e)] != 0 for e in expressions], 0) for s in ids}
    own = {s: contrasts(np.stack([maps[(s, e)] for e in expressions])) * faces[s] for s in ids}
    out = {}
    for s in ids:
        others = [own[t] for t in ids if t != s]
        if others:
            out[s] = contrast_correlation(np.mean(others, 0), np.stack([maps[(s, e)] for e in expressions]), faces[s])
    return out


def wrinkle_energy(displacement: np.ndarray, face: np.ndarray) -> float:
    """Mean squared high-pass displacement (model units squared) over `face`."""

    return float((high_pass(displacement)[face] ** 2).mean())


def leave_one_out_change_correlation(maps: dict, ids: list[str]) -> dict[str, dict[str, float]]:
    """`reference_change_correlation` on maps already read: {(subject, expression): map}."""
    changes = {}
    for (s, e), y in maps.items():
        n = maps.get((s, NEUTRAL))
        if e != NEUTRAL and n is not None:
            changes[(s, e)] = (y, n, (y - n) * ((y != 0) & (n != 0)))
    out: dict[str, dict[str, float]] = {s: {} for s in ids}
    for (s, e), (y, n, _) in changes.items():
        others = [c for (t, f), (_, _, c) in changes.items() if f == e and t != s]
        if others:
            out[s][e] = change_correlation(np.mean(others, 0), np.zeros_like(n), y, n)
    return out


def finite_mean(values) -> float | None:
    values = [v for v in values if v is not None and np.isfinite(v)]
    return float(np.mean(values)) if values else None
