"""Tests of the plain-torch LPIPS (AlexNet v0.1): metric properties, the official figures, weight-file errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from semm_model.errors import InputError
from semm_model.training.lpips import LPIPS, displacement_to_rgb

SHARED_DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
WEIGHTS = SHARED_DATA / "lpips" / "lpips_alex_v0.1.npz"
SAMPLE = SHARED_DATA / "facescape_sample"
# The official `lpips` 0.1.4 package (net="alex", version="0.1", inputs in [-1, 1]), fed these maps as
# model units repeated to grey RGB, with the same AlexNet weights, gives these distances.
OFFICIAL = ((("122", "1_neutral"), ("122", "2_smile"), 0.12504151),
            (("122", "1_neutral"), ("594", "1_neutral"), 0.30294675),
            (("122", "2_smile"), ("212", "16_grin"), 0.24972183))
STATIC_FROM_NEUTRAL = 0.1253  # static copy, mean over the sample's 8 x 19 (neutral, other) pairs


def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"{path} not found: this test reads the team's shared data (../shared/data), which a fresh "
                    "clone does not have")
    return path


@pytest.fixture(scope="module")
def net() -> LPIPS:
    return LPIPS.from_npz(_need(WEIGHTS))


def _map(subject: str, expression: str) -> np.ndarray:
    from semm_model.io.map_files import read_png16

    return read_png16(_need(SAMPLE) / subject / "dpmap" / f"{expression}.png")


def _smooth_noise(seed: int, scale: float = 0.1) -> np.ndarray:
    import cv2

    rng = np.random.default_rng(seed)
    return scale * cv2.GaussianBlur(rng.normal(0, 1, (256, 256)).astype(np.float32), (0, 0), 2) * 5


def test_identical_is_zero_and_symmetric(net):
    a, b = _smooth_noise(0), _smooth_noise(1)
    assert net.distance(a, a) == 0.0
    d_ab, d_ba = net.distance(a, b), net.distance(b, a)
    assert d_ab > 0.01
    assert d_ab == pytest.approx(d_ba, rel=1e-5)


def test_grows_with_noise(net):
    base = _smooth_noise(2)
    rng = np.random.default_rng(3)
    noise = rng.normal(0, 1, base.shape).astype(np.float32)
    levels = [net.distance(base, base + s * noise) for s in (0.005, 0.02, 0.05, 0.2)]
    assert all(x < y for x, y in zip(levels, levels[1:])), levels


def test_batches_embed_and_compare_agree(net):
    maps = np.stack([_smooth_noise(i) for i in range(3)])
    batch = net.distance(maps, maps[::-1].copy())
    one = [net.distance(maps[i], maps[2 - i]) for i in range(3)]
    feats = net.embed(maps)
    cached = net.compare(feats, [f.flip(0) for f in feats]).numpy()
    np.testing.assert_allclose(batch, one, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(cached, one, rtol=1e-5, atol=1e-7)


def test_input_convention_clamps_to_grey():
    rgb = displacement_to_rgb(np.array([[[-3.0, 0.25], [0.5, 2.0]]], np.float32))
    assert tuple(rgb.shape) == (1, 3, 2, 2)
    np.testing.assert_allclose(rgb[0, 1].numpy(), [[-1, 0.25], [0.5, 1]])
    assert (rgb[:, 0] == rgb[:, 2]).all()
    with pytest.raises(InputError, match="NaN"):
        displacement_to_rgb(np.full((1, 4, 4), np.nan, np.float32))


@pytest.mark.parametrize(("a", "b", "expected"), OFFICIAL)
def test_matches_official_package(net, a, b, expected):
    assert net.distance(_map(*a), _map(*b)) == pytest.approx(expected, abs=1e-5)


def test_other_subject_is_farther_than_own_expression(net):
    pairs = (("122", "594"), ("212", "393"), ("421", "344"))
    neutral = np.stack([_map(s, "1_neutral") for s, _ in pairs])
    own = net.distance(neutral, np.stack([_map(s, "2_smile") for s, _ in pairs]))
    across = net.distance(neutral, np.stack([_map(other, "1_neutral") for _, other in pairs]))
    assert (across > own * 1.3).all(), (own, across)


def test_static_copy_from_neutral_on_sample(net):
    """The issue's figure, "static copy gives about 0.12 on the shared sample": 0.125 with model units fed
    as is (grey, clamped). Doubling the units gives 0.151 and per-map min-max scaling far more."""
    from semm_model.training.facescape import FaceScapeFolder

    data = FaceScapeFolder(_need(SAMPLE))
    values = []
    for s in data.subjects:
        names = data.expressions(s)
        feats = net.embed(np.stack([data.displacement(s, e) for e in names]))
        i = names.index("1_neutral")
        others = [j for j in range(len(names)) if j != i]
        values.extend(net.compare([f[[i] * len(others)] for f in feats], [f[others] for f in feats]).numpy())
    assert len(values) == 8 * 19
    assert np.mean(values) == pytest.approx(STATIC_FROM_NEUTRAL, abs=0.005)
    assert 0.10 < np.mean(values) < 0.14


def _weights(**changes) -> dict:
    rng = np.random.default_rng(0)
    shapes = ((11, 3, 64), (5, 64, 192), (3, 192, 384), (3, 384, 256), (3, 256, 256))
    arrays = {}
    for i, (k, cin, cout) in enumerate(shapes):
        arrays[f"conv{i}_kernel_hwio"] = rng.normal(0, 0.05, (k, k, cin, cout)).astype(np.float32)
        arrays[f"conv{i}_bias"] = np.zeros(cout, np.float32)
        arrays[f"lin{i}"] = np.abs(rng.normal(0, 0.1, cout)).astype(np.float32)
    arrays.update(changes)
    return {k: v for k, v in arrays.items() if v is not None}


def test_weight_file_errors(tmp_path):
    with pytest.raises(InputError, match="not found"):
        LPIPS.from_npz(tmp_path / "absent.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="not a readable"):
        LPIPS.from_npz(tmp_path / "junk.npz")
    cases = {"missing": (dict(lin3=None), "lin3 missing"),
             "shape": (dict(conv1_bias=np.zeros(5, np.float32)), "conv1_bias should be"),
             "negative": (dict(lin0=-np.ones(64, np.float32)), "negative")}
    for name, (change, message) in cases.items():
        np.savez(tmp_path / f"{name}.npz", **_weights(**change))
        with pytest.raises(InputError, match=message):
            LPIPS.from_npz(tmp_path / f"{name}.npz")
    np.savez(tmp_path / "ok.npz", **_weights())
    assert LPIPS.from_npz(tmp_path / "ok.npz").distance(_smooth_noise(0), _smooth_noise(1)) > 0
