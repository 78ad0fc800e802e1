"""Benchmark a frame change of one face in live mode (the frame handler computes and writes its fields) and as
a shader rig (drivers only, no handler), in Blender.

    .venv/bin/python scripts/bench/bench_shader_rig.py [--frames 40] [--keys 51] [--components 8 52] [--repeats 3]
        [--regions NONE|STRENGTHS|CURVES] [--json OUT]

The face is a grid with `--keys` ARKit-named shape keys, each keyed on its own ramp so every frame has a new
expression (the live rig misses its cache on every frame); the medians are of `scene.frame_set` over
`--frames` frames. Also: the time to make the shader rig (median of `--repeats` makes) and its packed
textures' bytes (the .blend's growth). `--regions` gives the face region weights: STRENGTHS (every region's
strength 1.2: gain maps) or CURVES (and every curve 0.7: all 14 activations follow the keys, the most drivers
and nodes region weights take).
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


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--keys", type=int, default=51, help="ARKit-named shape keys on the face (1..51)")
    p.add_argument("--components", type=int, nargs="+", default=[8, 52])
    p.add_argument("--repeats", type=int, default=3, help="makes of each shader rig, for the median time")
    p.add_argument("--detail-size", choices=["256", "512", "1024", "2048", "4096"], default="2048")
    p.add_argument("--regions", choices=["NONE", "STRENGTHS", "CURVES"], default="NONE",
                   help="region weights to carry: none, strengths (gain maps), or curves too (activation drivers)")
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)

    import bpy
    import semm_blender
    from semm_blender import session, shader_rig
    from semm_model.vocabulary import CHANNELS

    semm_blender.register()
    ob = rigged_grid(bpy, {c.arkit: [(1, 0.0), (args.frames + 2, 0.3 + 0.7 * ((i * 7) % 11) / 10)]
                           for i, c in enumerate(CHANNELS[:args.keys])})
    ob.semm.detail_size = args.detail_size
    if args.regions != "NONE":
        from semm_model.region_strengths import REGIONS
        for name in REGIONS:
            getattr(ob.semm.regions, name).strength = 1.2
            if args.regions == "CURVES":
                getattr(ob.semm.regions, name).curve = 0.7
    scene = bpy.context.scene

    def median_frame_ms() -> float:
        times = frame_times(scene, range(2, args.frames + 2))
        session.FIELD_CACHE.clear()
        return statistics.median(times)

    mapped = sum(1 for c in ob.semm.channels if c.shape_keys)
    result = {"frames": args.frames, "regions": args.regions, "mapped_channels": mapped,
              "detail_size": int(args.detail_size), "live_ms": median_frame_ms(), "shader": {}}
    ob.semm.live = False
    result["no_wrinkles_ms"] = median_frame_ms()  # the shape keys alone: what both modes pay anyway
    ob.semm.live = True
    for k in args.components:
        made = []
        for _ in range(max(args.repeats, 1)):
            t0 = time.perf_counter()
            shader_rig.use_shader_rig(ob, k)
            made.append(time.perf_counter() - t0)
        nt = ob.data.materials[0].node_tree
        images = [im for im in bpy.data.images if im.get(shader_rig.IMAGE_TAG)]
        result["shader"][k] = {"frame_ms": median_frame_ms(), "make_s": statistics.median(made), "make_all_s": made,
                               "nodes": sum(1 for n in nt.nodes if n.name.startswith(shader_rig.SHADER)),
                               "drivers": len(nt.animation_data.drivers) + sum(  # and the region activations'
                                   fc.data_path.startswith('["semm_region_')
                                   for fc in (ob.animation_data.drivers if ob.animation_data else ())),
                               "packed_bytes": sum(im.packed_file.size for im in images)}
    shader_rig.use_live_rig(ob)
    result["live_again_ms"] = median_frame_ms()
    print(f"{mapped} mapped channels, {args.detail_size} identity, median scene.frame_set of {args.frames} frames: "
          f"regions {args.regions}: live {result['live_ms']:.2f} ms (again {result['live_again_ms']:.2f} ms); "
          f"handler off (shape keys only) {result['no_wrinkles_ms']:.2f} ms")
    for k, r in result["shader"].items():
        print(f"  shader rig K={k}: {r['frame_ms']:.2f} ms per frame, {r['nodes']} nodes, {r['drivers']} drivers, "
              f"{r['packed_bytes'] / 1024:.0f} KiB packed, made in {r['make_s']:.2f} s "
              f"(median of {len(r['make_all_s'])})")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
