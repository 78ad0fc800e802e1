"""A face's basis (face_basis) and its engine export (engine_export): the bundled model's frame is linear in its
inputs, all components reproduce it, fewer cost error in order, and the files alone give the model's frame."""

import dataclasses
import json
import re
import time

import numpy as np
import pytest

from bounded import exr_of_zeros, run_capped
from semm_model import DetailModel, InputError, vocabulary
from semm_model.io.bake_files import BakeFolder, BakeFolderError
from semm_model.change_model import compose
from semm_model.engine_export import ENGINE_FILE, FORMAT_VERSION, EngineExportError, evaluate, write
from semm_model.errors import SEMMError
from semm_model.face_basis import GUTTER, N_INPUTS, FaceBasis, random_inputs, texture_plane, tile_uv
from semm_model.identity import IdentityMaps


@pytest.fixture(scope="module")
def model():
    return DetailModel.load()


@pytest.fixture(scope="module")
def code(model):
    """A generated face with its own detail at 512."""
    return model.encode_identity(IdentityMaps.generated(3, age=35.0, size=512))


@pytest.fixture(scope="module")
def basis(model, code):
    return FaceBasis.from_code(model, code)


def test_the_fields_are_linear_in_the_channels_and_the_years(model, code):
    rng = np.random.default_rng(1)
    e1, e2 = rng.uniform(0, 0.5, (2, vocabulary.N_CHANNELS)).astype(np.float32)
    both = model.fields(code, e1 + e2, 52.0)
    apart = model.fields(code, e1, 41.0) + model.fields(code, e2, 46.0)  # 6 + 11 years = 52 - 35
    assert np.abs(both - apart).max() < 1e-6 * np.abs(both).max()
    assert np.abs(model.fields(code, None, 52.0) - 17 * model.fields(code, None, 36.0)).max() < 1e-7
    assert np.abs(both).max() > 0.1


def test_all_components_are_the_model_fields(model, code, basis):
    assert basis.size == N_INPUTS and basis.age == code.age and not basis.mean.any()
    e, ages = random_inputs(np.random.default_rng(7), 6)
    for x, age in zip(e, ages):
        want = model.fields(code, x, age)
        assert np.abs(basis.fields(x, age) - want).max() < 2e-6 * np.abs(want).max()
    over = np.where(e[0] > 0.5, 1.7, -0.3)  # clamped to 0..1 as the frame clamps it
    assert np.array_equal(basis.weights(over, 60.0), basis.weights(np.clip(over, 0, 1), 60.0))
    assert not basis.fields().any()  # at rest the frame is the face's map
    errors = basis.error(model, code, samples=4)
    assert set(errors) == {256, 512} and all(v["max_mm"] < 1e-5 for v in errors.values())
    with pytest.raises(InputError):
        basis.weights(None, 130.0)


def test_fewer_components_cost_error_in_order(model, code, basis):
    rms = [basis.truncated(k).error(model, code, samples=12)[512]["rms_mm"] for k in (4, 8, 16, N_INPUTS)]
    assert rms[0] > rms[1] > rms[2] > rms[3] and rms[3] < 1e-6 and rms[0] > 0.01
    eight = FaceBasis.from_code(model, code, components=8)
    assert np.allclose(eight.fields(vocabulary.key_expression("smile"), 50.0),
                       basis.truncated(8).fields(vocabulary.key_expression("smile"), 50.0), atol=1e-5)


def test_textures_hold_the_components_in_packing_order(basis):
    small = basis.truncated(5)
    textures, packing = small.textures(), small.packing
    assert len(textures) == 4 and len(packing) == 15 and all(t.shape == (256, 256, 4) and t.dtype == np.float16
                                                            for t in textures)
    for p in packing:
        plane = textures[p["texture"]][..., "RGBA".index(p["channel"])]
        assert np.array_equal(plane, small.components[p["component"], "SPD".index(p["field"])].astype(np.float16))
    assert not textures[-1][..., 3].any()  # the 16th channel is padding


