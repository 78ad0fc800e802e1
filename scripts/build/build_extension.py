"""Build the Blender extension: one zip per platform, each carrying the wheels it runs on.

    .venv/bin/python scripts/build/build_extension.py [--out dist] [--platforms linux-x64 windows-x64 ...]

Each zip holds the entry point (`__init__.py`), the template head's CC0 assets and these wheels, which
Blender installs with the extension:
- `semm_wrinkle_rig`: the add-on (`semm_blender`), the library's runtime (`semm_model` without its training
  wing) and the bundled model as ONNX graphs (exported first; the torch weights stay out, as the extension
  runs on ONNX Runtime);
- onnxruntime and OpenEXR for the platform, fetched through pip (Python 3.11, what Blender 4.2+ runs).
The manifest written into the zip lists them all; Blender's tool validates it and splits the build by
platform (`--split-platforms`). The image work runs on numpy, which Blender ships; only turning a scan
into a map needs more (SciPy, trimesh), and says so.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
STAGE = ROOT / "build" / "extension"
# Blender's platform names -> pip's platform tags for Python 3.11 wheels, newest first
PLATFORMS = {
    "linux-x64": ["manylinux_2_28_x86_64", "manylinux_2_27_x86_64", "manylinux_2_17_x86_64"],
    "windows-x64": ["win_amd64"],
    "macos-arm64": [f"macosx_{v}_0_arm64" for v in (15, 14, 13, 12, 11)] + ["macosx_11_0_universal2"],
    "macos-x64": [f"macosx_{v}_0_x86_64" for v in (15, 14, 13, 12, 11)] + ["macosx_10_15_x86_64",
                                                                          "macosx_10_9_x86_64"],
}
RUNTIME_WHEELS = ["onnxruntime", "OpenEXR"]  # numpy comes with Blender
LIMIT_MB = 60


def run(cmd: list[str], what: str) -> str:
    result = subprocess.run(cmd, capture_output=True, text=True)
    if result.returncode != 0:
        raise SystemExit(f"build_extension: {what} failed:\n{result.stdout}{result.stderr}")
    return result.stdout


def blender_ext_tool() -> Path:
    """Blender's extension CLI (`blender_ext.py`), found inside the installed bpy module."""
    import bpy

    tool = Path(bpy.utils.system_resource("SCRIPTS")) / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py"
    if not tool.is_file():
        raise SystemExit(f"build_extension: Blender's extension tool not found at {tool}")
    return tool


def left_out(name: str) -> bool:
    """A file of our wheel that the extension does not ship."""
    return name.endswith(".safetensors") or name.startswith("semm_model/training/")


def package_wheel(wheels: Path) -> Path:
    """Our wheel without the torch weights (the extension loads the bundled model's ONNX graphs) and without
    the training wing (`semm_model/training/`, which the runtime never imports)."""
    run([sys.executable, str(ROOT / "scripts" / "build" / "export_onnx.py")], "exporting the ONNX graphs")
    built = ROOT / "build" / "wheel"
    shutil.rmtree(built, ignore_errors=True)
    run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(built),
         str(ROOT)], "building the wheel")
    source = next(built.glob("semm_wrinkle_rig-*.whl"))
    target = wheels / source.name
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            if left_out(item.filename):
                continue
            data = src.read(item)
            if item.filename.endswith(".dist-info/RECORD"):
                data = b"".join(line for line in data.splitlines(keepends=True)
                                if not left_out(line.split(b",")[0].decode()))
            dst.writestr(item, data)
    return target


def platform_wheels(wheels: Path, platform: str) -> list[Path]:
    """Download the runtime wheels for one Blender platform into `wheels/`."""
    tags = [arg for tag in PLATFORMS[platform] for arg in ("--platform", tag)]
    folder = ROOT / "build" / "downloads" / platform
    run([sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--only-binary=:all:", "--python-version",
         "3.11", "--implementation", "cp", *tags, "-d", str(folder), *RUNTIME_WHEELS],
        f"fetching {', '.join(RUNTIME_WHEELS)} for {platform}")
    found = []
    for name in RUNTIME_WHEELS:
        matches = sorted(folder.glob(f"{name.lower()}-*.whl"), key=lambda p: p.stat().st_mtime)
        if not matches:
            raise SystemExit(f"build_extension: no {name} wheel for {platform} in {folder}")
        found.append(Path(shutil.copy2(matches[-1], wheels / matches[-1].name)))
    return found


def manifest(wheels: list[Path], platforms: list[str]) -> str:
    """The repository's manifest with the wheels and platforms of this build."""
    text = (ROOT / "blender_manifest.toml").read_text()
    listed = ",\n".join(f'    "./wheels/{w.name}"' for w in wheels)
    return text.replace("[permissions]", f"platforms = {platforms!r}\n".replace("'", '"')
                        + f"wheels = [\n{listed},\n]\n\n[permissions]", 1)


def build(out: Path, platforms: list[str]) -> list[Path]:
    tool = blender_ext_tool()
    shutil.rmtree(STAGE, ignore_errors=True)
    (STAGE / "wheels").mkdir(parents=True)
    shutil.copy2(ROOT / "__init__.py", STAGE / "__init__.py")
    shutil.copytree(ROOT / "assets" / "anny", STAGE / "assets" / "anny")
    wheels = [package_wheel(STAGE / "wheels")]
    for platform in platforms:
        wheels += platform_wheels(STAGE / "wheels", platform)
    (STAGE / "blender_manifest.toml").write_text(manifest(wheels, platforms))
    run([sys.executable, str(tool), "validate", str(STAGE)], "validating the manifest")
    for old in out.glob("semm_wrinkle_rig-*.zip"):
        old.unlink()
    run([sys.executable, str(tool), "build", "--source-dir", str(STAGE), "--output-dir", str(out),
         "--split-platforms"], "building the zips")
    zips = sorted(out.glob("semm_wrinkle_rig-*.zip"))
    if len(zips) != len(platforms):
        raise SystemExit(f"build_extension: expected {len(platforms)} zips in {out}, found {len(zips)}")
    return zips


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=ROOT / "dist")
    p.add_argument("--platforms", nargs="+", choices=sorted(PLATFORMS), default=list(PLATFORMS))
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    zips = build(args.out.resolve(), args.platforms)
    for z in zips:
        size = z.stat().st_size / 2**20
        print(f"{z.name}: {size:.1f} MB" + ("" if size <= LIMIT_MB else f" (over the {LIMIT_MB} MB limit)"))
    for z in zips:
        print(z)
    return 0 if all(z.stat().st_size <= LIMIT_MB * 2**20 for z in zips) else 1


if __name__ == "__main__":
    raise SystemExit(main())
