"""The layering rules: the library never imports Blender; its folders import only downward (FLOORS); its runtime
and the add-on (what the extension ships) import nothing of the training wing (`semm_model/training/`) nor the
libraries only training needs; no import circle in the library's runtime nor among the add-on's modules."""

import ast
import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PACKAGE = REPO / "semm_model"
ADDON = REPO / "semm_blender"
TORCH_BACKEND = {"semm_model.net.networks", "semm_model.net.checkpoints"}  # the torch backend: torch, loaded on demand
TRAINING_ONLY = ("torch", "cv2", "scipy", "skimage", "tqdm", "PIL", "trimesh")

# semm_model's floors, bottom up: a module imports only modules of its own floor or of one below, at module
# level or inside a function. A floor is a set of folders (a module at the top of semm_model is in the folder
# "semm_model"), or single modules for the shared facts at the bottom.
FLOORS = [
    ("the shared facts", {"semm_model.errors", "semm_model.input_checks", "semm_model.optional",
                          "semm_model.vocabulary", "semm_model.key_names", "semm_model.landmarks"}),
    ("2-D maps", {"semm_model.maps"}),
    ("file formats", {"semm_model.io"}),
    ("face geometry", {"semm_model.face"}),
    ("the network backends", {"semm_model.net"}),
    ("what users import", {"semm_model"}),
    ("the teacher", {"semm_model.teacher"}),
    ("the training wing", {"semm_model.training"}),
]
# The climbs the house still has, each named with what it takes (a target names a module or a folder); a new
# one fails the test. The first is by design (test_the_teacher_is_loaded_from_one_place): rendering a generated
# identity loads the teacher, lazily, when first asked.
KNOWN_CLIMBS = {
    ("semm_model.identity", "semm_model.teacher"),  # the generated person
    ("semm_model.net.onnx_graphs", "semm_model.change_model"),  # PREFIX: the change model's tensor names
}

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


def _floor(module: str, path: Path) -> int:
    """The index in FLOORS of a module's floor: its own name for the shared facts, else its folder's."""
    folder = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for i, (_, members) in enumerate(FLOORS):
        if module in members:
            return i
    while folder:
        for i, (_, members) in enumerate(FLOORS):
            if folder in members:
                return i
        if folder.count(".") < 2:  # semm_model.X: a folder of its own, which FLOORS must name
            break
        folder = folder.rpartition(".")[0]
    raise AssertionError(f"{module}: its folder is on no floor; add it to FLOORS in {Path(__file__).name}")


def _arrows(path: Path, modules: set[str]) -> set[str]:
    """The modules among `modules` that a file imports (lazily too): `from . import x` is an arrow to x, and
    to the package only when it takes a name defined there."""
    package = _module(path) if path.name == "__init__.py" else _module(path).rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name in modules)
        elif isinstance(node, ast.ImportFrom):
            base = package.split(".")[:len(package.split(".")) - node.level + 1] if node.level else []
            module = ".".join(base + ([node.module] if node.module else []))
            for a in node.names:
                out.add(f"{module}.{a.name}" if f"{module}.{a.name}" in modules else module)
    return out & modules - {_module(path)}


def _graph(package: Path) -> dict[str, set[str]]:
    """Module -> the modules of the same package it imports, lazily too; the package's `__init__` is a node."""
    files = {_module(p): p for p in package.rglob("*.py") if p.name != "__main__.py"}
    return {m: _arrows(p, set(files)) for m, p in files.items()}


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Each module on an import circle, with one circle through it (module, ..., module)."""
    out = []
    for start in sorted(graph):
        paths, seen = [[start]], {start}
        while paths:
            path = paths.pop(0)
            for n in sorted(graph[path[-1]]):
                if n == start:
                    out.append(path + [start])
                    paths = []
                    break
                if n not in seen:
                    seen.add(n)
                    paths.append(path + [n])
    return out


def test_every_folder_of_the_library_is_on_a_floor():
    names = {_module(p): p for p in PACKAGE.rglob("*.py")}
    assert len({_floor(m, p) for m, p in names.items()}) >= 3


def test_the_library_imports_only_downward():
    """An arrow from a module to one on a higher floor (FLOORS) is a climb; only KNOWN_CLIMBS are allowed."""
    files = {_module(p): p for p in PACKAGE.rglob("*.py")}
    floor = {m: _floor(m, p) for m, p in files.items()}
    climbs = sorted((m, n) for m, arrows in _graph(PACKAGE).items() for n in arrows
                    if n != "semm_model" and floor[n] > floor[m])  # the package re-exports from below
    known = [(m, n) for m, n in climbs if any(m == a and (n == b or n.startswith(b + ".")) for a, b in KNOWN_CLIMBS)]
    new = [f"{m} ({FLOORS[floor[m]][0]}) -> {n} ({FLOORS[floor[n]][0]})" for m, n in climbs if (m, n) not in known]
    assert not new, "imports that climb a floor:\n" + "\n".join(new)
    stale = [(a, b) for a, b in KNOWN_CLIMBS if not any(m == a and (n == b or n.startswith(b + ".")) for m, n in climbs)]
    assert not stale, f"climbs listed in KNOWN_CLIMBS that the code no longer makes (remove them): {stale}"


def test_the_add_on_never_imports_the_training_wing_even_lazily():
    files = [p for p in ADDON.rglob("*.py")]
    assert len(files) >= 10
    offenders = {_module(p): sorted(n for n in _imported_names(p) if n.startswith("semm_model.training"))
                 for p in files}
    assert not {m: n for m, n in offenders.items() if n}


def test_the_add_on_has_no_import_circle():
    """No circle among semm_blender's modules, its package `__init__` included (lazy imports count: a module
    that imports another inside a function still needs it)."""
    circles = _circles(_graph(ADDON))
    assert not circles, "import circles in semm_blender:\n" + "\n".join(" -> ".join(c) for c in circles)


def test_the_circle_finder_finds_circles():
    assert _circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"], ["b", "c", "a", "b"],
                                                                         ["c", "a", "b", "c"]]
    assert _circles({"a": {"b"}, "b": set()}) == []
