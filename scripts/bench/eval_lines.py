"""Score the classical wrinkle-line extractor against the FaceScape sample's network-made line masks.

Usage: python scripts/bench/eval_lines.py [--data DIR] [--tolerance 2] [--no-high-pass] [--json OUT]
Prints per-subject and overall precision / recall / F1, both micro-averaged over all pixels and averaged
over maps.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from semm_model.io.map_files import read_line_image, read_png16  # noqa: E402
from semm_model.maps.wrinkle_lines import extract_lines, line_scores, scores_from_counts  # noqa: E402

COUNT_KEYS = ("predicted", "predicted_matched", "target", "target_matched")
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "facescape_sample"


def find_pairs(data: Path) -> list[tuple[str, Path, Path]]:
    """(subject, displacement PNG, line-mask PNG) for every expression present in both folders."""
    pairs = []
    for subject in sorted((p for p in data.iterdir() if (p / "dpmap").is_dir()), key=lambda p: p.name):
        for dp in sorted((subject / "dpmap").glob("*.png")):
            mask = subject / "mask_simp_v6" / dp.name
            if mask.is_file():
                pairs.append((subject.name, dp, mask))
    return pairs


def summarise(rows: list[dict]) -> dict:
    """Micro-averaged scores (summed pixel counts) and per-map means of precision / recall / F1."""
    totals = {k: sum(r[k] for r in rows) for k in COUNT_KEYS}
    means = {k: float(np.mean([r[k] for r in rows])) for k in ("precision", "recall", "f1")}
    return {"maps": len(rows), "micro": scores_from_counts(**totals), "mean": means, **totals}


def evaluate(data: Path, tolerance: float = 2, apply_high_pass: bool = True) -> dict:
    """Run the extractor on every pair under `data`; per-map rows, per-subject and overall summaries."""
    pairs = find_pairs(data)
    if not pairs:
        raise SystemExit(f"no dpmap/*.png with a matching mask_simp_v6/*.png under {data}")
    rows, seconds = [], 0.0
    for subject, dp, mask in pairs:
        displacement, target = read_png16(dp), read_line_image(mask, exact=True)
        start = time.perf_counter()
        lines = extract_lines(displacement, apply_high_pass=apply_high_pass)
        seconds += time.perf_counter() - start
        rows.append({"subject": subject, "expression": dp.stem, **line_scores(lines, target, tolerance)})
    subjects = sorted({r["subject"] for r in rows}, key=lambda s: (len(s), s))
    return {
        "data": str(data), "tolerance": tolerance, "high_pass": apply_high_pass,
        "ms_per_map": 1000 * seconds / len(rows),
        "overall": summarise(rows),
        "subjects": {s: summarise([r for r in rows if r["subject"] == s]) for s in subjects},
        "maps": rows,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help=f"default {DEFAULT_DATA}")
    parser.add_argument("--tolerance", type=float, default=2.0, help="match distance in pixels (default 2)")
    parser.add_argument("--no-high-pass", action="store_true", help="filter the raw map, not its high pass")
    parser.add_argument("--json", type=Path, metavar="OUT", help="also write all scores to this JSON file")
    args = parser.parse_args(argv)
    if not args.data.is_dir():
        raise SystemExit(f"data folder not found: {args.data} (expected <ID>/dpmap/*.png and "
                         "<ID>/mask_simp_v6/*.png; pass --data)")
    result = evaluate(args.data, args.tolerance, not args.no_high_pass)
    print(f"{'subject':>8} {'maps':>4} | {'micro P':>7} {'R':>6} {'F1':>6} | {'mean P':>6} {'R':>6} {'F1':>6}")
    for name, s in [*result["subjects"].items(), ("overall", result["overall"])]:
        mi, me = s["micro"], s["mean"]
        print(f"{name:>8} {s['maps']:>4} | {mi['precision']:7.3f} {mi['recall']:6.3f} {mi['f1']:6.3f} | "
              f"{me['precision']:6.3f} {me['recall']:6.3f} {me['f1']:6.3f}")
    print(f"tolerance {args.tolerance:g} px, high pass {'on' if result['high_pass'] else 'off'}, "
          f"{result['ms_per_map']:.1f} ms per map (extraction only)")
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
