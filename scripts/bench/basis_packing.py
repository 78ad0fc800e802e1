"""How few texture channels could hold a face's 52 per-input field maps exactly, if channels whose supports do
not overlap shared one (issue 32 item 3): per threshold, the most planes that reach one pixel (no packing that
reads one value a channel per pixel needs fewer channels), the channels a greedy colouring needs, and the frame
error of cutting each plane to that support.

    .venv/bin/python scripts/bench/basis_packing.py [--seed 0] [--age 30] [--json OUT]

The planes are `FaceBasis.from_code(per_input=True)`'s 52 x (S, P, D) at 256 for the bundled model and a
generated identity (the rig's default: seed 0, age 30); a plane's support is where it exceeds the threshold
times its own largest value, dilated by 2 px (a cubic texture filter reads 4 x 4 pixels, so two planes in one
channel must stay that far apart). The error: the most the frame moves, in mm, with every input at 1.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy import ndimage

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
THRESHOLDS = (2.0 ** -11, 1e-3, 1e-2, 1e-1)  # the first: a half float's rounding, so "exact"


def colours(supports: np.ndarray) -> int:
    """The channels a greedy colouring (largest support first) of the overlap graph needs."""
    channels: list[np.ndarray] = []
    for i in np.argsort(-supports.reshape(len(supports), -1).sum(1)):
        free = next((c for c in channels if not (c & supports[i]).any()), None)
        if free is None:
            channels.append(supports[i].copy())
        else:
            free |= supports[i]
    return len(channels)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--age", type=float, default=30.0)
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    from semm_model import DetailModel
    from semm_model.face_basis import FaceBasis
    from semm_model.identity import IdentityMaps
    from semm_model.maps.detail_maps import MM_PER_MODEL_UNIT

    model = DetailModel.load()
    code = model.encode_identity(IdentityMaps.generated(args.seed, age=args.age))
    basis = FaceBasis.from_code(model, code, per_input=True)
    fields = basis.components * np.diag(basis.mixing)[:, None, None, None].astype(np.float32)
    planes = fields.reshape(-1, *fields.shape[2:])
    peak = np.abs(planes).reshape(len(planes), -1).max(1)[:, None, None]
    reach = np.stack([np.ones_like(code.displacement), np.abs(code.line_weight), np.abs(code.displacement)])
    rows = []
    for t in THRESHOLDS:
        inside = np.abs(planes) > t * peak
        support = np.stack([ndimage.binary_dilation(s, np.ones((5, 5), bool)) for s in inside])
        cut = np.abs(np.where(inside, 0.0, planes)).reshape(fields.shape).sum(0)  # (3, 256, 256)
        need = colours(support)
        rows.append({"threshold": t, "most_planes_at_a_pixel": int(support.sum(0).max()),
                     "undilated": int(inside.sum(0).max()), "greedy_channels": need, "textures": -(-need // 4),
                     "cut_error_mm": float((cut * reach).sum(0).max() * MM_PER_MODEL_UNIT)})
    print(f"{len(planes)} planes (52 inputs x S, P, D), seed {args.seed}, age {args.age:g}; 6 RGBA textures hold 24")
    for r in rows:
        print(f"  threshold {r['threshold']:.1e} of each plane's largest: up to {r['most_planes_at_a_pixel']} planes "
              f"at one pixel ({r['undilated']} undilated), greedy colouring {r['greedy_channels']} channels = "
              f"{r['textures']} textures, cutting to the supports moves the frame by up to {r['cut_error_mm']:.3f} mm")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
