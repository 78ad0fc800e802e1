"""Benchmark `extract_lines` (numpy only) against the same steps done by OpenCV, scikit-image and SciPy.

    .venv/bin/python scripts/bench/bench_extract_lines.py [--data DIR] [--maps 8] [--generated] [--runs 5]
                                                    [--rounds 5] [--json OUT]

The chain: `cv2.bilateralFilter` and `cv2.GaussianBlur` (high pass), `cv2.GaussianBlur` and `cv2.Sobel` (Hessian
valley strength), `skimage.filters.apply_hysteresis_threshold`, `skimage.morphology.skeletonize`,
`scipy.ndimage.label` (8-connected) and the length filter, with `extract_lines`' thresholds. Both run single
threaded in the same process, interleaved over `--rounds` rounds of `--runs` passes over the maps; the
figures are medians, in ms per 256 x 256 map. The maps are FaceScape sample displacement maps (`--data`,
default ../shared/data/facescape_sample) or, without them or with `--generated`, generated identities.
Target: ours at most 4x the chain. The two line maps need not be identical (`thin` is textbook Zhang-Suen,
not scikit-image's variant): their agreement is printed as the F1 of line pixels, exact and within 1 px, and
as the maps that come out identical, also with our `thin` in the chain (every other step should match).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # one thread for numpy's BLAS too, before numpy is imported

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import scipy  # noqa: E402
import skimage  # noqa: E402
from scipy import ndimage  # noqa: E402
from skimage.filters import apply_hysteresis_threshold  # noqa: E402
from skimage.morphology import skeletonize  # noqa: E402

from semm_model.maps import wrinkle_lines as wl  # noqa: E402
from semm_model.maps.image_ops import thin  # noqa: E402
from semm_model.io.map_files import read_png16  # noqa: E402

DEFAULT_DATA = ROOT.parent / "shared" / "data" / "facescape_sample"
TARGET_RATIO = 4.0


def chain_extract_lines(d: np.ndarray, skeleton=skeletonize) -> np.ndarray:
    """`wrinkle_lines.extract_lines(d)` with its defaults, each step a library call (`skeleton` thins)."""
    region = d != 0
    if not region.any():
        return np.zeros(d.shape, bool)
    smooth = cv2.bilateralFilter(d, 5, 0.05, 2.0)
    h = smooth - cv2.GaussianBlur(smooth, (0, 0), 10.0, borderType=cv2.BORDER_REFLECT)
    strength = np.zeros_like(h)
    for s in wl.SIGMAS:
        g = cv2.GaussianBlur(h, (0, 0), s, borderType=cv2.BORDER_REFLECT)
        xx, yy, xy = (cv2.Sobel(g, cv2.CV_32F, dx, dy, ksize=3) / 4 for dx, dy in ((2, 0), (0, 2), (1, 1)))
        largest = 0.5 * (xx + yy + np.sqrt((xx - yy) ** 2 + 4 * xy**2))
        np.maximum(strength, s**wl.GAMMA * np.maximum(largest, 0), out=strength)
    q_low, q_high = np.quantile(strength[region], [wl.LOW_QUANTILE, wl.HIGH_QUANTILE])
    high = max(float(q_high), wl.MIN_STRENGTH)
    low = min(max(float(q_low), 0.5 * wl.MIN_STRENGTH), high)
    mask = apply_hysteresis_threshold(np.where(region, strength, 0), low, high)
    lines = skeleton(mask)
    labels, count = ndimage.label(lines, np.ones((3, 3), bool))
    if count:
        keep = np.bincount(labels.ravel()) >= wl.MIN_LENGTH
        keep[0] = False
        lines = keep[labels]
    return lines


def load_maps(data: Path, count: int, generated: bool) -> tuple[list[np.ndarray], str]:
    """`count` displacement maps: the sample's first ones (every subject in turn), or generated identities."""
    paths = [] if generated or not data.is_dir() else sorted(data.glob("*/dpmap/*.png"))
    if paths:
        by_subject: dict[str, list[Path]] = {}
        for p in paths:
            by_subject.setdefault(p.parent.parent.name, []).append(p)
        order = [p for group in zip(*by_subject.values()) for p in group][:count]
        return [read_png16(p) for p in order], f"{len(order)} FaceScape sample maps ({data})"
    from semm_model.identity import IdentityMaps
    return ([IdentityMaps.generated(seed=s).displacement for s in range(count)],
            f"{count} generated identities (seeds 0..{count - 1})")


