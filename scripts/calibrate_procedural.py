"""Fit the procedural teacher to the FaceScape sample and measure how real it looks.

    python scripts/calibrate_procedural.py [--fit] [--out out/calibration] [--data DIR] [--lpips-weights F]

Measures (the teacher issue's definitions), on the 8 real subjects against FIT_IDENTITIES procedural
identities with fixed seeds at age 30:

- nearest-neighbour LPIPS: for each real neutral, the smallest LPIPS to a procedural neutral; beside it
  the smallest LPIPS to another real neutral;
- teacher change correlation: per subject and key expression, `evaluate.change_correlation` of the
  teacher's mean change over the identities (p - p0) against the real change; beside it the mean real
  change of the other subjects (leave one out).

`--fit` first refits the anatomy library (`procedural.anatomy_curves()`): least squares, per curve, of its
rest depth against the real mean neutral and of its depth change per key expression against the real mean
signed, smoothed change, given what the rest of the teacher contributes on average; the numbers go to
`semm_model/data/procedural_fit.py`, one per curve and key expression. No real pixels are stored.
Writes DIR/realism.json and DIR/realism.png (real mean change | teacher mean change per key expression;
real neutrals | their nearest procedural neutrals) and times `render`.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from semm_model.data import procedural as P  # noqa: E402
from semm_model.data.facescape import FaceScapeFolder  # noqa: E402
from semm_model.evaluate import (CHANGE_SIGMA, change_correlation, leave_one_out_change_correlation,  # noqa: E402
                                 smoothed_change)
from semm_model.vocabulary import KEY_EXPRESSIONS  # noqa: E402

SHARED = REPO.parent / "shared" / "data"
NEUTRAL = "1_neutral"
FIT_FILE = REPO / "semm_model" / "data" / "procedural_fit.py"
FIT_IDENTITIES = 24
FIT_AGE = 30.0
RIDGE = 1e-3


def fixed_identities(n: int = FIT_IDENTITIES) -> list:
    """The teacher's measured population: identities with seeds 1000, 1001, ..."""
    return [P.sample_identity(np.random.default_rng(1000 + i)) for i in range(n)]


def smooth(x: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.GaussianBlur(x.astype(np.float32), (0, 0), CHANGE_SIGMA)


def real_mean_change(real: dict, expression: str, subjects: list[str]) -> np.ndarray:
    """The subjects' mean signed, smoothed real change (expression - neutral) over each one's face."""
    return np.mean([smoothed_change(real[(s, expression)], real[(s, NEUTRAL)],
                                    (real[(s, expression)] != 0) & (real[(s, NEUTRAL)] != 0)) for s in subjects], 0)


def load_real(data: Path) -> dict:
    folder = FaceScapeFolder(data)
    return {(s, e): folder.displacement(s, e) for s in folder.subjects for e in KEY_EXPRESSIONS
            if e in folder.expressions(s)}


# ---------------------------------------------------------------------------------------------- fitting

def _ridge(basis: np.ndarray, target: np.ndarray, ridge: float = RIDGE) -> np.ndarray:
    """Least-squares weights of `basis` (n, pixels) for `target` (pixels,), with a small relative ridge."""
    gram = basis.astype(np.float64) @ basis.T
    return np.linalg.solve(gram + ridge * np.trace(gram) / len(gram) * np.eye(len(gram)), basis @ target)


def anatomy_bases() -> np.ndarray:
    """Every anatomy curve at unit depth, through the teacher's high-pass: (n, 256, 256) float32."""
    import cv2

    mask = P.face_mask()
    norm = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), P.HIGH_PASS_SIGMA) + 1e-6
    out = np.zeros((len(P.anatomy_curves()), 256, 256), np.float32)
    for i, (r0, c0, patch, _, _) in enumerate(P._anatomy_templates()):
        if patch.size:
            out[i, r0:r0 + patch.shape[0], c0:c0 + patch.shape[1]] = patch
        x = out[i] * mask
        out[i] = np.where(mask, x - cv2.GaussianBlur(x, (0, 0), P.HIGH_PASS_SIGMA) / norm, 0)
    return out


