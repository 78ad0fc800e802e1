"""The layering rule: the library never imports Blender."""

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

CHECK = """
import importlib, pkgutil, sys
import semm_model
names = [m.name for m in pkgutil.walk_packages(semm_model.__path__, "semm_model.") if not m.name.endswith("__main__")]
for name in names:
    importlib.import_module(name)
print(len(names), "bpy" in sys.modules)
"""


def test_no_semm_model_module_imports_bpy():
    r = subprocess.run([sys.executable, "-c", CHECK], capture_output=True, text=True, cwd=REPO, timeout=300)
    assert r.returncode == 0, r.stderr
    count, has_bpy = r.stdout.split()
    assert int(count) >= 20 and has_bpy == "False", r.stdout
