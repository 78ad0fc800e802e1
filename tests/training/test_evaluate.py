"""Tests of the FaceScape-format loader and the evaluation entry point (`python -m semm_model.training.evaluate`)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from semm_model.training import evaluate, metrics
from semm_model.training.facescape import FaceScapeFolder, canonical_expression
from semm_model.errors import CheckpointError, DetailMapError, InputError
from semm_model.io.map_files import write_png16

SHARED_DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
KEYS = ("recon_lpips", "recon_l1", "edit_lpips_from_neutral", "edit_l1_from_neutral", "edit_lpips_all",
        "static_lpips_from_neutral", "static_lpips_all", "change_correlation", "age_monotonic", "line_f1",
        "per_subject")


def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"{path} not found: this test reads the team's shared data (../shared/data), which a fresh "
                    "clone does not have")
    return path


def _face(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A synthetic scan: smooth noise inside an ellipse (zero outside), with two drawn creases."""
    rng = np.random.default_rng(seed)
    d = cv2.GaussianBlur(rng.normal(0, 0.3, (256, 256)).astype(np.float32), (0, 0), 1.5)
    lines = np.zeros((256, 256), np.uint8)
    cv2.line(lines, (60, 90 + seed), (120, 95), 255, 2)
    cv2.ellipse(lines, (150, 170), (40, 20), 0, 200, 340, 255, 2)
    d[lines > 0] -= 0.1
    inside = np.zeros((256, 256), np.uint8)
    cv2.ellipse(inside, (128, 128), (110, 125), 0, 0, 360, 1, -1)
    return np.where(inside > 0, d, 0).astype(np.float32), lines


def make_folder(root: Path, subjects=("10", "9"), expressions=("1_neutral", "2_smile", "19_brow_raiser"),
                table: str | None = "id\tsex\tage\n9\tf\t31\n10\t-\t-\n") -> Path:
    for k, s in enumerate(subjects):
        for j, e in enumerate(expressions):
            (root / s / "dpmap").mkdir(parents=True, exist_ok=True)
            (root / s / "mask_simp_v6").mkdir(parents=True, exist_ok=True)
            d, lines = _face(k * 10 + j)
            write_png16(root / s / "dpmap" / f"{e}.png", d)
            cv2.imwrite(str(root / s / "mask_simp_v6" / f"{e}.png"), lines)
    if table is not None:
        (root / "subjects.tsv").write_text(table)
    return root


def random_lpips_weights(path: Path) -> Path:
    """Well-formed LPIPS weights with random values (the real ones live in the shared data)."""
    rng = np.random.default_rng(0)
    arrays = {}
    for i, (k, cin, cout) in enumerate(((11, 3, 64), (5, 64, 192), (3, 192, 384), (3, 384, 256), (3, 256, 256))):
        arrays[f"conv{i}_kernel_hwio"] = rng.normal(0, 0.05, (k, k, cin, cout)).astype(np.float32)
        arrays[f"conv{i}_bias"] = np.zeros(cout, np.float32)
        arrays[f"lin{i}"] = np.abs(rng.normal(0, 0.1, cout)).astype(np.float32)
    np.savez(path, **arrays)
    return path


# ------------------------------------------------------------------------------------------ the loader

def test_loader_reads_a_folder(tmp_path):
    make_folder(tmp_path)
    (tmp_path / "10" / "dpmap" / "notes.png").write_bytes(b"")  # not a key expression: ignored
    data = FaceScapeFolder(tmp_path)
    assert data.subjects == ["9", "10"]  # natural order
    assert data.age("9") == 31.0 and data.age("10") is None
    assert data.expressions("9") == ["1_neutral", "2_smile", "19_brow_raiser"]
    d, lines = data.displacement("9", "smile"), data.lines("9", 2)
    assert d.shape == (256, 256) and d.dtype == np.float32 and lines.dtype == bool and lines.any()
    assert canonical_expression("Brow raiser") == canonical_expression(19) == "19_brow_raiser"
    samples = list(data)
    assert len(samples) == len(data) == 6
    assert (samples[0].subject, samples[0].expression, samples[0].age) == ("9", "1_neutral", 31.0)


def test_loader_errors(tmp_path):
    with pytest.raises(DetailMapError, match="data folder not found"):
        FaceScapeFolder(tmp_path / "absent")
    root = make_folder(tmp_path / "a", table=None)
    with pytest.raises(DetailMapError, match="subjects table not found.*id<TAB>sex<TAB>age"):
        FaceScapeFolder(root)
    (root / "subjects.tsv").write_text("id\tsex\n9\tf\n")
    with pytest.raises(DetailMapError, match="columns id and age"):
        FaceScapeFolder(root)
    (root / "subjects.tsv").write_text("id\tsex\tage\n9\tf\tthirty\n")
    with pytest.raises(DetailMapError, match="line 2: age 'thirty'"):
        FaceScapeFolder(root)
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "subjects.tsv").write_text("id\tsex\tage\n1\tf\t20\n")
    with pytest.raises(DetailMapError, match="no subject folders"):
        FaceScapeFolder(tmp_path / "empty")

    data = FaceScapeFolder(make_folder(tmp_path / "b"))
    with pytest.raises(InputError, match="subject '7' is not in"):
        data.expressions("7")
    with pytest.raises(InputError, match="unknown key expression"):
        data.displacement("9", "frown")
    with pytest.raises(DetailMapError, match="no map for 4_anger"):
        data.displacement("9", "anger")
    (tmp_path / "b" / "9" / "mask_simp_v6" / "2_smile.png").unlink()
    with pytest.raises(DetailMapError, match="line mask not found"):
        data.lines("9", "2_smile")


