"""Tests of the classical wrinkle-line extractor and its tolerant line scores."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy import ndimage

from semm_model.errors import DetailMapError, InputError
from semm_model.io.map_files import read_line_image, read_png16
from semm_model.maps.wrinkle_lines import extract_lines, line_scores, scores_from_counts

SHARED_DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
SAMPLE = SHARED_DATA / "facescape_sample"
REAL_F1 = 0.868  # overall micro F1 reached by scripts/bench/eval_lines.py with the defaults
MARGIN = 0.02


def known_lines() -> np.ndarray:
    """1-px reference lines: a straight crease, a diagonal one and a curved one."""
    img = np.zeros((256, 256), np.uint8)
    cv2.line(img, (40, 60), (210, 70), 1, 1)
    cv2.line(img, (50, 120), (120, 200), 1, 1)
    cv2.ellipse(img, (170, 170), (50, 35), 0, 200, 340, 1, 1)
    return img.astype(bool)


def noisy_face(rng: np.random.Generator, noise: float = 0.003) -> np.ndarray:
    """A broad smooth bump (the face's low frequencies) plus mild noise, in model units."""
    y, x = np.mgrid[:256, :256]
    bump = 0.2 * np.exp(-((x - 128) ** 2 + (y - 128) ** 2) / (2 * 60.0**2))
    return (bump + rng.normal(0, noise, (256, 256))).astype(np.float32)


def grooved_map(rng: np.random.Generator, depth: float = 0.08, width: float = 1.5) -> tuple[np.ndarray, np.ndarray]:
    """A noisy map with Gaussian-profile grooves carved along `known_lines`; returns (map, lines)."""
    lines = known_lines()
    dist = ndimage.distance_transform_edt(~lines)
    groove = -depth * np.exp(-(dist**2) / (2 * width**2))
    return (noisy_face(rng) + groove).astype(np.float32), lines


def test_finds_synthetic_grooves():
    d, lines = grooved_map(np.random.default_rng(0))
    found = extract_lines(d)
    assert found.dtype == bool and found.shape == (256, 256)
    assert line_scores(found, lines, tolerance=2)["f1"] >= 0.8


def test_output_is_thin():
    d, _ = grooved_map(np.random.default_rng(1))
    found = extract_lines(d)
    full_blocks = found[:-1, :-1] & found[1:, :-1] & found[:-1, 1:] & found[1:, 1:]
    assert found.any() and not full_blocks.any()  # a skeleton never holds a 2 x 2 block


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_nothing_on_flat_noisy_map(seed):
    assert not extract_lines(noisy_face(np.random.default_rng(seed))).any()
    assert not extract_lines(np.zeros((256, 256), np.float32)).any()


def test_roi_restricts_output():
    d, lines = grooved_map(np.random.default_rng(3))
    roi = np.zeros((256, 256), bool)
    roi[:100] = True
    found = extract_lines(d, roi=roi)
    assert found.any() and not found[100:].any()


def test_line_scores_hand_made():
    line = np.zeros((256, 256), bool)
    line[100, 20:200] = True
    exact = line_scores(line, line)
    assert (exact["precision"], exact["recall"], exact["f1"]) == (1.0, 1.0, 1.0)
    assert line_scores(np.roll(line, 1, axis=0), line, tolerance=2)["f1"] == 1.0
    assert line_scores(np.roll(line, 2, axis=0), line, tolerance=2)["f1"] == 1.0
    assert line_scores(np.roll(line, 1, axis=0), line, tolerance=0)["f1"] == 0.0
    assert line_scores(np.roll(line, 50, axis=0), line, tolerance=2)["f1"] == 0.0
    half = line.copy()
    half[100, 110:200] = False
    s = line_scores(half, line)
    assert s["precision"] == 1.0 and 0.5 < s["recall"] < 0.6
    assert s["target"] == 180 and s["predicted"] == half.sum()


def test_line_scores_empty_maps():
    empty = np.zeros((256, 256), bool)
    line = empty.copy()
    line[10, 10:50] = True
    assert line_scores(empty, empty)["f1"] == 1.0
    assert line_scores(empty, line)["f1"] == 0.0 and line_scores(empty, line)["recall"] == 0.0
    assert line_scores(line, empty)["f1"] == 0.0 and line_scores(line, empty)["precision"] == 0.0
    assert line_scores(line.astype(np.uint8) * 255, line)["f1"] == 1.0  # 0/255 masks are accepted
    assert scores_from_counts(0, 0, 0, 0)["f1"] == 1.0


@pytest.mark.parametrize("bad", [np.zeros((255, 256), np.float32), np.zeros((256, 256, 3), np.float32),
                                 np.full((256, 256), np.nan, np.float32), np.zeros((256, 256), bool)])
def test_bad_input_raises(bad):
    with pytest.raises(DetailMapError):
        extract_lines(bad)


def test_bad_roi_and_scores_input_raise():
    d = np.zeros((256, 256), np.float32)
    d[5, 5] = np.inf
    with pytest.raises(DetailMapError):
        extract_lines(d)
    with pytest.raises(DetailMapError):
        extract_lines(np.zeros((256, 256), np.float32), roi=np.ones((128, 128), bool))
    with pytest.raises(DetailMapError):
        line_scores(np.zeros((128, 128), bool), np.zeros((256, 256), bool))
    with pytest.raises(InputError):
        extract_lines(np.zeros((256, 256), np.float32), high_quantile=0.5, low_quantile=0.8)


def test_real_data_f1():
    if not SAMPLE.is_dir():
        pytest.skip(f"../shared/data/facescape_sample not found: {SAMPLE} (shared evaluation data is absent)")
    totals = np.zeros(4, np.int64)
    keys = ("predicted", "predicted_matched", "target", "target_matched")
    n = 0
    for dp in sorted(SAMPLE.glob("*/dpmap/*.png")):
        mask = dp.parent.parent / "mask_simp_v6" / dp.name
        if not mask.is_file():
            continue
        s = line_scores(extract_lines(read_png16(dp)), read_line_image(mask, exact=True), tolerance=2)
        totals += [s[k] for k in keys]
        n += 1
    if n == 0:
        pytest.skip(f"../shared/data/facescape_sample not found: no dpmap / mask_simp_v6 pairs under {SAMPLE}")
    assert scores_from_counts(*totals)["f1"] >= REAL_F1 - MARGIN
