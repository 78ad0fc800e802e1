"""Fit the procedural teacher to the FaceScape sample and measure how real it looks.

    python -m semm_model.training.calibrate_teacher [--fit] [--out out/calibration] [--data DIR] [--lpips-weights F]

Measures (the teacher issue's definitions), on the 8 real subjects against FIT_IDENTITIES procedural
identities with fixed seeds at age 30:

- nearest-neighbour LPIPS: for each real neutral, the smallest LPIPS to a procedural neutral; beside it
  the smallest LPIPS to another real neutral;
- teacher contrast correlation (`metrics.contrast_correlation`): per subject, the teacher's mean change
  over the identities at each key expression minus its mean over them, against the subject's real maps minus
  theirs; overall, on the feature band and on the skin, per expression; beside it the other subjects' real
  mean (leave one out), and with `--held-out` the teacher fitted without the subject;
- the old change correlation (p - p0 against target - neutral), kept as a label.

`--fit` first refits the anatomy library (`teacher.anatomy.anatomy_curves()`): least squares, per curve, of its
rest depth against the real mean neutral and of its depth change per key expression against the real mean
signed, smoothed change, given what the rest of the teacher contributes on average, skin first (see
`fit_anatomy`); the numbers go to
`semm_model/teacher/anatomy_fit.json`, one per curve and key expression. No real pixels are stored.
Writes DIR/realism.json and DIR/realism.png (real mean change | teacher mean change per key expression;
real neutrals | their nearest procedural neutrals) and times `render`.
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from pathlib import Path

import numpy as np

from ..maps.regions import BAND_PX, feature_band
from ..teacher import procedural as P
from ..teacher.anatomy import (ANATOMY_SHARPNESS, FIT_FILE, anatomy_curves, anatomy_fit, anatomy_response,
                              channel_response, residue_curves)
from ..teacher.expressions import random_expression
from ..teacher.sampling import sample_identity
from ..teacher.skin import face_mask
from ..vocabulary import KEY_EXPRESSIONS
from .metrics import (CHANGE_SIGMA, NEUTRAL, change_correlation, contrast_correlation, leave_one_out_change_correlation,
                      leave_one_out_contrast, smoothed_change)
from .facescape import FaceScapeFolder

SHARED = Path(__file__).resolve().parents[3] / "shared" / "data"  # the team's data beside a checkout
FIT_IDENTITIES = 24
FIT_AGE = 30.0
RIDGE = 1e-3
SKIN_FIT_MARGIN_PX = 8.0  # the skin layer is fitted this far from the features: their residue's high-pass
# halo reaches past the band, and fitted into the skin it would ring the eyes
SKIN_RIDGE = 0.1  # the skin basis (curves and overlapping pads) is fitted a little smoother


def fixed_identities(n: int = FIT_IDENTITIES) -> list:
    """The teacher's measured population: identities with seeds 1000, 1001, ..."""
    return [sample_identity(np.random.default_rng(1000 + i)) for i in range(n)]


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

class _Ridge:
    """Least-squares weights of a basis (n, pixels) for targets (pixels,), with a relative ridge; the basis's
    Gram matrix is factored once for all the targets fitted to it."""

    def __init__(self, basis: np.ndarray, ridge: float = RIDGE):
        self.basis = basis.astype(np.float64)
        gram = self.basis @ self.basis.T
        self.inverse = np.linalg.inv(gram + ridge * np.trace(gram) / len(gram) * np.eye(len(gram)))

    def __call__(self, target: np.ndarray) -> np.ndarray:
        return self.inverse @ (self.basis @ target)


