"""The anatomy library every procedural face shares: landmark-anchored curves and tissue pads whose depths
and expression responses are fitted to the real sample (`anatomy_fit.json`)."""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np

from ..key_names import channel_index
from ..landmarks import LANDMARKS_RC
from ..vocabulary import CHANNELS, KEY_EXPRESSIONS
from .constants import MID_COL, landmark as _L
from .drives import UPPER_FACE_CHANNELS
from .elements import Element, arc, bezier, build_template, mirror

FIT_FILE = Path(__file__).with_name("anatomy_fit.json")  # anatomy_fit(): generated, do not edit


# ---- anatomy: landmark-anchored curves whose depths and expression responses are fitted -------------------
# The eyes, brows, nose, lips and the main folds of every face are a fixed library of curves: each base curve
# (from the canonical landmarks) is copied at ANATOMY_OFFSETS px along its normal and at ANATOMY_WIDTHS valley
# widths. `anatomy_fit.json` holds, per copy, its signed depth at rest and its depth change under each key
# expression, fitted by least squares so the teacher's mean neutral and its mean change per key expression
# match the real sample's (signed, smoothed); channel responses follow from the key-expression table.

ANATOMY_OFFSETS = (-6.0, -3.0, 0.0, 3.0, 6.0)
ANATOMY_WIDTHS = (1.2, 2.5)
ANATOMY_LINE_DEPTH = 0.08  # a centreline pixel of the anatomy layer this deep (or more) counts as a line
ANATOMY_GAIN_SIGMA = 0.25  # per person and family, lognormal spread of the anatomy's depths
ANATOMY_END_TAPER = {"glabella": 1.0, "forehead": 1.0, "crow": 1.0}  # the open lines of the library end softly:
# at the others' 0.3 a line still has 40 % of its depth one pixel from its end, so the glabella's six parallel
# lines, ending on the same rows, cut a box with straight top and bottom edges into every frown (issue 29,
# point 4), and the forehead's lines a notch on one column at each end
ANATOMY_SHARPNESS = 2.0  # a person's features are deeper than the sample mean, which misalignment blurs (LPIPS)
# FaceScape's base mesh is smooth at the lids, lips and nostrils, so its maps carry those outlines (and their
# changes): residue of that mesh, not skin. These families are that layer (`render(..., features=)`).
RESIDUE_FAMILIES = ("eye_R", "eye_L", "nose", "lip", "mouth")
TISSUE_RADII = (5.0, 8.0)  # px: each tissue pad of the library at these two sizes


def _polyline(points, n: int = 40) -> np.ndarray:
    """`n` points evenly spaced along a polyline through `points`, lightly smoothed."""
    pts = np.asarray(points, np.float64)
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    t = np.linspace(0, s[-1], n)
    out = np.stack([np.interp(t, s, pts[:, 0]), np.interp(t, s, pts[:, 1])], 1)
    k = np.array([1, 2, 3, 2, 1], np.float64) / 9
    for d in range(2):
        for _ in range(2):
            out[:, d] = np.convolve(np.pad(out[:, d], 2, mode="edge"), k, "valid")
    return out


def _offset(pts: np.ndarray, distance: float) -> np.ndarray:
    """The polyline moved `distance` px along its normal (positive: towards larger rows on average)."""
    tang = np.gradient(pts, axis=0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True) + 1e-9
    nrm = np.stack([tang[:, 1], -tang[:, 0]], 1)
    return pts + distance * (nrm if nrm[:, 0].mean() >= 0 else -nrm)


def _ellipse(center, radii, n: int = 40) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, n)
    return np.stack([center[0] + radii[0] * np.sin(t), center[1] + radii[1] * np.cos(t)], 1)


