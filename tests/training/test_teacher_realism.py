"""The procedural teacher against the real FaceScape sample: the teacher issue's figures (signed, smoothed
change correlation; nearest-neighbour LPIPS), and the rule that only fitted numbers are stored."""

import numpy as np
import pytest

from helpers import shared
from semm_model.teacher.anatomy import anatomy_curves, anatomy_fit, anatomy_response
from semm_model.training import calibrate_teacher
from semm_model.training.metrics import change_correlation

BEFORE_NEAREST_LPIPS = 0.333  # the teacher before the fit (this repo's history), same measure


@pytest.fixture(scope="module")
def realism():
    data, weights = shared("facescape_sample"), shared("lpips", "lpips_alex_v0.1.npz")
    from semm_model.training.lpips import LPIPS

    figures, _ = calibrate_teacher.teacher_realism(calibrate_teacher.load_real(data), LPIPS.from_npz(weights))
    return figures


def test_fit_holds_numbers_per_curve_only():
    names = [n for n, *_ in anatomy_curves()]
    fit = anatomy_fit()
    assert fit["curves"] == names and set(fit) == {"about", "curves", "expressions", "rest", "response"}
    assert len(fit["rest"]) == len(names) and all(isinstance(v, float) for v in fit["rest"])
    assert np.asarray(fit["response"]).shape == (len(names), len(fit["expressions"])) == (len(names), 19)
    rest, per_channel = anatomy_response()
    assert per_channel.shape == (len(names), 51) and np.isfinite(per_channel).all()


def test_teacher_changes_where_real_faces_change(realism):
    assert realism["teacher_change_correlation"] >= 0.20
    worst = min(r["teacher"] for r in realism["per_expression"].values())
    assert worst > 0, realism["per_expression"]
    jaw = [realism["per_expression"][e]["teacher"] for e in ("5_jaw_left", "6_jaw_right", "7_jaw_forward")]
    assert min(jaw) > 0.1, jaw


def test_teacher_neutrals_are_nearer_real_ones_than_before(realism):
    assert realism["nearest_lpips"] < BEFORE_NEAREST_LPIPS - 0.01


@pytest.mark.xfail(strict=True, raises=AssertionError,
                   reason="procedural skin texture still reads as noise to LPIPS (0.32 against a target of 0.20)")
def test_teacher_neutrals_as_near_as_the_target(realism):
    assert realism["nearest_lpips"] <= 0.20


def test_change_correlation_definition():
    rng = np.random.default_rng(0)
    n = np.where(np.ones((256, 256), bool), rng.normal(0, 0.05, (256, 256)), 0).astype(np.float32)
    bump = np.zeros((256, 256), np.float32)
    bump[100:110, 60:200] = -0.2
    y = n + bump + rng.normal(0, 0.05, n.shape).astype(np.float32)  # scan noise differs between captures
    p0 = rng.normal(0, 0.05, n.shape).astype(np.float32)
    assert change_correlation(p0 + bump, p0, y, n) > 0.8  # the right place scores
    assert change_correlation(p0 + np.roll(bump, 40, 0), p0, y, n) < 0.1  # the wrong place does not
    assert change_correlation(p0, p0, y, n) == 0.0  # no change scores 0
    assert change_correlation(np.zeros_like(n), np.zeros_like(n), y, n) == 0.0  # forgetting the input earns nothing
