"""`DetailModel.frame`: identity-exact frames (a code remembers its map), the change model in a model file,
and what it does on unseen procedural faces and on the template face's frame path."""

import cv2
import numpy as np
import pytest

from semm_model import DetailModel, InputError
from semm_model.change_model import ChangeModel, line_weight
from semm_model.teacher import procedural as P
from semm_model.teacher.sampling import sample_identity
from semm_model.teacher.skin import face_mask
from semm_model.training.fit_change import fit
from semm_model.model import DetailCode
from semm_model.key_names import channel_index
from test_default_model import CHIN, FOREHEAD, energy

ZERO = np.zeros(51, np.float32)


@pytest.fixture(scope="module")
def bundled():
    return DetailModel.load()


@pytest.fixture(scope="module")
def face():
    return P.render(sample_identity(np.random.default_rng(4242)), ZERO, 30.0)


def test_a_code_remembers_its_map_exactly_and_survives_bytes(bundled, face):
    d, lines = face
    code = bundled.encode(d, lines=lines, age=35)
    assert np.abs(bundled.frame(code) - d).max() <= 1e-4
    again = DetailCode.from_bytes(code.to_bytes())
    assert np.array_equal(again.displacement, d) and np.array_equal(again.lines, lines) and again.age == 35
    assert np.array_equal(bundled.frame(again), bundled.frame(code))
    assert np.abs(bundled.frame(code, ZERO, age=35) - d).max() <= 1e-4  # at rest and its own age: itself
    with pytest.raises(InputError, match="truncated or corrupt"):
        DetailCode.from_bytes(code.to_bytes()[:-100])
    data = bytearray(code.to_bytes())
    data[300] ^= 0x10  # one flipped bit in the latent values: finite, so only the checksum can tell
    with pytest.raises(InputError, match="checksum does not match"):
        DetailCode.from_bytes(bytes(data))
    v2 = bytearray(code.to_bytes()[:-4])  # files written before the checksum still read
    v2[8] = 2
    assert np.array_equal(DetailCode.from_bytes(bytes(v2)).displacement, d)


def test_every_other_frame_is_the_map_plus_the_predicted_change(bundled, face):
    d, lines = face
    code = bundled.encode(d, lines=lines)
    smile = {"mouthSmileLeft": 1.0, "mouthSmileRight": 1.0}
    f = bundled.frame(code, smile, age=50)
    assert np.allclose(f, d + bundled.change(code, smile, age=50), atol=1e-6)
    assert np.abs(f - d).mean() > 0.003 and np.all(f[d == 0] == 0)  # it changes, inside the face only


def test_a_scanned_face_keeps_every_pore_at_rest(bundled):
    rng = np.random.default_rng(0)
    scan = np.where(face_mask(), rng.normal(0, 0.05, (256, 256)), 0).astype(np.float32)  # pore-level detail
    code = bundled.encode(scan)
    assert np.array_equal(bundled.frame(code), scan)
    smiling = bundled.frame(code, {"mouthSmileLeft": 1.0})
    assert np.abs(smiling - scan).max() > 0.01  # it animates ...
    fine = lambda x: x - cv2.GaussianBlur(x, (0, 0), 1.0)  # noqa: E731
    assert np.corrcoef(fine(smiling).ravel(), fine(scan).ravel())[0, 1] > 0.8  # ... and keeps its pores


def test_models_without_a_change_model_use_their_networks(face):
    d, lines = face
    model = DetailModel.random("tiny", seed=3)
    assert model.change_model is None
    code = model.encode(d, lines=lines)
    expected = model.decode(model.edit(code, {"browInnerUp": 1.0})) - model.decode(code)
    assert np.allclose(model.frame(code, {"browInnerUp": 1.0}), d + expected, atol=1e-6)


def test_the_change_model_round_trips_through_a_model_file(tmp_path, bundled, face):
    d, lines = face
    path = bundled.save(tmp_path / "m.safetensors")
    loaded = DetailModel.load(path)
    code = bundled.encode(d, lines=lines)
    assert np.allclose(loaded.frame(code, {"jawOpen": 1.0}, 60), bundled.frame(code, {"jawOpen": 1.0}, 60), atol=1e-6)
    plain = DetailModel.load(bundled.with_change_model(None).save(tmp_path / "plain.safetensors"))
    assert plain.change_model is None