@functools.lru_cache(maxsize=1)
def _teacher_parts() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The teacher without its anatomy, mean over the fixed identities per key expression; the anatomy bases,
    and the same smoothed (what every fit of the library needs, computed once)."""
    people = fixed_identities()
    rest_of_teacher = np.mean([[P.render(p, KEY_EXPRESSIONS[e], FIT_AGE, anatomy=False)[0] for e in KEY_EXPRESSIONS]
                               for p in people], 0)
    bases = P.anatomy_bases()
    return rest_of_teacher, bases, np.stack([smooth(b) for b in bases])


def fit_anatomy(real: dict, subjects: list[str] | None = None) -> dict:
    """Rest depths and key-expression responses of the anatomy library, fitted so the teacher's mean
    neutral and mean smoothed change per key expression match the real sample's, given what the rest of
    the teacher (wrinkle families, texture) already contributes on average.

    Skin first: the skin curves and tissue pads are fitted on the skin alone (the face SKIN_FIT_MARGIN_PX
    clear of the features), so the band's strong base-mesh residue cannot trade the skin away; the residue curves
    (`teacher.anatomy.residue_curves`) then fit what is left, over the whole face."""
    subjects = sorted({s for s, _ in real}) if subjects is None else subjects
    names = list(KEY_EXPRESSIONS)
    rest_of_teacher, bases, smooth_bases = _teacher_parts()
    neutrals = np.stack([real[(s, NEUTRAL)] for s in subjects])
    face = (neutrals != 0).all(0) & face_mask()
    skin = face & ~feature_band(SKIN_FIT_MARGIN_PX)
    residue = residue_curves()
    tissue = np.array([family == "tissue" for _, family, _, _ in anatomy_curves()])

    def two_layers(basis: np.ndarray):
        skin_basis = basis[~residue]  # taken apart once: each of the many fits below only multiplies
        on_skin, on_face = _Ridge(skin_basis[:, skin], SKIN_RIDGE), _Ridge(basis[residue][:, face])
        flat = skin_basis.reshape(len(skin_basis), -1)

        def fit(target: np.ndarray) -> np.ndarray:
            weights = np.zeros(len(basis))
            weights[~residue] = on_skin(target[skin])
            left = target - (weights[~residue].astype(np.float32) @ flat).reshape(target.shape)
            weights[residue] = on_face(left[face])
            return weights
        return fit

    # rendered, the anatomy is ANATOMY_SHARPNESS x these depths (a person's features are sharper than the
    # sample mean): fit so that the teacher's mean is the sharpened real mean, the rest of the teacher included
    sharp = ANATOMY_SHARPNESS
    rest = two_layers(bases)(neutrals.mean(0) - rest_of_teacher[0] / sharp)
    rest[tissue] = 0.0  # pads only move with expressions: at rest they would read as spots
    response, fit_change = [], two_layers(smooth_bases)
    for k, e in enumerate(names[1:], 1):
        real_change = real_mean_change(real, e, subjects)
        own = smooth(rest_of_teacher[k] - rest_of_teacher[0]) / sharp
        response.append(fit_change(real_change - own))
    return {"names": [n for n, *_ in anatomy_curves()], "expressions": names[1:], "rest": rest,
            "response": np.stack(response, 1), "rest_of_teacher": rest_of_teacher, "bases": bases}


def _summary(scores: dict) -> dict:
    """{subject: {region: [r per expression]}} -> {region: mean over subjects and expressions}."""
    return {k: float(np.mean([np.mean(v[k]) for v in scores.values()])) for k in ("overall", "feature_band", "skin")}


def _per_expression(scores: dict, names: list[str]) -> dict:
    return {e: {k: float(np.mean([v[k][i] for v in scores.values()])) for k in ("overall", "feature_band", "skin")}
            for i, e in enumerate(names)}


def held_out_contrast(real: dict) -> dict:
    """The teacher's contrast correlation when each subject is left out of the fit and scored on its own: what
    the fit knows about people it never saw (its in-sample figure flatters). The teacher's mean change is
    linear in the channel responses (mean family gain = ANATOMY_SHARPNESS), so no re-rendering is needed;
    beside it the leave-one-out real mean, and the old change correlation."""
    subjects = sorted({s for s, _ in real})
    names = [e for e in KEY_EXPRESSIONS if e != NEUTRAL]
    contrast, old = {}, []
    for s in subjects:
        fit = fit_anatomy(real, [t for t in subjects if t != s])
        own = fit["rest_of_teacher"]
        per_channel = channel_response(fit["response"], fit["expressions"])
        changes = np.stack([own[k + 1] - own[0] + ANATOMY_SHARPNESS
                            * np.tensordot(per_channel @ KEY_EXPRESSIONS[e], fit["bases"], 1)
                            for k, e in enumerate(names)])
        targets = np.stack([real[(s, e)] for e in names])
        contrast[s] = contrast_correlation(changes, targets)
        n = real[(s, NEUTRAL)]
        old += [change_correlation(c, np.zeros_like(n), y, n) for c, y in zip(changes, targets)]
    reference = leave_one_out_contrast(real, subjects, names)
    return {"held_out_contrast": _summary(contrast), "held_out_contrast_per_expression": _per_expression(contrast, names),
            "reference_contrast": _summary(reference),
            "reference_contrast_per_expression": _per_expression(reference, names),
            "held_out_change_correlation_old": float(np.mean(old))}


def held_out_model_contrast(real: dict, pairs: int = 400, identities: int = 80, log=print) -> dict:
    """The bundled model's contrast correlation on people it never saw: per subject, the anatomy refitted
    without them, a change model fitted to that teacher (`pairs` teacher pairs: fewer than the bundled
    model's 1,200, to keep 8 fits to minutes), and that model's frames from the subject's neutral at its key
    expressions, on FaceScape's topology (the residue layer at full strength); and the same with the change
    model's population part alone (its person parts off), which says whether they help on real faces."""
    from ..model import DetailModel
    from . import fit_change

    subjects = sorted({s for s, _ in real})
    names = [e for e in KEY_EXPRESSIONS if e != NEUTRAL]
    networks = DetailModel.load()
    numbers = anatomy_fit()  # the cached numbers, replaced per held-out fit and put back after
    saved = numbers["rest"], numbers["response"]
    scores, population_only = {}, {}
    try:
        for s in subjects:
            fit = fit_anatomy(real, [t for t in subjects if t != s])
            numbers["rest"], numbers["response"] = list(fit["rest"]), [list(r) for r in fit["response"]]
            anatomy_response.cache_clear()
            change = fit_change.fit(pairs, identities, log=None)
            targets = np.stack([real[(s, e)] for e in names])
            for out, c in ((scores, change), (population_only, change.population_only())):
                model = networks.with_change_model(c)
                code = model.encode(real[(s, NEUTRAL)], age=FIT_AGE)
                out[s] = contrast_correlation(np.stack([model.frame(code, KEY_EXPRESSIONS[e]) for e in names]), targets)
            if log:
                log(f"held-out model: subject {s}: {_summary({s: scores[s]})}, population part alone: "
                    f"{_summary({s: population_only[s]})}")
    finally:
        numbers["rest"], numbers["response"] = saved
        anatomy_response.cache_clear()
    return {"held_out_model_contrast": _summary(scores),
            "held_out_model_contrast_per_expression": _per_expression(scores, names),
            "held_out_population_contrast": _summary(population_only), "held_out_model_pairs": pairs}


def write_fit(path: Path, fit: dict) -> None:
    """anatomy_fit.json: the fitted numbers (one per curve and key expression), a curve a line."""
    about = ("Numbers fitted by `python -m semm_model.training.calibrate_teacher --fit` to the FaceScape sample "
             "(8 subjects x 20 key expressions): per curve of `anatomy.anatomy_curves()`, its signed depth at "
             "rest (`rest`) and its depth change under each key expression (`response`: a row per curve, a column "
             "per `expressions`), in model units. Generated; do not edit by hand.")

    def block(rows) -> str:
        return "[\n" + ",\n".join(f"    {r}" for r in rows) + "\n  ]"

    def numbers(values) -> str:
        return ", ".join(f"{v:.4f}" for v in values)

    rest = [numbers(fit["rest"][k:k + 19]) for k in range(0, len(fit["rest"]), 19)]
    path.write_text(f'{{\n  "about": {json.dumps(about)},\n'
                    f'  "curves": {block(json.dumps(n) for n in fit["names"])},\n'
                    f'  "expressions": {json.dumps(fit["expressions"])},\n'
                    f'  "rest": {block(rest)},\n'
                    f'  "response": {block(f"[{numbers(r)}]" for r in fit["response"])}\n}}\n')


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
    contrast = {s: contrast_correlation(mean_change, np.stack([real[(s, e)] for e in names])) for s in subjects}
    reference = leave_one_out_contrast(real, subjects, names)
    figures = {
        "teacher_contrast": _summary(contrast), "teacher_contrast_per_expression": _per_expression(contrast, names),
        "reference_contrast": _summary(reference),
        "reference_contrast_per_expression": _per_expression(reference, names),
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
        P.render(people[k % 4], random_expression(rng), 16 + (k % 60))
        times.append(time.perf_counter() - s)
    return {"render_ms_median": 1000 * float(np.median(times)), "render_ms_p95": 1000 * float(np.quantile(times, 0.95))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m semm_model.training.calibrate_teacher",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--fit", action="store_true", help="refit the anatomy library into anatomy_fit.json first")
    ap.add_argument("--held-out", action="store_true",
                    help="also score teacher fits that left each subject out (8 fits, about a minute)")
    ap.add_argument("--held-out-model", action="store_true",
                    help="also score the model with each subject left out of the teacher it is fitted to "
                         "(8 change-model fits, about 15 minutes)")
    ap.add_argument("--out", type=Path, default=Path("out/calibration"))
    ap.add_argument("--data", type=Path, default=SHARED / "facescape_sample")
    ap.add_argument("--lpips-weights", type=Path, default=SHARED / "lpips" / "lpips_alex_v0.1.npz")
    args = ap.parse_args(argv)
    if not (args.data / "subjects.tsv").exists() or not args.lpips_weights.exists():
        print(f"skipped: the FaceScape sample ({args.data}) or the LPIPS weights ({args.lpips_weights}) are "
              "missing (they live in the team's shared data, not in the repository); pass --data / --lpips-weights")
        return 0
    import torch

    from .lpips import LPIPS

    torch.set_num_threads(1)
    real = load_real(args.data)
    if args.fit:
        start = time.perf_counter()
        write_fit(FIT_FILE, fit_anatomy(real))
        anatomy_fit.cache_clear()
        anatomy_response.cache_clear()
        print(f"fitted {len(anatomy_curves())} anatomy curves in {time.perf_counter() - start:.1f} s -> {FIT_FILE}")
    figures, pictures = teacher_realism(real, LPIPS.from_npz(args.lpips_weights))
    figures["timing"] = render_timing()
    if args.held_out:
        figures.update(held_out_contrast(real))
    if args.held_out_model:
        figures.update(held_out_model_contrast(real))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "realism.json").write_text(json.dumps(figures, indent=1) + "\n")
    old = P.render(fixed_identities(1)[0], np.zeros(51, np.float32), 70)[0]
    picture(args.out / "realism.png", pictures, old)
    held = "held_out_contrast" in figures
    print(f"contrast correlation (mean over 19 key expressions x {len(set(s for s, _ in real))} subjects); "
          "teacher in sample" + (", teacher with the subject left out of the fit" if held else "")
          + ", the other subjects' real mean")
    rows = [("all", figures["teacher_contrast"], figures.get("held_out_contrast"), figures["reference_contrast"])]
    rows += [(e, r, figures.get("held_out_contrast_per_expression", {}).get(e),
              figures["reference_contrast_per_expression"][e]) for e, r in figures["teacher_contrast_per_expression"].items()]
    print(f"  {'':22s}" + "".join(f"{region:>27s}" for region in ("overall", "feature band", "skin")))
    for name, teacher, held_out, reference in rows:
        cells = [f"{teacher[k]:7.3f} {held_out[k] if held_out else float('nan'):7.3f} {reference[k]:7.3f}     "
                 for k in ("overall", "feature_band", "skin")]
        print(f"  {name:22s}" + "".join(f"{c:>27s}" for c in cells))
    if "held_out_model_contrast" in figures:
        m = figures["held_out_model_contrast"]
        print(f"  {'model, subject held out':22s}" + "".join(f"{m[k]:7.3f}{'':20s}" for k in ("overall", "feature_band", "skin")))
    print(f"{'nearest-neighbour LPIPS (a guard, not a target)':48s} {figures['nearest_lpips']:8.3f} "
          f"{figures['nearest_real_lpips']:9.3f}")
    print(f"{'change correlation (old measure)':48s} {figures['teacher_change_correlation']:8.3f} "
          f"{figures['others_mean_change_correlation']:9.3f}")
    timing = figures["timing"]
    print(f"render: median {timing['render_ms_median']:.2f} ms, p95 {timing['render_ms_p95']:.2f} ms")
    print(f"wrote {args.out / 'realism.json'} and {args.out / 'realism.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
