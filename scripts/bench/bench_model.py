"""Benchmark: median latency of encode, edit, decode and frame (batch 1, CPU) for each model config and backend.

    .venv/bin/python scripts/bench/bench_model.py [--runs 30] [--configs default,paper,small,realtime]
        [--backend torch|onnx|both] [--threads N] [--json OUT]

`default` is the bundled model file (its frames come from its change model); the others are seeded random
networks (their frames are decode(edit) - decode plus the code's map). The onnx backend runs graphs
exported from the same weights into a temporary folder. Targets on the 2-core dev machine:
`paper` decode <= 60 ms; `realtime` edit + decode <= 15 ms; the bundled frame <= 15 ms.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from semm_model import DetailModel  # noqa: E402
from semm_model.net.config import CONFIGS  # noqa: E402
from semm_model.net.onnx_graphs import export  # noqa: E402


def median_ms(fn, runs: int, warmup: int = 2) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1000)
    return statistics.median(times)


def setup(config: str, backend: str, graphs: Path):
    """A seeded model on `backend` (graphs exported under `graphs` for onnx) and the calls one frame needs."""
    model = DetailModel.load(backend="torch") if config == "default" else DetailModel.random(config, seed=0)
    parameters = sum(p.numel() for p in model.net.parameters())
    if backend == "onnx":
        model = DetailModel.load(export(model, graphs / f"{config}.onnx"), backend="onnx",
                                 threads=torch.get_num_threads())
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
    }, parameters


def bench(configs: list[str], backends: list[str], runs: int, rounds: int) -> list[dict]:
    """Medians over `rounds` interleaved rounds of `runs` calls each, so that a slow spell of a shared
    machine hits every config and backend alike instead of one."""
    with tempfile.TemporaryDirectory(prefix="semm_bench_") as tmp:
        cases = {(c, b): setup(c, b, Path(tmp)) for c in configs for b in backends}
    samples = {case: {k: [] for k in cases[case][0]} for case in cases}
    for _ in range(rounds):
        for case, (calls, _) in cases.items():
            for key, fn in calls.items():
                samples[case][key].append(median_ms(fn, runs))
    return [{"config": c, "backend": b, "parameters_inference": cases[c, b][1],
             **{k: statistics.median(v) for k, v in samples[c, b].items()},
             "round_medians": samples[c, b]} for c, b in cases]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=int, default=20, help="timed calls per round (median taken)")
    p.add_argument("--rounds", type=int, default=5, help="interleaved rounds (median of the round medians)")
    p.add_argument("--configs", default=",".join(["default", *CONFIGS]), help="comma-separated config names")
    p.add_argument("--backend", choices=["torch", "onnx", "both"], default="torch",
                   help="what runs the networks; both: side by side, interleaved")
    p.add_argument("--threads", type=int, help="threads per call for either backend (default: torch's)")
    p.add_argument("--json", type=Path, help="also write the results here")
    args = p.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    backends = ["torch", "onnx"] if args.backend == "both" else [args.backend]
    results = bench(args.configs.split(","), backends, args.runs, args.rounds)
    machine = f"{platform.processor() or platform.machine()}, {torch.get_num_threads()} threads"
    versions = f"torch {torch.__version__}"
    if "onnx" in backends:
        import onnxruntime
        versions += f", ONNX Runtime {onnxruntime.__version__}"
    print(f"median of {args.rounds} rounds x {args.runs} calls, batch 1, CPU ({machine}), {versions}")
    print("| config | backend | params | encode ms | edit ms | decode ms | edit+decode ms | frame ms |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for r in results:
        print(f"| {r['config']} | {r['backend']} | {r['parameters_inference'] / 1e6:.2f} M | {r['encode_ms']:.1f} | "
              f"{r['edit_ms']:.2f} | {r['decode_ms']:.1f} | {r['edit_decode_ms']:.1f} | {r['frame_ms']:.1f} |")
    if args.json:
        args.json.write_text(json.dumps({"machine": machine, "versions": versions, "runs": args.runs,
                                         "rounds": args.rounds, "results": results}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