def test_fitting_recovers_a_channel_from_the_teacher():
    change = fit(pairs=24, identities=6, seed=3, log=None)
    assert isinstance(change, ChangeModel)
    brow = change.population[channel_index("browInnerUp")]
    assert np.abs(brow[FOREHEAD]).mean() > np.abs(brow[CHIN]).mean()
    assert line_weight(np.eye(256, dtype=bool))[10, 10] == 1.0


def test_changes_follow_the_teacher_on_unseen_faces(bundled):
    from semm_model.training.evaluate import procedural_change_correlation
    scores = procedural_change_correlation(bundled, identities=12)
    assert scores["procedural_change_correlation"] >= 0.7
    # the person parts must not cost anything: a generated face's line map also holds the lines it will show
    # by 70 (for age), which expressions at 30 barely deepen, so they add little here (0.748 against 0.748)
    assert scores["procedural_change_correlation"] >= scores["procedural_population_change_correlation"] - 0.005


def test_brow_raise_changes_the_forehead_more_than_the_chin(bundled, face):
    d, lines = face
    code = bundled.encode(d, lines=lines)
    change = np.abs(bundled.frame(code, {"browInnerUp": 1.0}) - bundled.frame(code, {"browInnerUp": 0.0}))
    assert change[FOREHEAD].mean() >= 3 * change[CHIN].mean()


def test_age_raises_wrinkle_energy_monotonically(bundled, face):
    d, lines = face
    code = bundled.encode(d, lines=lines)
    whole = np.ones((256, 256), bool)
    energies = [energy(bundled.frame(code, age=a), whole) for a in range(20, 71, 10)]
    assert all(b > a for a, b in zip(energies, energies[1:])) and energies[-1] >= 1.2 * energies[0], energies


def test_a_code_holding_nan_is_refused(bundled, face):
    d, lines = face
    bad = d.copy()
    bad[100, 100] = np.nan
    code = DetailCode(np.zeros((8, 16, 16), np.float32), np.zeros(64, np.float32), bad, lines)
    with pytest.raises(InputError, match="NaN"):
        DetailCode.from_bytes(code.to_bytes())


def test_expressions_outside_0_to_1_are_clamped_once_with_a_warning(face):
    d, lines = face
    model = DetailModel.load()  # its own instance: the warning is given once per model
    code = model.encode(d, lines=lines)
    with pytest.warns(UserWarning, match="clamped to 0..1"):
        wild = model.frame(code, {"jawOpen": 1e6, "browInnerUp": -10})
    assert np.array_equal(wild, model.frame(code, {"jawOpen": 1.0}))
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model.frame(code, {"jawOpen": 5.0})  # once is enough


def test_a_flipped_version_byte_or_an_inflating_map_is_refused(bundled, face):
    import struct
    import zlib
    d, lines = face
    data = bytearray(bundled.encode(d, lines=lines).to_bytes())
    for version in (1, 2):  # 3 -> 1 would drop the map and its checksum; 3 -> 2 the checksum
        flipped = bytearray(data)
        flipped[8] = version
        with pytest.raises(InputError, match="corrupt"):
            DetailCode.from_bytes(bytes(flipped))
    code = bundled.encode(d, lines=lines)
    latent = DetailCode(code.structure, code.texture).to_bytes()
    bomb = zlib.compress(b"\0" * (256 << 20), 9)  # 256 MiB of zeros in a few hundred kB
    body = bytearray(latent)
    body[8] = 3
    body += struct.pack("<fI", 30.0, len(bomb)) + bomb
    body += struct.pack("<I", zlib.crc32(bytes(body)))  # a valid checksum: only the size bound can stop it
    with pytest.raises(InputError, match="map has the wrong size"):
        DetailCode.from_bytes(bytes(body))


@pytest.mark.parametrize("age", [float("nan"), 1e30, -1e9])
def test_ages_that_are_no_age_are_refused_wherever_they_enter(bundled, face, age):
    import struct
    import zlib
    d, lines = face
    code = bundled.encode(d, lines=lines)
    with pytest.raises(InputError, match="age"):
        bundled.frame(code, ZERO, age=age)
    with pytest.raises(InputError, match="age"):
        bundled.encode(d, lines=lines, age=age)
    data = bytearray(code.to_bytes()[:-4])
    at = len(DetailCode(code.structure, code.texture).to_bytes())
    data[at:at + 4] = struct.pack("<f", age)
    data += struct.pack("<I", zlib.crc32(bytes(data)))  # stored with a valid checksum
    with pytest.raises(InputError, match="the code's age must be"):
        DetailCode.from_bytes(bytes(data))
