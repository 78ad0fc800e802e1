"""`export-engine` and the export operator on hostile settings (issue 30): an empty --out, a link, a Depth of
0 and a folder another export holds are one sentence with nothing written; two exports at once leave a
complete folder."""

import os
import subprocess
import sys

import pytest

from helpers import make_face

bpy = pytest.importorskip("bpy")
from semm_blender.cli import run  # noqa: E402
from semm_model import engine_export  # noqa: E402
from semm_model.io.bake_files import BakeFolder  # noqa: E402

pytestmark = pytest.mark.usefixtures("blender", "default_model", "empty_scene")


@pytest.fixture
def saved_face(tmp_path):
    make_face()
    bpy.ops.semm.setup_rig()
    bpy.context.active_object.semm.detail_size = "256"
    path = tmp_path / "face.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return path


def test_an_export_into_no_folder_a_link_or_a_held_folder_is_one_sentence(saved_face, tmp_path, monkeypatch,
                                                                           capsys):
    shell = tmp_path / "shell"
    shell.mkdir()
    monkeypatch.chdir(shell)
    assert run(["export-engine", str(saved_face), "--out", ""]) == 1
    assert "--out is empty" in capsys.readouterr().err
    (tmp_path / "target").mkdir()
    (shell / "link").symlink_to(tmp_path / "target")
    assert run(["export-engine", str(saved_face), "--out", "link", "--components", "2"]) == 1
    assert "is a link; export into the folder it points to" in capsys.readouterr().err
    assert sorted(p.name for p in shell.iterdir()) == ["link"] and not list((tmp_path / "target").iterdir())
    with BakeFolder(tmp_path / "busy"):
        assert run(["export-engine", str(saved_face), "--out", str(tmp_path / "busy"), "--components", "2"]) == 1
    err = capsys.readouterr().err
    assert "another bake is writing into" in err and err.count("\n") == 1
    assert run(["export-engine", str(saved_face), "--out", "out", "--components", "2"]) == 0
    assert engine_export.read(shell / "out")["components"] == 2


def test_an_export_at_depth_0_says_so_instead_of_writing_3(saved_face, tmp_path):
    ob = bpy.data.objects["Face"]
    ob.semm.depth_mm = 0.0
    with pytest.raises(RuntimeError, match=r"Depth\) is 0"):
        bpy.ops.semm.export_engine(directory=str(tmp_path / "flat"), components=2)
    assert not (tmp_path / "flat" / engine_export.ENGINE_FILE).exists()
    ob.semm.depth_mm = 1.5
    assert bpy.ops.semm.export_engine(directory=str(tmp_path / "flat"), components=2) == {"FINISHED"}
    assert engine_export.read(tmp_path / "flat")["mm_per_unit"] == 1.5


def test_two_exports_into_one_folder_at_once_leave_a_complete_export(saved_face, tmp_path):
    out = tmp_path / "engine"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "semm_blender", "export-engine", str(saved_face), "--out", str(out),
           "--components", "52"]
    jobs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
            for _ in range(2)]
    results = [(job.wait(timeout=300), job.stderr.read()) for job in jobs]
    assert any(code == 0 for code, _ in results), results
    for code, err in results:
        assert code == 0 or "another engine export is writing into" in err, err[-400:]
    doc = engine_export.read(out)
    assert doc["components"] == 52 and all((out / name).is_file() for name in doc["textures"])
    assert engine_export.evaluate(out, {}, 40.0).shape == (256, 256)


def test_an_export_carries_the_rigs_region_strengths_and_evaluates_to_its_frame(tmp_path):
    ob = make_face()
    bpy.ops.semm.setup_rig()
    s = ob.semm
    s.detail_size = "256"
    for name, value in (("browInnerUp", 0.8), ("mouthSmile_L", 0.6), ("mouthSmile_R", 0.6)):
        ob.data.shape_keys.key_blocks[name].value = value
    s.age = 55.0
    s.regions.forehead.strength, s.regions.mouth.curve, s.regions.strength = 0.0, 0.5, 1.5
    from semm_blender import per_frame
    from semm_blender.engine_export import export_engine
    shown = per_frame.current_map(ob)
    path = export_engine(ob, str(tmp_path / "out"))
    doc = engine_export.read(path.parent)
    assert doc["regions"]["strengths"][0] == 0.0 and doc["regions"]["strength"] == 1.5
    weights = {kb.name: kb.value for kb in ob.data.shape_keys.key_blocks[1:] if kb.name in
               {c["shape_key"] for c in doc["channels"]}}
    assert abs(engine_export.evaluate(path.parent, weights, 55.0) - shown).max() < 2e-3
