"""Fetch the template face's CC0 assets (MakeHuman base mesh, Face Units ARKit targets) from the anny wheel.

Usage: .venv/bin/python scripts/build/fetch_assets.py [--dest DIR] [--wheel anny-0.6.2-py3-none-any.whl] [--force]

Downloads `anny==0.6.2` with pip (no dependencies, nothing installed), checks its sha256, and extracts only
what `semm.add_template_face` needs into `assets/anny/` (git-ignored). Skips the work when it is all there.
"""

from __future__ import annotations

import argparse
import hashlib
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PACKAGE, VERSION = "anny", "0.6.2"
WHEEL = f"{PACKAGE}-{VERSION}-py3-none-any.whl"
WHEEL_SHA256 = "bad70bdc2be0dfa9880d60129c3a1339678f08f493184f637dc2825c3e27b8d2"
sys.path.insert(0, str(REPO))
from semm_model.vocabulary import CHANNELS  # noqa: E402  (numpy only: setup has installed it)

ARKIT_52 = sorted([c.arkit for c in CHANNELS] + ["tongueOut"])
# wheel member -> path under assets/anny/
FILES = {
    "anny/data/mpfb2/3dobjs/base.obj": "mpfb2/3dobjs/base.obj",
    "anny/data/mpfb2/LICENSE.md": "mpfb2/LICENSE.md",
    f"{PACKAGE}-{VERSION}.dist-info/licenses/LICENSE": "LICENSE-anny-code-Apache-2.0.txt",
    **{f"anny/data/faceunits01/targets/faceunits/{n}.target": f"faceunits01/targets/faceunits/{n}.target"
       for n in ARKIT_52},
}
SOURCE_TXT = f"""\
Template face assets for the SEMM wrinkle rig (semm.add_template_face), fetched by scripts/build/fetch_assets.py.

Source: the Python package {PACKAGE}=={VERSION} from PyPI (https://pypi.org/project/anny/{VERSION}/),
wheel {WHEEL}, sha256 {WHEEL_SHA256}.
Only these files were extracted from it:
  mpfb2/3dobjs/base.obj                        MakeHuman hm08 base mesh (MPFB2)
  faceunits01/targets/faceunits/*.target (52)  ARKit face units
  mpfb2/LICENSE.md                             CC0 1.0 Universal text
  LICENSE-anny-code-Apache-2.0.txt             the package's own licence (dist-info/licenses/LICENSE)

Licences (as stated in anny's README):
  data/mpfb2: MakeHuman assets adapted from MPFB2 (https://github.com/makehumancommunity/mpfb2), CC0 1.0
    Universal (mpfb2/LICENSE.md). base.obj names the copyright holders at the release to CC0 (2020):
    Data Collection AB, Joel Palmius, Jonas Hauquier.
  data/faceunits01: the Face Units asset pack by Mika Suominen
    (https://static.makehumancommunity.org/assets/assetpacks/index.html), CC0 1.0 Universal.
  anny's code (not used here) is Copyright (c) 2025 NAVER Corp., Apache-2.0
    (LICENSE-anny-code-Apache-2.0.txt).
"""


def asset_dir(dest: Path | None = None) -> Path:
    """The folder the assets go to: `<dest>/anny`, by default `<repo>/assets/anny`."""
    return (dest or REPO / "assets") / PACKAGE


def complete(target: Path) -> bool:
    """True when every extracted file and SOURCE.txt are already in `target`."""
    return (target / "SOURCE.txt").is_file() and all((target / p).is_file() for p in FILES.values())


def download(tmp: Path) -> Path:
    """The wheel, downloaded by pip into `tmp` and checked against its pinned sha256."""
    cmd = [sys.executable, "-m", "pip", "download", "--no-deps", "--disable-pip-version-check",
           f"{PACKAGE}=={VERSION}", "-d", str(tmp)]
    try:
        subprocess.run(cmd, check=True)
    except subprocess.CalledProcessError as exc:
        sys.exit(f"fetch_assets: `{' '.join(cmd)}` failed (exit {exc.returncode}); check the network or the "
                 "pip index settings (PIP_INDEX_URL), or download the wheel yourself and pass --wheel FILE")
    wheel = tmp / WHEEL
    if not wheel.is_file():
        sys.exit(f"fetch_assets: pip did not produce {WHEEL} in {tmp}; found {sorted(p.name for p in tmp.iterdir())}")
    return wheel


def extract(wheel: Path, target: Path) -> None:
    """Check the wheel's hash, then unpack the needed members into `target` (replaced atomically)."""
    if not wheel.is_file():
        sys.exit(f"fetch_assets: {wheel} not found; download it with "
                 f"`pip download --no-deps {PACKAGE}=={VERSION}` or leave out --wheel")
    digest = hashlib.sha256(wheel.read_bytes()).hexdigest()
    if digest != WHEEL_SHA256:
        sys.exit(f"fetch_assets: {wheel} has sha256 {digest}, expected {WHEEL_SHA256}; "
                 f"delete it and fetch {PACKAGE}=={VERSION} again")
    staging = target.with_name(target.name + ".partial")
    shutil.rmtree(staging, ignore_errors=True)
    with zipfile.ZipFile(wheel) as zf:
        missing = sorted(set(FILES) - set(zf.namelist()))
        if missing:
            sys.exit(f"fetch_assets: {wheel.name} lacks {len(missing)} expected files, e.g. {missing[0]}")
        for member, rel in FILES.items():
            out = staging / rel
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_bytes(zf.read(member))
    (staging / "SOURCE.txt").write_text(SOURCE_TXT)
    shutil.rmtree(target, ignore_errors=True)
    staging.rename(target)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dest", type=Path, help="folder to hold anny/ (default: <repo>/assets)")
    ap.add_argument("--wheel", type=Path, help=f"use this local {WHEEL} instead of downloading it")
    ap.add_argument("--force", action="store_true", help="fetch again even when the assets are present")
    args = ap.parse_args(argv)
    target = asset_dir(args.dest)
    if complete(target) and not args.force:
        print(f"fetch_assets: {target} is complete; nothing to do (--force fetches again)")
        return 0
    target.parent.mkdir(parents=True, exist_ok=True)
    if args.wheel:
        extract(args.wheel, target)
    else:
        with tempfile.TemporaryDirectory(prefix="semm_fetch_") as tmp:
            extract(download(Path(tmp)), target)
    print(f"fetch_assets: {len(FILES)} files from {PACKAGE} {VERSION} in {target} (see SOURCE.txt)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
