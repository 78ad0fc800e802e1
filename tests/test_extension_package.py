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

    print("RESULT " + json.dumps({
        "result": sorted(result),
        "operators": [name for name in ("setup_rig", "bake", "update", "no_such_op") if registered(name)],
        "module": semm_blender.__file__,
        "has_settings": hasattr(bpy.types.Object, "semm"),
    }))
""")


@pytest.fixture(scope="module")
def extension_zip(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "build_extension.py"), "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    return Path(r.stdout.strip().splitlines()[-1])


def test_zip_holds_the_addon_library_and_manifest_only(extension_zip):
    import zipfile
    names = zipfile.ZipFile(extension_zip).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names
    assert any(n.startswith("semm_blender/") for n in names) and any(n.startswith("semm_model/") for n in names)
    assert not any(n.startswith(("tests/", "scripts/", ".venv/", "out/")) or "__pycache__" in n for n in names)


def test_zip_installs_into_a_fresh_user_folder_and_registers_operators(extension_zip, tmp_path):
    user = tmp_path / "user"
    env = {**os.environ, "BLENDER_USER_RESOURCES": str(user), "OMP_NUM_THREADS": "1"}
    r = subprocess.run([sys.executable, "-c", INSTALL, str(extension_zip)], capture_output=True, text=True,
                       env=env, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    result = json.loads(next(line for line in r.stdout.splitlines() if line.startswith("RESULT "))[7:])
    assert result["result"] == ["FINISHED"]
    assert result["operators"] == ["setup_rig", "bake", "update"] and result["has_settings"]
    assert result["module"].startswith(str(user))  # the installed copy, not this checkout


def test_blender_tests_script_runs_pytest_in_the_current_python(tmp_path):
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "blender_tests.py"), "--",
                        "-k", "channel_index or key_expression", "tests/test_vocabulary.py"],
                       capture_output=True, text=True, cwd=REPO, timeout=300,
                       env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stdout + r.stderr
    assert " passed" in r.stdout
