"""The ONNX Runtime backend: graphs exported from the same weights give torch's codes and maps (to 1e-4) on
the bundled default and on an official-format file, it runs with torch blocked from import, and missing
or stale graphs are refused with what to do."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("onnxruntime")
torch = pytest.importorskip("torch")

from semm_model import BackendError, CheckpointError, DetailModel, InputError  # noqa: E402
from semm_model.teacher.procedural import render  # noqa: E402
from semm_model.teacher.sampling import sample_identity  # noqa: E402
from semm_model.net.onnx_graphs import export  # noqa: E402
from semm_model.vocabulary import key_expression  # noqa: E402

from helpers import REPO, shared  # noqa: E402

TOL = 1e-4
torch.set_num_threads(1)


def worst(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(np.asarray(a) - np.asarray(b)).max())


@pytest.fixture(scope="module")
def default_pair(tmp_path_factory):
    """The bundled default on torch, and on ONNX Runtime from graphs exported to a temporary folder."""
    model = DetailModel.load(backend="torch")
    folder = export(model, tmp_path_factory.mktemp("onnx") / "default.onnx")
    return model, DetailModel.load(folder, backend="onnx", threads=1), folder


@pytest.fixture(scope="module")
def official_pair(tmp_path_factory):
    """The official-format reference file on both backends, with the official noise maps."""
    ref = shared("official_reference")
    model = DetailModel.load(ref / "official_format_random_init.pth", backend="torch")
    folder = export(model, tmp_path_factory.mktemp("onnx") / "official.onnx")
    onnx = DetailModel.load(folder, backend="onnx", threads=1)
    io = np.load(ref / "official_io.npz")
    for m in (model, onnx):  # set after the export: set_noise reaches the graphs' noise inputs too
        m.set_noise([io[f"noise_{i:02d}"] for i in range(14)])
    return model, onnx, io


def faces(n=2):
    """Procedural identity maps with their lines, as a user's scan or painting would give."""
    return [render(sample_identity(np.random.default_rng(40 + i)), np.zeros(51, np.float32), 30.0) for i in range(n)]


def assert_same(a: DetailModel, b: DetailModel, inputs):
    """encode, edit (expression, age, both) and decode agree to TOL, and the outputs are not trivial."""
    for kwargs in inputs:
        ca, cb = a.encode(**kwargs), b.encode(**kwargs)
        assert worst(ca.structure, cb.structure) <= TOL and worst(ca.texture, cb.texture) <= TOL
        for edit in ({"expression": key_expression("smile")}, {"age": 68}, {"expression": key_expression("brow_raiser"), "age": 20}):
            ea, eb = a.edit(ca, **edit), b.edit(cb, **edit)
            assert worst(ea.structure, eb.structure) <= TOL and worst(ea.texture, eb.texture) <= TOL
            assert worst(ea.structure, ca.structure) > 10 * TOL  # the edit moved the code
            da, db = a.decode(ea), b.decode(eb)
            assert worst(da, db) <= TOL and np.abs(da).max() > 1e-3
        for i in range(2):
            assert worst(a.generate(ca)[i], b.generate(cb)[i]) <= TOL


def test_default_model_matches_torch(default_pair):
    model, onnx, _ = default_pair
    assert (model.backend, onnx.backend) == ("torch", "onnx")
    assert onnx.config == model.config and onnx.info["training"] == model.info["training"]
    assert_same(model, onnx, [{"displacement": d, "lines": lines, "age": 30} for d, lines in faces()])
    d, lines = faces(1)[0]
    code = model.encode(d, lines=lines)
    for args in ((key_expression("smile"), 55), (None, 70), (key_expression("brow_lower"), None)):
        assert np.array_equal(model.frame(code, *args), onnx.frame(code, *args))  # the change model: numpy


def test_official_model_matches_torch_and_the_official_outputs(official_pair):
    model, onnx, io = official_pair
    assert onnx.config == model.config
    assert_same(model, onnx, [{"displacement": io["x"][i, 1], "distance_field": io["x"][i, 0]} for i in range(2)])
    for i in range(2):
        code = onnx.encode(io["x"][i, 1], distance_field=io["x"][i, 0])
        assert worst(onnx.decode(code), io["out"][i, 1]) <= TOL
        assert worst(onnx.decode(onnx.edit(code, key_expression("smile"))), io["out_smile"][i, 1]) <= TOL