def fit_anatomy(real: dict, subjects: list[str] | None = None) -> dict:
    """Rest depths and key-expression responses of the anatomy library, fitted so the teacher's mean
    neutral and mean smoothed change per key expression match the real sample's, given what the rest of
    the teacher (wrinkle families, texture) already contributes on average."""
    subjects = sorted({s for s, _ in real}) if subjects is None else subjects
    names = list(KEY_EXPRESSIONS)
    people = fixed_identities()
    rest_of_teacher = np.mean([[P.render(p, KEY_EXPRESSIONS[e], FIT_AGE, anatomy=False)[0] for e in names]
                               for p in people], 0)
    bases = anatomy_bases()
    smooth_bases = np.stack([smooth(b) for b in bases])
    neutrals = np.stack([real[(s, NEUTRAL)] for s in subjects])
    face = (neutrals != 0).all(0) & P.face_mask()
    # rendered, the anatomy is ANATOMY_SHARPNESS x these depths (a person's features are sharper than the
    # sample mean): fit so that the teacher's mean is the sharpened real mean, the rest of the teacher included
    sharp = P.ANATOMY_SHARPNESS
    rest = _ridge(bases[:, face], (neutrals.mean(0) - rest_of_teacher[0] / sharp)[face])
    response = []
    for k, e in enumerate(names[1:], 1):
        real_change = real_mean_change(real, e, subjects)
        own = smooth(rest_of_teacher[k] - rest_of_teacher[0]) / sharp
        response.append(_ridge(smooth_bases[:, face], (real_change - own)[face]))
    return {"names": [n for n, *_ in P.anatomy_curves()], "expressions": names[1:], "rest": rest,
            "response": np.stack(response, 1), "rest_of_teacher": rest_of_teacher, "bases": bases}


def held_out_change_correlation(real: dict) -> dict:
    """The teacher change correlation when each subject is left out of the fit and scored on its own: what
    the fit knows about people it never saw (its in-sample figure can flatter). The teacher's mean change is
    linear in the channel responses (mean family gain = ANATOMY_SHARPNESS), so no re-rendering is needed."""
    subjects = sorted({s for s, _ in real})
    names = [e for e in KEY_EXPRESSIONS if e != NEUTRAL]
    scores = {e: [] for e in names}
    for s in subjects:
        fit = fit_anatomy(real, [t for t in subjects if t != s])
        own = fit["rest_of_teacher"]
        per_channel = P.channel_response(fit["response"], fit["expressions"])
        for k, e in enumerate(names):
            weights = per_channel @ KEY_EXPRESSIONS[e]
            change = own[k + 1] - own[0] + P.ANATOMY_SHARPNESS * np.tensordot(weights, fit["bases"], 1)
            n = real[(s, NEUTRAL)]
            scores[e].append(change_correlation(change, np.zeros_like(n), real[(s, e)], n))
    return {"held_out_change_correlation": float(np.mean([v for vs in scores.values() for v in vs])),
            "held_out_per_expression": {e: float(np.mean(v)) for e, v in scores.items()}}


def write_fit(path: Path, fit: dict) -> None:
    """procedural_fit.py: the fitted numbers as Python literals (one number per curve and key expression)."""
    def row(values, digits=4):
        return "(" + ", ".join(f"{v:.{digits}f}" for v in values) + ",)"

    lines = ['"""Numbers fitted by `scripts/calibrate_procedural.py --fit` to the FaceScape sample (8 subjects x',
             '20 key expressions): per curve of `procedural.anatomy_curves()`, its signed depth at rest and its',
             'depth change under each key expression, in model units. Generated; do not edit by hand."""',
             "", "# fmt: off",
             "ANATOMY_CURVES = (\n" + "".join(f"    {n!r},\n" for n in fit["names"]) + ")",
             "RESPONSE_EXPRESSIONS = (\n" + "".join(f"    {n!r},\n" for n in fit["expressions"]) + ")",
             "ANATOMY_REST = " + row(fit["rest"]),
             "ANATOMY_RESPONSE = (\n" + "".join(f"    {row(r)},\n" for r in fit["response"]) + ")",
             "# fmt: on", ""]
    path.write_text("\n".join(lines))


