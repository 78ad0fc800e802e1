#!/usr/bin/env bash
# Set up everything into .venv/ at the repository root (Python 3.11; bpy 5.0.1 needs exactly 3.11).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3.11}"
if ! command -v "$PYTHON" >/dev/null; then
    echo "setup: $PYTHON not found; install Python 3.11 (bpy 5.0.1 requires exactly 3.11) or set PYTHON=" >&2
    exit 2
fi
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
# torch is pinned to 2.13.0 (a CPU build); a looser requirement can pull a multi-GB CUDA build.
.venv/bin/python -m pip install --quiet --disable-pip-version-check -e ".[dev]"
.venv/bin/python scripts/build/export_onnx.py  # the bundled model's ONNX graphs into semm_model/weights/default.onnx/ (not in git)
.venv/bin/python scripts/build/fetch_assets.py  # CC0 template-face assets into assets/anny (semm.add_template_face)
.venv/bin/python -c "import semm_model, torch, bpy, onnxruntime; print('setup: ok (torch', torch.__version__ + ', ONNX Runtime', onnxruntime.__version__ + ', Blender', bpy.app.version_string + ')')"
