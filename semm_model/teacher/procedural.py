"""Procedural facial detail maps: seeded identities rendered under any expression (51 channels) and age.

Why: FaceScape maps cannot be redistributed, so the bundled model trains on maps made here. A render is a
256 x 256 high-passed displacement map in model units (canonical SEMM frame, row 0 = forehead, positive
outward, 0 outside the face) plus the exact 1-px centrelines of the wrinkles visible in it, so the line
channel of every training pair is known without running an extractor.

How: every face shares an *anatomy library*: eyes, brows, nose, lips, folds and forehead lines as curves
placed from the canonical iBUG landmarks, each copied at a few offsets and widths, whose rest depths and
depth changes under the key expressions are fitted to the real sample (`anatomy_fit.json`, written by
`python -m semm_model.training.calibrate_teacher --fit`: the teacher's mean neutral and its mean signed, smoothed change
per key expression match the real ones); channel responses follow from the key-expression table, split
by side for paired muscles. On top, an `Identity` holds every per-person choice as plain data: per-family
anatomy gains, skin texture (strength fitted per region and by distance from the scan's edge) and a list
of `Element`s (wrinkle lines, creases, blobs) whose depth grows with age and with a *drive* (a weighted
sum of the channels that cause that wrinkle family, `DRIVES`: the one place that says which channel drives
which family). Geometry (unit template patches, texture fields, the face mask) is computed once and
cached, so `render` is a weighted sum of small patches, one masked high-pass (the same Gaussian sigma 10
as the real data's preprocessing) and a threshold on the centrelines.

Sides: iBUG's subject-right eye (36-41) lies at small u, so subject-left ("...Left" / "_L" channels) is the
image's right half (col > 128). Constants marked "fitted" come from `training/calibrate_teacher.py` run on
the 8-subject FaceScape sample (numbers only; no real pixels are stored here).
"""

from __future__ import annotations

import dataclasses
import functools
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..high_pass import GAUSSIAN_SIGMA
from ..image_ops import distance_to, draw_polyline, gaussian_blur, thin
from ..landmarks import LANDMARKS_RC
from ..regions import edge_fade
from ..vocabulary import AGE_MIN, CHANNELS, KEY_EXPRESSIONS, N_CHANNELS, channel_index

SIZE = 256
FIT_FILE = Path(__file__).with_name("anatomy_fit.json")  # anatomy_fit(): generated, do not edit
MID_COL = 127.7  # facial midline (landmarks 27-30, 51, 57, 8)

# ---- fitted constants (training/calibrate_teacher.py, FaceScape sample, 8 subjects x 20 expressions) ----
# Face support: left/right edge column at these rows (median over subjects of the nonzero support).
FACE_EDGE_ROWS = (0, 16, 32, 48, 64, 80, 96, 112, 128, 144, 160, 176, 192, 208, 224, 240, 256)
FACE_EDGE_LEFT = (66, 49, 34, 20, 9, 6, 5, 3, 5, 7, 6, 7, 12, 22, 26, 36, 38)
FACE_EDGE_RIGHT = (190, 206, 219, 228, 240, 241, 242, 242, 241, 239, 238, 235, 230, 227, 218, 210, 209)
# Real neutral maps: std of d over the face 0.049..0.108 (median ~0.057); target band for the identities.
SKIN_NOISE_AMP = (0.6, 1.4)  # per-identity scale of the fitted texture strength (TEXTURE_*_STD)
SKIN_SLOPE = (0.8, 1.5)  # power-spectrum slope of the fine noise (P ~ k^-slope); real maps: 1.44 on k 8..90
SKIN_ROLLOFF = 110.0  # Gaussian roll-off (cycles/map) standing in for the real bilateral denoising
SKIN_KMIN = 10.0  # real high-passed maps carry little power below ~10 cycles/map
PORE_DENSITY = (0.08, 0.18)  # pores per face pixel
PORE_DEPTH = (0.01, 0.025)
WRINKLE_DEPTH = 0.22  # typical valley depth of a fully expressed dynamic wrinkle, model units
VISIBLE_DEPTH = 0.035  # a centreline pixel counts as a visible line when its valley is at least this deep
RIM_AMP = (0.0, 0.0)  # no scan-edge rim: real maps are flat over the outer 6 px (std 0.004)
# Skin texture strength: std of the fine texture (what a 1.5 px high-pass keeps), medians over the real
# neutrals. By distance inside the face edge (px): the scan's outer rim is smooth, a band 6-24 px inside it
# (sideburns, hairline, jaw) is rough; inside that, by region.
TEXTURE_EDGE_PX = (0.0, 3.0, 6.0, 14.0, 24.0, 34.0)
TEXTURE_EDGE_STD = (0.004, 0.02, 0.052, 0.056, 0.045, 0.0)
TEXTURE_REGION_STD = {"forehead": 0.038, "cheeks": 0.019, "nose": 0.022, "chin": 0.030, "other": 0.025}
TEXTURE_GAIN = 0.6  # the real texture's strength reads as noise in LPIPS when drawn as random noise: 0.6 x
TEXTURE_KURTOSIS = 0.35  # g * (1 + k g^2): real fine texture is heavy-tailed (kurtosis 4-7)
SMOOTH_TEXTURE_PX = 1.5  # the display texture (`render(..., fine=0)`) is the scan texture blurred this much

OLDEST = 80.0  # the teacher's lines stop deepening here: FaceScape's oldest, past the network's vocabulary.AGE_MAX


def _L(i: int) -> np.ndarray:
    return np.array(LANDMARKS_RC[i], np.float64)


def _ch(name: str) -> int:
    i = channel_index(name)
    assert i is not None, name
    return i


# ---- drives: family -> channel weights (side "L" = subject's left = image right) -------------------------

def _sided(side: str, **weights: float) -> dict[int, float]:
    """Channel weights where names ending in '_' get the side's suffix (Left/Right)."""
    out: dict[int, float] = {}
    for name, w in weights.items():
        key = name[:-1] + ("Left" if side == "L" else "Right") if name.endswith("_") else name
        out[_ch(key)] = out.get(_ch(key), 0.0) + w
    return out


def _drive_table() -> dict[str, dict[int, float]]:
    t: dict[str, dict[int, float]] = {
        "none": {},
        "forehead_C": {_ch("browInnerUp"): 1.0, _ch("browOuterUpLeft"): 0.25, _ch("browOuterUpRight"): 0.25},
        "procerus": {_ch("browDownLeft"): 0.5, _ch("browDownRight"): 0.5, _ch("noseSneerLeft"): 0.35,
                     _ch("noseSneerRight"): 0.35},
        "perioral": {_ch("mouthPucker"): 1.0, _ch("mouthFunnel"): 0.8, _ch("mouthPressLeft"): 0.2,
                     _ch("mouthPressRight"): 0.2, _ch("mouthRollUpper"): 0.3, _ch("mouthRollLower"): 0.2},
        "chin": {_ch("mouthShrugLower"): 1.0, _ch("mouthShrugUpper"): 0.8, _ch("mouthPressLeft"): 0.2,
                 _ch("mouthPressRight"): 0.2, _ch("mouthFrownLeft"): 0.2, _ch("mouthFrownRight"): 0.2},
        "mentolabial": {_ch("mouthShrugUpper"): 0.8, _ch("mouthShrugLower"): 0.5, _ch("mouthRollLower"): 0.6,
                        _ch("mouthPucker"): 0.3, _ch("mouthFrownLeft"): 0.2, _ch("mouthFrownRight"): 0.2},
        "lip": {_ch("mouthPucker"): 1.0, _ch("mouthFunnel"): 0.6},
    }
    for s in "LR":
        other = "Right" if s == "L" else "Left"
        t["forehead_" + s] = _sided(s, browOuterUp_=1.0, browInnerUp=0.4)
        t["glabella_" + s] = _sided(s, browDown_=1.0, noseSneer_=0.3, eyeSquint_=0.15)
        t["crow_" + s] = _sided(s, eyeSquint_=0.7, cheekSquint_=0.7, mouthSmile_=0.55, eyeBlink_=0.35)
        t["undereye_" + s] = _sided(s, eyeSquint_=0.6, cheekSquint_=0.6, mouthSmile_=0.35)
        t["nasolabial_" + s] = _sided(s, mouthSmile_=1.0, cheekSquint_=0.6, noseSneer_=0.6, mouthUpperUp_=0.5,
                                      mouthDimple_=0.3, mouthStretch_=0.25, jawOpen=0.15)
        t["nasolabial_" + s][_ch("mouth" + ("Left" if s == "L" else "Right"))] = 0.5
        t["bunny_" + s] = _sided(s, noseSneer_=1.0, cheekSquint_=0.25, browDown_=0.2)
        t["marionette_" + s] = _sided(s, mouthFrown_=1.0, mouthStretch_=0.3)
        t["marionette_" + s][_ch("mouth" + other)] = 0.3
        t["dimple_" + s] = _sided(s, mouthDimple_=1.0, mouthSmile_=0.3, mouthPress_=0.3)
        t["eyelid_" + s] = _sided(s, eyeBlink_=1.0, eyeSquint_=0.3)
    return t