# ---------------------------------------------------------------------------------------------- measuring

def teacher_realism(real: dict, lpips) -> tuple[dict, dict]:
    """The issue's figures (JSON-ready) and the maps the picture needs."""
    subjects = sorted({s for s, _ in real})
    names = [e for e in KEY_EXPRESSIONS if e != NEUTRAL]
    people = fixed_identities()
    teacher = np.stack([[P.render(p, KEY_EXPRESSIONS[e], FIT_AGE)[0] for e in KEY_EXPRESSIONS] for p in people])
    mean_change = (teacher[:, 1:] - teacher[:, :1]).mean(0)
    neutrals = np.stack([real[(s, NEUTRAL)] for s in subjects])
    to_teacher = lpips.distance(np.repeat(neutrals, len(people), 0), np.tile(teacher[:, 0], (len(subjects), 1, 1)))
    to_teacher = np.asarray(to_teacher).reshape(len(subjects), len(people))
    n = len(subjects)
    to_real = np.asarray(lpips.distance(np.repeat(neutrals, n, 0), np.tile(neutrals, (n, 1, 1))))
    to_real = to_real.reshape(len(subjects), len(subjects)) + np.diag(np.full(len(subjects), np.inf))
    corr = {e: {} for e in names}
    for s in subjects:
        n = real[(s, NEUTRAL)]
        for k, e in enumerate(names):
            if (s, e) in real:
                corr[e][s] = change_correlation(mean_change[k], np.zeros_like(n), real[(s, e)], n)
    by_subject = leave_one_out_change_correlation(real, subjects)
    ref = {e: {s: by_subject[s][e] for s in subjects if e in by_subject[s]} for e in names}
    per_expression = {e: {"teacher": float(np.mean(list(corr[e].values()))),
                          "others_mean": float(np.mean(list(ref[e].values())))} for e in names}
    figures = {
        "nearest_lpips": float(to_teacher.min(1).mean()),
        "nearest_lpips_per_subject": dict(zip(subjects, to_teacher.min(1).round(4).tolist())),
        "nearest_real_lpips": float(to_real.min(1).mean()),
        "teacher_change_correlation": float(np.mean([v for e in names for v in corr[e].values()])),
        "others_mean_change_correlation": float(np.mean([v for e in names for v in ref[e].values()])),
        "per_expression": per_expression,
        "identities": len(people), "age": FIT_AGE,
    }
    real_mean = {e: real_mean_change(real, e, subjects) for e in names}
    pictures = {"real_mean_change": real_mean, "teacher_mean_change": dict(zip(names, map(smooth, mean_change))),
                "neutrals": neutrals, "nearest": teacher[to_teacher.argmin(1), 0]}
    return figures, pictures


