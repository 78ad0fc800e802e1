"""Model demo: `python -m semm_model.demo --out DIR` animates a face's wrinkles with the bundled model.

A generated face (no scan data needed), as the rig makes one for a head that is not FaceScape's, is encoded
once; its frames at key expressions and ages follow. Writes `DIR/demo.png` (shaded relief, the way wrinkles read on a render), the maps as
16-bit PNG, and `DIR/demo.json` (timings and what was run).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from .errors import SEMMError
from .identity import IdentityMaps
from .io.map_files import write_png16
from .model import DetailModel
from .io.preview import grid, shade, write_png
from .vocabulary import key_expression

SHOTS = ["1_neutral", "2_smile", "19_brow_raiser", "20_brow_lower", "18_eye_closed"]
AGES = (25, 45, 70)


def run(out: Path, model_path: str | None = None, seed: int = 7) -> dict:

    model = DetailModel.load(model_path)
    face = IdentityMaps.generated(seed, 30.0, features=0.0)  # as the rig makes it for a head not FaceScape's
    neutral = face.displacement
    t0 = time.perf_counter()
    code = model.encode_identity(face)
    encode_ms = (time.perf_counter() - t0) * 1000
    out.mkdir(parents=True, exist_ok=True)
    tiles, labels, decode_ms = [], [], []
    for age in AGES:
        row, row_labels = [], []
        for name in SHOTS:
            t0 = time.perf_counter()
            d = model.frame(code, expression=key_expression(name), age=age, features=0.0)
            decode_ms.append((time.perf_counter() - t0) * 1000)
            write_png16(out / f"{name.split('_', 1)[1]}_age{age}.png", d)
            row.append(shade(d))
            row_labels.append(f"{name.split('_', 1)[1].replace('_', ' ')}, {age}")
        tiles.append(row)
        labels.append(row_labels)
    tiles.insert(0, [shade(neutral)] + [np.full_like(tiles[0][0], 255)] * (len(SHOTS) - 1))
    labels.insert(0, ["input face (procedural), 30"] + [""] * (len(SHOTS) - 1))
    write_png(out / "demo.png", grid(tiles, labels))
    report = {"model": model.info.get("path"), "config": model.config.name,
              "training": model.info.get("training"), "encode_ms": round(encode_ms, 1),
              "edit_decode_ms_median": round(float(np.median(decode_ms)), 1), "picture": str(out / "demo.png")}
    (out / "demo.json").write_text(json.dumps(report, indent=2) + "\n")
    return report


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m semm_model.demo", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("demo_out"), help="output folder (default demo_out)")
    p.add_argument("--model", help="model file (default: the bundled model)")
    p.add_argument("--seed", type=int, default=7, help="which procedural face")
    args = p.parse_args(argv)
    try:
        report = run(args.out, args.model, args.seed)
    except (SEMMError, OSError) as exc:
        print(f"demo: {exc}", file=sys.stderr)
        return 2
    print(f"demo: wrote {report['picture']} (edit + decode {report['edit_decode_ms_median']} ms per frame, "
          f"{report['config']} model)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
