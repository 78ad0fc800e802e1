"""Evaluate a detail model on a FaceScape-format folder: the paper's metrics, beside the static-copy baseline.

Here the per-subject loop and the command line; the metrics are `metrics`, the table and the grid `reports`.

    python -m semm_model.training.evaluate --data DIR [--ids A,B] [--model PATH | random:small] \\
        --lpips-weights lpips_alex_v0.1.npz [--json OUT] [--out DIR] [--quick] [--threads N]

Per subject and overall:

- contrast correlation (the measure to read): from the neutral's code, the model's frames at the 19 other
  key expressions, each minus their mean, against the real maps each minus theirs (`contrast_correlation`);
  overall, on the feature band (FaceScape's base-mesh residue at the lids, lips and nostrils) and on the
  skin, per expression, beside the leave-one-out reference (the other subjects' mean contrast);
- reconstruction: encode each map with its line mask, decode; LPIPS and L1;
- expression editing (expression only, T_age is not applied): from `1_neutral` to each other key expression,
  and all-to-all (every expression to every other, 20 x 19 per subject; `--quick` skips it), against the
  real map; the static-copy baseline (the input map as the prediction) beside every figure; the change
  correlation, the old measure (`change_correlation`: signed, smoothed changes, the model's change measured from its own map
  at the input's expression, so forgetting the input earns nothing), overall and per expression, beside
  the leave-one-out reference: the mean real change of the other subjects scored the same way;
- age: encode neutral, edit to 20, 30, ..., 70 years; the wrinkle energy (mean squared high-pass
  displacement) must rise at every step (`age_monotonic`);
- structure: the neutral line map with one synthetic cheek stroke added and one line component removed;
  encode with the edited lines, `generate`, and score the lines of the output (extracted from the
  displacement, and read from the distance-field channel) against the edited map at 2 px (`line_f1`,
  `line_f1_distance_field`; `line_f1_static` scores the input's own lines, the copy baseline).

Conventions: L1 is the mean absolute difference in model units over the face region, the pixels where the
real (target) map is non-zero (the scan's coverage; about 82 % of the frame); the change correlation uses
the pixels where both the input and the target are non-zero. LPIPS is `semm_model.training.lpips` on the whole map (clamped model units, grey to RGB).
Figures are means over maps (pairs) per subject, and means over subjects overall. Exit code 2 with a
one-line reason for a missing data folder, weights file or model.

Cost: the full run on the 8-subject sample with the `small` config takes about 4 minutes on one CPU thread
(all-to-all is nearly all of it; `--quick` about 30 s). On a machine that other jobs keep busy, `--threads 1`
is many times faster than torch's default thread count.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch
from scipy import ndimage
from tqdm import tqdm

from ..maps.distance_field import LINE_VALUE, TRUNCATION
from ..errors import SEMMError
from ..maps.image_ops import distance_to, gaussian_blur
from ..landmarks import LANDMARKS_RC
from ..model import DetailModel
from ..maps.regions import BAND_PX, cheeks_and_chin, feature_band, skin_ring
from ..teacher import procedural as P
from ..teacher.sampling import sample_identity
from ..vocabulary import KEY_EXPRESSIONS, key_expression
from ..maps.wrinkle_lines import extract_lines, line_scores
from .facescape import FaceScapeFolder
from .lpips import LPIPS
from .metrics import (CHANGE_SIGMA, CONTRAST_REGIONS, NEUTRAL, change_correlation, contrast_correlation, finite_mean,
                      l1, leave_one_out_change_correlation, leave_one_out_contrast, wrinkle_energy)
from .reports import json_ready, markdown_table, write_grid

AGES = (20, 30, 40, 50, 60, 70)
GRID_EXPRESSIONS = ("2_smile", "4_anger", "19_brow_raiser")
LINE_TOLERANCE = 2.0
SUMMARY_KEYS = (
    "recon_lpips", "recon_l1",
    "edit_lpips_from_neutral", "edit_l1_from_neutral", "static_lpips_from_neutral", "static_l1_from_neutral",
    "edit_lpips_all", "edit_l1_all", "static_lpips_all", "static_l1_all",
    *(f"{kind}contrast_{region}" for region in CONTRAST_REGIONS for kind in ("", "reference_")),
    "change_correlation", "reference_change_correlation", "change_correlation_all",
    "age_monotonic", "line_f1", "line_f1_distance_field", "line_f1_static", "added_line_recall",
    "removed_line_residual",
)


# ---------------------------------------------------------------------------------------------- structure

def _feature_region(shape: tuple[int, int], pad: int = 4) -> np.ndarray:
    """Boxes around the eyes, the nostrils and the lips (landmarks 36-47, 31-35, 48-59), padded."""

    region = np.zeros(shape, bool)
    for group in ((36, 42), (42, 48), (31, 36), (48, 60)):
        pts = LANDMARKS_RC[group[0]:group[1]]
        (r0, c0), (r1, c1) = pts.min(0).astype(int) - pad, pts.max(0).astype(int) + pad + 1
        region[max(r0, 0):r1, max(c0, 0):c1] = True
    return region


def _stroke_centre(lines: np.ndarray, face: np.ndarray) -> tuple[int, int]:
    """The cheek pixel farthest from existing lines (both cheeks searched; inside the face)."""

    box = np.zeros_like(face)
    r0, r1 = int(LANDMARKS_RC[31, 0]) - 25, int(LANDMARKS_RC[48, 0]) - 5  # subject's right cheek, image left
    box[r0:r1, int(LANDMARKS_RC[2, 1]) + 15:int(LANDMARKS_RC[48, 1]) - 5] = True
    r0, r1 = int(LANDMARKS_RC[35, 0]) - 25, int(LANDMARKS_RC[54, 0]) - 5  # left cheek, image right
    box[r0:r1, int(LANDMARKS_RC[54, 1]) + 5:int(LANDMARKS_RC[13, 1]) - 15] = True
    inner = ndimage.binary_erosion(face, iterations=16)
    far = ndimage.distance_transform_edt(~lines) if lines.any() else np.full(face.shape, 1e3)
    score = np.where(box & inner, far, -1)
    r, c = np.unravel_index(np.argmax(score), score.shape)
    return int(r), int(c)


def edit_line_map(lines: np.ndarray, face: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A structure edit of a line map: (edited lines, the added stroke, the removed component).

    Adds a 3 px wide curved stroke about 30 px long (the masks' own width) in the cheek where no line is
    near, and removes the largest 8-connected line component that lies inside the face (at least 16 px from
    the scan's border, so not the hairline) and mostly (70 %) outside the eye, nostril and lip contours,
    so a wrinkle rather than a facial feature's outline.
    """

    r, c = _stroke_centre(lines, face)
    t = np.linspace(0, 1, 32)[:, None]
    p0, p1, p2 = np.array([c - 12, r - 8]), np.array([c + 8, r - 6]), np.array([c + 10, r + 12])
    curve = ((1 - t) ** 2 * p0 + 2 * (1 - t) * t * p1 + t ** 2 * p2).round().astype(np.int32)
    canvas = np.zeros(lines.shape, np.uint8)
    cv2.polylines(canvas, [curve[:, None]], False, 1, thickness=3)
    added = (canvas > 0) & face & ~lines
    inner = ndimage.binary_erosion(face, iterations=16)
    labels, count = ndimage.label(lines, structure=np.ones((3, 3), bool))
    removed = np.zeros_like(lines)
    if count:
        sizes = np.bincount(labels.ravel(), minlength=count + 1)
        in_features = np.bincount(labels[_feature_region(lines.shape)].ravel(), minlength=count + 1)
        sizes[in_features > 0.3 * sizes] = 0
        sizes[np.unique(labels[lines & ~inner])] = 0
        sizes[0] = 0
        if sizes.max() > 0:
            removed = labels == int(np.argmax(sizes))
    return (lines & ~removed) | added, added, removed