DRIVES: dict[str, dict[int, float]] = _drive_table()
# Channels whose fitted anatomy response stays above the nose tip (see anatomy_response).
UPPER_FACE_CHANNELS = ("browInnerUp",) + tuple(
    f"{stem}{side}" for stem in ("eyeBlink", "eyeSquint", "eyeWide", "eyeLookDown", "eyeLookIn", "eyeLookOut",
                                 "eyeLookUp", "browDown", "browOuterUp") for side in ("Left", "Right"))
DRIVE_NAMES: tuple[str, ...] = tuple(DRIVES)
_DRIVE_MATRIX = np.zeros((len(DRIVE_NAMES), N_CHANNELS), np.float32)
for _k, _name in enumerate(DRIVE_NAMES):
    for _c, _w in DRIVES[_name].items():
        _DRIVE_MATRIX[_k, _c] = _w
# Cheek puff and jaw opening stretch the skin and flatten these families.
_STRETCHED = {"nasolabial", "perioral", "marionette", "mentolabial", "chin", "dimple"}


# ---- data --------------------------------------------------------------------------------------------------

@dataclass(eq=False)
class Element:
    """One wrinkle line, crease or blob of a face, as data.

    `points` (N, 2) row/col polyline for lines (`width` = valley sigma in px); blobs give `points` (1, 2) centre
    and `radius` (r_rows, r_cols, angle). Depth: `sign * depth * (rest(age) + dyn * s(drive))` with
    rest(age) = rest_max * clip((age - onset) / 25, 0, 1) (+ `rest0` from birth) and s a smoothstep from
    drive = `threshold` to `threshold + 0.5`. `kind` is "static" (editable wrinkle), "dynamic" or "blob";
    only lines (not blobs) appear in the line map. (The eyes, nose and lips are the shared anatomy library.)
    """

    kind: str
    family: str
    drive: str
    points: np.ndarray
    width: float = 1.5
    depth: float = WRINKLE_DEPTH
    sign: float = -1.0
    rest0: float = 0.0
    rest_max: float = 0.0
    onset: float = 40.0
    dyn: float = 1.0
    threshold: float = 0.0
    shoulder: float = 0.25
    radius: tuple[float, float, float] | None = None
    taper_power: float = 0.6
    _template: tuple | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.kind == "blob" and self.drive == "none" and self.rest0 == 0 and self.rest_max == 0:
            self.rest0 = 1.0  # a static blob is there from birth

    @property
    def is_line(self) -> bool:
        return self.radius is None and self.kind != "blob"


@dataclass(eq=False)
class Identity:
    """All per-person parameters of a procedural face (plain data plus seeds; geometry is cached lazily).

    `elements`: wrinkles/creases/blobs; `gains`: per-family response strength; `texture_seed` and the skin
    parameters make the pore and fine-noise fields; `edge_jitter` perturbs the face outline; `brow_hair` and
    `beard` add hair-like noise in those regions; `rim` the scan-edge rim.
    """

    seed: int
    elements: tuple[Element, ...]
    gains: dict[str, float]
    texture_seed: int
    noise_amp: float
    noise_slope: float
    pore_density: float
    pore_depth: float
    pore_size: float
    brow_hair: float
    beard: float
    rim: float
    edge_jitter: tuple[float, ...]
    asymmetry: float
    anatomy_gains: dict[str, float] = field(default_factory=dict)
    _cache: dict = field(default_factory=dict, repr=False)


# ---- geometry helpers --------------------------------------------------------------------------------------

def _mirror(p: np.ndarray) -> np.ndarray:
    q = np.array(p, np.float64)
    q[..., 1] = 2 * MID_COL - q[..., 1]
    return q


def _bezier(p0, p1, p2, n: int = 24) -> np.ndarray:
    t = np.linspace(0, 1, n)[:, None]
    return (1 - t) ** 2 * np.asarray(p0, float) + 2 * (1 - t) * t * np.asarray(p1, float) + t**2 * np.asarray(p2, float)


def _wobble(pts: np.ndarray, rng: np.random.Generator, amp: float) -> np.ndarray:
    """Low-frequency sideways wobble along a polyline (amp in px)."""
    if amp <= 0 or len(pts) < 3:
        return pts
    t = np.linspace(0, 1, len(pts))
    tang = np.gradient(pts, axis=0)
    normal = np.stack([-tang[:, 1], tang[:, 0]], 1) / (np.linalg.norm(tang, axis=1, keepdims=True) + 1e-9)
    off = sum(amp * rng.uniform(0.3, 1) * np.sin(2 * np.pi * (f * t + rng.uniform())) for f in (0.5, 1.3))
    return pts + normal * off[:, None]


def _arc(center, direction_deg: float, start: float, length: float, bend: float, n: int = 16) -> np.ndarray:
    """A gently curved stroke starting `start` px from `center` along `direction_deg` (0 = +col, 90 = -row)."""
    a = np.deg2rad(direction_deg)
    d = np.array([-np.sin(a), np.cos(a)])
    nrm = np.array([-d[1], d[0]])
    s = np.linspace(0, 1, n)[:, None]
    return np.asarray(center, float) + d * (start + length * s) + nrm * (bend * length * (s * (1 - s)) * 4)