def test_noise_is_part_of_the_graphs(default_pair):
    model, onnx, folder = default_pair
    code = onnx.encode(*faces(1)[0])
    noisy = [np.full(m.shape, 5.0, np.float32) for m in onnx.noise_maps]
    kept = onnx.noise_maps
    onnx.set_noise(noisy)
    model.set_noise(noisy)
    try:
        noisy_map = onnx.decode(code)
        assert worst(noisy_map, model.decode(code)) <= TOL
    finally:
        onnx.set_noise(kept)
        model.set_noise(kept)
    assert worst(onnx.decode(code), DetailModel.load(folder, backend="onnx").decode(code)) == 0
    assert worst(onnx.decode(code), noisy_map) > 1e-3  # the noise inputs reach the map


def test_graphs_beside_the_model_file_are_found_and_stale_ones_refused(tmp_path):
    path = DetailModel.random("tiny", seed=1).save(tmp_path / "tiny.safetensors")
    with pytest.raises(CheckpointError, match="export_onnx.py"):
        DetailModel.load(path, backend="onnx")
    folder = export(DetailModel.load(path, backend="torch"))
    assert folder == tmp_path / "tiny.onnx"
    assert DetailModel.load(path, backend="onnx").info["path"] == str(path)
    DetailModel.random("tiny", seed=2).save(path)  # new weights, old graphs
    with pytest.raises(CheckpointError, match="another version.*export_onnx.py"):
        DetailModel.load(path, backend="onnx")
    export(DetailModel.load(path, backend="torch"))
    (folder / "generator.onnx").write_bytes(b"not a graph")
    with pytest.raises(CheckpointError, match="generator.onnx does not match its checksum in model.json"):
        DetailModel.load(path, backend="onnx")
    export(DetailModel.load(path, backend="torch"))
    with np.load(folder / "arrays.npz") as npz:
        arrays = {k: npz[k] * 100 for k in npz.files}
    np.savez(folder / "arrays.npz", **arrays)  # edited numbers, a valid file
    with pytest.raises(CheckpointError, match="arrays.npz does not match its checksum"):
        DetailModel.load(path, backend="onnx")
    from semm_model.io.map_files import file_sha256
    np.savez_compressed(folder / "arrays.npz", **arrays, bomb=np.zeros(80_000_000, np.float32))  # 320 MB in 300 kB
    meta = json.loads((folder / "model.json").read_text())
    meta["files"]["arrays.npz"] = file_sha256(folder / "arrays.npz")  # its checksum made to match
    (folder / "model.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="would inflate past 256 MiB"):
        DetailModel.load(path, backend="onnx")
    meta = json.loads((folder / "model.json").read_text())
    (folder / "model.json").write_text(json.dumps({**meta, "format_version": 99}))
    with pytest.raises(CheckpointError, match="not a readable ONNX graphs folder"):
        DetailModel.load(folder, backend="onnx")


def test_backend_errors(default_pair, tmp_path):
    _, onnx, folder = default_pair
    with pytest.raises(InputError, match="choose one of"):
        DetailModel.load(backend="tensorflow")
    with pytest.raises(CheckpointError, match="backend='onnx'"):
        DetailModel.load(folder, backend="torch")
    with pytest.raises(BackendError, match="backend='torch'"):
        onnx.save(tmp_path / "copy.safetensors")
    with pytest.raises(BackendError, match="backend='torch'"):
        export(onnx, tmp_path / "again.onnx")


TORCH_FREE = r"""
import sys
sys.modules["torch"] = None  # any `import torch` now raises ImportError
import numpy as np
from semm_model import BackendError, DetailModel
from semm_model.teacher.procedural import render
from semm_model.teacher.sampling import sample_identity
from semm_model.vocabulary import key_expression
model = DetailModel.load(sys.argv[1], threads=1)  # no backend named: torch is missing, so onnx
assert model.backend == "onnx", model.backend
d, lines = render(sample_identity(np.random.default_rng(7)), np.zeros(51, np.float32), 30.0)
code = model.encode(d, lines=lines, age=30)
edited = model.edit(code, key_expression("smile"), age=60)
np.savez(sys.argv[2], structure=code.structure, texture=code.texture, edited=edited.structure,
         decoded=model.decode(edited), frame=model.frame(code, key_expression("smile"), age=60))
try:
    DetailModel.random("tiny")
    raise SystemExit("DetailModel.random ran without torch")
except BackendError as exc:
    assert "backend='onnx'" in str(exc)
assert sys.modules["torch"] is None and not any(m.startswith("torch.") for m in sys.modules), "torch imported"
print("torch-free ok")
"""


def test_onnx_path_runs_without_torch(default_pair, tmp_path):
    model, _, folder = default_pair
    out = tmp_path / "out.npz"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    run = subprocess.run([sys.executable, "-c", TORCH_FREE, str(folder), str(out)], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0 and "torch-free ok" in run.stdout, run.stderr[-3000:]
    got = np.load(out)
    d, lines = render(sample_identity(np.random.default_rng(7)), np.zeros(51, np.float32), 30.0)
    code = model.encode(d, lines=lines, age=30)
    edited = model.edit(code, key_expression("smile"), age=60)
    assert worst(got["structure"], code.structure) <= TOL and worst(got["texture"], code.texture) <= TOL
    assert worst(got["edited"], edited.structure) <= TOL
    assert worst(got["decoded"], model.decode(edited)) <= TOL
    assert worst(got["frame"], model.frame(code, key_expression("smile"), age=60)) <= TOL


def _rewrite_arrays(folder, write) -> None:
    """`arrays.npz` replaced by what `write(path)` makes, its checksum in model.json made to match."""
    from semm_model.io.map_files import file_sha256
    write(folder / "arrays.npz")
    meta = json.loads((folder / "model.json").read_text())
    meta["files"]["arrays.npz"] = file_sha256(folder / "arrays.npz")
    (folder / "model.json").write_text(json.dumps(meta))


def test_graphs_whose_arrays_lie_about_their_size_or_hold_absurd_values_are_refused(tmp_path):
    """A checksum a tamperer rewrote does not let a header claiming 10^12 floats, or numbers 1e30 times too
    large, through: each is one sentence at load, before any frame comes out near 5e29."""
    import zipfile
    path = DetailModel.random("tiny", seed=1).save(tmp_path / "tiny.safetensors")
    folder = export(DetailModel.load(path, backend="torch"))
    with np.load(folder / "arrays.npz") as npz:
        arrays = {k: npz[k] for k in npz.files}
    header = b"{'descr': '<f4', 'fortran_order': False, 'shape': (1000000000000,), }"
    header = header.ljust(118) + b"\n"

    def huge(target):
        np.savez(target, **arrays)
        with zipfile.ZipFile(target, "a") as z:
            z.writestr("bomb.npy", b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header + bytes(64))
    _rewrite_arrays(folder, huge)
    with pytest.raises(CheckpointError, match=r"header claims shape \(1000000000000,\)"):
        DetailModel.load(path, backend="onnx")
    noise = next(k for k in arrays if k.startswith("noise"))
    _rewrite_arrays(folder, lambda target: np.savez(target, **{**arrays, noise: arrays[noise] * 1e30}))
    with pytest.raises(CheckpointError, match="noise map 0 reaches"):
        DetailModel.load(path, backend="onnx")


def test_graphs_whose_change_model_was_scaled_are_refused(default_pair, tmp_path):
    import shutil
    from semm_model.change_model import PREFIX
    folder = Path(shutil.copytree(default_pair[2], tmp_path / "default.onnx"))
    with np.load(folder / "arrays.npz") as npz:
        arrays = {k: (npz[k] * 1000 if k == PREFIX + "population" else npz[k]) for k in npz.files}
    _rewrite_arrays(folder, lambda target: np.savez(target, **arrays))
    with pytest.raises(CheckpointError, match="population reaches 10[0-9.]*, past"):
        DetailModel.load(folder, backend="onnx")


def test_a_model_file_with_absurd_weights_is_refused(tmp_path):
    from safetensors.numpy import load_file, save_file
    from semm_model.net.checkpoints import config_path
    from semm_model.io.map_files import file_sha256
    path = DetailModel.random("tiny", seed=1).save(tmp_path / "tiny.safetensors")
    state = load_file(str(path))
    key = next(k for k in state if k.startswith("G.") and np.abs(state[k]).max() > 0.1)
    save_file({**state, key: state[key] * np.float32(1e30)}, str(path))
    meta = json.loads(config_path(path).read_text())
    config_path(path).write_text(json.dumps({**meta, "weights_sha256": file_sha256(path)}))
    with pytest.raises(CheckpointError, match=f"{key} holds NaN, infinite or absurd values"):
        DetailModel.load(path, backend="torch")