def _near(pixels: np.ndarray, lines: np.ndarray, tolerance: float = LINE_TOLERANCE) -> float | None:
    """Fraction of `pixels` within `tolerance` of a line pixel."""

    if not pixels.any():
        return None
    if not lines.any():
        return 0.0
    return float((ndimage.distance_transform_edt(~lines)[pixels] <= tolerance).mean())


def structure_scores(model, displacement: np.ndarray, lines: np.ndarray) -> tuple[dict, dict]:
    """Line F1 of the output against an edited line map (see `edit_line_map`); also the pictures."""

    face = displacement != 0
    edited, added, removed = edit_line_map(lines, face)
    code = model.encode_line_edit(displacement, lines, edited)
    field, out = model.generate(code)[0], model.frame(code)
    half_pixel = 0.5 / 256 / TRUNCATION / 10  # half a pixel in distance-field units: lines within it count
    from_field = (field <= LINE_VALUE + half_pixel) & face
    from_map = extract_lines(out, roi=face)
    static = extract_lines(displacement, roi=face)
    return {
        "line_f1": line_scores(from_map, edited, LINE_TOLERANCE)["f1"],
        "line_f1_distance_field": line_scores(from_field, edited, LINE_TOLERANCE)["f1"],
        "line_f1_static": line_scores(static, edited, LINE_TOLERANCE)["f1"],
        "added_line_recall": _near(added, from_map),
        "removed_line_residual": _near(removed, from_map),
    }, {"edited_lines": edited, "output": out, "output_lines": from_map}