def _anatomy_paths() -> dict[str, tuple[str, np.ndarray, bool]]:
    """Base curves: name -> (family, points, copied at every offset)."""
    L = lambda *idx: np.array([LANDMARKS_RC[i] for i in idx], np.float64)  # noqa: E731
    p: dict[str, tuple[str, np.ndarray, bool]] = {}
    for s, brow, up, lo in (("R", (17, 18, 19, 20, 21), (36, 37, 38, 39), (36, 41, 40, 39)),
                            ("L", (22, 23, 24, 25, 26), (42, 43, 44, 45), (42, 47, 46, 45))):
        p["brow_" + s] = ("brow", _polyline(L(*brow)), True)
        p["lid_upper_" + s] = ("eye_" + s, _polyline(L(*up)), True)
        p["lid_lower_" + s] = ("eye_" + s, _polyline(L(*lo)), True)
        nostril = 0.5 * (_L(31) + _L(32)) if s == "R" else 0.5 * (_L(34) + _L(35))
        p["nostril_" + s] = ("nose", _ellipse(nostril + [-3, 0], (4.0, 5.0)), True)
    bridge = L(27, 28, 29, 30)
    # the bridge is smooth in real maps: one copy each (copies at every offset ring into stripes)
    p["nose_side_R"] = ("nose", _polyline(bridge + [0, -7]), False)
    p["nose_side_L"] = ("nose", _polyline(bridge + [0, 7]), False)
    p["nose_midline"] = ("nose", _polyline(bridge), False)
    p["nose_tip"] = ("nose", _ellipse(_L(30) + [-1, 0], (6.0, 8.0)), False)
    p["nostril_sill"] = ("nose", _polyline(L(31, 32, 33, 34, 35)), True)
    ala = bezier(_L(31) + [-14, 3], _L(31) + [-6, -10], _L(31) + [6, 2], 30)
    p["ala_R"], p["ala_L"] = ("nose", ala, True), ("nose", mirror(ala), True)
    p["lip_upper"] = ("lip", _polyline(L(48, 49, 50, 51, 52, 53, 54)), True)
    p["lip_lower"] = ("lip", _polyline(L(48, 59, 58, 57, 56, 55, 54)), True)
    p["slit_upper"] = ("mouth", _polyline(L(48, 61, 62, 63, 54)), True)
    p["slit_lower"] = ("mouth", _polyline(L(48, 67, 66, 65, 54)), True)
    p["philtrum"] = ("lip", _polyline(L(33, 51), 16), False)
    top, end = _L(31) + [-5, -7], _L(48) + [14, -9]
    fold = bezier(top, 0.5 * (top + end) + [0, -8], end, 30)
    p["nasolabial_R"], p["nasolabial_L"] = ("nasolabial", fold, True), ("nasolabial", mirror(fold), True)
    y = _L(57)[0] + 13
    p["mentolabial"] = ("chin", bezier((y + 3, MID_COL - 20), (y - 3, MID_COL), (y + 3, MID_COL + 20), 30), True)
    jowl = arc(_L(48) + [4, -1], -100, 0, 24, 0, 20)
    p["marionette_R"], p["marionette_L"] = ("chin", jowl, True), ("chin", mirror(jowl), True)
    for k, r in enumerate(range(8, 46, 4)):
        left, right = 50 + (7 * k) % 18, 205 - (11 * k) % 18  # staggered ends: no notch on one column
        p[f"forehead_{k}"] = ("forehead", _polyline([[r + 4, left], [r, MID_COL], [r + 4, right]]), False)
    for k, (dx, top, bottom) in enumerate(((4, 50, 76), (8, 46, 79), (12, 52, 73))):  # staggered ends, no box
        line = _polyline([[top, MID_COL - dx], [bottom, MID_COL - dx + 2 * (bottom - top) / 30]], 20)
        p[f"glabella_R{k}"], p[f"glabella_L{k}"] = ("glabella", line, False), ("glabella", mirror(line), False)
    for k, angle in enumerate((150, 180, 210)):
        ray = arc(_L(36) + [0, -3], angle, 5, 18, 0, 16)
        p[f"crow_R{k}"], p[f"crow_L{k}"] = ("crow", ray, False), ("crow", mirror(ray), False)
    return p


