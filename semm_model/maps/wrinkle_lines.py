"""Classical wrinkle-line extraction from displacement maps, standing in for SEMM's unpublished sketch network."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .detail_maps import check_line_map, check_map
from ..errors import InputError
from .high_pass import high_pass
from .image_ops import components, distance_to, gaussian_blur, hysteresis, second_derivatives, thin

# Fitted on the FaceScape sample (8 subjects x 20 expressions, 2-px tolerance); see scripts/bench/eval_lines.py.
SIGMAS = (1.0, 2.0)
GAMMA = 2.0
HIGH_QUANTILE = 0.90
LOW_QUANTILE = 0.82
MIN_STRENGTH = 0.01
MIN_LENGTH = 5


def valley_strength(surface, sigmas: Sequence[float] = SIGMAS, gamma: float = GAMMA) -> np.ndarray:
    """Multi-scale valley measure: max over scales of sigma**gamma * max(largest Hessian eigenvalue, 0).

    A crease (negative displacement groove) curves upward across its axis, so the largest eigenvalue of the
    Hessian is positive there; ridges and flat skin give zero. Units: model units (scale-normalised).
    """

    h = np.asarray(surface, np.float32)  # `extract_lines` checked it
    best = np.zeros_like(h)
    for s in sigmas:
        hxx, hyy, hxy = (k / 4 for k in second_derivatives(gaussian_blur(h, s, border="reflect")))  # 3x3 Sobel: x4
        largest = 0.5 * (hxx + hyy + np.sqrt((hxx - hyy) ** 2 + 4 * hxy**2))
        np.maximum(best, s**gamma * np.maximum(largest, 0), out=best)
    return best


def extract_lines(displacement, *, roi=None, apply_high_pass: bool = True, sigmas: Sequence[float] = SIGMAS,
                  gamma: float = GAMMA, high_quantile: float = HIGH_QUANTILE, low_quantile: float = LOW_QUANTILE,
                  min_strength: float = MIN_STRENGTH, min_length: int = MIN_LENGTH) -> np.ndarray:
    """Binary 1-px wrinkle-line map (bool 256 x 256) from a displacement map in model units.

    Steps: optional `high_pass`, `valley_strength`, hysteresis thresholding, skeletonisation, removal of
    8-connected pieces shorter than `min_length` pixels. The thresholds adapt to each map: the high one is the
    `high_quantile` of the valley strength over the scanned face (pixels with d != 0, or `roi` when given), the
    low one the `low_quantile`; `min_strength` (model units; half of it for the low threshold) is an absolute
    floor so that a map without wrinkles, e.g. flat with mild noise, yields no lines. `roi` (bool or 0/255
    256 x 256) restricts the statistics and the output; None means the whole map.
    """

    d = check_map(displacement)
    if not 0 < low_quantile <= high_quantile < 1:
        raise InputError(f"need 0 < low_quantile <= high_quantile < 1, got {low_quantile}, {high_quantile}")
    region = check_line_map(roi, "roi") if roi is not None else d != 0
    if not region.any():
        return np.zeros(d.shape, bool)
    strength = valley_strength(high_pass(d) if apply_high_pass else d, sigmas, gamma)
    q_low, q_high = np.quantile(strength[region], [low_quantile, high_quantile])
    high = max(float(q_high), min_strength)
    low = min(max(float(q_low), 0.5 * min_strength), high)
    mask = hysteresis(np.where(region, strength, 0), low, high)
    lines = thin(mask)
    labels, count = components(lines)
    if count:
        keep = np.bincount(labels.ravel()) >= min_length
        keep[0] = False
        lines = keep[labels]
    return lines


def line_scores(predicted, target, tolerance: float = 2) -> dict:
    """Tolerant pixel precision / recall / F1 of a predicted line map against a target line map.

    A predicted pixel is correct when a target pixel lies within `tolerance` pixels (Euclidean), and a target
    pixel is recalled when a predicted one lies within `tolerance`. Both maps empty score 1; exactly one empty
    scores 0. The dict also holds the pixel counts (`predicted`, `predicted_matched`, `target`,
    `target_matched`) for micro-averaging over many maps.
    """
    pred, targ = check_line_map(predicted, "predicted"), check_line_map(target, "target")
    n_pred, n_targ = int(pred.sum()), int(targ.sum())
    counts = {"predicted": n_pred, "predicted_matched": 0, "target": n_targ, "target_matched": 0}
    if n_pred == 0 or n_targ == 0:
        score = 1.0 if n_pred == n_targ else 0.0
        return {"precision": score, "recall": score, "f1": score, **counts}
    counts["predicted_matched"] = int((distance_to(targ, limit=tolerance)[pred] <= tolerance).sum())
    counts["target_matched"] = int((distance_to(pred, limit=tolerance)[targ] <= tolerance).sum())
    return {**scores_from_counts(**counts), **counts}


def scores_from_counts(predicted: int, predicted_matched: int, target: int, target_matched: int) -> dict:
    """Precision / recall / F1 from (summed) `line_scores` pixel counts, with the same empty-map rules."""
    if predicted == 0 or target == 0:
        score = 1.0 if predicted == target else 0.0
        return {"precision": score, "recall": score, "f1": score}
    precision, recall = predicted_matched / predicted, target_matched / target
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return {"precision": precision, "recall": recall, "f1": f1}