# ---------------------------------------------------------------------------------------------- evaluation

def _pairs_lpips(lpips, pred_feats, target_feats, targets: list[int]) -> np.ndarray:

    with torch.inference_mode():
        idx = torch.as_tensor(targets)
        return lpips.compare(pred_feats, [f[idx] for f in target_feats]).numpy()


def evaluate_subject(model, lpips, data: FaceScapeFolder, subject: str, all_to_all: bool = True,
                     progress=None) -> tuple[dict, list[tuple[str, np.ndarray]]]:
    """All figures for one subject, and its row of the picture grid (label, map) tiles."""
    names = data.expressions(subject)
    maps = np.stack([data.displacement(subject, e) for e in names])
    lines = [data.lines(subject, e) for e in names]
    target_feats = lpips.embed(maps)
    codes = [model.encode(d, lines=l) for d, l in zip(maps, lines)]
    recon = np.stack([model.decode(c) for c in codes])
    res: dict = {"expressions": len(names)}
    res["recon_lpips"] = float(_pairs_lpips(lpips, lpips.embed(recon), target_feats, list(range(len(names)))).mean())
    res["recon_l1"] = float(np.mean([l1(p, t) for p, t in zip(recon, maps)]))
    if progress is not None:
        progress.update(1)

    n = names.index(NEUTRAL) if NEUTRAL in names else None
    sources = range(len(names)) if all_to_all else ([] if n is None else [n])
    rows, previews = [], {}
    for i in sources:
        js = [j for j in range(len(names)) if j != i]
        own = model.frame(codes[i], expression=key_expression(names[i]))  # p0: same code, own expression
        preds = np.stack([model.frame(codes[i], expression=key_expression(names[j])) for j in js])
        edit = _pairs_lpips(lpips, lpips.embed(preds), target_feats, js)
        static = _pairs_lpips(lpips, [f[[i] * len(js)] for f in target_feats], target_feats, js)
        for k, j in enumerate(js):
            rows.append({"source": names[i], "target": names[j], "edit_lpips": float(edit[k]),
                         "static_lpips": float(static[k]), "edit_l1": l1(preds[k], maps[j]),
                         "static_l1": l1(maps[i], maps[j]),
                         "change_correlation": change_correlation(preds[k], own, maps[j], maps[i])})
            if i == n and names[j] in GRID_EXPRESSIONS:
                previews[names[j]] = (preds[k], maps[j])
        if progress is not None:
            progress.update(1)

    def summary(selected: list[dict], suffix: str) -> None:
        for key in ("edit_lpips", "edit_l1", "static_lpips", "static_l1"):
            res[f"{key}_{suffix}"] = finite_mean(r[key] for r in selected)
        res["change_correlation" + ("" if suffix == "from_neutral" else "_all")] = finite_mean(
            r["change_correlation"] for r in selected)

    from_neutral = [r for r in rows if r["source"] == NEUTRAL]
    summary(from_neutral, "from_neutral")
    summary(rows if all_to_all else [], "all")
    res["per_expression_from_neutral"] = {r["target"]: {k: r[k] for k in ("edit_lpips", "static_lpips", "edit_l1",
                                                                          "static_l1", "change_correlation")}
                                          for r in from_neutral}
    tiles: list[tuple[str, np.ndarray]] = []
    if n is not None:
        res.update(subject_contrast(model, codes[n], names, maps))
        neutral = maps[n]
        energies = [wrinkle_energy(model.frame(codes[n], age=a), neutral != 0) for a in AGES]
        res["age_energy"] = dict(zip(map(str, AGES), energies))
        res["age_monotonic"] = bool(np.all(np.diff(energies) > 0))
        scores, _ = structure_scores(model, neutral, lines[n])
        res.update(scores)
        tiles.append((f"{subject} {NEUTRAL}", neutral))
        for name in GRID_EXPRESSIONS:
            if name in previews:
                tiles += [(f"pred {name}", previews[name][0]), (f"real {name}", previews[name][1])]
    else:
        res["age_monotonic"] = None
    if progress is not None:
        progress.update(1)
    return res, tiles


