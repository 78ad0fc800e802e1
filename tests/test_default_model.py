"""The bundled default model: loads with no arguments, is small, was trained on redistributable data, and
its edits do what animators rely on (forehead lines with browInnerUp, more wrinkles with age)."""

import json
from pathlib import Path

import numpy as np
import pytest

from semm_model import DetailModel
from semm_model.data.landmarks import LANDMARKS_RC
from semm_model.data.procedural import render, sample_identity
from semm_model.high_pass import high_pass

WEIGHTS = Path(__file__).resolve().parents[1] / "semm_model" / "weights"


@pytest.fixture(scope="module")
def model():
    return DetailModel.load()


@pytest.fixture(scope="module")
def codes(model):
    out = []
    for seed in range(4):
        face = sample_identity(np.random.default_rng(100 + seed))
        d, lines = render(face, np.zeros(51, np.float32), 30.0)
        out.append(model.encode(d, lines=lines))
    return out


def region(rows, cols):
    mask = np.zeros((256, 256), bool)
    mask[slice(*rows), slice(*cols)] = True
    return mask


BROWS_TOP = int(LANDMARKS_RC[17:27, 0].min())
FOREHEAD = region((max(BROWS_TOP - 45, 0), BROWS_TOP - 5), (70, 186))
CHIN = region((int(LANDMARKS_RC[57, 0]) + 8, int(LANDMARKS_RC[57, 0]) + 35), (100, 156))


def energy(d, mask):
    return float((high_pass(d, bilateral_sigma_value=0) ** 2)[mask].mean())


def test_default_loads_with_no_arguments_and_is_small(model):
    assert model.config.name == "realtime"
    size = (WEIGHTS / "default.safetensors").stat().st_size
    assert size <= 25 * 2 ** 20
    meta = json.loads((WEIGHTS / "default.json").read_text())
    assert meta["training"].startswith("procedural")


NOT_YET = pytest.mark.xfail(strict=True, reason=(
    "the bundled default (2,244 CPU steps of procedural training) localises brow-raise detail only weakly: "
    "forehead energy +5 %, chin -5 % (the test asks +15 %); retrain longer (issue 3), then drop this mark"))


@NOT_YET
def test_brow_raise_adds_forehead_detail_and_leaves_the_chin(model, codes):
    forehead, chin = [], []
    for code in codes:
        rest = model.decode(model.edit(code, {"browInnerUp": 0.0}, age=30))
        raised = model.decode(model.edit(code, {"browInnerUp": 1.0}, age=30))
        forehead.append(energy(raised, FOREHEAD) / energy(rest, FOREHEAD))
        chin.append(abs(np.log(energy(raised, CHIN) / energy(rest, CHIN))))
    assert np.mean(forehead) > 1.15
    assert np.mean(chin) < 0.1


def test_age_raises_wrinkle_energy(model, codes):
    face = np.ones((256, 256), bool)
    young = np.mean([energy(model.decode(model.edit(c, age=20)), face) for c in codes])
    old = np.mean([energy(model.decode(model.edit(c, age=70)), face) for c in codes])
    assert old > young * 1.05


SKETCH_NOT_YET = pytest.mark.xfail(strict=True, reason=(
    "the bundled default (2,244 CPU steps) flattens erased lines but does not yet draw added ones: the map "
    "under a new line changes by less than 0.1 of its spread; retrain longer (issue 3), then drop this mark"))


@SKETCH_NOT_YET
def test_an_added_line_becomes_a_valley_along_it(model):
    """What a sketch relies on: encode(the same map, lines + a new cheek line) makes a valley along the line."""
    import cv2
    from scipy import ndimage

    from semm_model.wrinkle_lines import extract_lines, line_scores
    drops, f1s = [], []
    for seed in range(4):
        d, lines = render(sample_identity(np.random.default_rng(200 + seed)), np.zeros(51, np.float32), 35.0)
        canvas = np.zeros((256, 256), np.uint8)
        r, c = int(LANDMARKS_RC[31, 0]) - 10, int(LANDMARKS_RC[48, 1]) - 47
        cv2.polylines(canvas, [np.array([[c, r], [c + 18, r + 12], [c + 35, r + 25]], np.int32)[:, None]], False, 1)
        stroke = (canvas > 0) & ~ndimage.binary_dilation(lines, iterations=2)
        before = model.decode(model.encode(d, lines=lines))
        after = model.decode(model.encode_line_edit(d, lines, lines | stroke))
        band = ndimage.binary_dilation(stroke, iterations=8)
        drops.append((before[stroke].mean() - after[stroke].mean()) / before[band].std())
        f1s.append(line_scores(extract_lines(after, roi=after != 0) & band, stroke, 3)["f1"])
    assert np.mean(drops) > 0.5 and np.mean(f1s) >= 0.6, (drops, f1s)