def _build_template(e: Element, exact: bool = True) -> tuple:
    """(r0, c0, patch float32 unit-depth, centreline flat indices, centreline taper) for an element; `exact`:
    the valley from the exact distance to its polyline, else from the distance to its drawn 1-px centreline."""

    pts = np.asarray(e.points, np.float64)
    if not e.is_line:
        ry, rx, ang = e.radius
        reach = 3.0 * max(ry, rx) + 2
        r0, c0 = int(np.floor(pts[0, 0] - reach)), int(np.floor(pts[0, 1] - reach))
        h = w = int(2 * reach + 2)
        rr, cc = np.mgrid[r0:r0 + h, c0:c0 + w].astype(np.float64)
        y, x = rr - pts[0, 0], cc - pts[0, 1]
        ca, sa = np.cos(np.deg2rad(ang)), np.sin(np.deg2rad(ang))
        u, v = (x * ca - y * sa) / rx, (x * sa + y * ca) / ry
        patch = np.exp(-0.5 * (u * u + v * v)).astype(np.float32)
        return _clip_patch(r0, c0, patch) + (np.zeros(0, np.int64), np.zeros(0, np.float32))
    margin = int(np.ceil(4.5 * e.width + 3))
    r0, c0 = int(np.floor(pts[:, 0].min())) - margin, int(np.floor(pts[:, 1].min())) - margin
    h = int(np.ceil(pts[:, 0].max())) + margin - r0 + 1
    w = int(np.ceil(pts[:, 1].max())) + margin - c0 + 1
    canvas = np.zeros((h, w), np.uint8)
    xy = np.round((pts[:, ::-1] - [c0, r0]) * 16).astype(np.int32)
    draw_polyline(canvas, xy)
    rows, cols = np.nonzero(canvas)
    # arc-length parameter of each centreline pixel from the nearest densified polyline sample
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    dense_s = np.linspace(0, s[-1], max(int(s[-1] * 2), 2))
    dense = np.stack([np.interp(dense_s, s, pts[:, 0]), np.interp(dense_s, s, pts[:, 1])], 1) - [r0, c0]
    near = np.argmin((rows[:, None] - dense[None, :, 0]) ** 2 + (cols[:, None] - dense[None, :, 1]) ** 2, axis=1)
    t_pix = dense_s[near] / max(s[-1], 1e-6)
    taper_pix = np.clip(np.sin(np.pi * t_pix), 0, 1) ** e.taper_power
    if exact:
        dist, t_near = _polyline_distance(np.mgrid[0:h, 0:w].astype(np.float64), pts - [r0, c0])
        taper = np.clip(np.sin(np.pi * t_near), 0, 1) ** e.taper_power  # the valley is smooth along its length
    else:  # the distance to the drawn centreline, as the anatomy library was fitted with
        dist, nearest = distance_to(canvas > 0, with_nearest=True)
        along = np.zeros(canvas.size, np.float32)
        along[rows * w + cols] = taper_pix
        taper = along[nearest]  # each pixel takes the taper of its nearest centreline pixel
    sig = e.width
    profile = np.exp(-0.5 * (dist / sig) ** 2) - e.shoulder * np.exp(-0.5 * ((dist - 2.4 * sig) / sig) ** 2)
    patch = (profile * taper).astype(np.float32)
    if not exact:  # the drawn centreline's pixel steps would bead the valley's floor
        patch = gaussian_blur(patch, DRAWN_LINE_BLUR)
    r0c, c0c, patch_c = _clip_patch(r0, c0, patch)
    rr, cc = rows + r0, cols + c0
    ok = (rr >= 0) & (rr < SIZE) & (cc >= 0) & (cc < SIZE)
    return r0c, c0c, patch_c, (rr[ok] * SIZE + cc[ok]).astype(np.int64), taper_pix[ok].astype(np.float32)


