"""Export a model's networks to ONNX graphs, so that it runs on ONNX Runtime without torch.

    .venv/bin/python scripts/build/export_onnx.py [MODEL_FILE] [--out FOLDER]

MODEL_FILE is one of ours (.safetensors) or an official SEMM .pth; without it, the bundled default. The
graphs go to `<stem>.onnx/` beside the file (`semm_model/weights/default.onnx/` for the default) unless
--out says; `DetailModel.load(MODEL_FILE, backend="onnx")` finds them there (see semm_model/net/onnx_graphs.py).
The export is checked: encode, edit and decode of a seeded map must match torch to 1e-4.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np  # noqa: E402

from semm_model import DetailModel, SEMMError  # noqa: E402
from semm_model.net.onnx_graphs import export  # noqa: E402

TOLERANCE = 1e-4


def differences(a: DetailModel, b: DetailModel, seed: int = 0) -> dict[str, float]:
    """Max abs differences of encode, edit and decode between two models on a seeded map and expression."""
    rng = np.random.default_rng(seed)
    d = rng.normal(0, 0.05, (256, 256)).astype(np.float32)
    lines = np.zeros((256, 256), bool)
    lines[80, 40:200] = True
    expression = rng.uniform(0, 1, 51).astype(np.float32)
    codes = [m.encode(d, lines=lines) for m in (a, b)]
    edits = [m.edit(c, expression, age=60) for m, c in zip((a, b), codes)]
    maps = [m.decode(e) for m, e in zip((a, b), edits)]
    return {"encode": max(float(np.abs(codes[0].structure - codes[1].structure).max()),
                          float(np.abs(codes[0].texture - codes[1].texture).max())),
            "edit": max(float(np.abs(edits[0].structure - edits[1].structure).max()),
                        float(np.abs(edits[0].texture - edits[1].texture).max())),
            "decode": float(np.abs(maps[0] - maps[1]).max())}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model", nargs="?", type=Path, help="model file (default: the bundled default)")
    p.add_argument("--out", type=Path, help="folder for the graphs (default: <stem>.onnx/ beside the file)")
    args = p.parse_args(argv)
    try:
        model = DetailModel.load(args.model, backend="torch")
        folder = export(model, args.out)
        diff = differences(model, DetailModel.load(folder if args.out else model.info["path"], backend="onnx"))
    except SEMMError as exc:
        print(f"export_onnx: {exc}", file=sys.stderr)
        return 1
    size = sum(f.stat().st_size for f in folder.iterdir()) / 1e6
    print(f"export_onnx: {folder} ({size:.1f} MB); max abs difference to torch: "
          + ", ".join(f"{k} {v:.2g}" for k, v in diff.items()))
    if max(diff.values()) > TOLERANCE:
        print(f"export_onnx: the graphs differ from torch by more than {TOLERANCE}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
