"""Per-region strength: the change shaped by region (forehead off, eyes up), the face at rest never."""

import json

import numpy as np
import pytest

from semm_model import DetailModel, InputError
from semm_model.landmarks import LANDMARKS_RC
from semm_model.maps.regions import region_masks
from semm_model.region_strengths import REGIONS, RegionStrengths
from semm_model.teacher.procedural import render
from semm_model.teacher.sampling import sample_identity
from semm_model.vocabulary import key_expression

BROWS_TOP = int(LANDMARKS_RC[17:27, 0].min())
FOREHEAD = np.zeros((256, 256), bool)
FOREHEAD[max(BROWS_TOP - 45, 0):BROWS_TOP - 5, 70:186] = True  # as test_default_model measures it


@pytest.fixture(scope="module")
def model():
    return DetailModel.load()


@pytest.fixture(scope="module")
def code(model):
    d, lines = render(sample_identity(np.random.default_rng(100)), np.zeros(51, np.float32), 30.0)
    return model.encode(d, lines=lines)


def cheeks():
    m = region_masks()
    return (m[REGIONS.index("cheek_left")] + m[REGIONS.index("cheek_right")]) >= 0.5


def rms(x, mask):
    return float(np.sqrt((x[mask] ** 2).mean()))


def test_forehead_off_removes_a_brow_raise_there_and_leaves_a_smile_on_the_cheeks(model, code):
    rest, off = model.frame(code), RegionStrengths(strengths={"forehead": 0.0})
    brow = model.frame(code, key_expression("brow_raiser")) - rest
    brow_off = model.frame(code, key_expression("brow_raiser"), regions=off) - rest
    assert rms(brow_off, FOREHEAD) <= 0.05 * rms(brow, FOREHEAD)
    smile = model.frame(code, key_expression("smile")) - rest
    smile_off = model.frame(code, key_expression("smile"), regions=off) - rest
    assert rms(smile_off - smile, cheeks()) < 0.02 * rms(smile, cheeks())


def test_defaults_change_nothing_bit_for_bit(model, code):
    e = key_expression("smile")
    for age in (None, 55.0):
        assert np.array_equal(model.frame(code, e, age), model.frame(code, e, age, regions=RegionStrengths()))
        assert np.array_equal(model.fields(code, e, age), model.fields(code, e, age, regions=RegionStrengths()))


def test_strengths_shape_the_change_never_the_rest(model, code):
    half = RegionStrengths(strength=0.5)
    assert np.array_equal(model.frame(code, regions=half), model.frame(code))
    e = key_expression("brow_raiser")
    full, halved = model.fields(code, e, 50.0), model.fields(code, e, 50.0, regions=half)
    np.testing.assert_allclose(halved, 0.5 * full, atol=1e-6)


def test_a_curve_is_a_power_on_the_regions_activation(model, code):
    """At activation 0.5 a curve of 2 gives the region the change of activation 0.25; at 1 it changes nothing."""
    curve = RegionStrengths(curves={"forehead": 2.0})
    brow = key_expression("brow_raiser")
    unit = brow / brow.max()
    drive = model.change_model.region_drive[:, REGIONS.index("forehead")]
    assert drive.max() == 1.0 and drive[np.argmax(unit * drive)] == 1.0
    half = model.fields(code, 0.5 * unit, regions=curve)
    quarter = model.fields(code, 0.25 * unit)
    mask = region_masks()[REGIONS.index("forehead")] > 0.9999
    np.testing.assert_allclose(half[:, mask], quarter[:, mask], atol=1e-5)
    np.testing.assert_allclose(model.fields(code, unit, regions=curve)[:, mask], model.fields(code, unit)[:, mask],
                               atol=1e-6)


def test_masks_are_smooth_and_sum_to_at_most_one():
    m = region_masks()
    assert m.shape == (len(REGIONS), 256, 256) and m.min() >= 0 and m.sum(0).max() <= 1.0
    assert np.abs(np.diff(m, axis=1)).max() < 0.5 and np.abs(np.diff(m, axis=2)).max() < 0.5  # no box edge (a jump of 1)
    owners = {REGIONS[k] for k in np.unique(m.argmax(0))}
    assert owners == set(REGIONS) - {"neck"} or owners == set(REGIONS)


def test_round_trip_and_refusals():
    r = RegionStrengths(1.5, {"crow_left": 2.0}, {"mouth": 0.25})
    assert RegionStrengths.from_dict(json.loads(json.dumps(r.to_dict()))) == r
    assert hash(r) == hash(RegionStrengths.from_dict(r.to_dict())) and RegionStrengths().is_default
    for bad in (dict(strength=2.5), dict(strengths={"forehead": -1}), dict(curves={"chin": 0.1}),
                dict(strengths={"ears": 1.0}), dict(curves={"chin": float("nan")})):
        with pytest.raises(InputError):
            RegionStrengths(**bad)


def test_the_engine_export_carries_the_regions_and_evaluate_matches_the_frame(model, tmp_path):
    from semm_model import vocabulary
    from semm_model.engine_export import ENGINE_FILE, EngineExportError, evaluate, write
    from semm_model.face_basis import FaceBasis
    from semm_model.identity import IdentityMaps
    code = model.encode_identity(IdentityMaps.generated(3, age=35.0, size=512))
    basis = FaceBasis.from_code(model, code)
    names = {c.index: c.arkit for c in vocabulary.CHANNELS}
    e = key_expression("brow raiser") * 0.6 + key_expression("smile") * 0.8
    weights = {names[i]: float(v) for i, v in enumerate(e) if v}
    plain = tmp_path / "plain"
    write(plain, basis, code.detail, code.detail_line_weight, names)
    doc = json.loads((plain / ENGINE_FILE).read_text())
    assert doc["format_version"] == 1 and "regions" not in doc  # without regions: as before
    shaped = RegionStrengths(1.2, {"forehead": 0.0, "crow_left": 2.0}, {"mouth": 0.5, "cheek_right": 2.0})
    out = tmp_path / "regions"
    write(out, basis, code.detail, code.detail_line_weight, names, regions=shaped,
          region_drive=model.change_model.region_drive)
    doc = json.loads((out / ENGINE_FILE).read_text())
    assert doc["format_version"] == 2 and doc["regions"]["names"] == list(REGIONS)
    want = model.frame(code, e, 62.0, regions=shaped)
    assert np.abs(want - model.frame(code, e, 62.0)).max() > 0.02  # the regions matter here
    assert np.abs(evaluate(out, weights, 62.0) - want).max() < 2e-3
    other = RegionStrengths(strengths={"chin": 0.5})  # an engine animating them: the file's masks, new weights
    assert np.abs(evaluate(out, weights, 62.0, regions=other) - model.frame(code, e, 62.0, regions=other)).max() < 2e-3
    with pytest.raises(EngineExportError, match="no region masks"):
        evaluate(plain, weights, 62.0, regions=other)
    doc["regions"]["curves"][0] = 5.0
    (out / ENGINE_FILE).write_text(json.dumps(doc))
    with pytest.raises(EngineExportError, match="regions' curves"):
        evaluate(out, weights, 62.0)