def subject_contrast(model, code, names: list[str], maps: np.ndarray) -> dict:
    """The contrast correlation of the model's frames from one subject's neutral `code` at its key expressions
    against the subject's real maps: per region, overall and per expression."""
    keys = [i for i, e in enumerate(names) if e != NEUTRAL and e in KEY_EXPRESSIONS]
    if len(keys) < 2:
        return {}
    frames = np.stack([model.frame(code, expression=key_expression(names[i])) for i in keys])
    scores = contrast_correlation(frames, maps[keys])
    out = {f"contrast_{region}": finite_mean(values) for region, values in scores.items()}
    out["per_expression_contrast"] = {names[i]: {region: scores[region][k] for region in scores}
                                      for k, i in enumerate(keys)}
    return out


def reference_contrast(data: FaceScapeFolder, ids: list[str]) -> dict[str, dict[str, list[float]]]:
    """`leave_one_out_contrast` over the key expressions every subject has (needs two subjects or more)."""
    names = [e for e in KEY_EXPRESSIONS if e != NEUTRAL and all(e in data.expressions(s) for s in ids)]
    if len(ids) < 2 or len(names) < 2:
        return {}
    maps = {(s, e): data.displacement(s, e) for s in ids for e in names}
    return {s: dict(r, expressions=names) for s, r in leave_one_out_contrast(maps, ids, names).items()}


def look_figures(model, code, expression="2_smile", features: float = 0.0) -> dict:
    """What an animator sees, as numbers, for a code made from a map (256 px, model units), with the change's
    base-mesh residue layer at `features` (0: a mesh that is not FaceScape's, as the rig sets it up):

    - `band_detail`: high-pass detail (map minus its Gaussian sigma 4 px, mean |.|) in the feature polygons
      dilated 4 px, over that of the skin 4-14 px around them (residue of a base mesh reads above 1);
    - `lip_change`: mean |change| of `expression` in the outer-lip polygon dilated 4 px, over that of the skin
      4-14 px around it;
    - `edge`: mean |map| in the outer 3 px of the map's region over that more than 12 px inside;
    - `roughness`, `change_roughness`: std of the map (and of the change) minus its Gaussian sigma 1 px on the
      cheeks and chin: gravel at 256 px."""
    d = code.displacement
    face = d != 0
    change = model.change(code, key_expression(expression) if isinstance(expression, str) else expression,
                          features=features)
    hp = d - gaussian_blur(d, 4.0)
    lips, near_lips = feature_band(4.0, ("lips",)) & face, skin_ring(4.0, 14.0, ("lips",)) & face
    inside = distance_to(~np.pad(face, 1))[1:-1, 1:-1]
    cheeks = cheeks_and_chin() & face
    fine = lambda x: float((x - gaussian_blur(x, 1.0))[cheeks].std())  # noqa: E731
    ratio = lambda x, a, b: float(np.abs(x[a]).mean() / max(np.abs(x[b]).mean(), 1e-12))  # noqa: E731
    return {"band_detail": ratio(hp, feature_band(4.0) & face, skin_ring(4.0, 14.0) & face),
            "lip_change": ratio(change, lips, near_lips),
            "edge": ratio(d, face & (inside <= 3.5), face & (inside > 12)),
            "roughness": fine(d), "change_roughness": fine(change)}


