"""The README's demo writes its picture and maps, and fails with a one-line reason on a bad model path."""

import json

import numpy as np
import pytest

from semm_model import DetailModel
from semm_model.io import png
from semm_model.io import preview
from semm_model.demo import SHOTS, main
from semm_model.io.map_files import read_png16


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


def test_captions_read_as_opencvs_without_opencv(tmp_path):
    """The grid's captions are drawn with numpy alone (the runtime has no OpenCV), as `cv2.putText` draws them."""
    cv2 = pytest.importorskip("cv2")
    text = "frame 12: smile, age 45 (3x)"
    ours, theirs = np.full((24, 240), 255, np.uint8), np.full((24, 240), 255, np.uint8)
    preview.draw_text(ours, text, 2, 16)
    cv2.putText(theirs, text, (2, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.4, 0, 1, cv2.LINE_AA)
    assert np.abs(ours.astype(int) - theirs).mean() < 6 and (ours < 128).sum() > 150
    inked = np.flatnonzero((ours < 128).any(0))
    assert abs(inked[-1] - np.flatnonzero((theirs < 128).any(0))[-1]) <= 2  # as wide, to 2 px
    path = preview.write_png(tmp_path / "sheet.png", preview.grid([[ours, ours]], [["a", "é?"]]))
    assert np.array_equal(png.decode(path.read_bytes())[4:28, 4:244], ours)
