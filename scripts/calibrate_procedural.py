"""Compare procedural detail maps with the FaceScape sample and suggest the scalars procedural.py stores.

Measures, for real (8 subjects x 20 key expressions) and procedural maps (as many identities, same key
expressions, ages like the sample's): value statistics and histogram over the face, radial power spectrum
(slope fitted on 8..90 cycles per map), line density per face region (regions from the canonical
landmarks; real masks are skeletonised to 1 px first, and `extract_lines` density is shown for both), and
how much each key expression changes each region relative to neutral (mean |d_expr - d_neutral|).
Writes DIR/comparison.png and DIR/calibration.json and prints the tables; also times `render`.
Only scalar statistics of the real maps are used; nothing of them is stored.

    python scripts/calibrate_procedural.py [--out out/calibration] [--data ../shared/data/facescape_sample]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from semm_model.data import procedural as P  # noqa: E402
from semm_model.data.landmarks import LANDMARKS_RC as LM  # noqa: E402
from semm_model.detail_maps import read_line_map, read_png16  # noqa: E402
from semm_model.vocabulary import KEY_EXPRESSIONS  # noqa: E402
from semm_model.wrinkle_lines import extract_lines  # noqa: E402

DEFAULT_DATA = REPO.parent / "shared" / "data" / "facescape_sample"
SHOW = ("1_neutral", "2_smile", "19_brow_raiser", "4_anger", "12_lip_puckerer", "11_chin_raiser")


def regions() -> dict[str, np.ndarray]:
    """Face regions as bool (256, 256) masks, boxes placed from the canonical landmarks."""
    def box(r0, r1, c0, c1):
        m = np.zeros((256, 256), bool)
        m[int(max(r0, 0)):int(min(r1, 256)), int(max(c0, 0)):int(min(c1, 256))] = True
        return m

    brow_top = LM[17:27, 0].min()
    eye_r, eye_l = LM[36:42], LM[42:48]
    mouth = LM[48:60]
    out = {
        "forehead": box(0, brow_top - 4, LM[17, 1], LM[26, 1]),
        "glabella": box(brow_top, LM[27, 0] + 2, LM[21, 1] - 6, LM[22, 1] + 6),
        "eyes": box(eye_r[:, 0].min() - 12, eye_r[:, 0].max() + 12, eye_r[:, 1].min() - 25, eye_r[:, 1].max() + 2)
        | box(eye_l[:, 0].min() - 12, eye_l[:, 0].max() + 12, eye_l[:, 1].min() - 2, eye_l[:, 1].max() + 25),
        "cheeks": box(LM[41, 0] + 14, LM[48, 0] - 20, LM[36, 1] - 35, LM[31, 1] - 22)
        | box(LM[46, 0] + 14, LM[54, 0] - 20, LM[35, 1] + 22, LM[45, 1] + 35),
        "nasolabial": box(LM[31, 0] - 8, LM[48, 0] + 18, LM[48, 1] - 20, LM[31, 1] - 2)
        | box(LM[35, 0] - 8, LM[54, 0] + 18, LM[35, 1] + 2, LM[54, 1] + 20),
        "mouth": box(mouth[:, 0].min() - 8, mouth[:, 0].max() + 6, mouth[:, 1].min() - 4, mouth[:, 1].max() + 4),
        "chin": box(mouth[:, 0].max() + 6, LM[8, 0], LM[7, 1] - 5, LM[9, 1] + 5),
    }
    out["nasolabial"] &= ~out["mouth"]
    out["cheeks"] &= ~out["nasolabial"]
    return out


def radial_spectrum(d: np.ndarray) -> np.ndarray:
    """Radially averaged power (integer k = 1..127 cycles per map) of a map (zero outside the face)."""
    f = np.abs(np.fft.fftshift(np.fft.fft2(d))) ** 2 / d.size
    y, x = np.indices(d.shape) - 128
    k = np.round(np.hypot(y, x)).astype(int)
    return (np.bincount(k.ravel(), f.ravel(), 182) / np.maximum(np.bincount(k.ravel(), None, 182), 1))[1:128]


def slope(spec: np.ndarray, lo: int = 8, hi: int = 90) -> float:
    k = np.arange(1, 128)
    sel = (k >= lo) & (k <= hi)
    return float(-np.polyfit(np.log(k[sel]), np.log(spec[sel]), 1)[0])


def stats(maps: dict, lines: dict, regs: dict) -> dict:
    """maps/lines: {(subject, expression): array}; returns the summary statistics."""
    from skimage.morphology import skeletonize

    keys = sorted(maps)
    neutral_std = [maps[k][maps[k] != 0].std() for k in keys if k[1] == "1_neutral"]
    allv = np.concatenate([maps[k][maps[k] != 0] for k in keys])
    specs = np.mean([radial_spectrum(maps[k]) for k in keys if k[1] == "1_neutral"], 0)
    dens, ext = {r: [] for r in regs}, {r: [] for r in regs}
    for k in keys:
        sk = skeletonize(lines[k])
        ex = extract_lines(maps[k])
        for r, m in regs.items():
            dens[r].append(sk[m].mean())
            ext[r].append(ex[m].mean())
    change = {}
    for expr in KEY_EXPRESSIONS:
        if expr == "1_neutral":
            continue
        per = {r: [] for r in regs}
        for s in sorted({k[0] for k in keys}):
            if (s, expr) in maps:
                diff = np.abs(maps[(s, expr)] - maps[(s, "1_neutral")])
                for r, m in regs.items():
                    per[r].append(diff[m].mean())
        change[expr] = {r: float(np.mean(v)) for r, v in per.items()}
    hist, edges = np.histogram(allv, bins=80, range=(-0.4, 0.4), density=True)
    return {
        "neutral_std_median": float(np.median(neutral_std)), "neutral_std_range": [float(min(neutral_std)), float(max(neutral_std))],
        "quantiles_1_10_50_90_99": [float(q) for q in np.quantile(allv, [0.01, 0.1, 0.5, 0.9, 0.99])],
        "kurtosis": float(((allv - allv.mean()) ** 4).mean() / allv.var() ** 2),
        "face_fraction": float(np.mean([(maps[k] != 0).mean() for k in keys])),
        "spectrum_slope": slope(specs), "spectrum": specs.tolist(),
        "line_density": {r: float(np.mean(v)) for r, v in dens.items()},
        "extracted_density": {r: float(np.mean(v)) for r, v in ext.items()},
        "change": change, "hist": hist.tolist(), "hist_edges": edges.tolist(),
    }


def _gray(d: np.ndarray) -> np.ndarray:
    return np.clip(d * 3 * 127 + 128, 0, 255).astype(np.uint8)


def _plot(curves: list[tuple[np.ndarray, np.ndarray, tuple]], title: str, logx=False, logy=False, w=512, h=256):
    import cv2

    img = np.full((h, w, 3), 255, np.uint8)
    xs = [np.log10(x) if logx else x for x, _, _ in curves]
    ys = [np.log10(np.maximum(y, 1e-12)) if logy else y for _, y, _ in curves]
    x0, x1 = min(x.min() for x in xs), max(x.max() for x in xs)
    y0, y1 = min(y.min() for y in ys), max(y.max() for y in ys)
    for x, y, (_, _, color) in zip(xs, ys, curves):
        px = 30 + (x - x0) / (x1 - x0 + 1e-12) * (w - 40)
        py = h - 20 - (y - y0) / (y1 - y0 + 1e-12) * (h - 45)
        cv2.polylines(img, [np.stack([px, py], 1).astype(np.int32)], False, color, 2, cv2.LINE_AA)
    cv2.putText(img, title, (10, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "real", (w - 120, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (200, 60, 0), 1)
    cv2.putText(img, "procedural", (w - 80, 36), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 220), 1)
    return img


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/calibration")
    ap.add_argument("--data", default=str(DEFAULT_DATA))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    data = Path(args.data)
    if not (data / "subjects.tsv").exists():
        print(f"skipped: the FaceScape sample is not at {data} (it lives in the team's shared data, not in "
              "the repository); pass --data DIR")
        return 0
    import cv2

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    subjects = [line.split("\t") for line in (data / "subjects.tsv").read_text().splitlines()[1:] if line.strip()]
    real_maps, real_lines = {}, {}
    for sid, _, _ in subjects:
        for expr in KEY_EXPRESSIONS:
            p = data / sid / "dpmap" / f"{expr}.png"
            if p.exists():
                real_maps[(sid, expr)] = read_png16(p)
                real_lines[(sid, expr)] = read_line_map(data / sid / "mask_simp_v6" / f"{expr}.png")
    rng = np.random.default_rng(args.seed)
    proc_maps, proc_lines = {}, {}
    people = []
    for sid, _, age in subjects:
        ident = P.sample_identity(rng)
        people.append((ident, float(age)))
        for expr, e in KEY_EXPRESSIONS.items():
            proc_maps[(sid, expr)], proc_lines[(sid, expr)] = P.render(ident, e, float(age))
    regs = regions()
    real, proc = stats(real_maps, real_lines, regs), stats(proc_maps, proc_lines, regs)

    # timing (after warm-up; the first render of an identity builds its cached geometry)
    t0 = time.perf_counter()
    t_sample = []
    for _ in range(10):
        s = time.perf_counter()
        ident = P.sample_identity(rng)
        t_sample.append(time.perf_counter() - s)
        s = time.perf_counter()
        P.render(ident, P.random_expression(rng), 40)
        t_sample[-1] += time.perf_counter() - s
    times = []
    for k in range(100):
        ident, age = people[k % len(people)]
        s = time.perf_counter()
        P.render(ident, P.random_expression(rng), 16 + (k % 64))
        times.append(time.perf_counter() - s)
    timing = {"render_ms_median": 1000 * float(np.median(times)), "render_ms_p95": 1000 * float(np.quantile(times, 0.95)),
              "new_identity_first_render_ms": 1000 * float(np.median(t_sample))}
    del t0

    # suggested scalars
    excess = {}
    for r in regs:
        rr = np.mean([real["change"][e][r] for e in real["change"]])
        pp = np.mean([proc["change"][e][r] for e in proc["change"]])
        excess[r] = (rr, pp)
    suggest = {
        "amplitude_scale": real["neutral_std_median"] / proc["neutral_std_median"],
        "spectral_slope_delta": real["spectrum_slope"] - proc["spectrum_slope"],
        "line_density_ratio": {r: real["line_density"][r] / max(proc["line_density"][r], 1e-6) for r in regs},
        "expression_change_ratio": {r: excess[r][0] / max(excess[r][1], 1e-6) for r in regs},
    }
    result = {"real": real, "procedural": proc, "timing": timing, "suggest": suggest}
    (out / "calibration.json").write_text(json.dumps(result, indent=1))

    # table
    print(f"{'statistic':34s} {'real':>10s} {'procedural':>10s}")
    row = lambda name, a, b: print(f"{name:34s} {a:10.4f} {b:10.4f}")  # noqa: E731
    row("neutral std over face (median)", real["neutral_std_median"], proc["neutral_std_median"])
    for i, q in enumerate((1, 10, 50, 90, 99)):
        row(f"quantile {q}%", real["quantiles_1_10_50_90_99"][i], proc["quantiles_1_10_50_90_99"][i])
    row("kurtosis", real["kurtosis"], proc["kurtosis"])
    row("face fraction", real["face_fraction"], proc["face_fraction"])
    row("spectrum slope (k 8..90)", real["spectrum_slope"], proc["spectrum_slope"])
    for r in regs:
        row(f"line density {r}", real["line_density"][r], proc["line_density"][r])
    for r in regs:
        row(f"extract_lines density {r}", real["extracted_density"][r], proc["extracted_density"][r])
    print("\nmean |d_expr - d_neutral| per region (real / procedural)")
    print(f"{'expression':18s}" + "".join(f"{r:>16s}" for r in regs))
    for e in real["change"]:
        print(f"{e:18s}" + "".join(f"{real['change'][e][r]:7.3f}/{proc['change'][e][r]:<7.3f} " for r in regs))
    print(f"\nrender: median {timing['render_ms_median']:.2f} ms, p95 {timing['render_ms_p95']:.2f} ms per map; "
          f"new identity + first render {timing['new_identity_first_render_ms']:.1f} ms")
    print("suggested:", json.dumps({k: (round(v, 3) if isinstance(v, float) else {a: round(b, 2) for a, b in v.items()})
                                    for k, v in suggest.items()}))

    # picture: rows = shown expressions; columns = 3 real subjects | 3 procedural people; then plots
    sids = [s for s, _, _ in subjects][:3]
    tiles = []
    for expr in SHOW:
        tiles.append(np.hstack([_gray(real_maps[(s, expr)]) for s in sids]
                               + [np.full((256, 8), 255, np.uint8)] + [_gray(proc_maps[(s, expr)]) for s in sids]))
    grid = cv2.cvtColor(np.vstack(tiles), cv2.COLOR_GRAY2BGR)
    for i, expr in enumerate(SHOW):
        cv2.putText(grid, expr, (4, 256 * i + 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 200, 255), 1)
    cv2.putText(grid, "real (FaceScape)", (300, 250), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 200, 255), 1)
    cv2.putText(grid, "procedural", (1080, 250), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 200, 255), 1)
    lines_row = np.hstack([(real_lines[(s, "2_smile")] * 255).astype(np.uint8) for s in sids]
                          + [np.full((256, 8), 128, np.uint8)]
                          + [(proc_lines[(s, "2_smile")] * 255).astype(np.uint8) for s in sids])
    edges = np.array(real["hist_edges"])
    centres = 0.5 * (edges[1:] + edges[:-1])
    k = np.arange(1, 128)
    red, blue = (0, 0, 220), (200, 60, 0)
    plots = np.hstack([
        _plot([(centres, np.array(real["hist"]), blue), (centres, np.array(proc["hist"]), red)], "value histogram (log)", logy=True, w=772),
        _plot([(k, np.array(real["spectrum"]), blue), (k, np.array(proc["spectrum"]), red)], "radial power spectrum (log-log)", True, True, w=772)])
    picture = np.vstack([grid, cv2.cvtColor(lines_row, cv2.COLOR_GRAY2BGR), plots])
    cv2.imwrite(str(out / "comparison.png"), picture)
    print(f"wrote {out / 'comparison.png'} and {out / 'calibration.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