def _tissue_pads() -> dict[str, np.ndarray]:
    """Centres (row, col) of the soft-tissue pads that bulge or flatten as the face moves: the cheek beside
    the nasolabial fold, the malar pad, the lower-lid bag and the upper-lid fold, the chin, the upper lip, the brows, the forehead
    between its lines, the glabella and the temples; subject-right ones mirrored to the left."""
    right = {
        "cheek_fold": _L(31) + [8, -20], "cheek_apple": _L(41) + [22, -6], "malar": _L(36) + [18, -14],
        "cheek_low": _L(48) + [-2, -24], "jowl": _L(48) + [20, -16], "lid_bag": _L(40) + [12, 0],
        "upper_lip": _L(33) + [7, -11], "chin_side": _L(57) + [16, -16], "brow_pad": _L(19) + [-7, 0],
        "forehead_side": _L(19) + [-26, -10], "temple": _L(36) + [-14, -18], "crow_pad": _L(36) + [4, -16],
        "nose_wing_cheek": _L(31) + [-8, -14], "cheek_mid": _L(31) + [-4, -34], "cheek_outer": _L(36) + [40, -8],
        "zygoma": _L(36) + [26, -26], "cheek_lower_outer": _L(48) + [4, -42], "mouth_corner": _L(48) + [0, -9],
        "lower_lip_side": _L(57) + [4, -14], "jaw": _L(48) + [34, -30], "brow_outer": _L(17) + [-6, 4],
        "brow_inner": _L(21) + [-6, 0], "forehead_lateral": _L(17) + [-24, 8], "forehead_high": _L(19) + [-44, 0],
        "nose_side": _L(29) + [0, -11], "lid_fold": _L(37) + [-10, 4]}
    pads = {f"{k}_R": v for k, v in right.items()}
    pads.update({f"{k}_L": mirror(v) for k, v in right.items()})
    pads.update({"chin": _L(8) + [-22, 0], "mentalis": _L(57) + [14, 0], "glabella_pad": _L(27) + [-8, 0],
                 "forehead_mid": np.array([24.0, MID_COL]), "forehead_low": np.array([40.0, MID_COL]),
                 "philtrum_pad": _L(33) + [7, 0], "forehead_top": np.array([10.0, MID_COL]),
                 "chin_low": _L(8) + [-10, 0], "nose_root": _L(27) + [4, 0]})
    return pads


@functools.lru_cache(maxsize=1)
def anatomy_curves() -> tuple[tuple[str, str, np.ndarray, float], ...]:
    """The anatomy library: (name, family, points, width) per curve, in the order anatomy_fit.json uses;
    then the tissue pads, as (name, "tissue", centre (1, 2), radius)."""
    out = []
    for name, (family, pts, offsets) in _anatomy_paths().items():
        for o in (ANATOMY_OFFSETS if offsets else (0.0,)):
            for w in ANATOMY_WIDTHS:
                out.append((f"{name}{o:+g}/{w:g}", family, _offset(pts, o) if o else pts, w))
    for name, centre in _tissue_pads().items():
        for r in TISSUE_RADII:
            out.append((f"pad_{name}/{r:g}", "tissue", np.asarray(centre, np.float64)[None], r))
    return tuple(out)


@functools.lru_cache(maxsize=1)
def residue_curves() -> np.ndarray:
    """Bool per anatomy curve: part of FaceScape's base-mesh residue (RESIDUE_FAMILIES)."""
    return np.array([family in RESIDUE_FAMILIES for _, family, _, _ in anatomy_curves()])


@functools.lru_cache(maxsize=1)
def _anatomy_copies() -> tuple[tuple[int, ...], ...]:
    """Per base curve, the indices of its narrowest copies (one per offset) in `anatomy_curves()`, which
    lists every base curve's offsets in turn, each at every width."""
    out, start, widths = [], 0, len(ANATOMY_WIDTHS)
    for _, _, offsets in _anatomy_paths().values():
        n = len(ANATOMY_OFFSETS) if offsets else 1
        out.append(tuple(start + k * widths for k in range(n)))
        start += n * widths
    return tuple(out)


