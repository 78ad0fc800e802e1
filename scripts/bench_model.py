"""Benchmark: median latency of encode, edit, decode and frame (batch 1, CPU) for each model config.

    .venv/bin/python scripts/bench_model.py [--runs 30] [--configs default,paper,small,realtime] [--json OUT]

`default` is the bundled model file (its frames come from its change model); the others are seeded random
networks (their frames are decode(edit) - decode plus the code's map). Targets on the 2-core dev machine:
`paper` decode <= 60 ms; `realtime` edit + decode <= 15 ms; the bundled frame <= 15 ms.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from semm_model import DetailModel  # noqa: E402
from semm_model.config import CONFIGS  # noqa: E402


def median_ms(fn, runs: int, warmup: int = 2) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1000)
    return statistics.median(times)


def setup(config: str):
    """A seeded model and the inputs one animation frame needs."""
    model = DetailModel.load() if config == "default" else DetailModel.random(config, seed=0)
    rng = np.random.default_rng(0)
    d = rng.normal(0, 0.05, (256, 256)).astype(np.float32)
    lines = np.zeros((256, 256), bool)
    lines[80, 40:200] = True
    code = model.encode(d, lines=lines)
    expression = np.zeros(51, np.float32)
    expression[[30, 31]] = 0.6
    edited = model.edit(code, expression, age=50)
    return {
        "encode_ms": lambda: model.encode(d, lines=lines),
        "edit_ms": lambda: model.edit(code, expression, age=50),
        "decode_ms": lambda: model.decode(edited),
        "edit_decode_ms": lambda: model.decode(model.edit(code, expression, age=50)),
        "frame_ms": lambda: model.frame(code, expression, age=50),
    }, sum(p.numel() for p in model.net.parameters())


def bench(configs: list[str], runs: int, rounds: int) -> list[dict]:
    """Medians over `rounds` interleaved rounds of `runs` calls each, so that a slow spell of a shared
    machine hits every config alike instead of one."""
    cases = {c: setup(c) for c in configs}
    samples = {c: {k: [] for k in cases[c][0]} for c in configs}
    for _ in range(rounds):
        for c in configs:
            for key, fn in cases[c][0].items():
                samples[c][key].append(median_ms(fn, runs))
    return [{"config": c, "parameters_inference": cases[c][1],
             **{k: statistics.median(v) for k, v in samples[c].items()},
             "round_medians": samples[c]} for c in configs]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=int, default=20, help="timed calls per round (median taken)")
    p.add_argument("--rounds", type=int, default=5, help="interleaved rounds (median of the round medians)")
    p.add_argument("--configs", default=",".join(["default", *CONFIGS]), help="comma-separated config names")
    p.add_argument("--json", type=Path, help="also write the results here")
    args = p.parse_args(argv)
    results = bench(args.configs.split(","), args.runs, args.rounds)
    machine = f"{platform.processor() or platform.machine()}, {torch.get_num_threads()} torch threads"
    print(f"median of {args.rounds} rounds x {args.runs} calls, batch 1, CPU ({machine}), torch {torch.__version__}")
    print("| config | params | encode ms | edit ms | decode ms | edit+decode ms | frame ms |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for r in results:
        print(f"| {r['config']} | {r['parameters_inference'] / 1e6:.2f} M | {r['encode_ms']:.1f} | "
              f"{r['edit_ms']:.2f} | {r['decode_ms']:.1f} | {r['edit_decode_ms']:.1f} | {r['frame_ms']:.1f} |")
    if args.json:
        args.json.write_text(json.dumps({"machine": machine, "runs": args.runs, "rounds": args.rounds,
                                         "results": results}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
