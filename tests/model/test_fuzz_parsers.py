"""Property-based tests of the parsers users feed files to: capture streams, landmark files, stored codes,
PNG and EXR maps, model configs, engine exports' semm_engine.json. Whatever the bytes, each either parses or raises its one `SEMMError`
(a sentence), never another exception, and what it returns is finite."""

import copy
import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from semm_model.io import png
from semm_model.face.canonical_frame import LandmarkError
from semm_model.face.landmark_files import read_landmark_file
from semm_model.io.capture import read_faceshift, read_live_link_csv
from semm_model.net.config import ModelConfig
from semm_model.errors import SEMMError
from semm_model.io.map_files import read_exr, write_exr
from semm_model.model import DetailCode

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
NUMBERS = st.sampled_from(["0", "1", "-1", "0.5", "nan", "inf", "-inf", "1e30", "", "x", "00:00:00:00",
                           "23:59:59:59.9", "99999999:00:00:00", "12:00:00:75", "-1:00:00:00"])


def mutations(seed: bytes):
    """Bytes near a valid file: flipped bytes, cut short, or grown."""
    return st.tuples(st.lists(st.tuples(st.integers(0, len(seed) - 1), st.integers(0, 255)), max_size=8),
                     st.integers(0, len(seed)), st.binary(max_size=64)).map(
        lambda m: _mutate(seed, *m))


def _mutate(seed, flips, cut, tail):
    data = bytearray(seed)
    for at, value in flips:
        data[at] = value
    return bytes(data[:cut]) + tail if cut < len(seed) // 2 else bytes(data) + tail[:8]


@FUZZ
@given(st.lists(st.lists(NUMBERS, min_size=1, max_size=60), max_size=12), st.booleans())
def test_capture_streams_parse_or_say_why(rows, live_link):
    if live_link:
        text = "Timecode,BlendShapeCount,JawOpen,EyeBlinkLeft,mouthSmileLeft\n" + "\n".join(",".join(r) for r in rows)
        parse = lambda: read_live_link_csv(text, 60.0)  # noqa: E731
    else:
        text = "\n".join("FS 1 C 51 " + " ".join(r) for r in rows)
        parse = lambda: read_faceshift(text)  # noqa: E731
    try:
        capture = parse()
    except SEMMError:
        return
    assert np.isfinite(capture.expressions).all()
    if len(capture.expressions):
        try:
            assert np.isfinite(capture.frames(1, 24.0)).all()
        except SEMMError:
            pass


@FUZZ
@given(st.lists(st.lists(st.one_of(NUMBERS, st.sampled_from(["36", "45", "30", "#", "8"])), max_size=5),
                max_size=12))
def test_landmark_files_parse_or_say_why(tmp_path_factory, rows):
    path = tmp_path_factory.mktemp("marks") / "marks.txt"
    path.write_text("\n".join(" ".join(r) for r in rows))
    try:
        marks = read_landmark_file(path)
    except LandmarkError:
        return
    for value in marks.values():
        assert np.isfinite(np.asarray(value, np.float64)).all() and (np.ndim(value) or value >= 0)


def _valid_code() -> bytes:
    rng = np.random.default_rng(0)
    d = rng.normal(0, 0.05, (256, 256)).astype(np.float32)
    return DetailCode(np.zeros((8, 8, 8), np.float32), np.zeros(64, np.float32), d, d < -0.1, 40.0).to_bytes()


@FUZZ
@given(st.one_of(mutations(_valid_code()), st.binary(max_size=200)))
def test_stored_codes_parse_or_say_why(data):
    try:
        code = DetailCode.from_bytes(data)
    except SEMMError:
        return
    assert np.isfinite(code.structure).all() and 0 <= code.age <= 120
    assert code.displacement is None or np.isfinite(code.displacement).all()


_PNG = png.encode(np.arange(40 * 24, dtype=np.uint16).reshape(40, 24) * 37)


@FUZZ
@given(st.one_of(mutations(_PNG), st.binary(max_size=300).map(lambda b: png.SIGNATURE + b)))
def test_png_files_decode_or_say_why(data):
    try:
        image = png.decode(data)
    except SEMMError:
        return
    assert image.ndim in (2, 3) and image.dtype in (np.uint8, np.uint16)