def test_engine_export_gives_the_model_frame_from_its_files(model, code, basis, tmp_path):
    names = {c.index: f"Face.{c.arkit}" for c in vocabulary.CHANNELS[:40]}
    names[16] = "brows_inner_up"
    write(tmp_path, basis, code.detail, code.detail_line_weight, names, mm_per_unit=2.5)
    doc = json.loads((tmp_path / ENGINE_FILE).read_text())
    assert doc["channels"][16] == {"index": 16, "shape_key": "brows_inner_up", "arkit": "browInnerUp",
                                   "faceshift": "BrowsU_C"}
    assert doc["channels"][45]["shape_key"] is None and doc["mm_per_unit"] == 2.5 and doc["age_reference"] == 35.0
    e = vocabulary.key_expression("brow raiser") + vocabulary.key_expression("anger") * 0.5
    weights = {names[i]: float(v) for i, v in enumerate(e) if v}
    frame = evaluate(tmp_path, weights, 62.0)
    want = model.frame(code, e, 62.0)
    assert frame.shape == (512, 512) and np.abs(frame - want).max() < 2e-3
    assert np.abs(want - code.detail).max() > 0.05  # the change is there to match
    with pytest.raises(InputError, match="drive no channel"):
        evaluate(tmp_path, {"Face.tongueOut": 1.0}, 40.0)
    write(tmp_path, basis.truncated(4), code.detail, code.detail_line_weight, names)  # fewer: old textures go
    assert sorted(p.name for p in tmp_path.glob("semm_basis_*.exr")) == ["semm_basis_0.exr", "semm_basis_1.exr",
                                                                         "semm_basis_2.exr"]
    assert np.abs(evaluate(tmp_path, weights, 62.0) - want).max() > 2e-3


def test_a_per_input_basis_holds_the_model_fields_to_half_floats_and_exports_them(model, code, tmp_path):
    exact = FaceBasis.from_code(model, code, per_input=True)
    scale = np.diag(exact.mixing)
    assert exact.per_input and not FaceBasis.from_code(model, code).per_input and np.all(scale > 0)
    assert np.allclose(np.abs(exact.components).reshape(N_INPUTS, -1).max(1), 1.0)  # each input to 1, for halves
    textures = exact.textures()
    assert len(textures) == 39  # 156 planes, 4 a texture (no two can share one: scripts/bench/basis_packing.py)
    e, ages = random_inputs(np.random.default_rng(3), 4)
    for x, age in zip(e, ages):
        want = model.fields(code, x, age)
        assert np.abs(exact.fields(x, age) - want).max() < 2e-6 * np.abs(want).max()
    for p in exact.packing:  # each texture channel is input k's field, exact to half-float rounding
        got = textures[p["texture"]][..., "RGBA".index(p["channel"])].astype(np.float64) * scale[p["component"]]
        field = exact.components[p["component"], "SPD".index(p["field"])] * scale[p["component"]]
        assert np.all(np.abs(got - field) <= 2.0 ** -11 * np.abs(field) + 2.0 ** -25 * scale[p["component"]])
    names = {c.index: c.arkit for c in vocabulary.CHANNELS}
    write(tmp_path, exact, code.detail, code.detail_line_weight, names)
    assert json.loads((tmp_path / ENGINE_FILE).read_text())["per_input"] is True
    x = vocabulary.key_expression("smile") + vocabulary.key_expression("brow raiser") * 0.5
    frame = evaluate(tmp_path, {names[i]: float(v) for i, v in enumerate(x) if v}, 64.0)
    assert np.abs(frame - model.frame(code, x, 64.0)).max() < 2e-3
    with pytest.raises(InputError, match="per-input basis holds all 52"):
        FaceBasis.from_code(model, code, components=8, per_input=True)
    with pytest.raises(InputError, match="make a basis with components=8"):
        exact.truncated(8)