@functools.lru_cache(maxsize=1)
def copy_pixels() -> tuple[list[int], np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The copies of `_anatomy_copies` in one list, for one vectorised mean per copy: (template index per copy,
    their centreline pixels end to end, the copy of each, pixels per copy, where each base curve's copies
    start and end)."""
    copies = _anatomy_copies()
    order = [i for group in copies for i in group]
    pixels = [anatomy_templates()[i][3] for i in order]
    sizes = np.array([p.size for p in pixels])
    bounds = np.concatenate([[0], np.cumsum([len(group) for group in copies])])
    return order, np.concatenate(pixels), np.repeat(np.arange(len(order)), sizes), sizes, bounds


@functools.lru_cache(maxsize=1)
def anatomy_templates() -> tuple:
    """Per anatomy curve: its unit-depth template (r0, c0, patch, centreline pixels, taper), built once."""
    return tuple(build_template(Element("blob", fam, "none", pts, depth=1.0, radius=(w, w, 0.0)) if len(pts) == 1
                                 else Element("static", fam, "none", pts, width=w, depth=1.0, shoulder=0.0,
                                              taper_power=ANATOMY_END_TAPER.get(fam, 0.3)), exact=False)
                 for _, fam, pts, w in anatomy_curves())


@functools.lru_cache(maxsize=1)
def anatomy_response() -> tuple[np.ndarray, np.ndarray]:
    """(rest depth per curve, depth change per curve and channel (n, 51)) from `anatomy_fit()`."""

    fit, names = anatomy_fit(), [n for n, *_ in anatomy_curves()]
    if fit["curves"] != names:
        raise RuntimeError(f"{FIT_FILE.name} does not match the anatomy library; rerun "
                           "python -m semm_model.training.calibrate_teacher --fit")
    per_channel = channel_response(np.asarray(fit["response"], np.float64), fit["expressions"])
    return np.asarray(fit["rest"], np.float32), per_channel


@functools.lru_cache(maxsize=1)
def anatomy_fit() -> dict:
    """The numbers fitted to the real sample, read once from FIT_FILE: `curves`, `expressions`, `rest` (one
    depth per curve) and `response` (per curve, its change under each of `expressions`), model units."""
    return json.loads(FIT_FILE.read_text())


def channel_response(response: np.ndarray, expressions) -> np.ndarray:
    """Per anatomy curve and channel (n, 51), from its fitted change per key expression (n, 19): the
    minimum-norm channel weights that reproduce each key expression's change, split by side for paired
    muscles, and kept above the nose for the eye and brow channels."""
    keys = np.stack([KEY_EXPRESSIONS[k] for k in expressions]).astype(np.float64)  # (19, 51)
    per_channel = response @ np.linalg.solve(keys @ keys.T + 1e-3 * np.eye(len(keys)), keys)
    # The key expressions move both sides of a paired muscle together: a pair's summed response goes to
    # each side's curves (subject-left = image right; curves on the midline share), so a one-sided smile
    # changes one side and a symmetric one reproduces the fit exactly.
    curves = anatomy_curves()
    left = np.array([np.mean(np.clip(0.5 + (pts[:, 1] - MID_COL) / 8.0, 0, 1)) for _, _, pts, _ in curves])
    for ch in CHANNELS:
        if ch.facescape.endswith("_L"):
            other = channel_index(ch.arkit[:-4] + "Right")
            both = per_channel[:, ch.index] + per_channel[:, other]
            per_channel[:, ch.index], per_channel[:, other] = both * left, both * (1 - left)
    # The eye and brow muscles move the upper face only: what the sample's brow raises and eye closings do
    # below the nose is the mouth's posture changing between captures, not the channel.
    lower = np.array([np.mean(pts[:, 0]) > _L(30)[0] for _, _, pts, _ in curves])
    per_channel[np.ix_(lower, [channel_index(n) for n in UPPER_FACE_CHANNELS])] = 0.0
    return per_channel.astype(np.float32)
