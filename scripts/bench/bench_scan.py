"""Benchmark the scan's occlusion test (`canonical_frame.occluded`, used by the scan and Make SEMM UV) on
closed head-sized shells of growing size: seconds (median of `--runs`) and peak traced memory.

    .venv/bin/python scripts/bench/bench_scan.py [--subdivisions 6,7,8] [--runs 3] [--json OUT]

Target: memory linear in the mesh, under 2 GB for a 5M-vertex head (subdivision 9 is 2.6M vertices; its
figures double for 5M). Single-threaded numpy; set OMP_NUM_THREADS=1 for steady timings.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
import tracemalloc
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import trimesh  # noqa: E402

from semm_model.face.canonical_frame import occluded  # noqa: E402

RADII = (0.09, 0.12, 0.10)  # metres: a head's half-widths


def measure(subdivisions: int, runs: int) -> dict:
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = sphere.vertices * RADII
    centres = v[sphere.faces].mean(1)
    seconds, peaks = [], []
    for _ in range(runs):
        tracemalloc.start()
        t = time.perf_counter()
        occluded(centres, v, sphere.faces)
        seconds.append(time.perf_counter() - t)
        peaks.append(tracemalloc.get_traced_memory()[1] / 2**20)
        tracemalloc.stop()
    return {"vertices": len(v), "triangles": len(sphere.faces), "seconds_median": statistics.median(seconds),
            "peak_mib": max(peaks)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--subdivisions", default="6,7,8", help="icosphere subdivisions (6: 41k vertices, 9: 2.6M)")
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    results = []
    for n in (int(x) for x in args.subdivisions.split(",")):
        r = measure(n, args.runs)
        results.append(r)
        print(f"{r['vertices']:>9} vertices: {r['seconds_median']:7.2f} s, peak {r['peak_mib']:6.0f} MiB")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
