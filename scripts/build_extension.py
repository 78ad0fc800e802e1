"""Validate the manifest and build the Blender extension zip with Blender's own tool (shipped in bpy).

    .venv/bin/python scripts/build_extension.py [--out dist]

The zip holds the entry point and one wheel, built first, with the add-on (`semm_blender`), the library and
the bundled model (`semm_model`) with the model's ONNX graphs, exported first; Blender installs the wheel.
Blender's Python also needs onnxruntime (or torch and safetensors), scipy, scikit-image,
opencv-python-headless and OpenEXR (see README).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def blender_ext_tool() -> Path:
    """Blender's extension CLI (`blender_ext.py`), found inside the installed bpy module."""
    import bpy

    tool = Path(bpy.utils.system_resource("SCRIPTS")) / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py"
    if not tool.is_file():
        raise SystemExit(f"build_extension: Blender's extension tool not found at {tool}")
    return tool


def build(out: Path) -> Path:
    tool = blender_ext_tool()
    # semm_model/weights/default.onnx/: the bundled model's graphs, so that it runs without torch
    export = subprocess.run([sys.executable, str(ROOT / "scripts" / "export_onnx.py")],
                            capture_output=True, text=True)
    if export.returncode != 0:
        raise SystemExit(f"build_extension: exporting the ONNX graphs failed:\n{export.stdout}{export.stderr}")
    # wheels/semm_wrinkle_rig-*.whl: the add-on and the library with the model, which the manifest lists
    wheels = ROOT / "wheels"
    for old in wheels.glob("semm_wrinkle_rig-*.whl"):
        old.unlink()
    wheel = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                            "-w", str(wheels), str(ROOT)], capture_output=True, text=True)
    if wheel.returncode != 0:
        raise SystemExit(f"build_extension: building the wheel failed:\n{wheel.stdout}{wheel.stderr}")
    for cmd in (["validate", str(ROOT)], ["build", "--source-dir", str(ROOT), "--output-dir", str(out)]):
        result = subprocess.run([sys.executable, str(tool), *cmd], capture_output=True, text=True)
        if result.returncode != 0:
            raise SystemExit(f"build_extension: {cmd[0]} failed:\n{result.stdout}{result.stderr}")
    zips = sorted(out.glob("semm_wrinkle_rig-*.zip"))
    if not zips:
        raise SystemExit(f"build_extension: no zip was written to {out}")
    return zips[-1]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=ROOT / "dist")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    print(build(args.out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
