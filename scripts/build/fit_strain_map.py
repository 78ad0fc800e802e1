"""Fit the strain map the DEFORMATION source infers channels with, from the template face's 51 ARKit keys
(`semm_model.face.strain.template_map`).

    .venv/bin/python scripts/build/fit_strain_map.py [--out FILE]

Writes `semm_model/weights/strain_map.npz` (unless --out says): each key's strain alone at 1 in the canonical
frame (`semm_model.face.strain`). It is shipped with the model so the rig needs no template assets at run
time; tests/model/test_strain.py checks it is what this script makes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from semm_model.face.strain import MAP_FILE, template_map  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=MAP_FILE, help="where to write the map (.npz)")
    args = parser.parse_args(argv)
    strain_map = template_map()
    strain_map.save(args.out)
    print(f"strain map of {strain_map.keys.shape[1]} keys x {strain_map.keys.shape[0]} features -> {args.out} "
          f"({args.out.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
