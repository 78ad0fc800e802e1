"""Benchmark a bake at the detail size: 250 frames of a face with a 2048 x 2048 identity, in Blender.

    .venv/bin/python scripts/bench/bench_bake.py [--frames 250] [--detail-size 2048] [--format OPEN_EXR|PNG16]
                                           [--layered] [--normals] [--runs 1] [--json OUT]

Target on the 2-core dev machine: 250 full frames at 2048 (half-float EXR) in <= 90 s. Every frame has a new
expression and age, so every frame is computed; the folder is emptied between runs. It reports the median
time, the files' size on disk per frame (and the identity image of a layered bake) and the process's peak
memory (RSS).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from bench_face import rigged_grid  # noqa: E402  (beside this script)
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="semm_bench_"))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=250)
    p.add_argument("--detail-size", choices=["256", "512", "1024", "2048", "4096"], default="2048")
    p.add_argument("--format", choices=["OPEN_EXR", "PNG16"], default="OPEN_EXR")
    p.add_argument("--layered", action="store_true", help="identity once + 256 fields per frame")
    p.add_argument("--normals", action="store_true")
    p.add_argument("--runs", type=int, default=1)
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)

    import bpy
    import semm_blender
    from semm_blender.bake import bake_rig

    semm_blender.register()
    names = ("browInnerUp", "mouthSmileLeft", "mouthSmileRight", "jawOpen", "eyeSquintLeft")
    ob = rigged_grid(bpy, {name: [(frame, 0.5 + 0.5 * ((frame // 25 + k) % 2))  # each out of step with the others
                                  for frame in range(1, args.frames + 1, 25)] for k, name in enumerate(names)})
    ob.semm.detail_size = args.detail_size
    ob.semm.age = 30.0
    ob.semm.keyframe_insert("age", frame=1)
    ob.semm.age = 60.0
    ob.semm.keyframe_insert("age", frame=args.frames)
    out = Path(tempfile.mkdtemp(prefix="semm_bench_bake_"))
    times = []
    try:
        for _ in range(args.runs):
            shutil.rmtree(out / "bake", ignore_errors=True)
            t0 = time.perf_counter()
            counts = bake_rig(ob, str(out / "bake"), 1, args.frames, args.format, args.normals, overwrite=True,
                              use_baked=False, layered=args.layered)
            times.append(time.perf_counter() - t0)
            assert counts["written"] == args.frames, counts
        files = [f for f in (out / "bake").iterdir() if f.name.startswith("semm_")]
        identity = sum(f.stat().st_size for f in files if f.name == "semm_identity.png")
        per_frame = (sum(f.stat().st_size for f in files) - identity) / args.frames
    finally:
        shutil.rmtree(out, ignore_errors=True)
    result = {"frames": args.frames, "detail_size": int(args.detail_size), "format": args.format,
              "layered": args.layered, "normals": args.normals, "runs": args.runs,
              "seconds_median": statistics.median(times), "seconds": times,
              "mb_per_frame": per_frame / 1e6, "identity_mb": identity / 1e6,
              "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "cpus": os.cpu_count()}
    kind = "layered (identity + 256 fields)" if args.layered else f"full {args.detail_size} {args.format}"
    print(f"bake of {args.frames} frames, {kind}: {result['seconds_median']:.1f} s (median of {args.runs}), "
          f"{result['mb_per_frame']:.2f} MB a frame" + (f" + {result['identity_mb']:.1f} MB identity" if identity else "")
          + f", peak RSS {result['peak_rss_mb']:.0f} MB")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
