"""The extension zip: Blender's own validator accepts the manifest, and the zip installs into a fresh user
folder, enables, and brings its operators (run in a subprocess with its own BLENDER_USER_RESOURCES)."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

import pytest

bpy = pytest.importorskip("bpy")
REPO = Path(__file__).resolve().parents[2]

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
def extension_zips(tmp_path_factory):
    """Every platform's zip, built as a release is (the runtime wheels come through pip)."""
    out = tmp_path_factory.mktemp("dist")
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "build" / "build_extension.py"), "--out", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    return {z.name.split("-")[-1].removesuffix(".zip"): z for z in out.glob("*.zip")}


@pytest.fixture(scope="module")
def extension_zip(extension_zips):
    return extension_zips["linux_x64"]


def test_one_zip_per_platform_each_valid_and_within_60_mb(extension_zips):
    import zipfile
    assert sorted(extension_zips) == ["linux_x64", "macos_arm64", "macos_x64", "windows_x64"]
    tool = Path(bpy.utils.system_resource("SCRIPTS")) / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py"
    for platform, z in extension_zips.items():
        r = subprocess.run([sys.executable, str(tool), "validate", str(z)], capture_output=True, text=True)
        assert r.returncode == 0, r.stdout + r.stderr  # Blender's own validator
        assert z.stat().st_size <= 60 * 2**20, (platform, z.stat().st_size)
        wheels = [n for n in zipfile.ZipFile(z).namelist() if n.endswith(".whl")]
        assert any(n.startswith("wheels/onnxruntime-") for n in wheels) and any("openexr" in n for n in wheels)