def _polyline_distance(grid: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact distance from each (row, col) of `grid` (2, H, W) to the polyline `pts`, and the arc-length
    fraction (0..1) of its nearest point: a valley drawn from it has no pixel steps along its floor."""
    p = np.moveaxis(grid, 0, -1)
    lengths = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    start = np.concatenate([[0.0], np.cumsum(lengths)])
    best, where = np.full(grid.shape[1:], np.inf), np.zeros(grid.shape[1:])
    for a, b, s0, length in zip(pts[:-1], pts[1:], start, lengths):
        t = np.clip(((p - a) @ (b - a)) / max(length * length, 1e-12), 0.0, 1.0)
        d2 = ((p - (a + t[..., None] * (b - a))) ** 2).sum(-1)
        closer = d2 < best
        best, where = np.where(closer, d2, best), np.where(closer, s0 + t * length, where)
    return np.sqrt(best), where / max(start[-1], 1e-12)


def _clip_patch(r0: int, c0: int, patch: np.ndarray) -> tuple[int, int, np.ndarray]:
    h, w = patch.shape
    a, b = max(0, -r0), max(0, -c0)
    e, f = min(h, SIZE - r0), min(w, SIZE - c0)
    return r0 + a, c0 + b, np.ascontiguousarray(patch[a:e, b:f]) if e > a and f > b else np.zeros((0, 0), np.float32)


def _template(e: Element) -> tuple:
    if e._template is None:
        e._template = _build_template(e)
    return e._template


# ---- anatomy: landmark-anchored curves whose depths and expression responses are fitted -------------------
# The eyes, brows, nose, lips and the main folds of every face are a fixed library of curves: each base curve
# (from the canonical landmarks) is copied at ANATOMY_OFFSETS px along its normal and at ANATOMY_WIDTHS valley
# widths. `anatomy_fit.json` holds, per copy, its signed depth at rest and its depth change under each key
# expression, fitted by least squares so the teacher's mean neutral and its mean change per key expression
# match the real sample's (signed, smoothed); channel responses follow from the key-expression table.

ANATOMY_OFFSETS = (-6.0, -3.0, 0.0, 3.0, 6.0)
ANATOMY_WIDTHS = (1.2, 2.5)
DRAWN_LINE_BLUR = 0.7  # px: the anatomy's templates (drawn centrelines, as fitted) are smoothed this much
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
    ala = _bezier(_L(31) + [-14, 3], _L(31) + [-6, -10], _L(31) + [6, 2], 30)
    p["ala_R"], p["ala_L"] = ("nose", ala, True), ("nose", _mirror(ala), True)
    p["lip_upper"] = ("lip", _polyline(L(48, 49, 50, 51, 52, 53, 54)), True)
    p["lip_lower"] = ("lip", _polyline(L(48, 59, 58, 57, 56, 55, 54)), True)
    p["slit_upper"] = ("mouth", _polyline(L(48, 61, 62, 63, 54)), True)
    p["slit_lower"] = ("mouth", _polyline(L(48, 67, 66, 65, 54)), True)
    p["philtrum"] = ("lip", _polyline(L(33, 51), 16), False)
    top, end = _L(31) + [-5, -7], _L(48) + [14, -9]
    fold = _bezier(top, 0.5 * (top + end) + [0, -8], end, 30)
    p["nasolabial_R"], p["nasolabial_L"] = ("nasolabial", fold, True), ("nasolabial", _mirror(fold), True)
    y = _L(57)[0] + 13
    p["mentolabial"] = ("chin", _bezier((y + 3, MID_COL - 20), (y - 3, MID_COL), (y + 3, MID_COL + 20), 30), True)
    jowl = _arc(_L(48) + [4, -1], -100, 0, 24, 0, 20)
    p["marionette_R"], p["marionette_L"] = ("chin", jowl, True), ("chin", _mirror(jowl), True)
    for k, r in enumerate(range(8, 46, 4)):
        left, right = 50 + (7 * k) % 18, 205 - (11 * k) % 18  # staggered ends: no notch on one column
        p[f"forehead_{k}"] = ("forehead", _polyline([[r + 4, left], [r, MID_COL], [r + 4, right]]), False)
    for k, (dx, top, bottom) in enumerate(((4, 50, 76), (8, 46, 79), (12, 52, 73))):  # staggered ends, no box
        line = _polyline([[top, MID_COL - dx], [bottom, MID_COL - dx + 2 * (bottom - top) / 30]], 20)
        p[f"glabella_R{k}"], p[f"glabella_L{k}"] = ("glabella", line, False), ("glabella", _mirror(line), False)
    for k, angle in enumerate((150, 180, 210)):
        ray = _arc(_L(36) + [0, -3], angle, 5, 18, 0, 16)
        p[f"crow_R{k}"], p[f"crow_L{k}"] = ("crow", ray, False), ("crow", _mirror(ray), False)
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
    pads.update({f"{k}_L": _mirror(v) for k, v in right.items()})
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
def _copy_pixels() -> tuple[list[int], np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The copies of `_anatomy_copies` in one list, for one vectorised mean per copy: (template index per copy,
    their centreline pixels end to end, the copy of each, pixels per copy, where each base curve's copies
    start and end)."""
    copies = _anatomy_copies()
    order = [i for group in copies for i in group]
    pixels = [_anatomy_templates()[i][3] for i in order]
    sizes = np.array([p.size for p in pixels])
    bounds = np.concatenate([[0], np.cumsum([len(group) for group in copies])])
    return order, np.concatenate(pixels), np.repeat(np.arange(len(order)), sizes), sizes, bounds


@functools.lru_cache(maxsize=1)
def _anatomy_templates() -> tuple:
    """Per anatomy curve: its unit-depth template (r0, c0, patch, centreline pixels, taper), built once."""
    return tuple(_build_template(Element("blob", fam, "none", pts, depth=1.0, radius=(w, w, 0.0)) if len(pts) == 1
                                 else Element("static", fam, "none", pts, width=w, depth=1.0, shoulder=0.0,
                                              taper_power=ANATOMY_END_TAPER.get(fam, 0.3)), exact=False)
                 for _, fam, pts, w in anatomy_curves())


def anatomy_bases() -> np.ndarray:
    """Every anatomy curve at unit depth on the default face, as a render shows it (`finish`): (n, 256, 256)
    float32. The teacher is linear in the curves' depths, so these are what the calibration fits and what
    the change model's exact anatomy share is made of."""
    mask = face_mask()
    norm, fade = gaussian_blur(mask.astype(np.float32), GAUSSIAN_SIGMA) + 1e-6, edge_fade(mask)
    out = np.zeros((len(anatomy_curves()), SIZE, SIZE), np.float32)
    for i, (r0, c0, patch, _, _) in enumerate(_anatomy_templates()):
        if patch.size:
            out[i, r0:r0 + patch.shape[0], c0:c0 + patch.shape[1]] = patch
        out[i] = finish(out[i], mask, norm, fade)
    return out


def finish(d: np.ndarray, mask: np.ndarray, norm: np.ndarray, fade: np.ndarray) -> np.ndarray:
    """A render's last step: inside the face `mask`, the map less its Gaussian low pass (normalised by the
    mask's own, `norm`), faded out at the edge by `fade`; float32."""
    d = d * mask
    d = d - gaussian_blur(d, GAUSSIAN_SIGMA) / norm
    return (np.where(mask, d, 0.0) * fade).astype(np.float32)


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


# ---- face outline, regions, texture --------------------------------------------------------------------------

def face_mask(edge_jitter: tuple[float, ...] = ()) -> np.ndarray:
    """Bool (256, 256) face support: between the fitted left/right edge curves, optionally jittered (px)."""
    rows = np.arange(SIZE) + 0.5
    left = np.interp(rows, FACE_EDGE_ROWS, FACE_EDGE_LEFT)
    right = np.interp(rows, FACE_EDGE_ROWS, FACE_EDGE_RIGHT)
    if edge_jitter:
        j = np.asarray(edge_jitter, np.float64)
        k = len(j) // 2
        left = left + np.interp(rows, np.linspace(0, SIZE, k), j[:k])
        right = right + np.interp(rows, np.linspace(0, SIZE, k), j[k:])
    cols = np.arange(SIZE)[None, :] + 0.5
    return (cols >= left[:, None]) & (cols <= right[:, None])


def _spectral_noise(rng: np.random.Generator, slope: float, kmin: float = 1.0) -> np.ndarray:
    """Unit-std Gaussian noise with radial power spectrum ~ k^-slope (k in cycles per map)."""
    white = rng.standard_normal((SIZE, SIZE))
    ky = np.fft.fftfreq(SIZE)[:, None] * SIZE
    kx = np.fft.rfftfreq(SIZE)[None, :] * SIZE
    k = np.sqrt(kx * kx + ky * ky)
    filt = np.where(k < kmin, 0.0, np.maximum(k, kmin) ** (-slope / 2)) * np.exp(-0.5 * (k / SKIN_ROLLOFF) ** 2)
    f = np.fft.irfft2(np.fft.rfft2(white) * filt, s=(SIZE, SIZE))
    return (f / (f.std() + 1e-12)).astype(np.float32)


def _soft_region(center, radii, angle: float = 0.0) -> np.ndarray:
    rr, cc = np.mgrid[0:SIZE, 0:SIZE].astype(np.float64) + 0.5
    y, x = rr - center[0], cc - center[1]
    ca, sa = np.cos(np.deg2rad(angle)), np.sin(np.deg2rad(angle))
    u, v = (x * ca - y * sa) / radii[1], (x * sa + y * ca) / radii[0]
    return np.exp(-0.5 * (u * u + v * v) ** 2).astype(np.float32)


@functools.lru_cache(maxsize=1)
def _region_fields() -> dict[str, np.ndarray]:
    """Smooth weights for brows, beard area and per-region skin texture strength."""
    brow_r = (_L(17) + _L(19) + _L(21)) / 3
    brow_l = (_L(22) + _L(24) + _L(26)) / 3
    brows = _soft_region(brow_r + [2, 0], (6, 28), -10) + _soft_region(brow_l + [2, 0], (6, 28), 10)
    beard = (_soft_region(_L(57) + [28, 0], (24, 48)) + _soft_region(_L(51) - [8, 0], (6, 30))
             + _soft_region((195, 60), (30, 22)) + _soft_region((195, 196), (30, 22)))
    # pores are strongest on nose and cheeks, weaker on the eyelids
    pores = (0.7 + 0.5 * _soft_region((125, 128), (30, 18)) + 0.3 * _soft_region((130, 70), (30, 30))
             + 0.3 * _soft_region((130, 186), (30, 30)) - 0.5 * _soft_region(_L(37) * 0.5 + _L(40) * 0.5, (6, 16))
             - 0.5 * _soft_region(_L(44) * 0.5 + _L(46) * 0.5, (6, 16)))
    weights = {"forehead": _soft_region((24, MID_COL), (22, 60)),
               "cheeks": _soft_region((135, 62), (28, 26)) + _soft_region((135, 194), (28, 26)),
               "nose": _soft_region((95, MID_COL), (28, 12)), "chin": _soft_region((222, MID_COL), (20, 40))}
    total = sum(weights.values())
    rest = np.clip(1 - total, 0, 1)
    texture = sum(TEXTURE_REGION_STD[k] * w for k, w in weights.items()) + TEXTURE_REGION_STD["other"] * rest
    texture = texture / np.maximum(total + rest, 1e-6)
    return {"brows": np.clip(brows, 0, 1), "beard": np.clip(beard, 0, 1), "pores": np.clip(pores, 0.2, 1.6),
            "texture": texture.astype(np.float32)}


def _textures(ident: Identity) -> dict[str, np.ndarray]:
    """Cached per-identity fields: face mask, normaliser, young/old skin texture, hair noise, rim."""
    c = ident._cache
    if "drive_idx" not in c:
        c.update(_element_arrays(ident))
    if "young" in c:
        return c

    rng = np.random.default_rng(ident.texture_seed)
    mask = face_mask(ident.edge_jitter)
    mf = mask.astype(np.float32)
    regions = _region_fields()
    fine = _spectral_noise(rng, ident.noise_slope, kmin=SKIN_KMIN)
    fine = fine * (1 + TEXTURE_KURTOSIS * fine * fine)
    fine /= (fine - gaussian_blur(fine, 1.5)).std() + 1e-9
    inside = distance_to(~mask.astype(bool), limit=TEXTURE_EDGE_PX[-1]).astype(np.float32)
    edge = np.interp(inside, TEXTURE_EDGE_PX, TEXTURE_EDGE_STD)
    strength = np.where(inside < TEXTURE_EDGE_PX[2], edge, np.maximum(edge, regions["texture"]))
    n = int(ident.pore_density * mask.sum())
    pr, pc = rng.integers(0, SIZE, n), rng.integers(0, SIZE, n)
    depths = rng.uniform(0.4, 1.0, n) * ident.pore_depth
    imp = np.zeros((SIZE, SIZE), np.float32)
    np.add.at(imp, (pr, pc), -depths.astype(np.float32))
    pores = {}
    for key, s in (("young", ident.pore_size), ("old", ident.pore_size * 1.2)):
        pores[key] = gaussian_blur(imp, s) * (2 * np.pi * s * s)
    hair = _spectral_noise(rng, 0.6, kmin=20.0)
    c["mask"] = mask
    fam = [f for _, f, _, _ in anatomy_curves()]
    c["anatomy_gain"] = np.array([ident.anatomy_gains.get(f, 1.0) for f in fam], np.float32)
    c["norm"] = gaussian_blur(mf, GAUSSIAN_SIGMA) + 1e-6
    texture = ident.noise_amp * TEXTURE_GAIN * strength * fine
    c["young"] = (texture + pores["young"] * regions["pores"]).astype(np.float32)
    c["old"] = (1.15 * texture + 1.2 * pores["old"] * regions["pores"]).astype(np.float32)  # no blotches: finer, deeper
    c["hair"] = (hair * (ident.brow_hair * regions["brows"] + ident.beard * regions["beard"])).astype(np.float32)
    for key in ("young", "old"):  # the display texture: nothing finer than about 2 px (see render's `fine`)
        c[key + "_smooth"] = gaussian_blur(c[key] + c["hair"], SMOOTH_TEXTURE_PX).astype(np.float32)
    c["fade"] = edge_fade(mask)
    c["rim"] = (ident.rim * np.exp(-0.5 * ((inside - 2.0) / 1.5) ** 2) * mask).astype(np.float32)
    return c


def _element_arrays(ident: Identity) -> dict[str, np.ndarray]:
    """Per-element response parameters as vectors, for a vectorised amplitude computation."""
    els = ident.elements
    fam_gain = np.array([ident.gains.get(e.family, 1.0) for e in els], np.float32)
    return {
        "drive_idx": np.array([DRIVE_NAMES.index(e.drive) for e in els], np.int64),
        "depth": np.array([e.sign * e.depth for e in els], np.float32) * fam_gain,
        "rest0": np.array([e.rest0 for e in els], np.float32),
        "rest_max": np.array([e.rest_max for e in els], np.float32),
        "onset": np.array([e.onset for e in els], np.float32),
        "dyn": np.array([e.dyn for e in els], np.float32),
        "thr": np.array([e.threshold for e in els], np.float32),
        "stretched": np.array([e.family in _STRETCHED for e in els], np.float32),
    }


# ---- identity sampling -----------------------------------------------------------------------------------------

def _side_points(pts: np.ndarray, side: str, rng: np.random.Generator, asym: float) -> np.ndarray:
    """Points designed on the image-left (subject-right, "R") side, mirrored for "L" with a small jitter."""
    if side == "R":
        return pts
    return _mirror(pts) + rng.normal(0, asym, 2)


def _forehead(rng, out: list) -> None:
    n = int(rng.integers(3, 8))
    top, bottom = rng.uniform(6, 12), rng.uniform(28, 34)
    ys = np.sort(rng.uniform(top, bottom, n)) if rng.uniform() < 0.3 else np.linspace(top, bottom, n)
    ys = ys + rng.normal(0, 0.8, n)
    curv, dip = rng.uniform(-2, 7), rng.uniform(-3, 3)
    for k, y in enumerate(ys):
        half = np.interp(y, FACE_EDGE_ROWS, FACE_EDGE_RIGHT) - MID_COL - rng.uniform(10, 25)
        cols = np.linspace(MID_COL - half, MID_COL + half, 40)
        x = (cols - MID_COL) / 70
        rows = y + curv * x * x + dip * np.exp(-x * x / 0.08) + rng.normal(0, 0.3)
        pts = _wobble(np.stack([rows, cols], 1), rng, rng.uniform(0.3, 1.5))
        cuts = np.sort(rng.choice(np.arange(6, 34), int(rng.integers(1, 5)), replace=False))
        pieces = np.split(np.arange(40), cuts)
        static = rng.uniform() < 0.7
        onset = rng.uniform(22, 60)
        for piece in pieces:
            if len(piece) < 4 or rng.uniform() < 0.12:
                continue
            seg = pts[piece[1:-1]] if len(piece) > 6 else pts[piece]
            mid = seg[:, 1].mean() - MID_COL
            drive = "forehead_C" if abs(mid) < 28 else ("forehead_L" if mid > 0 else "forehead_R")
            out.append(Element("static" if static else "dynamic", "forehead", drive, seg,
                               width=rng.uniform(1.2, 2.2), depth=WRINKLE_DEPTH * rng.uniform(0.6, 1.2),
                               rest_max=rng.uniform(0.5, 0.9) if static else 0.3, onset=onset,
                               threshold=rng.uniform(0, 0.35) + 0.05 * k, shoulder=0.3))


def _glabella(rng, out: list, asym: float) -> None:
    for side in "RL":
        for k in range(int(rng.integers(1, 4))):
            x = MID_COL - rng.uniform(4, 13)
            top, bot = rng.uniform(46, 56), rng.uniform(70, 80)
            tilt = rng.uniform(-1, 6)
            p = _bezier((top, x - tilt), (0.5 * (top + bot), x - tilt * 0.3 + rng.uniform(-2, 2)), (bot, x))
            out.append(Element("dynamic", "glabella", "glabella_" + side, _side_points(p, side, rng, asym),
                               width=rng.uniform(1.2, 2.0), depth=WRINKLE_DEPTH * rng.uniform(0.8, 1.4),
                               rest_max=0.45, onset=rng.uniform(28, 50), threshold=rng.uniform(0, 0.35) + 0.1 * k,
                               shoulder=0.35))
    if rng.uniform() < 0.7:  # the procerus line: across the nasal root, below and between the glabellar lines
        y = rng.uniform(81, 87)
        half = 5.0 + 0.5 * (y - 81)  # 5-8 px: it spanned MID_COL +-10 on the row where the glabellar lines
        # end (70-80), at the columns where they run (4-13 px out), so the three drew a box (issue 29, point 4)
        p = _bezier((y, MID_COL - half), (y - rng.uniform(-2, 2) - 1.5, MID_COL), (y, MID_COL + half), 12)
        out.append(Element("dynamic", "glabella", "procerus", p, width=1.4, depth=WRINKLE_DEPTH * 0.8,
                           rest_max=0.3, onset=45, threshold=rng.uniform(0.1, 0.4), taper_power=1.0))


def _crows_feet(rng, out: list, asym: float) -> None:
    canthus = _L(36) + [0, -3]
    for side in "RL":
        n = int(rng.integers(3, 7))
        angles = np.sort(rng.uniform(-50, 50, n)) + 180  # pointing to image-left (outward for R side)
        for k, a in enumerate(angles):
            p = _arc(canthus, a, rng.uniform(4, 9), rng.uniform(10, 24), rng.uniform(-0.15, 0.15))
            p = _wobble(p, rng, 0.5)
            out.append(Element("dynamic", "crow", "crow_" + side, _side_points(p, side, rng, asym),
                               width=rng.uniform(1.0, 1.6), depth=WRINKLE_DEPTH * rng.uniform(0.6, 1.1),
                               rest_max=0.4, onset=rng.uniform(28, 50), threshold=rng.uniform(0, 0.4),
                               shoulder=0.3))


def _under_eye(rng, out: list, asym: float) -> None:
    lid = np.array([_L(36), _L(41), _L(40), _L(39)])
    for side in "RL":
        for k in range(int(rng.integers(1, 4))):  # the first follows the lid 5-9 px below it, the others run
            # parallel to it 4.5-6 px further down each: offsets drawn per line (5-9 + 4.5 k) put two lines
            # ~1 px apart, a double, beaded line along the lower lid at 70 on a smile (issue 29, point 6)
            first = rng.uniform(5, 9) if k == 0 else first
            step = 0.0 if k == 0 else step + rng.uniform(4.5, 6.0)
            p = _bezier(lid[0] + [first * 0.6 + step, -3], 0.5 * (lid[1] + lid[2]) + [first + 2 + step, 0],
                        lid[3] + [first * 0.7 + step, 2])
            out.append(Element("dynamic", "undereye", "undereye_" + side, _side_points(_wobble(p, rng, 0.3), side, rng, asym),
                               width=rng.uniform(1.0, 1.6), depth=WRINKLE_DEPTH * rng.uniform(0.5, 0.9),
                               rest_max=0.7, onset=rng.uniform(25, 55), threshold=rng.uniform(0, 0.4)))


def _nasolabial(rng, out: list, asym: float) -> None:
    for side in "RL":
        top = _L(31) + [rng.uniform(-7, -2), rng.uniform(-9, -5)]
        end = _L(48) + [rng.uniform(8, 18), rng.uniform(-12, -5)]
        ctrl = 0.5 * (top + end) + [0, -rng.uniform(4, 10)]
        p = _wobble(_bezier(top, ctrl, end, 30), rng, 0.5)
        out.append(Element("dynamic", "nasolabial", "nasolabial_" + side, _side_points(p, side, rng, asym),
                           width=rng.uniform(1.6, 2.4), depth=WRINKLE_DEPTH * rng.uniform(0.5, 0.9),
                           rest0=rng.uniform(0.2, 0.4), rest_max=0.6, onset=16, threshold=0.0,
                           taper_power=0.4, shoulder=0.4))
        if rng.uniform() < 0.6:  # a second, lateral smile line
            q = p[6:] + [rng.uniform(1, 4), -rng.uniform(4, 8)]
            out.append(Element("dynamic", "nasolabial", "nasolabial_" + side, _side_points(q, side, rng, asym),
                               width=rng.uniform(1.2, 2.0), depth=WRINKLE_DEPTH * rng.uniform(0.5, 0.9),
                               rest_max=0.4, onset=rng.uniform(30, 55), threshold=rng.uniform(0.15, 0.45)))


def _bunny(rng, out: list, asym: float) -> None:
    for side in "RL":
        for k in range(int(rng.integers(2, 5))):  # a fan of spaced oblique lines down the nasal sidewall: starts
            # 5 px apart (4.2 px across the lines), each turned 8 deg further down. Starts drawn anywhere in rows
            # 88-108 within 4 px of column overlapped and crumpled into one patch in a sneer (issue 29, point 5)
            start = np.array([89 + 5 * k + rng.uniform(-0.5, 0.5), MID_COL - 6 - 1.5 * k + rng.uniform(-0.5, 0.5)])
            p = _arc(start, 200 + 8 * k + rng.uniform(-3, 3), 0, rng.uniform(7, 12), rng.uniform(-0.1, 0.1), 10)
            out.append(Element("dynamic", "bunny", "bunny_" + side, _side_points(p, side, rng, asym),
                               width=rng.uniform(1.0, 1.5), depth=WRINKLE_DEPTH * rng.uniform(0.6, 1.0),
                               rest_max=0.2, onset=50, threshold=rng.uniform(0, 0.4)))


def _perioral(rng, out: list) -> None:
    for k in range(int(rng.integers(4, 12))):
        upper = rng.uniform() < 0.6
        c = rng.uniform(98, 158)
        if abs(c - MID_COL) < 6:
            continue
        if upper:
            y0 = np.interp(c, [92, 111, 128, 144, 162], [176, 165, 165, 165, 176]) - 1.5
            p = _arc((y0, c), 90 + rng.uniform(-20, 20) + (c - MID_COL) * 0.4, 0, rng.uniform(5, 11), rng.uniform(-0.2, 0.2), 8)
        else:
            y0 = np.interp(c, [92, 114, 128, 138, 162], [180, 188, 190, 188, 180]) + 1.5
            p = _arc((y0, c), -90 + rng.uniform(-20, 20) - (c - MID_COL) * 0.4, 0, rng.uniform(4, 9), rng.uniform(-0.2, 0.2), 8)
        out.append(Element("dynamic", "perioral", "perioral", p, width=rng.uniform(0.9, 1.3),
                           depth=WRINKLE_DEPTH * rng.uniform(0.5, 0.9), rest_max=0.6, onset=rng.uniform(40, 65),
                           threshold=rng.uniform(0, 0.4), shoulder=0.3))


def _chin(rng, out: list) -> None:
    y = _L(57)[0] + rng.uniform(11, 16)
    p = _bezier((y + 3, MID_COL - 18), (y - 3, MID_COL), (y + 3, MID_COL + 18), 16)
    out.append(Element("dynamic", "mentolabial", "mentolabial", p, width=rng.uniform(1.6, 2.4),
                       depth=WRINKLE_DEPTH * rng.uniform(0.7, 1.2), rest0=0.3, rest_max=0.5, onset=30,
                       threshold=0.0))
    for k in range(int(rng.integers(8, 16))):  # dimpling ("peau d'orange") of the mentalis
        c = np.array([rng.uniform(y + 6, y + 30), MID_COL + rng.uniform(-20, 20)])
        r = rng.uniform(1.5, 3.0)
        out.append(Element("blob", "chin", "chin", c[None], depth=WRINKLE_DEPTH * rng.uniform(0.4, 0.9),
                           radius=(r, r * rng.uniform(0.8, 1.4), rng.uniform(0, 180)), threshold=rng.uniform(0, 0.3)))
    out.append(Element("blob", "chin", "chin", np.array([[y + 18, MID_COL]]), depth=WRINKLE_DEPTH * 0.4,
                       sign=1.0, radius=(10.0, 16.0, 0.0)))


def _marionette(rng, out: list, asym: float) -> None:
    for side in "RL":
        start = _L(48) + [rng.uniform(3, 6), rng.uniform(-3, 0)]
        p = _arc(start, rng.uniform(-110, -95), 0, rng.uniform(16, 28), rng.uniform(-0.15, 0.1), 14)
        out.append(Element("dynamic", "marionette", "marionette_" + side, _side_points(p, side, rng, asym),
                           width=rng.uniform(1.4, 2.2), depth=WRINKLE_DEPTH * rng.uniform(0.7, 1.1),
                           rest_max=0.7, onset=rng.uniform(35, 55), threshold=rng.uniform(0, 0.2)))
        d = _L(48) + [rng.uniform(-6, 4), -rng.uniform(6, 10)]
        q = _arc(d, rng.uniform(-100, -70), -5, rng.uniform(10, 16), rng.uniform(-0.2, 0.2), 10)
        out.append(Element("dynamic", "dimple", "dimple_" + side, _side_points(q, side, rng, asym),
                           width=rng.uniform(1.3, 2.0), depth=WRINKLE_DEPTH * rng.uniform(0.6, 1.0),
                           rest_max=0.2, onset=45, threshold=rng.uniform(0, 0.3)))


def _eyelid_crinkles(rng, out: list, asym: float) -> None:
    """Short lines on the upper lids that show when the eyes close (the lids themselves are anatomy)."""
    for side, idx in (("R", (36, 37, 38, 39)), ("L", (45, 44, 43, 42))):
        upper = np.array([_L(i) for i in idx])
        up = _bezier(upper[0], 0.5 * (upper[1] + upper[2]) + [-3, 0], upper[3])
        for k in range(3):
            p = _bezier(up[4] + [-2.0 - 1.5 * k, 0], up[12] + [-3.5 - 1.5 * k, 0], up[20] + [-2.0 - 1.5 * k, 0], 10)
            out.append(Element("dynamic", "eyelid", "eyelid_" + side, p + rng.normal(0, 0.5, 2), width=0.9,
                               depth=WRINKLE_DEPTH * 0.5, threshold=0.3 + 0.15 * k))


_FINE_AREAS = (  # (centre row, centre col, half-height, half-width, direction deg, spread deg) for fine lines;
    # repeated entries weight the draw towards where the real masks are densest (forehead, glabella, eyes, chin);
    # the eighth was the nose tip (125, 128, 6, 6): ~10 criss-crossing lines in 12 px (issue 29, point 5)
    (20, 128, 14, 58, 0, 15), (20, 128, 14, 58, 0, 15), (20, 128, 14, 58, 0, 40), (100, 60, 14, 18, 120, 30),
    (100, 196, 14, 18, 60, 30), (150, 55, 22, 18, 100, 25), (150, 200, 22, 18, 80, 25), (20, 128, 14, 58, 0, 40),
    (212, 128, 14, 28, 0, 60), (212, 128, 14, 28, 90, 40), (62, 128, 10, 10, 90, 25), (62, 128, 10, 10, 0, 30),
    (92, 86, 6, 18, 0, 25), (92, 170, 6, 18, 0, 25), (70, 86, 5, 20, 0, 20), (70, 170, 5, 20, 0, 20),
)


FINE_DEPTH = 0.08  # a fine line's depth scale (model units): at most ~0.14 (0.4 mm at the rig's 3 mm a unit) at
# rest at 70, after its rest ramp and the 1.5x aging. Fine static lines are tens of um to ~0.2 mm deep
# (assumed, the order of Akazaki et al. 2002, Br J Dermatol 147:689, for non-crow's-feet furrows). At
# WRINKLE_DEPTH (0.22) they reached 0.4 units (1.2 mm) at 70: 40-100 of them over the face, their tapered
# ends and raised sides off the line map, read as comma- and C-shaped lumps (issue 29, point 3). 0.04 (0.2 mm)
# cost the refitted change model 0.005 of the real skin contrast (static lines it no longer saw); 0.08 0.001


def _fine_line(rng: np.random.Generator, onset: float | None = None) -> Element:
    """One short static line at a plausible place (fine wrinkles; also what `with_line_edit` adds)."""
    cy, cx, hy, hx, ang, spread = _FINE_AREAS[int(rng.integers(len(_FINE_AREAS)))]
    c = np.array([cy + rng.uniform(-hy, hy), cx + rng.uniform(-hx, hx)])
    a = ang + rng.uniform(-spread, spread) + (180 if rng.uniform() < 0.5 else 0)
    p = _arc(c, a, -rng.uniform(3, 8), rng.uniform(7, 18), rng.uniform(-0.25, 0.25), 10)
    return Element("static", "fine", "none", p, width=rng.uniform(0.9, 1.4),
                   depth=FINE_DEPTH * rng.uniform(0.45, 0.8), rest0=float(rng.uniform(0.0, 0.7) ** 2),
                   rest_max=1.0,
                   onset=rng.uniform(16, 60) if onset is None else onset)


def sample_identity(rng: np.random.Generator) -> Identity:
    """A random person: outline, skin, static and dynamic wrinkles, per-family gains (all seeded by `rng`)."""
    seed = int(rng.integers(2**63))
    g = np.random.default_rng(seed)
    asym = g.uniform(0.3, 1.5)
    els: list[Element] = []
    _eyelid_crinkles(g, els, asym)
    _forehead(g, els)
    _glabella(g, els, asym)
    _crows_feet(g, els, asym)
    _under_eye(g, els, asym)
    _nasolabial(g, els, asym)
    _bunny(g, els, asym)
    _perioral(g, els)
    _chin(g, els)
    _marionette(g, els, asym)
    els += [_fine_line(g) for _ in range(int(g.integers(40, 100)))]
    families = {e.family for e in els}
    gains = {f: float(g.lognormal(0, 0.3)) for f in sorted(families)}
    sigma = ANATOMY_GAIN_SIGMA
    anatomy_gains = {f: float(ANATOMY_SHARPNESS * g.lognormal(-0.5 * sigma * sigma, sigma))
                     for f in sorted({f for _, f, _, _ in anatomy_curves()} - {"tissue"})}
    identity = Identity(
        seed=seed, elements=tuple(els), gains=gains, texture_seed=int(g.integers(2**63)),
        noise_amp=float(g.uniform(*SKIN_NOISE_AMP)), noise_slope=float(g.uniform(*SKIN_SLOPE)),
        pore_density=float(g.uniform(*PORE_DENSITY)), pore_depth=float(g.uniform(*PORE_DEPTH)),
        pore_size=float(g.uniform(0.7, 1.1)), brow_hair=float(g.uniform(0.05, 0.12)),
        beard=float(g.uniform(0.02, 0.06)) if g.uniform() < 0.35 else 0.0, rim=float(g.uniform(*RIM_AMP)),
        edge_jitter=tuple(float(x) for x in g.normal(0, 2.5, 12)), asymmetry=float(asym),
        anatomy_gains=anatomy_gains)
    # drawn last, so the pads (added after the rest) leave every earlier draw of a seed as it was
    identity.anatomy_gains["tissue"] = float(ANATOMY_SHARPNESS * g.lognormal(-0.5 * sigma * sigma, sigma))
    return identity


# ---- rendering -----------------------------------------------------------------------------------------------

def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def amplitudes(identity: Identity, expression: np.ndarray, age: float) -> np.ndarray:
    """Signed depth (model units) of every element of `identity` under `expression` and `age`."""
    c = _textures(identity)
    e = np.clip(np.asarray(expression, np.float32).reshape(N_CHANNELS), 0.0, 1.0)
    drive = np.clip(_DRIVE_MATRIX @ e, 0.0, 1.0)[c["drive_idx"]]
    a = float(np.clip(age, AGE_MIN, OLDEST))
    rest = c["rest0"] + c["rest_max"] * np.clip((a - c["onset"]) / 25.0, 0.0, 1.0)
    dyn = c["dyn"] * _smoothstep((drive - c["thr"]) / 0.5)
    aging = 1.0 + 0.5 * np.clip((a - 25.0) / 45.0, 0.0, 1.0)
    stretch = 1.0 - c["stretched"] * (0.6 * e[_ch("cheekPuff")] + 0.2 * e[_ch("jawOpen")])
    return (c["depth"] * (rest + dyn) * aging * stretch).astype(np.float32)


def anatomy_amplitudes(identity: Identity, expression: np.ndarray, features: float = 1.0) -> np.ndarray:
    """Signed depth (model units) of every anatomy curve of `identity` under `expression`; the base-mesh
    residue curves (`residue_curves`) times `features`."""
    rest, per_channel = anatomy_response()
    e = np.clip(np.asarray(expression, np.float32).reshape(N_CHANNELS), 0.0, 1.0)
    scale = np.where(residue_curves(), np.float32(features), np.float32(1.0))
    return ((rest + per_channel @ e) * _textures(identity)["anatomy_gain"] * scale).astype(np.float32)


def render(identity: Identity, expression: np.ndarray, age: float, anatomy: bool = True, features: float = 1.0,
           fine: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Render (displacement float32 (256, 256) model units, lines bool (256, 256)) for one expression and age.

    The displacement is high-passed (Gaussian sigma 10 inside the face), fades to 0 over the outer FADE_PX
    of the face mask and is exactly 0 outside it; `lines` holds the 1-px centrelines of the wrinkles and
    creases whose valley is at least VISIBLE_DEPTH deep. Deterministic: equal inputs give equal outputs.
    `anatomy=False` leaves the fitted anatomy library out (the calibration fits it to what the rest of the
    face leaves over); `features` scales its base-mesh residue layer (lids, lips, nose: 1 as in FaceScape's
    maps, 0 for a mesh that models its own features); `fine` is the share of the skin texture finer than
    2 px (1: the fitted scan texture the model trains on; 0: a clean map for display, where pores and
    texture finer than a pixel belong to a higher-resolution layer).
    """

    c = _textures(identity)
    a = float(np.clip(age, AGE_MIN, OLDEST))
    w_old = (a - AGE_MIN) / (OLDEST - AGE_MIN)
    skin = (1 - w_old) * c["young"] + w_old * c["old"] + c["hair"]
    if fine != 1.0:
        skin = fine * skin + (1.0 - fine) * ((1 - w_old) * c["young_smooth"] + w_old * c["old_smooth"])
    d = skin + c["rim"]
    amps = amplitudes(identity, expression, a)
    lines = np.zeros(SIZE * SIZE, bool)
    for e, amp in zip(identity.elements, amps):
        if abs(amp) < 1e-4:
            continue
        r0, c0, patch, pix, taper = _template(e)
        if patch.size:
            d[r0:r0 + patch.shape[0], c0:c0 + patch.shape[1]] += amp * patch
        if pix.size and amp < 0:
            lines[pix[-amp * taper >= VISIBLE_DEPTH]] = True
    if anatomy:
        layer = np.zeros((SIZE, SIZE), np.float32)
        templates = _anatomy_templates()
        for (r0, c0, patch, _, _), amp in zip(templates, anatomy_amplitudes(identity, expression, features)):
            if patch.size:
                layer[r0:r0 + patch.shape[0], c0:c0 + patch.shape[1]] += amp * patch
        flat = layer.ravel()
        features = np.zeros(SIZE * SIZE, bool)
        order, pixels, segment, sizes, bounds = _copy_pixels()
        means = np.bincount(segment, weights=flat[pixels], minlength=len(order)) / np.maximum(sizes, 1)
        for a, b in zip(bounds[:-1], bounds[1:]):  # per base curve, the copy along its deepest valley
            pix = templates[order[a + int(np.argmin(means[a:b]))]][3]
            features[pix[flat[pix] <= -ANATOMY_LINE_DEPTH]] = True
        lines |= thin(features.reshape(SIZE, SIZE)).ravel()  # neighbouring valleys: 1-px centrelines
        d += layer
    return finish(d, c["mask"], c["norm"], c["fade"]), lines.reshape(SIZE, SIZE) & c["mask"]


LINES_TO_COME_AGE = 70.0  # a generated face's line map also holds the lines it will show by this age


def lifetime_lines(identity: Identity, age: float, now: np.ndarray | None = None) -> np.ndarray:
    """Bool (256, 256): the wrinkle lines `identity` shows at rest at `age`, and those it will show by
    LINES_TO_COME_AGE: where its own lines will deepen and new ones appear as it ages (its line map).
    `now`: the lines at `age`, when the caller has them already (`render(identity, zero, age, features=0.0)`)."""
    zero = np.zeros(N_CHANNELS, np.float32)
    if now is None:
        now = render(identity, zero, age, features=0.0)[1]
    return now | render(identity, zero, max(age, LINES_TO_COME_AGE), features=0.0)[1]


# ---- line edits and expressions ------------------------------------------------------------------------------

def with_line_edit(identity: Identity, rng: np.random.Generator, age: float | None = None) -> Identity:
    """The same person with one static wrinkle line added (at a plausible place) or one removed.

    With `age`, a removed line is one visible at neutral at that age (so the pair differs) and an added
    line is visible at that age; without, the removed line is the earliest-onset static one of a random
    pick of three, and the added line shows from age 16. Texture and the other elements are shared.
    """
    static = [i for i, e in enumerate(identity.elements) if e.kind == "static"]
    if age is not None:  # keep lines that show at neutral with >= 8 pixels no other line covers
        amps = amplitudes(identity, np.zeros(N_CHANNELS, np.float32), age)
        mask = _textures(identity)["mask"].ravel()
        vis = {}
        for i, (e, amp) in enumerate(zip(identity.elements, amps)):
            pix, taper = _template(e)[3:]
            if pix.size and amp < 0:
                vis[i] = pix[(-amp * taper >= VISIBLE_DEPTH) & mask[pix]]
        cover = np.bincount(np.concatenate(list(vis.values()) + [np.zeros(0, np.int64)]), minlength=SIZE * SIZE)
        static = [i for i in static if i in vis and (cover[vis[i]] == 1).sum() >= 8]
    els = list(identity.elements)
    if static and rng.uniform() < 0.5:
        if age is None:
            pick = rng.choice(static, min(3, len(static)), replace=False)
            drop = min(pick, key=lambda i: els[i].onset)
        else:
            drop = static[int(rng.integers(len(static)))]
        del els[int(drop)]
    else:
        new = _fine_line(rng, onset=16.0)
        new.depth = WRINKLE_DEPTH * rng.uniform(0.7, 1.1)
        els.append(new)
    cache = {k: v for k, v in identity._cache.items() if k in ("mask", "norm", "young", "old", "hair", "rim",
                                                                "anatomy_gain", "young_smooth", "old_smooth",
                                                                "fade")}
    return dataclasses.replace(identity, elements=tuple(els), _cache=cache)


_KEYS = np.stack([KEY_EXPRESSIONS[k] for k in KEY_EXPRESSIONS]).astype(np.float32)


def random_expression(rng: np.random.Generator) -> np.ndarray:
    """A plausible 51-vector in [0, 1]: a key expression (scaled), a blend of two or three, or sparse channels."""
    kind = rng.uniform()
    if kind < 0.3:
        e = _KEYS[int(rng.integers(len(_KEYS)))] * rng.uniform(0.5, 1.4)
    elif kind < 0.7:
        idx = rng.choice(len(_KEYS), int(rng.integers(2, 4)), replace=False)
        e = (rng.dirichlet(np.ones(len(idx))) * rng.uniform(0.8, 2.0)) @ _KEYS[idx]
    else:
        e = np.zeros(N_CHANNELS, np.float32)
        ch = rng.choice(N_CHANNELS, int(rng.integers(1, 6)), replace=False)
        e[ch] = rng.uniform(0.2, 1.0, len(ch))
        if rng.uniform() < 0.5:  # symmetric partner for sided channels
            e = np.maximum(e, mirror_channels(e))
    return np.clip(e, 0.0, 1.0).astype(np.float32)


@functools.lru_cache(maxsize=1)
def _partner() -> np.ndarray:

    p = np.arange(N_CHANNELS)
    for ch in CHANNELS:
        if ch.facescape.endswith(("_L", "_R")):
            other = ch.facescape[:-1] + ("R" if ch.facescape.endswith("L") else "L")
            p[ch.index] = next(c.index for c in CHANNELS if c.facescape == other)
    return p


def mirror_channels(e: np.ndarray) -> np.ndarray:
    return e[_partner()]