@pytest.fixture(scope="module")
def exr_bytes(tmp_path_factory):
    path = tmp_path_factory.mktemp("exr") / "map.exr"
    write_exr(path, np.random.default_rng(1).normal(0, 0.05, (256, 256)).astype(np.float32))
    return path.read_bytes()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_exr_maps_read_or_say_why(tmp_path_factory, exr_bytes, data):
    path = tmp_path_factory.mktemp("bad") / "map.exr"
    path.write_bytes(data.draw(mutations(exr_bytes)))
    try:
        d = read_exr(path)
    except SEMMError:
        return
    assert d.shape == (256, 256) and np.isfinite(d).all()


SIZES = st.one_of(st.integers(-3, 70000), st.floats(allow_nan=True), st.booleans(), st.text(max_size=3),
                  st.none(), st.lists(st.integers(-1, 70000), max_size=20))


@FUZZ
@given(st.dictionaries(st.sampled_from([f.name for f in ModelConfig.__dataclass_fields__.values()] + ["bogus"]),
                       SIZES, max_size=6))
def test_model_configs_build_or_say_why(fields):
    try:
        config = ModelConfig.from_dict(fields)
    except SEMMError:
        return
    assert config.parameters() <= 400_000_000


JSON = st.recursive(st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.integers(-2, 60)
                    | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=6)
                    | st.sampled_from(["mean", "R", "RG", "S", "semm_basis_0.exr", "semm_identity.png", "../x", ""]),
                    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
                    max_leaves=10)


@pytest.fixture(scope="module")
def engine_folder(tmp_path_factory):
    """A real two-component engine export at 256 (its textures read in a few ms), and its JSON."""
    from semm_model.engine_export import ENGINE_FILE, write
    from semm_model.face_basis import N_INPUTS, FaceBasis
    rng = np.random.default_rng(3)
    basis = FaceBasis(rng.normal(0, 0.01, (3, 256, 256)), rng.normal(0, 0.01, (2, 3, 256, 256)),
                      rng.normal(0, 0.1, (2, N_INPUTS)), 40.0)
    folder = tmp_path_factory.mktemp("engine")
    write(folder, basis, rng.normal(0, 0.05, (256, 256)), np.ones((256, 256)), {0: "blink_L", 19: "jawOpen"})
    return folder, json.loads((folder / ENGINE_FILE).read_text())


def _tampered(doc, steps: list[int], value, delete: bool):
    """`doc` with the value `steps` lead to (each step a key or index, modulo) replaced by `value`, or deleted."""
    doc = copy.deepcopy(doc)
    parent, key = None, None
    node = doc
    for step in steps:
        if isinstance(node, dict) and node:
            parent, key = node, sorted(node)[step % len(node)]
        elif isinstance(node, list) and node:
            parent, key = node, step % len(node)
        else:
            break
        node = parent[key]
    if parent is None:
        return value
    if delete:
        del parent[key]
    else:
        parent[key] = value
    return doc


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.integers(0, 60), max_size=5), JSON, st.booleans(), st.sampled_from(["json", "text", "deep"]))
def test_engine_files_read_or_say_why(engine_folder, steps, value, delete, how):
    from semm_model.engine_export import ENGINE_FILE, evaluate, read
    folder, doc = engine_folder
    path = folder / ENGINE_FILE
    if how == "deep":  # nesting far past the parser's recursion limit, inside a valid file
        path.write_text(json.dumps(_tampered(doc, steps, "HOLE", False)).replace('"HOLE"', "[" * 5000 + "]" * 5000))
    else:
        path.write_text(json.dumps(_tampered(doc, steps, value, delete)) if how == "json" else str(value))
    try:
        got = read(folder)
        keys = [c["shape_key"] for c in got["channels"] if c["shape_key"]]
        frame = evaluate(folder, {keys[0]: 0.7} if keys else {}, 55.0)
    except SEMMError:
        return
    assert frame.shape == (256, 256) and np.isfinite(frame).all()


