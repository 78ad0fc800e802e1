"""Run the test suite inside a Blender binary's own Python:

    blender -b --factory-startup --python-exit-code 1 --python scripts/build/blender_tests.py [-- PYTEST_ARGS]

How pytest (and torch, numpy < 2, ...) is found: Blender 4.2+ runs Python 3.11, the same as this project's
`.venv`, so when Blender's Python lacks pytest this script appends the checkout's `.venv` site-packages to
`sys.path` (after Blender's own, so Blender's bundled numpy and bpy win). Without a `.venv`, install the
dependencies into Blender's Python: `<blender>/<version>/python/bin/python3.11 -m pip install pytest torch==2.13.0 ...`.
The same script also runs under plain `python` with the `bpy` module, which is how CI exercises it.
"""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def find_pytest():
    try:
        import pytest
        return pytest
    except ImportError:
        pass
    version = f"python{sys.version_info.major}.{sys.version_info.minor}"
    site = ROOT / ".venv" / "lib" / version / "site-packages"
    if not site.is_dir():
        raise SystemExit(f"blender_tests: pytest is not installed in this Python ({sys.executable}) and "
                         f"{site} does not exist; run ./scripts/setup.sh, or pip install pytest there")
    sys.path.append(str(site))
    import pytest
    return pytest


def main() -> int:
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    sys.path.insert(0, str(ROOT))
    pytest = find_pytest()
    targets = [] if any(not a.startswith("-") and Path(a).exists() for a in argv) else [str(ROOT / "tests")]
    return int(pytest.main(["-q", "-p", "no:cacheprovider", "--rootdir", str(ROOT), *targets, *argv]))


if __name__ == "__main__":
    sys.exit(main())
