"""A benchmark of the look (issue 29), not a test: figures on generated faces so the next change can be compared.

    PYTHONPATH=. .venv/bin/python scripts/bench/bench_look.py [--size 2048] [--seeds 3,5,7] [--model FILE]

Per seed, ages 30 and 70 (the code made at 30, aged by the model as the rig does), `features=0` as on a mesh
that is not FaceScape's: off-line cheek/chin lump relief (2-8 mm, um), the box figure between the brows in
a frown at 64 (1: no straight edge along a row), the change's cell-grid figure, line cross-sections by region
at rest and on the expression that folds each (depth mm, FWHM mm, depth/FWHM), a sketched crow's foot's
cross-section at 30 and 70, at rest and smiling, the forehead's 1-4 mm wrinkle energy against the distance
from the frame's top edge, and the largest rise over 4 mm of its continuation's fade above the frame. Medians
over seeds are printed last.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")

from semm_model import DetailModel  # noqa: E402
from semm_model.identity import IdentityMaps  # noqa: E402
from semm_model.training import look  # noqa: E402

FOLDS = {"forehead": {"browInnerUp": 1.0, "browOuterUpLeft": 1.0, "browOuterUpRight": 1.0},
         "glabella": {"browDownLeft": 1.0, "browDownRight": 1.0},
         "crow": {"mouthSmileLeft": 1.0, "mouthSmileRight": 1.0, "eyeSquintLeft": 0.5, "eyeSquintRight": 0.5},
         "nasolabial": {"mouthSmileLeft": 1.0, "mouthSmileRight": 1.0}}
FROWN = FOLDS["glabella"]


def seed_figures(model: DetailModel, seed: int, size: int) -> dict[str, float]:
    """Every figure for one generated face (see the module doc)."""
    code = model.encode_identity(IdentityMaps.generated(seed, 30.0, features=0.0, size=size))
    support, out = code.displacement != 0, {}
    for age in (30.0, 70.0):
        years = None if age == 30.0 else age
        rest = model.frame(code) if years is None else model.frame(code, None, years, features=0.0)
        out[f"lumps_um@{age:g}"] = look.lump_relief_um(rest, code.lines, support)
        for region, expression in FOLDS.items():
            for pose, frame in (("rest", rest), ("fold", model.frame(code, expression, age, features=0.0))):
                cs = look.cross_sections(frame, code.lines, region)
                for k, v in cs.items():
                    out[f"{region}.{pose}.{k}@{age:g}"] = v
        if age == 30.0:
            d, e = look.forehead_energy_profile(rest, look.mm_per_px(size))
            out["forehead_max_rise_4mm"] = look.max_rise(d, e)
            out["forehead_profile"] = " ".join(f"{x * 1e3:.1f}" for x in e[:24])  # um-units x1e3, 1 mm bins
    smile = FOLDS["nasolabial"]
    out.update({f"sketched_crow.{k}": v for k, v in look.sketched_crow(model, IdentityMaps.generated(
        seed, 30.0, features=0.0, size=size), {"rest@30": (None, 30.0), "smile@30": (smile, 30.0),
                                               "rest@70": (None, 70.0), "smile@70": (smile, 70.0)}).items()})
    out["continued_fade_max_rise@rest"] = look.continued_fade_rise(model, code)
    out["continued_fade_max_rise@brow70"] = look.continued_fade_rise(model, code, FOLDS["forehead"], 70.0)
    change = model.change(code, FROWN, 64.0, features=0.0)
    out["box_ratio"] = float(np.median([look.row_edge_ratio(change, look.glabella_box(), n, a)
                                        for n in (16, 32) for a in (30.0, 45.0)]))
    fields = model.fields(code, FROWN, 64.0, features=0.0)
    out["grid_ratio"] = max(look.cell_grid_ratio(f) for f in fields)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--size", type=int, default=2048)
    parser.add_argument("--seeds", default="3,5,7")
    parser.add_argument("--model", default=None)
    args = parser.parse_args(argv)
    try:
        import torch
        torch.set_num_threads(1)
    except ImportError:
        pass
    model = DetailModel.load(args.model)
    rows, t0 = [], time.perf_counter()
    for seed in (int(s) for s in args.seeds.split(",")):
        rows.append(seed_figures(model, seed, args.size))
        print(f"seed {seed} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    print(f"# bench_look: generated faces at {args.size}, seeds {args.seeds}; median over seeds (per seed)")
    for key in rows[0]:
        vals = [r[key] for r in rows]
        if isinstance(vals[0], str):
            print(f"{key:34s} (seed {args.seeds.split(',')[0]}) {vals[0]}")
            continue
        print(f"{key:34s} {np.nanmedian(vals):8.3f}   ({' '.join(f'{v:.3f}' for v in vals)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