PROCEDURAL_SEED = 90_000  # unseen procedural identities: seeds no training or fit uses


def procedural_change_correlation(model, identities: int = 12, age: float = 30.0) -> dict:
    """On unseen procedural identities at `age`, on the skin layer (the base-mesh residue off, in the teacher
    and the frames): the change correlation of the model's frames against the teacher's exact change per key
    expression, and the same with the population part alone (the change model's person parts zeroed) where
    the model has a change model. (The teacher's change is exact, so the old measure is sound here.)"""

    variants = {"procedural_change_correlation": model}
    if model.change_model is not None:
        variants["procedural_population_change_correlation"] = model.with_change_model(
            model.change_model.population_only())
    scores: dict[str, list[float]] = {k: [] for k in variants}
    zero = np.zeros(51, np.float32)
    for i in range(identities):
        person = sample_identity(np.random.default_rng(PROCEDURAL_SEED + i))
        neutral, lines = P.render(person, zero, age, features=0.0)
        code = model.encode(neutral, lines=P.lifetime_lines(person, age, now=lines), age=age)  # as a generated face
        rest = {key: m.frame(code, zero, age, features=0.0) for key, m in variants.items()}
        for name, e in KEY_EXPRESSIONS.items():
            if name == NEUTRAL:
                continue
            target = P.render(person, e, age, features=0.0)[0]
            for key, m in variants.items():
                scores[key].append(change_correlation(m.frame(code, e, age, features=0.0), rest[key], target,
                                                      neutral))
    return {k: float(np.mean(v)) for k, v in scores.items()}


def reference_change_correlation(data: FaceScapeFolder, ids: list[str]) -> dict[str, dict[str, float]]:
    """Per subject and key expression: the change correlation of the mean real change of the *other*
    subjects (what knowing only "where this expression changes faces" scores); needs two subjects or more."""
    maps = {(s, e): data.displacement(s, e) for s in ids for e in data.expressions(s)}
    return leave_one_out_change_correlation(maps, ids)


def evaluate(model, lpips, data: FaceScapeFolder, ids: list[str] | None = None, all_to_all: bool = True,
             show_progress: bool = True) -> tuple[dict, list[list[tuple[str, np.ndarray]]]]:
    """Every figure per subject and overall (JSON-ready), and the picture grid's rows."""

    ids = data.subjects if ids is None else ids
    steps = sum(2 + (len(data.expressions(s)) if all_to_all else 1) for s in ids)
    per_subject, grid = {}, []
    start = time.perf_counter()
    with tqdm(total=steps, desc="evaluate", unit="step", file=sys.stderr, disable=not show_progress) as bar:
        for s in ids:
            bar.set_postfix_str(f"subject {s}")
            per_subject[s], tiles = evaluate_subject(model, lpips, data, s, all_to_all, bar)
            grid.append(tiles)
    for s, scores in reference_contrast(data, ids).items():
        names = scores.pop("expressions")
        for region, values in scores.items():
            per_subject[s][f"reference_contrast_{region}"] = finite_mean(values)
            for name, v in zip(names, values):
                per_subject[s].setdefault("per_expression_contrast", {}).setdefault(name, {})[
                    f"reference_{region}"] = v
    reference = reference_change_correlation(data, ids)
    for s in ids:
        per_subject[s]["reference_change_correlation"] = finite_mean(reference[s].values())
        for name, r in reference[s].items():
            per_subject[s]["per_expression_from_neutral"].setdefault(name, {})["reference_change_correlation"] = r
    overall: dict = {}
    for key in SUMMARY_KEYS:
        values = [r.get(key) for r in per_subject.values()]
        overall[key] = finite_mean([float(v) for v in values if v is not None])
    overall.update({
        "subjects": list(ids), "all_to_all": all_to_all, "seconds": round(time.perf_counter() - start, 1),
        "conventions": {
            "lpips": "LPIPS v0.1 AlexNet on the displacement in model units, clamped to [-1, 1], grey to RGB",
            "l1": "mean |prediction - target| in model units over pixels where the real target map != 0",
            "editing": "expression only (T_exp); age unchanged (T_age not applied)",
            "static": "the input map itself as the prediction",
            "contrast": f"contrast correlation: per subject, each key expression's map minus the mean of its "
                        f"{len(KEY_EXPRESSIONS) - 1} key expressions, real against the model's frames from the "
                        f"neutral's code (minus their mean); gauss({CHANGE_SIGMA:g} px), Pearson r over the pixels "
                        "non-zero in every real map, mean over expressions and subjects; overall, on the feature "
                        f"band (iBUG eye, outer-lip and lower-nose polygons dilated {BAND_PX:g} px: FaceScape's "
                        "base-mesh residue) and on the skin (the rest); reference_contrast_*: the other subjects' "
                        "mean contrast as the prediction (leave one out)",
            "change_correlation": f"the old measure (the neutral scan's noise is in every target - input): "
                                  f"Pearson r over the face of gauss({CHANGE_SIGMA:g} px) of the real change "
                                  "(target - input) and of the model's change (its map for the target "
                                  "expression minus its map at the input's expression, one code); "
                                  "reference_change_correlation scores the mean real change of the other "
                                  "subjects as the prediction (leave one out)",
            "age_monotonic": f"fraction of subjects whose wrinkle energy rises at every step of ages {list(AGES)}",
            "line_f1": f"F1 at {LINE_TOLERANCE:g} px of lines extracted from the output displacement against "
                       "the edited line map (one cheek stroke added, one component removed)",
        },
        "per_subject": per_subject,
    })
    return overall, grid