def _glb(doc, binary: bytes) -> bytes:
    import struct
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    binary += b"\0" * (-len(binary) % 4)
    return (b"glTF" + struct.pack("<II", 2, 28 + len(text) + len(binary)) + struct.pack("<I", len(text)) + b"JSON"
            + text + struct.pack("<I", len(binary)) + b"BIN\0" + binary)


_GLB_BINARY = (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32).tobytes()
               + np.array([0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3], np.uint16).tobytes())
_GLB_DOC = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
            "nodes": [{"mesh": 0, "children": [1]}, {"mesh": 0, "translation": [1, 0, 0]}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "material": 0}]}],
            "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}],
            "textures": [{"source": 0}], "images": [{"bufferView": 1, "mimeType": "image/png"}],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3"},
                          {"bufferView": 1, "componentType": 5123, "count": 12, "type": "SCALAR"}],
            "bufferViews": [{"buffer": 0, "byteLength": 48}, {"buffer": 0, "byteOffset": 48, "byteLength": 24}],
            "buffers": [{"byteLength": 72}]}
_GLB_SLOTS = [("scene",), ("scenes", 0, "nodes"), ("nodes", 0, "children"), ("nodes", 1, "matrix"),
              ("nodes", 1, "rotation"), ("nodes", 0, "mesh"), ("meshes", 0, "primitives"),
              ("meshes", 0, "primitives", 0, "attributes"), ("meshes", 0, "primitives", 0, "indices"),
              ("meshes", 0, "primitives", 0, "mode"), ("accessors", 0, "count"), ("accessors", 0, "componentType"),
              ("accessors", 1, "byteOffset"), ("accessors", 0, "normalized"), ("accessors", 0, "sparse"),
              ("bufferViews", 0, "byteLength"), ("bufferViews", 1, "byteOffset"), ("bufferViews", 0, "byteStride"),
              ("bufferViews", 0, "extensions"), ("buffers", 0, "uri"), ("buffers", 0, "byteLength"), ("buffers",),
              ("textures",), ("textures", 0, "source"), ("images",), ("materials", 0, "pbrMetallicRoughness"),
              ("extensionsUsed",), ("extensionsRequired",)]
_URIS = st.sampled_from(["../../etc/passwd", "/dev/zero", "data:,x", "data:;base64,AAAA", "EXT_meshopt_compression"])
JSON_VALUES = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(-2, 2 ** 40), st.floats(),
                                     st.text(max_size=8), _URIS),
                           lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                   st.dictionaries(st.text(max_size=8), inner, max_size=4)),
                           max_leaves=10)


def _with(slot, value) -> bytes:
    """The seed GLB with one value of its JSON replaced by `value` (a list, a number, a URI, ...)."""
    doc = copy.deepcopy(_GLB_DOC)
    at = doc
    for key in slot[:-1]:
        at = at[key]
    at[slot[-1]] = value
    return _glb(doc, _GLB_BINARY)


@FUZZ
@given(st.one_of(mutations(_glb(_GLB_DOC, _GLB_BINARY)), st.binary(max_size=200).map(lambda b: b"glTF" + b),
                 st.builds(_with, st.sampled_from(_GLB_SLOTS), JSON_VALUES)))
def test_glb_files_read_or_say_why(tmp_path_factory, data):
    """Finding 9 (issue 30): any bytes as a .glb are its triangles or one GltfError, for the scan's reader and
    for `python -m semm_model.io.gltf_mesh`'s conversion alike."""
    from semm_model.io.gltf_mesh import decompress, triangles
    folder = tmp_path_factory.mktemp("glb")
    (folder / "f.glb").write_bytes(data)
    try:
        v, f = triangles(folder / "f.glb")
        assert v.shape[1:] == f.shape[1:] == (3,) and 0 <= f.min() <= f.max() < len(v)
    except SEMMError:
        pass
    try:
        out, dropped = decompress(folder / "f.glb", folder / "out.glb")
        assert out.is_file() and all(isinstance(d, str) for d in dropped)
    except SEMMError:
        pass
