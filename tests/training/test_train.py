"""Training runs end to end on a CPU: a few steps of the tiny config, resumable, reproducible, and under
torchrun-style DistributedDataParallel with one process."""

import json
import os

import numpy as np
import pytest
import torch

from semm_model import DetailModel
from semm_model.training.train import main

pytest.importorskip("semm_model.teacher.procedural")

ARGS = ["--config", "tiny", "--batch", "2", "--save-every", "2", "--seed", "5"]


def _weights(path):
    return {k: v.clone() for k, v in DetailModel.load(path).net.state_dict().items()}


def test_a_few_steps_write_a_loadable_model(tmp_path):
    assert main(ARGS + ["--out", str(tmp_path / "a"), "--steps", "4"]) == 0
    model = DetailModel.load(tmp_path / "a" / "model.safetensors")
    assert model.config.name == "tiny" and "4 steps" in model.info["training"]
    assert model.decode(model.edit(model.encode(np.zeros((256, 256), np.float32),
                                                lines=np.zeros((256, 256), bool)), age=40)).shape == (256, 256)
    assert (tmp_path / "a" / "train_state.pt").is_file()


def test_resume_gives_the_same_weights_as_an_uninterrupted_run(tmp_path):
    assert main(ARGS + ["--out", str(tmp_path / "full"), "--steps", "4", "--w-adv", "0"]) == 0
    assert main(ARGS + ["--out", str(tmp_path / "cut"), "--steps", "2", "--w-adv", "0"]) == 0
    assert main(ARGS + ["--out", str(tmp_path / "cut"), "--steps", "4", "--w-adv", "0", "--resume"]) == 0
    full, cut = _weights(tmp_path / "full" / "model.safetensors"), _weights(tmp_path / "cut" / "model.safetensors")
    assert all(torch.allclose(full[k], cut[k], atol=1e-6) for k in full)
    steps = [json.loads(line)["step"] for line in (tmp_path / "cut" / "log.jsonl").read_text().splitlines()]
    assert steps == sorted(steps)


def test_distributed_data_parallel_with_one_process(tmp_path, monkeypatch):
    for key, value in {"WORLD_SIZE": "1", "RANK": "0", "LOCAL_RANK": "0", "MASTER_ADDR": "127.0.0.1",
                       "MASTER_PORT": str(29500 + os.getpid() % 1000)}.items():
        monkeypatch.setenv(key, value)
    assert main(ARGS + ["--out", str(tmp_path / "ddp"), "--steps", "2"]) == 0
    assert not torch.distributed.is_initialized()  # cleaned up after the run
    assert (tmp_path / "ddp" / "model.safetensors").is_file()


def test_resuming_from_a_truncated_state_is_one_sentence(tmp_path, capsys):
    assert main(ARGS + ["--out", str(tmp_path), "--steps", "2", "--w-adv", "0"]) == 0
    state = tmp_path / "train_state.pt"
    state.write_bytes(state.read_bytes()[:1000])
    capsys.readouterr()
    assert main(ARGS + ["--out", str(tmp_path), "--steps", "4", "--w-adv", "0", "--resume"]) == 2
    err = capsys.readouterr().err
    assert "train_state.pt cannot be read" in err and "Traceback" not in err


def test_bad_arguments_give_a_one_line_error(tmp_path, capsys):
    assert main(["--config", "huge", "--out", str(tmp_path)]) == 2
    assert "unknown model config 'huge'" in capsys.readouterr().err


def test_the_same_command_trains_on_a_facescape_format_folder(tmp_path):
    from helpers import shared
    data = shared("facescape_sample")
    assert main(ARGS + ["--out", str(tmp_path / "real"), "--steps", "2", "--data", str(data)]) == 0
    model = DetailModel.load(tmp_path / "real" / "model.safetensors")
    assert str(data) in model.info["training"]


def test_a_missing_data_folder_is_reported(tmp_path, capsys):
    assert main(ARGS + ["--out", str(tmp_path / "x"), "--steps", "1", "--data", str(tmp_path / "nowhere")]) == 2
    assert "nowhere" in capsys.readouterr().err


@pytest.mark.parametrize("args, message", [(["--batch", "0"], "--batch must be between 1 and 4096, not 0"),
                                           (["--steps", "-5"], "--steps must be between 1"),
                                           (["--lr", "nan"], "--lr must be a finite number")])
def test_bad_training_settings_are_one_line(tmp_path, capsys, args, message):
    assert main(["--out", str(tmp_path / "run"), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and not (tmp_path / "run").exists()
