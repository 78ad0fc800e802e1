"""Model files: our safetensors format round-trips, and bad or unsafe files give clear errors."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from semm_model import CheckpointError, DetailModel
from semm_model.model import DetailCode

from helpers import shared


@pytest.fixture(scope="module")
def small():
    return DetailModel.random("small", seed=3)


def _some_code(model):
    rng = np.random.default_rng(0)
    return model.encode(rng.normal(0, 0.05, (256, 256)).astype(np.float32), lines=np.zeros((256, 256), bool))


def test_save_and_load_round_trip_gives_identical_maps(tmp_path, small):
    path = small.save(tmp_path / "face.safetensors", info={"training": "test"})
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["config"]["name"] == "small" and meta["training"] == "test"
    loaded = DetailModel.load(path)
    assert loaded.config == small.config
    code = _some_code(small)
    assert np.array_equal(loaded.decode(code), small.decode(code))
    assert np.array_equal(loaded.decode(loaded.edit(code, age=60)), small.decode(small.edit(code, age=60)))


def test_noise_is_fixed_so_equal_inputs_give_equal_maps():
    small = DetailModel.random("small", seed=3)
    for layer in small.net.G.noise_layers():  # untrained weights start at 0: let the noise through
        layer.weight.data.fill_(0.2)
    code = _some_code(small)
    first = small.decode(code)
    assert np.array_equal(first, small.decode(code))
    other = DetailModel.random("small", seed=3)  # same seed, same weights, same noise
    other.net.load_state_dict(small.net.state_dict())
    assert np.array_equal(first, other.decode(code))
    small.set_noise(small.default_noise(99))
    assert not np.array_equal(first, small.decode(code))  # the noise does reach the output
    small.set_noise(small.default_noise(3))
    assert np.array_equal(first, small.decode(code))


def test_detail_code_is_compact_and_faithful(tmp_path, small):
    code = _some_code(small)
    assert len(DetailCode(code.structure, code.texture).to_bytes()) < 1300  # the latent: 576 numbers as float16 plus a 17-byte header
    data = code.to_bytes()
    assert len(data) < 300_000  # with the map it remembers (float32, exact) and its lines, compressed
    again = DetailCode.from_bytes(data)
    assert np.array_equal(again.displacement, code.displacement) and np.array_equal(again.lines, code.lines)
    assert np.abs(again.structure - code.structure).max() < 1e-3
    assert np.abs(small.decode(again) - small.decode(code)).max() < 2e-3
    code.save(tmp_path / "id.semmcode")
    assert np.array_equal(DetailCode.load(tmp_path / "id.semmcode").texture, again.texture)
    with pytest.raises(Exception, match="truncated"):
        DetailCode.from_bytes(data[:-10])
    with pytest.raises(Exception, match="not a DetailCode"):
        DetailCode.from_bytes(b"PNG" + data)


def test_missing_empty_and_truncated_files(tmp_path, small):
    with pytest.raises(CheckpointError, match="not found"):
        DetailModel.load(tmp_path / "nope.pth")
    (tmp_path / "empty.pth").write_bytes(b"")
    with pytest.raises(CheckpointError, match="empty"):
        DetailModel.load(tmp_path / "empty.pth")
    torch.save({"E.x": torch.zeros(3)}, tmp_path / "full.pth")
    data = (tmp_path / "full.pth").read_bytes()
    (tmp_path / "cut.pth").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        DetailModel.load(tmp_path / "cut.pth")
    (tmp_path / "notes.pth").write_text("hello\n")  # a text file with a model's name
    with pytest.raises(CheckpointError, match="not a readable PyTorch checkpoint"):
        DetailModel.load(tmp_path / "notes.pth")
    path = small.save(tmp_path / "m.safetensors")
    data = path.read_bytes()
    (tmp_path / "cut.safetensors").write_bytes(data[: len(data) // 2])
    (tmp_path / "cut.json").write_text(path.with_suffix(".json").read_text())
    with pytest.raises(CheckpointError, match="checksum in cut.json: the file is truncated, corrupt"):
        DetailModel.load(tmp_path / "cut.safetensors")
    path.with_suffix(".json").unlink()
    with pytest.raises(CheckpointError, match="config m.json is missing"):
        DetailModel.load(path)


class _RunsCode:
    def __reduce__(self):
        import os
        return (os.system, (f"touch {self.marker}",))


def test_a_pickle_that_runs_code_is_refused_and_never_runs(tmp_path):
    marker = tmp_path / "pwned"
    payload = _RunsCode()
    payload.marker = marker
    path = tmp_path / "latest_checkpoint.pth"
    torch.save({"E.FromRGB.Conv.weight": torch.zeros(1), "evil": payload}, path)
    with pytest.raises(CheckpointError, match="refused to load"):
        DetailModel.load(path)
    assert not marker.exists()


def test_keys_or_shapes_that_fit_no_architecture(tmp_path):
    torch.save({"conv1.weight": torch.zeros(3, 3)}, tmp_path / "resnet.pth")
    with pytest.raises(CheckpointError, match="not a SEMM checkpoint"):
        DetailModel.load(tmp_path / "resnet.pth")
    state = torch.load(shared("official_reference", "official_format_random_init.pth"), weights_only=True)
    state["G.ToRGB.conv.weight"] = torch.zeros(1, 3, 32, 1, 1)  # three output channels: not SEMM
    torch.save(state, tmp_path / "bad_shape.pth")
    with pytest.raises(CheckpointError, match="G.ToRGB"):
        DetailModel.load(tmp_path / "bad_shape.pth")
    del state["E.ToGlobalCode.0.weight"]
    torch.save(state, tmp_path / "missing_key.pth")
    with pytest.raises(CheckpointError, match="E.ToGlobalCode.0.weight is missing"):
        DetailModel.load(tmp_path / "missing_key.pth")


def resave(path, state):
    """Write changed weights as a file saved so would be: its config's checksum matching them."""
    from safetensors.torch import save_file
    from semm_model.io.map_files import file_sha256
    save_file(state, str(path))
    meta = json.loads(path.with_suffix(".json").read_text())
    path.with_suffix(".json").write_text(json.dumps({**meta, "weights_sha256": file_sha256(path)}))


