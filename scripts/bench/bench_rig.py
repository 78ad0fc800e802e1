"""Benchmark the live rig: one frame change that misses the cache (the frame's map + image write), in Blender.

    .venv/bin/python scripts/bench/bench_rig.py [--frames 40] [--model PATH] [--backend torch|onnx] [--load N]
                                          [--threads T] [--detail-size 2048] [--json OUT]

Targets on the 2-core dev machine, with a 2048 x 2048 identity (`--detail-size`): a cache miss <= 5 ms, a hit
<= 1 ms per frame (a frame change writes only the change's 256 x 256 fields; the material composes them with
the static identity image); <= 25 ms with one other busy process beside it (`--load 1` starts N processes that
spin on a CPU core while it measures). Each timed frame has a new expression (a keyed ramp), so every frame
misses the cache; a second pass over the same frames times hits.
It also times `semm.sketch_apply` with one 40-point Draw stroke (surface lookup, rasterising, re-encoding,
the new frame), which has no target but should feel immediate. `--threads` sets the backend's threads (default: the
rig's `interactive_threads()`, half the cores).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from bench_face import frame_times, rigged_grid  # noqa: E402  (beside this script)
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="semm_bench_"))


def timed_sketches(bpy, ob, repeats: int) -> list[float]:
    """Milliseconds per `semm.sketch_apply` of one 40-point stroke across the grid (a new place each time)."""
    import numpy as np
    from mathutils import Vector
    bpy.ops.semm.sketch_start()
    gp_ob = ob.semm.sketch_object
    times = []
    for i in range(repeats):
        drawing = gp_ob.data.layers["Draw"].frames[0].drawing
        drawing.add_strokes([40])
        y = -0.05 + 0.015 * i
        for k, p in enumerate(drawing.strokes[0].points):
            p.position = Vector((-0.06 + 0.003 * k, y + 0.01 * np.sin(k / 6), 0.001))
        t0 = time.perf_counter()
        bpy.ops.semm.sketch_apply()
        times.append((time.perf_counter() - t0) * 1000)
    return times


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--model", help="model file (default: the bundled model)")
    p.add_argument("--load", type=int, default=0, metavar="N", help="busy processes beside the benchmark")
    p.add_argument("--backend", choices=["torch", "onnx"], help="what runs the networks (default: torch if installed)")
    p.add_argument("--threads", type=int, help="threads (default: the rig's choice for an interactive host)")
    p.add_argument("--detail-size", choices=["256", "512", "1024", "2048", "4096"], default="2048",
                   help="the face's identity image size")
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    if args.threads:
        os.environ["SEMM_THREADS"] = str(args.threads)
    import subprocess
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(max(args.load, 0))]
    try:
        return _bench(args)
    finally:
        for proc in busy:
            proc.kill()


def _bench(args) -> int:

    import bpy
    import semm_blender
    from semm_blender import session
    from semm_model import DetailModel

    semm_blender.register()
    session.set_model(DetailModel.load(args.model, backend=args.backend, threads=session.interactive_threads()))
    ob = rigged_grid(bpy, {name: [(1, 0.0), (args.frames + 1, 1.0)]
                           for name in ("browInnerUp", "mouthSmileLeft", "mouthSmileRight", "jawOpen")})
    t0 = time.perf_counter()
    ob.semm.detail_size = args.detail_size  # the identity image made again at that size
    setup_size_s = time.perf_counter() - t0
    scene = bpy.context.scene

    misses = frame_times(scene, range(2, args.frames + 2))
    hits = frame_times(scene, range(2, args.frames + 2))
    sketch = timed_sketches(bpy, ob, repeats=7)
    result = {"model": session.model().config.name, "backend": session.model().backend, "frames": args.frames,
              "load": args.load, "detail_size": int(args.detail_size), "detail_size_change_s": setup_size_s,
              "threads": session.interactive_threads(),
              "miss_ms_median": statistics.median(misses), "hit_ms_median": statistics.median(hits),
              "cache_misses": session.FIELD_CACHE.misses, "cache_hits": session.FIELD_CACHE.hits,
              "sketch_apply_ms_median": statistics.median(sketch)}
    print(f"live rig ({result['model']} model on {result['backend']}, {args.detail_size} identity, {args.load} busy "
          f"processes beside, {result['threads']} threads; the identity image took {setup_size_s:.1f} s): cache miss {result['miss_ms_median']:.1f} ms, "
          f"hit {result['hit_ms_median']:.2f} ms per frame (median of {args.frames}); "
          f"sketch apply {result['sketch_apply_ms_median']:.0f} ms (median of {len(sketch)})")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
