"""DetailModel's inference API: encode / edit / decode semantics and clear errors on bad input."""

import numpy as np
import pytest

from semm_model import DetailMapError, DetailModel, InputError
from semm_model.maps.distance_field import distance_field


@pytest.fixture(scope="module")
def model():
    return DetailModel.random("small", seed=1)


@pytest.fixture(scope="module")
def face():
    rng = np.random.default_rng(1)
    d = rng.normal(0, 0.02, (256, 256)).astype(np.float32)
    lines = np.zeros((256, 256), bool)
    lines[60, 40:216] = True  # one forehead line
    d[59:62, 40:216] -= 0.2
    return d, lines


def test_lines_and_distance_field_inputs_agree(model, face):
    d, lines = face
    a = model.encode(d, lines=lines)
    b = model.encode(d, distance_field=distance_field(lines))
    assert np.array_equal(a.structure, b.structure) and np.array_equal(a.texture, b.texture)
    c = model.encode(d, lines=np.zeros_like(lines))
    assert not np.allclose(a.structure, c.structure)  # the line channel matters


def test_encode_extracts_lines_when_given_neither(model, face):
    d, lines = face
    from semm_model.maps.wrinkle_lines import extract_lines
    auto = model.encode(d)
    assert np.array_equal(auto.structure, model.encode(d, lines=extract_lines(d)).structure)


def test_codes_are_normalised_and_edits_follow_the_documented_order(model, face):
    code = model.encode(*face)
    assert np.allclose(np.linalg.norm(code.structure, axis=0), 1, atol=1e-4)
    assert np.isclose(np.linalg.norm(code.texture), 1, atol=1e-4)
    smile = {"mouthSmileLeft": 0.6, "mouthSmileRight": 0.6}
    exp_only = model.edit(code, expression=smile)
    assert np.array_equal(exp_only.texture, code.texture) and not np.allclose(exp_only.structure, code.structure)
    both = model.edit(code, expression=smile, age=50)
    assert np.array_equal(both.structure, model.edit(exp_only, age=50).structure)
    assert np.array_equal(model.edit(code).structure, code.structure)  # no edit asked: unchanged


def test_decode_shape_dtype(model, face):
    out = model.decode(model.encode(*face))
    assert out.shape == (256, 256) and out.dtype == np.float32 and np.isfinite(out).all()
    df, disp = model.generate(model.encode(*face))
    assert df.min() >= -0.1 and df.max() <= 0


@pytest.mark.parametrize("bad, message", [
    (np.zeros((128, 128), np.float32), "square map of 256, 512, 1024, 2048, 4096 pixels"),
    (np.zeros((300, 300), np.float32), "square map of 256"),
    (np.zeros((256, 256, 3), np.float32), "got shape \\(256, 256, 3\\)"),
    (np.full((256, 256), np.nan, np.float32), "NaN or infinite"),
    (np.zeros((256, 256), bool), "dtype bool"),
    (np.array([["a"] * 256] * 256), "dtype"),
])
def test_bad_maps_are_named(model, bad, message):
    with pytest.raises(DetailMapError, match=message):
        model.encode(bad, lines=np.zeros((256, 256), bool))


def test_bad_distance_field_and_lines(model, face):
    d, lines = face
    with pytest.raises(DetailMapError, match="\\[-0.1, 0\\]"):
        model.encode(d, distance_field=np.ones((256, 256), np.float32))
    with pytest.raises(InputError, match="not both"):
        model.encode(d, lines=lines, distance_field=distance_field(lines))
    with pytest.raises(DetailMapError, match="line map"):
        model.encode(d, lines=np.zeros((64, 64), bool))


def test_bad_expressions_ages_and_codes(model, face):
    code = model.encode(*face)
    with pytest.raises(InputError, match="51 values"):
        model.edit(code, expression=np.zeros(29))
    with pytest.raises(InputError, match="notAChannel"):
        model.edit(code, expression={"notAChannel": 1.0})
    with pytest.raises(InputError):
        model.edit(code, expression=[np.nan] * 51)
    with pytest.raises(InputError):
        model.edit(code, age=float("inf"))
    with pytest.raises(InputError, match="DetailCode"):
        model.decode(np.zeros(576))
    other = DetailModel.random("realtime", seed=0)
    realtime_code = other.encode(*face)
    with pytest.raises(InputError, match="another model"):
        model.decode(type(realtime_code)(np.zeros((4, 8, 8), np.float32), realtime_code.texture))
    with pytest.raises(InputError, match="14 noise maps|noise maps"):
        model.set_noise([np.zeros((1, 1, 8, 8))])