def test_zip_holds_the_entry_point_one_wheel_and_the_assets_only(extension_zip):
    import io
    import zipfile
    zf = zipfile.ZipFile(extension_zip)
    names = zf.namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names
    assert any(n.startswith("assets/anny/") for n in names)
    ours = [n for n in names if n.startswith("wheels/semm_wrinkle_rig-") and n.endswith(".whl")]
    assert len(ours) == 1
    inside = zipfile.ZipFile(io.BytesIO(zf.read(ours[0]))).namelist()
    assert "semm_blender/rig.py" in inside and "semm_model/model.py" in inside
    assert any(n.startswith("semm_model/weights/default.onnx/") for n in inside)
    assert "semm_model/weights/strain_map.npz" in inside  # the deformation source's key strains
    assert not any(n.endswith(".safetensors") for n in inside)  # the extension runs on the ONNX graphs
    assert any(n.startswith("semm_model/teacher/") for n in inside)  # generated identities need the teacher
    assert not any("semm_model/training/" in n for n in inside)  # nor does it ship the training wing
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
    r = subprocess.run([sys.executable, str(REPO / "scripts" / "build" / "blender_tests.py"), "--",
                        "-k", "channel_index or key_expression", "tests/model/test_vocabulary.py"],
                       capture_output=True, text=True, cwd=REPO, timeout=300,
                       env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stdout + r.stderr
    assert " passed" in r.stdout


# A user's session: add the template face, rig it, play, sketch a line, bake 3 frames; prints the maps' folder.
# `installed`: from the extension zip, in a fresh profile, with what a stock Blender's Python lacks blocked
# from import (torch, OpenCV, SciPy, scikit-image, trimesh); else the checkout, on torch.
STOCK_BLENDER_LACKS = ("torch", "cv2", "scipy", "skimage", "trimesh")
SESSION = textwrap.dedent(f"""
    import json, sys
    installed = sys.argv[1] == "installed"
    if installed:
        for name in {STOCK_BLENDER_LACKS!r}:
            sys.modules[name] = None
    import bpy
    if installed:
        bpy.ops.extensions.package_install_files(filepath=sys.argv[3], repo="user_default", enable_on_install=True)
    else:
        import semm_blender
        semm_blender.register()
    import semm_blender, semm_model
    from semm_blender import session
    from semm_blender.demo import sketch_wrinkles
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.semm.add_template_face()
    bpy.ops.semm.setup_rig()
    ob = bpy.context.active_object
    for name, frame in (("mouthSmileLeft", 3), ("browInnerUp", 2)):
        kb = ob.data.shape_keys.key_blocks[name]
        kb.value = 0.0
        kb.keyframe_insert("value", frame=1)
        kb.value = 1.0
        kb.keyframe_insert("value", frame=frame)
    for frame in (1, 2, 3):
        bpy.context.scene.frame_set(frame)
    sketch_wrinkles(ob)
    bpy.ops.semm.bake(directory=sys.argv[2], frame_start=1, frame_end=3, use_baked=False)
    print("SESSION " + json.dumps({{"backend": session.model().backend,
                                    "loaded": [m for m in {STOCK_BLENDER_LACKS!r} if sys.modules.get(m)],
                                    "modules": [semm_blender.__file__, semm_model.__file__]}}))
""")


def _session(mode: str, out: Path, cwd: Path, zip_path: Path | None = None) -> dict:
    user = cwd / f"user_{mode}"
    env = {**os.environ, "BLENDER_USER_RESOURCES": str(user), "OMP_NUM_THREADS": "1", "SEMM_THREADS": "1"}
    args = [sys.executable, "-c", SESSION, mode, str(out)] + ([str(zip_path)] if zip_path else [])
    r = subprocess.run(args, capture_output=True, text=True, env=env, cwd=cwd, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    result = json.loads(next(line for line in r.stdout.splitlines() if line.startswith("SESSION "))[8:])
    return {**result, "user": str(user)}


def test_the_linux_zip_works_in_a_stock_blender_as_the_torch_path_does(extension_zip, tmp_path):
    from semm_model.io.bake_files import frame_path
    from semm_model.io.map_files import read_map
    installed = _session("installed", tmp_path / "installed", tmp_path, extension_zip)
    assert installed["backend"] == "onnx" and installed["loaded"] == []
    assert all(m.startswith(installed["user"]) for m in installed["modules"])  # the zip's copies
    checkout = _session("checkout", tmp_path / "checkout", tmp_path)
    assert checkout["backend"] == "torch"
    for frame in (1, 2, 3):
        a = read_map(frame_path(tmp_path / "installed", frame, "OPEN_EXR"), size=None)
        b = read_map(frame_path(tmp_path / "checkout", frame, "OPEN_EXR"), size=None)
        assert np.abs(a).max() > 0.01 and np.abs(a - b).max() <= 1e-4, (frame, np.abs(a - b).max())


SCAN = textwrap.dedent(f"""
    import sys
    for name in {STOCK_BLENDER_LACKS!r}:
        sys.modules[name] = None
    import bpy
    bpy.ops.extensions.package_install_files(filepath=sys.argv[1], repo="user_default", enable_on_install=True)
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.semm.add_template_face()
    bpy.ops.semm.setup_rig()
    try:
        bpy.ops.semm.identity_from_scan(filepath=sys.argv[2], landmarks=sys.argv[3])
    except RuntimeError as exc:
        print("SCAN", str(exc).strip())
""")


def test_in_a_stock_blender_only_scans_need_more_and_say_what_to_install(extension_zip, tmp_path):
    (tmp_path / "head.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (tmp_path / "marks.txt").write_text("30 0\n")
    env = {**os.environ, "BLENDER_USER_RESOURCES": str(tmp_path / "user"), "OMP_NUM_THREADS": "1"}
    r = subprocess.run([sys.executable, "-c", SCAN, str(extension_zip), str(tmp_path / "head.obj"),
                        str(tmp_path / "marks.txt")], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    scan = next(line for line in r.stdout.splitlines() if line.startswith("SCAN "))
    assert "is not installed in this Python" in scan and "pip install" in scan
    assert "Traceback" not in r.stdout + r.stderr
