"""The extension zip: Blender's own validator accepts the manifest, and the zip installs into a fresh user
folder, enables, and brings its operators (run in a subprocess with its own BLENDER_USER_RESOURCES)."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("bpy")
REPO = Path(__file__).resolve().parents[1]

INSTALL = textwrap.dedent("""
    import json, sys
    import bpy
    result = bpy.ops.extensions.package_install_files(filepath=sys.argv[1], repo="user_default",
                                                      enable_on_install=True)
    import semm_blender

    def registered(name):  # hasattr(bpy.ops.semm, name) is true for any name
        try:
            getattr(bpy.ops.semm, name).get_rna_type()
            return True
        except (KeyError, AttributeError):
            return False

    import semm_model
    bpy.ops.wm.read_homefile(use_empty=True)
    added = bpy.ops.semm.add_template_face()  # the installed extension's own assets
    rigged = bpy.ops.semm.setup_rig()  # and its wheel's library and model
    print("RESULT " + json.dumps({
        "result": sorted(result),
        "operators": [name for name in ("setup_rig", "bake", "update", "no_such_op") if registered(name)],
        "modules": [semm_blender.__file__, semm_model.__file__],
        "has_settings": hasattr(bpy.types.Object, "semm"),
        "template": sorted(added) + sorted(rigged),
    }))
""")


@pytest.fixture(scope="module")
def extension_zip(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "build_extension.py"), "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    return Path(r.stdout.strip().splitlines()[-1])


def test_zip_holds_the_entry_point_one_wheel_and_the_assets_only(extension_zip):
    import io
    import zipfile
    zf = zipfile.ZipFile(extension_zip)
    names = zf.namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names
    assert any(n.startswith("assets/anny/") for n in names)
    wheels = [n for n in names if n.startswith("wheels/") and n.endswith(".whl")]
    assert len(wheels) == 1
    inside = zipfile.ZipFile(io.BytesIO(zf.read(wheels[0]))).namelist()
    assert "semm_blender/rig.py" in inside and "semm_model/model.py" in inside
    assert any(n.startswith("semm_model/weights/default.onnx/") for n in inside)
    assert not any(n.startswith(("tests/", "scripts/", ".venv/", "out/", "semm_model/", "semm_blender/"))
                   or "__pycache__" in n for n in names)  # the packages come only through the wheel


def test_zip_installs_into_a_fresh_user_folder_and_registers_operators(extension_zip, tmp_path):
    user = tmp_path / "user"
    env = {**os.environ, "BLENDER_USER_RESOURCES": str(user), "OMP_NUM_THREADS": "1"}
    r = subprocess.run([sys.executable, "-c", INSTALL, str(extension_zip)], capture_output=True, text=True,
                       env=env, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    result = json.loads(next(line for line in r.stdout.splitlines() if line.startswith("RESULT "))[7:])
    assert result["result"] == ["FINISHED"]
    assert result["operators"] == ["setup_rig", "bake", "update"] and result["has_settings"]
    assert all(m.startswith(str(user)) for m in result["modules"])  # the installed copies, not this checkout
    assert result["template"] == ["FINISHED", "FINISHED"]


def test_blender_tests_script_runs_pytest_in_the_current_python(tmp_path):
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "blender_tests.py"), "--",
                        "-k", "channel_index or key_expression", "tests/test_vocabulary.py"],
                       capture_output=True, text=True, cwd=REPO, timeout=300,
                       env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stdout + r.stderr
    assert " passed" in r.stdout
