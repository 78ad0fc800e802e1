"""The README's demo writes its picture and maps, and fails with a one-line reason on a bad model path."""

import json

import numpy as np

from semm_model import DetailModel
from semm_model.demo import SHOTS, main
from semm_model.detail_maps import read_png16


def test_demo_writes_the_picture_and_one_map_per_shot(tmp_path):
    model = tmp_path / "m.safetensors"
    DetailModel.random("tiny", seed=0).save(model)
    assert main(["--out", str(tmp_path / "demo"), "--model", str(model)]) == 0
    report = json.loads((tmp_path / "demo" / "demo.json").read_text())
    assert report["config"] == "tiny" and (tmp_path / "demo" / "demo.png").stat().st_size > 10_000
    maps = sorted((tmp_path / "demo").glob("*_age*.png"))
    assert len(maps) == 3 * len(SHOTS)
    assert all(np.isfinite(read_png16(p)).all() for p in maps)


def test_demo_reports_a_missing_model(tmp_path, capsys):
    assert main(["--out", str(tmp_path), "--model", str(tmp_path / "none.safetensors")]) == 2
    assert "model file not found" in capsys.readouterr().err