# ---------------------------------------------------------------------------------------------- command line

def load_model(spec: str | None):
    """`None` -> the bundled default; `random:CONFIG` -> an untrained model; anything else is a path."""

    if spec is None:
        return DetailModel.load()
    if spec.startswith("random:"):
        return DetailModel.random(spec.split(":", 1)[1] or "small", seed=0)
    return DetailModel.load(spec)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m semm_model.training.evaluate",
                                     description="Evaluate a SEMM detail model on a FaceScape-format folder.")
    parser.add_argument("--data", type=Path, required=True, help="folder with ID/dpmap, ID/mask_simp_v6, subjects.tsv")
    parser.add_argument("--ids", help="comma-separated subject ids (default: all)")
    parser.add_argument("--model", help="model file; default the bundled model; random:small for an untrained one")
    parser.add_argument("--lpips-weights", type=Path, required=True, help="lpips_alex_v0.1.npz")
    parser.add_argument("--json", type=Path, metavar="OUT", help="write every figure to this JSON file")
    parser.add_argument("--out", type=Path, metavar="DIR", help="write evaluation.md and grid.png here")
    parser.add_argument("--quick", action="store_true", help="skip the all-to-all editing (from neutral only)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    parser.add_argument("--procedural", type=int, default=12, metavar="N",
                        help="also score changes on N unseen procedural identities against the teacher (0: skip)")
    parser.add_argument("--threads", type=int, metavar="N",
                        help="torch CPU threads (default torch's choice; 1 is far faster on a busy machine)")
    args = parser.parse_args(argv)

    threads = torch.get_num_threads()
    if args.threads:
        torch.set_num_threads(max(1, args.threads))
    try:

        data = FaceScapeFolder(args.data)
        ids = None
        if args.ids:
            ids = [s.strip() for s in args.ids.split(",") if s.strip()]
            unknown = [s for s in ids if s not in data.subjects]
            if unknown:
                raise SEMMError(f"unknown subject ids {', '.join(unknown)}; {args.data} has {', '.join(data.subjects)}")
        lpips = LPIPS.from_npz(args.lpips_weights)
        model = load_model(args.model)
        result, grid = evaluate(model, lpips, data, ids, all_to_all=not args.quick, show_progress=not args.no_progress)
        if args.procedural > 0:
            result.update(procedural_change_correlation(model, args.procedural))
        result["model"] = args.model or "bundled default"
        result = json_ready(result)
        table = markdown_table(result)
        print(table, end="")
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(result, indent=1) + "\n")
        if args.out:
            args.out.mkdir(parents=True, exist_ok=True)
            (args.out / "evaluation.md").write_text(f"# SEMM evaluation: {result['model']} on {args.data}\n\n{table}")
            write_grid(args.out / "grid.png", grid)
    except (SEMMError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    finally:
        torch.set_num_threads(threads)
    return 0


if __name__ == "__main__":
    sys.exit(main())
