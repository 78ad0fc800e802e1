"""The layering rules: the library never imports Blender, and its runtime (what the extension ships) imports
nothing of the training wing (`semm_model/training/`) nor the libraries only training needs."""

import ast
import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "semm_model"
TORCH_BACKEND = {"semm_model.networks", "semm_model.checkpoints"}  # the torch backend: torch, loaded on demand
TRAINING_ONLY = ("torch", "cv2", "scipy", "skimage", "tqdm", "PIL", "trimesh")

CHECK = """
import importlib, json, sys
for name in sys.argv[1:]:
    importlib.import_module(name)
print(json.dumps({"loaded": sorted({m.split(".")[0] for m in sys.modules}),
                  "ours": sorted(m for m in sys.modules if m.startswith("semm_model."))}))
"""


def _modules(*leave_out: str) -> list[str]:
    """Every module of the library but those under `leave_out` (names of packages or modules)."""
    names = [_module(p) for p in sorted(PACKAGE.rglob("*.py")) if p.name != "__main__.py"]
    return [n for n in names if not any(n == x or n.startswith(x + ".") for x in leave_out)]


def _imports(names: list[str]) -> dict:
    """What importing `names` in a fresh Python loads."""
    r = subprocess.run([sys.executable, "-c", CHECK, *names], capture_output=True, text=True, cwd=REPO, timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.splitlines()[-1])


def _module(path: Path) -> str:
    return ".".join(path.relative_to(REPO).with_suffix("").parts).removesuffix(".__init__")


def _imported_names(path: Path) -> set[str]:
    """Every module a file imports, at module level or inside a function, resolved to its full name."""
    package = _module(path) if path.name == "__init__.py" else _module(path).rpartition(".")[0]
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package.split(".")[:len(package.split(".")) - node.level + 1] if node.level else []
            module = ".".join(base + ([node.module] if node.module else []))
            names.add(module)
            names.update(f"{module}.{a.name}" for a in node.names)
    return names


def test_no_semm_model_module_imports_bpy():
    names = _modules()
    assert len(names) >= 35 and "bpy" not in _imports(names)["loaded"]


def test_the_runtime_loads_nothing_of_training_at_module_level():
    """The runtime, its torch backend and the teacher aside: no training wing, teacher or training library."""
    result = _imports(_modules("semm_model.training", "semm_model.teacher", *TORCH_BACKEND))
    assert not [m for m in result["ours"] if m.startswith(("semm_model.training", "semm_model.teacher"))]
    assert not set(TRAINING_ONLY) & set(result["loaded"]), result["loaded"]


def test_the_teacher_and_the_torch_backend_need_no_training_library_but_torch():
    result = _imports(_modules("semm_model.training"))
    assert "torch" in result["loaded"] and not [m for m in result["ours"] if m.startswith("semm_model.training")]
    assert not set(TRAINING_ONLY) - {"torch", "tqdm"} & set(result["loaded"]), result["loaded"]  # torch loads tqdm


def test_no_runtime_module_imports_the_training_wing_even_lazily():
    runtime = [p for p in PACKAGE.rglob("*.py") if "training" not in p.relative_to(PACKAGE).parts]
    assert len(runtime) >= 25
    offenders = {_module(p): sorted(n for n in _imported_names(p) if n.startswith("semm_model.training"))
                 for p in runtime}
    assert not {m: n for m, n in offenders.items() if n}


def test_the_teacher_is_loaded_from_one_place():
    """Rendering a generated identity is the runtime's one use of the teacher: one module imports it."""
    runtime = [p for p in PACKAGE.rglob("*.py") if "training" not in p.relative_to(PACKAGE).parts
               and "teacher" not in p.relative_to(PACKAGE).parts]
    users = sorted(_module(p) for p in runtime if any(n.startswith("semm_model.teacher") for n in _imported_names(p)))
    assert users == ["semm_model.identity"]


def test_the_runtime_has_no_import_cycle():
    runtime = {_module(p): p for p in PACKAGE.rglob("*.py") if "training" not in p.relative_to(PACKAGE).parts}
    graph = {m: {n for n in _imported_names(p) if n in runtime and n != m and n != "semm_model"}
             for m, p in runtime.items()}

    def reaches(start, goal, seen):
        return any(n == goal or (n not in seen and not seen.add(n) and reaches(n, goal, seen)) for n in graph[start])

    assert not sorted(m for m in graph if reaches(m, m, set()))


def test_the_training_wing_without_its_libraries_says_what_to_install():
    code = ("import sys; sys.modules['tqdm'] = sys.modules['cv2'] = None\n"
            "from semm_model.optional import MissingLibrary\n"
            "try:\n    import semm_model.training.train\nexcept MissingLibrary as e:\n    print(e)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "needs opencv-python-headless<4.12, tqdm" in r.stdout and "-m pip install 'opencv-python-headless<4.12' 'tqdm'" in r.stdout