def test_an_atlas_holds_every_plane_in_6_textures_and_exports_the_same_frame(model, code, tmp_path):
    exact = FaceBasis.from_code(model, code, per_input=True)
    atlas = dataclasses.replace(exact, tiles=3)
    basis_of = lambda k: FaceBasis(exact.mean, exact.components[:k], exact.mixing[:k], exact.age)  # noqa: E731
    textures, tiles = exact.textures(), atlas.textures()
    assert len(tiles) == 5 <= 6 and all(t.shape == (792, 792, 4) and t.dtype == np.float16 for t in tiles)
    for p, q in zip(atlas.packing, exact.packing):  # each plane in its tile, its gutter the plane's edge copied
        assert p["component"] == q["component"] and p["field"] == q["field"] and p["tile"] == [
            q["texture"] % 9 // 3, q["texture"] % 3]
        assert np.array_equal(texture_plane(tiles[p["texture"]], p), texture_plane(textures[q["texture"]], q))
        row, col = np.array(p["tile"]) * (256 + 2 * GUTTER)
        framed = tiles[p["texture"]][row:row + 256 + 2 * GUTTER, col:col + 256 + 2 * GUTTER, "RGBA".index(p["channel"])]
        assert np.array_equal(framed, np.pad(texture_plane(textures[q["texture"]], q), GUTTER, mode="edge"))
    names = {c.index: c.arkit for c in vocabulary.CHANNELS}
    write(tmp_path / "flat", exact, code.detail, code.detail_line_weight, names)
    write(tmp_path / "atlas", atlas, code.detail, code.detail_line_weight, names)
    doc = json.loads((tmp_path / "atlas" / ENGINE_FILE).read_text())
    assert doc["format_version"] == 3 and doc["atlas"]["tiles"] == 3 and doc["texture_size"] == 792
    weights = {"mouthSmileLeft": 0.7, "browInnerUp": 1.0, "jawOpen": 0.4}
    assert np.array_equal(evaluate(tmp_path / "atlas", weights, 58.0), evaluate(tmp_path / "flat", weights, 58.0))
    scale, offset = tile_uv((2, 1), 3)  # the tile's first texel centre, in its atlas' uv (v up)
    assert np.allclose(np.array([0.5, 255.5]) / 256 * scale + offset,
                       [(264 + GUTTER + 0.5) / 792, 1 - (528 + GUTTER + 0.5) / 792])
    path = tmp_path / "atlas" / ENGINE_FILE
    for change, says in ((lambda d: d["atlas"].update(gutter=2), '"atlas"'),
                         (lambda d: d["packing"][0].update(tile=[3, 0]), "packing entry 0's tile"),
                         (lambda d: d["packing"][4].pop("tile"), "packing entry 4's tile"),
                         (lambda d: d.update(texture_size=256), '"texture_size"'),
                         (lambda d: d.update(format_version=2), '"atlas"')):
        tampered = json.loads(json.dumps(doc))
        change(tampered)
        path.write_text(json.dumps(tampered))
        with pytest.raises(EngineExportError, match=re.escape(says)):
            evaluate(tmp_path / "atlas", weights, 58.0)
    with pytest.raises(InputError, match="tiles"):
        dataclasses.replace(exact, tiles=5)
    assert exact.atlased().tiles == 3 and basis_of(8).atlased().tiles == 1 and basis_of(20).atlased().tiles == 2
    assert len(basis_of(20).atlased().textures()) == 4  # 60 planes: 15 tiles, 4 a texture


def test_engine_export_refusals(basis, code, tmp_path):
    with pytest.raises(EngineExportError, match="no semm_engine.json"):
        evaluate(tmp_path, {}, 30.0)
    with pytest.raises(InputError, match="channel indices"):
        write(tmp_path, basis, code.detail, code.detail_line_weight, {51: "extra"})
    write(tmp_path, basis.truncated(2), code.detail, code.detail_line_weight, {0: "blink_L"})
    assert evaluate(tmp_path, {"blink_L": 1.0}, 35.0).shape == (512, 512)
    path = tmp_path / ENGINE_FILE
    doc = json.loads(path.read_text())
    path.write_text(json.dumps({**doc, "format_version": FORMAT_VERSION + 1}))
    with pytest.raises(EngineExportError, match="newer"):
        evaluate(tmp_path, {}, 30.0)
    path.write_text(json.dumps(doc))
    (tmp_path / "semm_basis_1.exr").write_bytes(b"not an exr")
    with pytest.raises(EngineExportError, match="semm_basis_1.exr is not"):
        evaluate(tmp_path, {}, 30.0)
    (tmp_path / "semm_basis_1.exr").unlink()
    with pytest.raises(EngineExportError, match="lacks semm_basis_1.exr"):
        evaluate(tmp_path, {}, 30.0)
    path.write_text("{")
    with pytest.raises(EngineExportError, match="not a readable"):
        evaluate(tmp_path, {}, 30.0)


def test_basis_refusals(model, code):
    with pytest.raises(InputError, match="encode"):
        FaceBasis.from_code(model, model.edit(code, age=40.0))
    for k in (0, 53, 2.5):
        with pytest.raises(InputError, match="components"):
            FaceBasis.from_code(model, code, components=k)
    with pytest.raises(InputError, match="samples"):
        FaceBasis.from_code(model.with_change_model(None), code, samples=20)


def test_networks_without_a_change_model_get_a_least_squares_basis(model, code, tmp_path):
    nets, face = model.with_change_model(None), code.with_detail(None)
    fitted = FaceBasis.from_code(nets, face, samples=60)
    assert fitted.mean.any() and not fitted.fields()[1:].any()  # the networks' change is all in field 0
    change = FaceBasis(np.zeros((3, 256, 256)), np.zeros((1, 3, 256, 256)), np.zeros((1, N_INPUTS)), code.age)
    own = change.error(nets, face, samples=10)[256]["rms_mm"]  # a basis of nothing: the change itself
    assert fitted.error(nets, face, samples=10)[256]["rms_mm"] < 0.5 * own and own > 1e-3
    write(tmp_path, fitted, face.displacement, face.line_weight, {19: "jawOpen"})  # the mean is packed too
    assert json.loads((tmp_path / ENGINE_FILE).read_text())["packing"][-1]["component"] == "mean"
    want = compose(fitted.fields({"jawOpen": 0.8}, 50.0), face.displacement, face.line_weight)
    assert np.abs(evaluate(tmp_path, {"jawOpen": 0.8}, 50.0) - want).max() < 1e-3


TAMPERED = {  # what a hand-edited or hostile semm_engine.json holds -> the field the sentence names
    "no age_reference": (lambda d: d.pop("age_reference"), "age_reference"),
    "age_reference a string": (lambda d: d.update(age_reference="35"), "age_reference"),
    "age_reference 1e308": (lambda d: d.update(age_reference=1e308), "age_reference"),
    "age_reference NaN": (lambda d: d.update(age_reference=float("nan")), "not a readable"),
    "shape_key a list": (lambda d: d["channels"][3].update(shape_key=["blink_L"]), "channel 3's shape_key"),
    "index abc": (lambda d: d["channels"][0].update(index="abc"), "channel 0's index"),
    "index 999": (lambda d: d["channels"][0].update(index=999), "channel 0's index"),
    "channels a dict": (lambda d: d.update(channels={"0": d["channels"][0]}), '"channels"'),
    "component 0.0": (lambda d: d["packing"][0].update(component=0.0), "packing entry 0's component"),
    "texture 0.5": (lambda d: d["packing"][1].update(texture=0.5), "packing entry 1's texture"),
    "channel RG": (lambda d: d["packing"][0].update(channel="RG"), "packing entry 0's channel"),
    "one component twice": (lambda d: d["packing"][1].update(field="S"), '"packing"'),
    "a file outside": (lambda d: d["textures"].__setitem__(0, "../semm_basis_0.exr"), '"textures"'),
    "mixing 1e300": (lambda d: d["mixing"][0].__setitem__(5, 1e300), '"mixing"'),
    "mixing ragged": (lambda d: d["mixing"][1].pop(), '"mixing"'),
    "components 2.0": (lambda d: d.update(components=2.0), '"components"'),
    "per_input on mixed components": (lambda d: d.update(per_input=True), '"per_input"'),
    "per_input 1": (lambda d: d.update(per_input=1), '"per_input"'),
    "version true": (lambda d: d.update(format_version=True), "format version True"),
    "identity size 300": (lambda d: d["identity"].update(size=300), "identity size"),
    "mm_per_unit 0": (lambda d: d.update(mm_per_unit=0), "mm_per_unit"),
    "features 5": (lambda d: d.update(features=5), '"features"'),
    "continuation a list": (lambda d: d.update(continuation=[]), '"continuation"'),
    "a list, not an object": (lambda d: [d], "not a readable"),
}


def test_a_tampered_engine_file_is_one_sentence_naming_what_is_wrong(basis, code, tmp_path):
    write(tmp_path, basis.truncated(2), code.detail, code.detail_line_weight, {0: "blink_L"})
    path = tmp_path / ENGINE_FILE
    good = path.read_text()
    for what, (change, says) in TAMPERED.items():
        doc = json.loads(good)
        doc = change(doc) if what.startswith("a list") else (change(doc), doc)[1]
        path.write_text(json.dumps(doc))
        with pytest.raises(EngineExportError, match=re.escape(says)) as err:
            evaluate(tmp_path, {"blink_L": 1.0}, 40.0)
        assert "\n" not in str(err.value) and str(err.value).endswith("again"), what
    path.write_text("[" * 100_000 + "]" * 100_000)  # 200 kB nested 100,000 deep
    with pytest.raises(EngineExportError, match="not a readable"):
        evaluate(tmp_path, {}, 40.0)
    path.write_text(good.replace('"size": 512', '"size": 1024'))
    with pytest.raises(EngineExportError, match="not the 1024 x 1024 identity image"):
        evaluate(tmp_path, {}, 40.0)
    path.write_text(good)
    assert evaluate(tmp_path, {"blink_L": 1.0}, 40.0).shape == (512, 512)


def test_an_engine_file_listing_one_texture_2500_times_is_refused_before_reading_it(basis, code, tmp_path):
    write(tmp_path, basis.truncated(2), code.detail, code.detail_line_weight, {0: "blink_L"})
    path = tmp_path / ENGINE_FILE
    doc = json.loads(path.read_text())
    path.write_text(json.dumps({**doc, "textures": ["semm_basis_0.exr"] * 2500}))
    t0 = time.perf_counter()
    with pytest.raises(EngineExportError, match="distinct files"):
        evaluate(tmp_path, {}, 40.0)
    path.write_text(json.dumps({**doc, "textures": [f"semm_basis_{i}.exr" for i in range(4)]}))
    with pytest.raises(EngineExportError, match="1 to 3 files"):
        evaluate(tmp_path, {}, 40.0)
    assert time.perf_counter() - t0 < 1.0


def test_an_oversized_basis_texture_is_refused_from_its_header(basis, code, tmp_path):
    write(tmp_path, basis.truncated(2), code.detail, code.detail_line_weight, {0: "blink_L"})
    exr_of_zeros(tmp_path / "semm_basis_1.exr", 16384, 16384, "RGBA")  # 2.2 MB on disk, 4 GiB as float32
    result = run_capped("from semm_model.engine_export import evaluate\n"
                        f"try:\n    evaluate({str(tmp_path)!r}, {{}}, 40.0)\n"
                        "except Exception as exc:\n    print(type(exc).__name__, exc)", 1 << 30)
    said = result.stdout + result.stderr
    assert said.startswith("EngineExportError") and "semm_basis_1.exr is not a 256 x 256" in said, said[-600:]
    assert "MemoryError" not in said  # (decoded whole, it was 4 GiB: OpenEXR's warning said so)


def test_an_export_says_why_instead_of_writing_a_wrong_folder(basis, code, tmp_path, monkeypatch):
    small = basis.truncated(2)
    with pytest.raises(InputError, match="Depth"):
        write(tmp_path / "flat", small, code.detail, code.detail_line_weight, {}, mm_per_unit=0.0)
    weight = code.detail_line_weight.copy()
    weight[5, 5] = 1e30
    with pytest.raises(SEMMError, match="line weight: 1 pixels lie outside -2..2"):
        write(tmp_path / "w", small, code.detail, weight, {})
    detail = code.detail.copy()
    detail[0, 0] = -3.0
    with pytest.raises(SEMMError, match="map: 1 pixels lie outside -1..1"):
        write(tmp_path / "d", small, detail, code.detail_line_weight, {})
    assert not any(p.name.startswith("semm_") for p in tmp_path.rglob("*"))
    monkeypatch.chdir(tmp_path)
    with pytest.raises(EngineExportError, match="output folder is empty"):
        write("", small, code.detail, code.detail_line_weight, {})
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(EngineExportError, match="is a link"):
        write("link", small, code.detail, code.detail_line_weight, {})
    assert not list((tmp_path / "elsewhere").iterdir())
    with BakeFolder(tmp_path / "held", "engine export"):  # another export (or a bake) holds the folder
        with pytest.raises(BakeFolderError, match="another engine export is writing"):
            write(tmp_path / "held", small, code.detail, code.detail_line_weight, {})
    assert write(tmp_path / "held", small, code.detail, code.detail_line_weight, {}).is_file()
    (tmp_path / "a_file").write_text("not a folder")
    with pytest.raises(OSError, match="cannot write to the engine export folder"):
        write(tmp_path / "a_file", small, code.detail, code.detail_line_weight, {})
