"""Benchmark the DEFORMATION source: per frame, the strain of the evaluated mesh and the channels inferred from
it, beside the shape keys' own evaluation, on the template face subdivided to 30k+ vertices, in Blender.

    .venv/bin/python scripts/bench/bench_deformation.py [--frames 40] [--cuts 2] [--json OUT]

Target (issue 32): at most 5 ms per frame for a 30k-vertex face beside the shape keys' own evaluation. Each
timed frame is a new pose (a smile and a brow raise keyed over the frames); the shape keys' evaluation is
`scene.frame_set` with the rig not live (its handler does nothing); the strain is `deformation.expression`
after it (the evaluated positions' `foreach_get`, the strain features, the bounded solve started from the
frame before's solution, as the rig does; and from nothing, as a first frame), split into its parts.
Medians over the frames; the one-off setup (`deformation.prepare`) is timed too.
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
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="semm_bench_"))


def face(bpy, cuts: int):
    """The template face, each quad cut `cuts` times (its shape keys and UV layers interpolated), keyed with
    a smile and a brow raise ramping over the frames, set up as a DEFORMATION rig on a tiny random model."""
    import semm_blender
    from semm_blender import session
    from semm_model import DetailModel
    semm_blender.register()
    session.set_model(DetailModel.random("tiny", seed=0))
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.semm.add_template_face()
    ob = bpy.context.active_object
    if cuts:
        bpy.ops.object.mode_set(mode="EDIT")
        bpy.ops.mesh.select_all(action="SELECT")
        bpy.ops.mesh.subdivide(number_cuts=cuts)
        bpy.ops.object.mode_set(mode="OBJECT")
    return ob


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--cuts", type=int, default=2, help="subdivide cuts per edge (2: about 38k vertices)")
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    import bpy
    import numpy as np
    from semm_blender import deformation
    ob = face(bpy, args.cuts)
    blocks, n = ob.data.shape_keys.key_blocks, args.frames
    for name, phase in (("mouthSmileLeft", 0.0), ("mouthSmileRight", 0.1), ("browInnerUp", 0.5)):
        for frame in range(1, n + 1):
            blocks[name].value = 0.5 + 0.5 * np.sin(2 * np.pi * (frame / n + phase))
            blocks[name].keyframe_insert("value", frame=frame)
    ob.semm.source = "DEFORMATION"
    assert bpy.ops.semm.setup_rig() == {"FINISHED"}
    t0 = time.perf_counter()
    p_ = deformation.prepare(ob)
    prepare_ms = (time.perf_counter() - t0) * 1000
    ob.semm.live = False  # the handler skips it: frame_set times the shape keys' evaluation alone
    scene, rows = bpy.context.scene, []
    for frame in [1, 2] + list(range(1, n + 1)):  # two warm-up frames
        t0 = time.perf_counter()
        scene.frame_set(frame)
        t1 = time.perf_counter()
        deformation.expression(ob)
        t2 = time.perf_counter()
        evaluated = ob.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
        evaluated.attributes["position"].data.foreach_get("vector", p_.buffer)
        t3 = time.perf_counter()
        f = p_.topologies[len(ob.data.vertices)].features(p_.buffer)
        t4 = time.perf_counter()
        p_.strain_map.key_weights(f, p_.last_keys)  # as the rig solves: from the frame's own solution's support
        t5 = time.perf_counter()
        p_.strain_map.infer(f)  # from nothing (the first frame)
        t6 = time.perf_counter()
        rows.append([(t1 - t0) * 1000, (t2 - t1) * 1000, (t3 - t2) * 1000, (t4 - t3) * 1000, (t5 - t4) * 1000,
                     (t6 - t5) * 1000])
    rows = np.array(rows[2:])
    med = {k: round(float(statistics.median(rows[:, i])), 3) for i, k in
           enumerate(("shape_keys_frame_set_ms", "strain_and_inference_ms", "read_positions_ms", "features_ms",
                      "inference_ms", "inference_cold_ms"))}
    measured = len(p_.topologies[len(ob.data.vertices)].cell)
    out = {"vertices": len(ob.data.vertices), "triangles_measured": measured, "frames": n,
           "prepare_ms": round(prepare_ms, 1), **med, "target_ms": 5.0,
           "within_target": bool(med["strain_and_inference_ms"] <= 5.0), "cpus": os.cpu_count()}
    print(json.dumps(out, indent=1))
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