def per_map_ms(fn, maps: list[np.ndarray], runs: int) -> float:
    """Median over `runs` passes of the mean ms per map."""
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        for d in maps:
            fn(d)
        times.append((time.perf_counter() - t0) * 1000 / len(maps))
    return statistics.median(times)


def agreement(maps: list[np.ndarray]) -> dict:
    """Micro-averaged F1 of our line pixels against the chain's, exact (tolerance 0) and within 1 px; and how
    many maps come out identical, as they are and with our `thin` in the chain."""
    ours, theirs = [wl.extract_lines(d) for d in maps], [chain_extract_lines(d) for d in maps]
    out = {}
    for tolerance in (0, 1):
        totals = dict.fromkeys(("predicted", "predicted_matched", "target", "target_matched"), 0)
        for a, b in zip(ours, theirs):
            s = wl.line_scores(a, b, tolerance=tolerance)
            for k in totals:
                totals[k] += s[k]
        out[f"f1_tolerance_{tolerance}"] = wl.scores_from_counts(**totals)["f1"]
    out["identical_maps"] = sum(bool(np.array_equal(a, b)) for a, b in zip(ours, theirs))
    out["identical_with_our_thin"] = sum(bool(np.array_equal(a, chain_extract_lines(d, thin)))
                                         for a, d in zip(ours, maps))
    out["pixels_ours"], out["pixels_chain"] = int(sum(a.sum() for a in ours)), int(sum(b.sum() for b in theirs))
    return out


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, {platform.platform()}, Python {platform.python_version()}"


def commit() -> str:
    def git(*args):
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    head = git("rev-parse", "--short", "HEAD") or "unknown"
    return head + ("+changes" if git("status", "--porcelain", "--untracked-files=no") else "")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=DEFAULT_DATA, help="FaceScape sample folder (*/dpmap/*.png)")
    p.add_argument("--maps", type=int, default=8, help="maps per pass")
    p.add_argument("--generated", action="store_true", help="generated identities even where the sample is")
    p.add_argument("--runs", type=int, default=5, help="timed passes over the maps per round (median taken)")
    p.add_argument("--rounds", type=int, default=5, help="interleaved rounds (median of the round medians)")
    p.add_argument("--json", type=Path, help="also write the results here")
    args = p.parse_args(argv)
    cv2.setNumThreads(1)
    maps, source = load_maps(args.data, args.maps, args.generated)
    calls = {"ours": wl.extract_lines, "chain": chain_extract_lines}
    for fn in calls.values():  # warm-up: caches, first-call costs
        for d in maps:
            fn(d)
    samples = {k: [] for k in calls}
    for _ in range(args.rounds):
        for key, fn in calls.items():
            samples[key].append(per_map_ms(fn, maps, args.runs))
    ours_ms, chain_ms = (statistics.median(samples[k]) for k in calls)
    ratio = ours_ms / chain_ms
    agree = agreement(maps)
    versions = (f"numpy {np.__version__}, OpenCV {cv2.__version__}, scikit-image {skimage.__version__}, "
                f"SciPy {scipy.__version__}")
    print(f"extract_lines on {source}, 1 thread, median of {args.rounds} rounds x {args.runs} passes")
    print(f"machine: {machine()}")
    print(f"commit: {commit()}; {versions}")
    print("| | ms per map |")
    print("|---|---:|")
    print(f"| ours (numpy) | {ours_ms:.2f} |")
    print(f"| OpenCV + scikit-image + SciPy | {chain_ms:.2f} |")
    print(f"| ratio | {ratio:.2f}x (target <= {TARGET_RATIO:g}x: {'met' if ratio <= TARGET_RATIO else 'NOT met'}) |")
    print(f"agreement: line-pixel F1 {agree['f1_tolerance_0']:.3f} exact, {agree['f1_tolerance_1']:.3f} within 1 px; "
          f"{agree['identical_maps']}/{len(maps)} maps identical ({agree['identical_with_our_thin']}/{len(maps)} with "
          f"our thin in the chain); {agree['pixels_ours']} vs {agree['pixels_chain']} line pixels")
    if args.json:
        args.json.write_text(json.dumps({"machine": machine(), "commit": commit(), "versions": versions,
                                         "source": source, "runs": args.runs, "rounds": args.rounds,
                                         "ours_ms": ours_ms, "chain_ms": chain_ms, "ratio": ratio,
                                         "round_medians": samples, "agreement": agree}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