def test_weights_holding_nan_are_refused_at_load(tmp_path, small):
    from safetensors.torch import load_file

    path = small.save(tmp_path / "m.safetensors")
    state = load_file(str(path))
    key = next(k for k in state if k.startswith("G."))
    state[key] = state[key].clone()
    state[key].view(-1)[0] = float("nan")
    resave(path, state)
    with pytest.raises(CheckpointError, match="NaN"):
        DetailModel.load(path)


def test_a_broken_change_model_is_refused_at_load(tmp_path):
    from safetensors.torch import load_file

    path = DetailModel.load().save(tmp_path / "m.safetensors")
    state = load_file(str(path))
    state["change.population"] = state["change.population"][:10].clone()
    resave(path, state)
    with pytest.raises(CheckpointError, match="population"):
        DetailModel.load(path)


@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_written_files_honour_the_umask(tmp_path, small, umask):
    """A render node running as another user must be able to read frames and models (mkstemp gives 0600)."""
    import os
    import stat

    from semm_model.io.map_files import write_exr, write_png16

    old = os.umask(umask)
    try:
        d = np.zeros((256, 256), np.float32)
        write_exr(tmp_path / "f.exr", d)
        write_png16(tmp_path / "f.png", d)
        small.save(tmp_path / "m.safetensors")
    finally:
        os.umask(old)
    for name in ("f.exr", "f.png", "m.safetensors", "m.json"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o666 & ~umask, name


@pytest.mark.parametrize("config", [[1, 2], "realtime", {"size": "big"}, {"encoder_channels": [8, -16]},
                                    {"structure_channels": 0}, {"io_scale": True}, {"typo": 1}])
def test_a_model_config_with_wrong_types_is_one_sentence(tmp_path, small, config):
    path = small.save(tmp_path / "m.safetensors")
    meta = json.loads(path.with_suffix(".json").read_text())
    meta["config"] = config if not isinstance(config, dict) else {**meta["config"], **config}
    path.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="not a valid model config"):
        DetailModel.load(path)


def test_an_unknown_config_name_is_one_sentence():
    from semm_model import InputError, SEMMError
    from semm_model.net.config import get_config
    from semm_model.training.evaluate import load_model

    with pytest.raises(InputError, match="choose one of"):
        get_config("huge")
    with pytest.raises(SEMMError, match="unknown model config 'huge'"):  # what evaluate --model reports
        load_model("random:huge")


def test_one_flipped_bit_anywhere_in_the_weights_is_refused(tmp_path):
    import shutil
    from semm_model.model import DEFAULT_WEIGHTS
    from importlib import resources
    bundled = Path(str(resources.files("semm_model") / "weights" / DEFAULT_WEIGHTS))
    path = tmp_path / "m.safetensors"
    shutil.copy(bundled, path)
    shutil.copy(bundled.with_suffix(".json"), path.with_suffix(".json"))
    data = bytearray(path.read_bytes())
    data[-1000] ^= 0x04  # the change model's data (stored last): finite, so only the checksum can tell
    path.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="does not match the checksum in m.json"):
        DetailModel.load(path, backend="torch")


@pytest.mark.parametrize("change", [{"mapping_dim": 60000}, {"encoder_channels": [4096] * 6},
                                    {"mapping_layers": 100}])
def test_a_config_asking_for_gigabytes_is_refused_before_allocating(tmp_path, small, change):
    path = small.save(tmp_path / "m.safetensors")
    meta = json.loads(path.with_suffix(".json").read_text())
    meta["config"].update(change)
    path.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="too large|more than the"):
        DetailModel.load(path)


def test_an_official_file_with_views_larger_than_their_storage_is_refused(tmp_path, small):
    state = {f"{prefix}x": torch.zeros(1) for prefix in ("E.", "G.", "TExp.", "TAge.")}
    state["TExp.mapping.layers.0.weight"] = torch.zeros(1).expand(40000, 541)  # 4 bytes pretending to be 86 MB
    torch.save(state, tmp_path / "big.pth")
    with pytest.raises(CheckpointError, match="views larger than their storage"):
        DetailModel.load(tmp_path / "big.pth")
