"""Tests for semm_model.vocabulary (channels, key expressions, age) and semm_model.key_names (name matching,
expression vectors)."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from semm_model import key_names
from semm_model import vocabulary as voc
from semm_model.errors import InputError

SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "data"
needs_shared = pytest.mark.skipif(not SHARED.is_dir(), reason=f"shared data folder {SHARED} is absent")


def _side_variants(arkit: str, facescape: str) -> list[str]:
    """The spellings of one sided or unsided name that capture tools and rigs use."""
    words = re.findall(r"[A-Z]?[a-z]+", arkit)
    cap = arkit[0].upper() + arkit[1:]
    out = [arkit, cap, arkit.lower(), arkit.upper(), "_".join(w.lower() for w in words), "-".join(words),
           " ".join(words)]
    if facescape[-2:] in ("_L", "_R"):
        side = facescape[-1]
        stem = arkit[: -len("Left" if side == "L" else "Right")]
        cap_stem = stem[0].upper() + stem[1:]
        out += [f"{stem}_{side}", f"{cap_stem}_{side}", f"{stem}.{side}", f"{cap_stem}{side}",
                f"{side}_{stem}", f"{stem.lower()}_{side.lower()}"]
    return out


PREFIXES = ["", "blendShape1.", "BS_", "bs_", "ARKit_", "head_geo:", "Face|blendShape2.", "A12_"]


def test_channels_and_paper_columns():
    assert len(voc.CHANNELS) == 51
    assert [c.index for c in voc.CHANNELS] == list(range(51))
    assert voc.CHANNELS[0] == voc.Channel(0, "EyeBlink_L", "eyeBlinkLeft", True)
    assert voc.CHANNELS[16].facescape == "BrowsU_C" and voc.CHANNELS[16].arkit == "browInnerUp"
    assert len({c.facescape for c in voc.CHANNELS}) == len({c.arkit for c in voc.CHANNELS}) == 51
    with pytest.raises(AttributeError):
        voc.CHANNELS[0].index = 3  # frozen
    assert len(voc.PAPER_COLUMNS) == 29
    assert list(voc.PAPER_COLUMNS) == sorted(voc.PAPER_COLUMNS)
    assert voc.PAPER_COLUMNS[:4] == (0, 1, 12, 13) and voc.PAPER_COLUMNS[-3:] == (48, 49, 50)
    # the official model keeps exactly the columns some key expression uses
    used = np.flatnonzero(np.any(np.stack(list(voc.KEY_EXPRESSIONS.values())) != 0, axis=0))
    assert tuple(used) == voc.PAPER_COLUMNS


@needs_shared
def test_tables_match_shared_tsv():
    rows = [line.split("\t") for line in (SHARED / "blendshapes/facescape51_arkit52.tsv").read_text().splitlines()[1:]]
    rows = [r for r in rows if r[2] != "-"]
    assert [(c.arkit, c.facescape, str(c.index), "yes" if c.used_by_paper else "no") for c in voc.CHANNELS] == \
        [tuple(r) for r in rows]
    lines = (SHARED / "blendshapes/facescape_key_expressions.tsv").read_text().splitlines()[1:]
    assert list(voc.KEY_EXPRESSIONS) == [line.split("\t")[0] for line in lines]
    for line in lines:
        name, *vals = line.split("\t")
        np.testing.assert_array_equal(voc.KEY_EXPRESSIONS[name], np.array(vals, dtype=np.float32))


def test_key_expressions():
    assert len(voc.KEY_EXPRESSIONS) == 20
    assert list(voc.KEY_EXPRESSIONS)[0] == "1_neutral" and list(voc.KEY_EXPRESSIONS)[-1] == "20_brow_lower"
    smile = voc.key_expression("smile")
    assert smile.dtype == np.float32 and smile.shape == (51,)
    assert smile[30] == smile[31] == np.float32(0.6) and np.count_nonzero(smile) == 2
    for alias in ("2_smile", 2, "2", " Smile ", np.int64(2)):
        np.testing.assert_array_equal(voc.key_expression(alias), smile)
    np.testing.assert_array_equal(voc.key_expression("Mouth stretch"), voc.KEY_EXPRESSIONS["3_mouth_stretch"])
    assert voc.key_expression(20)[14] == 1.0
    assert not voc.key_expression("neutral").any()
    smile[:] = 5  # a copy: the table is untouched
    assert voc.KEY_EXPRESSIONS["2_smile"][0] == 0
    with pytest.raises(ValueError):
        voc.KEY_EXPRESSIONS["2_smile"][0] = 1  # read-only rows
    cond = key_names.paper_condition(voc.key_expression("2_smile"))
    assert cond.shape == (29,) and cond[15] == cond[16] == np.float32(0.6) and np.count_nonzero(cond) == 2


@pytest.mark.parametrize("bad", ["laugh", 0, 21, True, None, "21_x"])
def test_key_expression_unknown(bad):
    with pytest.raises(InputError, match="1_neutral.*20_brow_lower"):
        voc.key_expression(bad)


@pytest.mark.parametrize("channel", voc.CHANNELS, ids=lambda c: c.arkit)
def test_arkit_variants(channel):
    for prefix in PREFIXES:
        for name in _side_variants(channel.arkit, channel.facescape):
            assert key_names.channel_index(prefix + name) == channel.index, prefix + name


@pytest.mark.parametrize("channel", voc.CHANNELS, ids=lambda c: c.facescape)
def test_facescape_names(channel):
    for name in (channel.facescape, channel.facescape.lower(), channel.facescape.upper(),
                 "BS_" + channel.facescape, "blendShape1." + channel.facescape, channel.facescape + ".001"):
        assert key_names.channel_index(name) == channel.index, name


def test_special_names():
    assert key_names.channel_index("BrowsU_C") == key_names.channel_index("browInnerUp_C") == 16
    assert key_names.channel_index("BrowsU_L") == 17  # FaceScape outer brow, not half of browInnerUp
    assert key_names.channel_index("EyeOpen_L") == 8 == key_names.channel_index("eyeWideLeft")
    assert key_names.channel_index("Puff_R") == key_names.channel_index("cheekPuff_Left") == 48
    assert key_names.channel_index("ChinUpperRaise") == 45 and key_names.channel_index("LipsPucker") == 40
    assert key_names.channel_index("Sneer_L") == 46 and key_names.channel_index("JawFwd") == 23
    assert key_names.channel_index("A25_Jaw_Open") == 19  # Character Creator style


@pytest.mark.parametrize("name", ["tongueOut", "TongueOut", "blendShape1.tongueOut", "tongue_out", "", "Left",
                                  "L", "eyeBlink", "BrowsU", "jaw_L", "mouth_R", "foo", "eyeBlinkMiddle", "123"])
def test_no_channel(name):
    assert key_names.channel_index(name) is None


def test_non_string_name():
    with pytest.raises(InputError, match="strings"):
        key_names.channel_index(3)


@needs_shared
def test_ict_facekit_names():
    names = [str(n) for n in np.load(SHARED / "ict_facekit/expression_deltas.npz")["names"]]
    assert len(names) == 53
    assert key_names.unmatched(names) == []
    matched = key_names.match_shape_keys(names)
    assert sorted(matched) == list(range(51))
    assert matched[16] == [("browInnerUp_L", 0.5), ("browInnerUp_R", 0.5)]
    assert matched[48] == [("cheekPuff_L", 0.5), ("cheekPuff_R", 0.5)]
    for index, keys in matched.items():
        assert math.isclose(sum(w for _, w in keys), 1.0)
        if index not in (16, 48):
            (name, weight), = keys
            arkit = voc.CHANNELS[index].arkit
            assert weight == 1.0
            assert name == re.sub(r"(Left|Right)$", lambda m: "_" + m.group(1)[0], arkit) or name == arkit


def test_match_shape_keys_and_unmatched():
    names = ["Key 1", "Basis", "eyeBlinkLeft", "tongueOut", "browInnerUp", "EyeBlinkRight", "Body.eyeBlinkLeft"]
    assert key_names.match_shape_keys(names) == {0: [("eyeBlinkLeft", 0.5), ("Body.eyeBlinkLeft", 0.5)],
                                           1: [("EyeBlinkRight", 1.0)], 16: [("browInnerUp", 1.0)]}
    assert key_names.unmatched(names) == ["Key 1", "Basis", "tongueOut"]
    assert key_names.match_shape_keys([]) == {}


def test_expression_vector_from_mapping():
    v = key_names.expression_vector({"eyeBlinkLeft": 1, "MouthSmile_R": 0.25, "blendShape1.jawOpen": 0.5,
                                     "tongueOut": 1})
    assert v.dtype == np.float32 and v.shape == (51,)
    assert v[0] == 1 and v[31] == 0.25 and v[19] == 0.5 and np.count_nonzero(v) == 3
    halves = key_names.expression_vector({"browInnerUp_L": 1.0, "browInnerUp_R": 0.5})
    assert halves[16] == 0.75 and np.count_nonzero(halves) == 1
    assert key_names.expression_vector({"cheekPuff_L": 0.4})[48] == np.float32(0.4)
    assert not key_names.expression_vector({}).any()


def test_expression_vector_from_sequence():
    seq = np.linspace(0, 1, 51)
    v = key_names.expression_vector(list(seq))
    np.testing.assert_allclose(v, seq, rtol=1e-6)
    assert v.dtype == np.float32
    np.testing.assert_array_equal(key_names.expression_vector(tuple(voc.key_expression("grin"))),
                                  voc.key_expression(16))


@pytest.mark.parametrize("values, message", [
    ([0.0] * 50, "expression vector must have 51 values in FaceScape order, got 50"),
    ([0.0] * 29, "got 29; expand"),
    (np.zeros((2, 51)), "51 values in FaceScape order, got an array of shape"),
    ([0.0] * 50 + [float("nan")], "non-finite.*CheekSquint_R"),
    ([0.0] * 50 + [float("inf")], "non-finite"),
    ("abc", "must be numbers"),
    (["a"] * 51, "must be numbers"),
    ({"eyeBlinkLeft": 1, "frobnicate": 1, "Basis": 0}, "unknown.*'frobnicate', 'Basis'"),
    ({"eyeBlinkLeft": float("nan")}, "non-finite.*EyeBlink_L"),
    ({"eyeBlinkLeft": "x"}, "must be numbers"),
    ({"eyeBlinkLeft": [1, 2]}, "one number"),
    ({"eyeBlinkLeft": 1, "EyeBlink_L": 1}, "given more than once.*'eyeBlinkLeft', 'EyeBlink_L'"),
    ({"browInnerUp": 1, "browInnerUp_L": 1}, "given more than once"),
    ({"browInnerUp_L": 1, "blendShape1.browInnerUp_L": 1}, "given more than once"),
])
def test_expression_vector_errors(values, message):
    with pytest.raises(InputError, match=message):
        key_names.expression_vector(values)


def test_paper_condition_round_trip():
    rng = np.random.default_rng(0)
    x29 = rng.random(29).astype(np.float32)
    full = key_names.expand_paper_condition(x29)
    assert full.shape == (51,) and full.dtype == np.float32
    np.testing.assert_array_equal(full[list(voc.PAPER_COLUMNS)], x29)
    assert not np.delete(full, voc.PAPER_COLUMNS).any()
    np.testing.assert_array_equal(key_names.paper_condition(full), x29)
    batch = rng.random((4, 29))
    np.testing.assert_allclose(key_names.paper_condition(key_names.expand_paper_condition(batch)), batch, rtol=1e-6)
    assert key_names.paper_condition({"mouthSmileLeft": 0.6})[15] == np.float32(0.6)
    for bad in ([0.0] * 51, 1.0, [float("nan")] * 29):
        with pytest.raises(InputError):
            key_names.expand_paper_condition(bad)
    with pytest.raises(InputError, match="51 values"):
        key_names.paper_condition(np.zeros((3, 29)))


def test_age_round_trip():
    assert voc.AGE_MIN == 16 and voc.AGE_SPAN == 52
    assert voc.age_to_network(16) == 0.0 and voc.age_to_network(68) == 1.0 and voc.age_to_network(42) == 0.5
    for years in (0, 5.5, 16, 30, 68, 90, 120):
        assert math.isclose(voc.network_to_age(voc.age_to_network(years)), years, abs_tol=1e-9)
    assert voc.age_to_network(np.float32(42)) == 0.5


@pytest.mark.parametrize("bad", [-1, 121, float("nan"), float("inf"), "old", None, True])
def test_age_errors(bad):
    with pytest.raises(InputError):
        voc.age_to_network(bad)


@pytest.mark.parametrize("bad", [-0.5, 2.1, float("nan"), "x"])
def test_network_age_errors(bad):
    with pytest.raises(InputError):
        voc.network_to_age(bad)


def test_age_groups():
    assert len(voc.AGE_GROUPS) == len(voc.AGE_CLUSTER_CENTRES) == 7
    assert voc.AGE_GROUPS[0][0] == 16 and voc.AGE_GROUPS[-1][1] == 68
    assert all(math.isclose(a[1], b[0]) for a, b in zip(voc.AGE_GROUPS, voc.AGE_GROUPS[1:]))
    widths = {round(hi - lo, 9) for lo, hi in voc.AGE_GROUPS}
    assert widths == {round(52 / 7, 9)}
    for i, (lo, hi) in enumerate(voc.AGE_GROUPS):
        assert voc.age_group((lo + hi) / 2) == i
        assert math.isclose(voc.network_to_age(voc.AGE_CLUSTER_CENTRES[i]), (lo + hi) / 2)
    assert voc.age_group(0) == 0 and voc.age_group(16) == 0 and voc.age_group(68) == 6 and voc.age_group(100) == 6
    assert voc.age_group(23) == 0 and voc.age_group(24) == 1
    with pytest.raises(InputError):
        voc.age_group(200)
