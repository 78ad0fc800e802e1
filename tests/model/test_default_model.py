"""The bundled default model: loads with no arguments, is small, was trained on redistributable data, and
its frames do what animators rely on (forehead lines with browInnerUp, more wrinkles with age, a drawn
line becomes a valley)."""

import json
from pathlib import Path

import numpy as np
import pytest

from semm_model import DetailModel
from semm_model.landmarks import LANDMARKS_RC
from semm_model.teacher.procedural import render
from semm_model.teacher.sampling import sample_identity
from semm_model.maps.high_pass import high_pass

WEIGHTS = Path(__file__).resolve().parents[2] / "semm_model" / "weights"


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
    assert size <= 27 * 2 ** 20  # 26.0 MiB: 23.2 before the base-mesh residue layer got its own 2.8 MB
    meta = json.loads((WEIGHTS / "default.json").read_text())
    assert meta["training"].startswith("procedural")


def test_brow_raise_adds_forehead_detail_and_leaves_the_chin(model, codes):
    forehead, chin = [], []
    for code in codes:
        rest = model.frame(code, {"browInnerUp": 0.0}, age=30)
        raised = model.frame(code, {"browInnerUp": 1.0}, age=30)
        forehead.append(energy(raised, FOREHEAD) / energy(rest, FOREHEAD))
        chin.append(abs(np.log(energy(raised, CHIN) / energy(rest, CHIN))))
        change = np.abs(raised - rest)
        assert change[FOREHEAD].mean() >= 3 * change[CHIN].mean()
    assert np.mean(forehead) > 1.15
    assert np.mean(chin) < 0.1


def test_age_raises_wrinkle_energy(model, codes):
    face = np.ones((256, 256), bool)
    energies = [np.mean([energy(model.frame(c, age=a), face) for c in codes]) for a in range(20, 71, 10)]
    assert all(b > a for a, b in zip(energies, energies[1:])) and energies[-1] >= 1.2 * energies[0], energies


def test_an_added_line_becomes_a_valley_along_it(model):
    """What a sketch relies on: encode(the same map, lines + a new cheek line) makes a valley along the line."""
    import cv2
    from scipy import ndimage

    from semm_model.maps.wrinkle_lines import extract_lines, line_scores
    drops, f1s = [], []
    for seed in range(4):
        d, lines = render(sample_identity(np.random.default_rng(200 + seed)), np.zeros(51, np.float32), 35.0)
        canvas = np.zeros((256, 256), np.uint8)
        r, c = int(LANDMARKS_RC[31, 0]) - 10, int(LANDMARKS_RC[48, 1]) - 47
        cv2.polylines(canvas, [np.array([[c, r], [c + 18, r + 12], [c + 35, r + 25]], np.int32)[:, None]], False, 1)
        stroke = (canvas > 0) & ~ndimage.binary_dilation(lines, iterations=2)
        before = model.frame(model.encode(d, lines=lines))
        code = model.encode_line_edit(d, lines, lines | stroke, age=35.0)
        after = model.frame(code)
        band = ndimage.binary_dilation(stroke, iterations=8)
        drops.append((before[stroke].mean() - after[stroke].mean()) / before[band].std())
        folded = model.frame(code, {"mouthSmileLeft": 1.0, "mouthSmileRight": 1.0}, 60.0)  # young, a sketch is a
        f1s.append(line_scores(extract_lines(folded, roi=folded != 0) & band, stroke, 3)["f1"])  # shadow; it shows folded
    assert np.mean(drops) > 0.5 and np.mean(f1s) >= 0.6, (drops, f1s)