def picture(path: Path, pictures: dict, old_age_map: np.ndarray) -> None:
    """Per key expression real | teacher mean change (grey = 0, +-0.04 full scale), then real neutrals over
    their nearest procedural neutrals, and one procedural face at 70."""
    import cv2

    def tile(x, scale, label):
        img = cv2.cvtColor(np.clip(128 + x * 127 / scale, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
        cv2.putText(img, label, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (0, 0, 255), 1, cv2.LINE_AA)
        return img

    pairs = [np.hstack([tile(pictures["real_mean_change"][e], 0.04, "real " + e),
                        tile(pictures["teacher_mean_change"][e], 0.04, "teacher")])
             for e in pictures["real_mean_change"]]
    pairs.append(np.hstack([tile(old_age_map, 0.25, "teacher age 70"), tile(np.zeros((256, 256)), 1, "")]))
    rows = [np.hstack(pairs[i:i + 4] + [np.zeros_like(pairs[0])] * (4 - len(pairs[i:i + 4])))
            for i in range(0, len(pairs), 4)]
    nn = np.vstack([np.hstack([tile(x, 0.25, "real neutral") for x in pictures["neutrals"]]),
                    np.hstack([tile(x, 0.25, "nearest procedural") for x in pictures["nearest"]])])
    width = max(rows[0].shape[1], nn.shape[1])
    pad = lambda im: np.pad(im, ((0, 0), (0, width - im.shape[1]), (0, 0)))  # noqa: E731
    cv2.imwrite(str(path), np.vstack([pad(r) for r in rows] + [pad(nn)]))


def render_timing(n: int = 100) -> dict:
    rng = np.random.default_rng(5)
    people = fixed_identities(4)
    for p in people:
        P.render(p, np.zeros(51, np.float32), 30)
    times = []
    for k in range(n):
        s = time.perf_counter()
        P.render(people[k % 4], P.random_expression(rng), 16 + (k % 60))
        times.append(time.perf_counter() - s)
    return {"render_ms_median": 1000 * float(np.median(times)), "render_ms_p95": 1000 * float(np.quantile(times, 0.95))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fit", action="store_true", help="refit the anatomy library into procedural_fit.py first")
    ap.add_argument("--held-out", action="store_true",
                    help="also score fits that left each subject out (8 fits, about 2 minutes)")
    ap.add_argument("--out", type=Path, default=Path("out/calibration"))
    ap.add_argument("--data", type=Path, default=SHARED / "facescape_sample")
    ap.add_argument("--lpips-weights", type=Path, default=SHARED / "lpips" / "lpips_alex_v0.1.npz")
    args = ap.parse_args(argv)
    if not (args.data / "subjects.tsv").exists() or not args.lpips_weights.exists():
        print(f"skipped: the FaceScape sample ({args.data}) or the LPIPS weights ({args.lpips_weights}) are "
              "missing (they live in the team's shared data, not in the repository); pass --data / --lpips-weights")
        return 0
    import torch

    from semm_model.lpips import LPIPS

    torch.set_num_threads(1)
    real = load_real(args.data)
    if args.fit:
        start = time.perf_counter()
        write_fit(FIT_FILE, fit_anatomy(real))
        P.anatomy_response.cache_clear()
        importlib.reload(importlib.import_module("semm_model.data.procedural_fit"))
        print(f"fitted {len(P.anatomy_curves())} anatomy curves in {time.perf_counter() - start:.1f} s -> {FIT_FILE}")
    figures, pictures = teacher_realism(real, LPIPS.from_npz(args.lpips_weights))
    figures["timing"] = render_timing()
    if args.held_out:
        figures.update(held_out_change_correlation(real))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "realism.json").write_text(json.dumps(figures, indent=1) + "\n")
    old = P.render(fixed_identities(1)[0], np.zeros(51, np.float32), 70)[0]
    picture(args.out / "realism.png", pictures, old)
    print(f"{'figure':44s} {'teacher':>8s} {'reference':>9s}")
    print(f"{'nearest-neighbour LPIPS (real neutral)':44s} {figures['nearest_lpips']:8.3f} "
          f"{figures['nearest_real_lpips']:9.3f}")
    print(f"{'change correlation (mean over 19 x subjects)':44s} {figures['teacher_change_correlation']:8.3f} "
          f"{figures['others_mean_change_correlation']:9.3f}")
    held = figures.get("held_out_per_expression", {})
    if held:
        print(f"{'  the same, each subject left out of the fit':44s} {figures['held_out_change_correlation']:8.3f}")
    for e, r in figures["per_expression"].items():
        print(f"  {e:42s} {r['teacher']:8.3f} {r['others_mean']:9.3f}" + (f" {held[e]:9.3f}" if held else ""))
    timing = figures["timing"]
    print(f"render: median {timing['render_ms_median']:.2f} ms, p95 {timing['render_ms_p95']:.2f} ms")
    print(f"wrote {args.out / 'realism.json'} and {args.out / 'realism.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