# ------------------------------------------------------------------------------------------ metrics

def test_metric_helpers():
    d, lines = _face(0)
    assert metrics.l1(d, d) == 0
    assert metrics.l1(d + 0.5 * (d != 0), d) == pytest.approx(0.5)  # face region only
    target = d + 0.05 * (d != 0) * np.sin(np.arange(256) / 5)[None]
    assert metrics.change_correlation(target, d, target, d) == pytest.approx(1.0)
    assert metrics.change_correlation(d, d, target, d) == 0.0  # the static copy has no change
    edited, added, removed = evaluate.edit_line_map(lines > 0, d != 0)
    assert added.any() and removed.any()
    assert not (added & (lines > 0)).any() and not (edited & removed).any()
    assert (edited == (((lines > 0) & ~removed) | added)).all()


# ------------------------------------------------------------------------------------------ the command line

def _run(argv, capsys) -> tuple[int, str, str]:
    code = evaluate.main([*argv, "--no-progress", "--threads", "1"])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli_end_to_end_synthetic(tmp_path, capsys):
    data = make_folder(tmp_path / "data", subjects=("1",))
    weights = random_lpips_weights(tmp_path / "w.npz")
    code, out, err = _run(["--data", str(data), "--model", "random:tiny", "--lpips-weights", str(weights),
                           "--procedural", "2", "--json", str(tmp_path / "r.json"), "--out", str(tmp_path / "out")],
                          capsys)
    assert code == 0, err
    result = json.loads((tmp_path / "r.json").read_text())
    assert set(KEYS) <= set(result)
    assert result["edit_lpips_all"] is not None  # all-to-all ran: 3 x 2 pairs
    assert -1 <= result["procedural_change_correlation"] <= 1
    assert set(result["per_subject"]["1"]["per_expression_from_neutral"]) == {"2_smile", "19_brow_raiser"}
    assert "| **overall** |" in out and (tmp_path / "out" / "evaluation.md").is_file()
    grid = cv2.imread(str(tmp_path / "out" / "grid.png"))
    assert grid.shape[0] == 276 and grid.shape[1] == 5 * 256  # neutral + 2 (prediction, real) pairs


def test_cli_on_shared_sample_quick(tmp_path, capsys):
    data, weights = _need(SHARED_DATA / "facescape_sample"), _need(SHARED_DATA / "lpips" / "lpips_alex_v0.1.npz")
    code, out, err = _run(["--data", str(data), "--ids", "122", "--model", "random:small", "--quick",
                           "--procedural", "0",  # the synthetic end-to-end test covers it, on a tiny model
                           "--lpips-weights", str(weights), "--json", str(tmp_path / "r.json")], capsys)
    assert code == 0, err
    result = json.loads((tmp_path / "r.json").read_text())
    assert set(KEYS) <= set(result) and list(result["per_subject"]) == ["122"]
    assert result["edit_lpips_all"] is None and result["static_lpips_all"] is None  # --quick
    subject = result["per_subject"]["122"]
    assert 0.12 < result["static_lpips_from_neutral"] < 0.18  # 0.151 for this subject
    assert isinstance(subject["age_monotonic"], bool) and len(subject["age_energy"]) == 6
    assert 0.7 < subject["line_f1_static"] < 1  # the input's own lines against the edited line map
    assert 0 <= result["line_f1"] <= 1


def test_cli_errors(tmp_path, capsys, monkeypatch):
    weights = random_lpips_weights(tmp_path / "w.npz")
    data = make_folder(tmp_path / "data", subjects=("1",))
    cases = [
        (["--data", str(tmp_path / "absent"), "--lpips-weights", str(weights)], "data folder not found"),
        (["--data", str(data), "--lpips-weights", str(tmp_path / "absent.npz")], "LPIPS weights file not found"),
        (["--data", str(data), "--ids", "1,5", "--lpips-weights", str(weights)], "unknown subject ids 5"),
        (["--data", str(data), "--model", str(tmp_path / "none.safetensors"), "--lpips-weights", str(weights)], ""),
    ]
    for argv, message in cases:
        code, _, err = _run(argv, capsys)
        assert code == 2 and err.startswith("error: ") and message in err, err
        assert "Traceback" not in err and err.count("\n") == 1

    from semm_model.model import DetailModel

    def no_default(cls, path=None):
        raise CheckpointError("the bundled default model is missing (x); reinstall the package")

    monkeypatch.setattr(DetailModel, "load", classmethod(no_default))
    code, _, err = _run(["--data", str(data), "--lpips-weights", str(weights)], capsys)
    assert code == 2 and err == "error: the bundled default model is missing (x); reinstall the package\n"
