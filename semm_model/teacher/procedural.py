"""The procedural teacher: seeded identities rendered under any expression (51 channels) and age, composed
from the teacher's parts (`render`, `lifetime_lines`, `with_line_edit`).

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

Parts: `constants` (sizes and fitted numbers), `drives` (family -> channels), `elements` (a face as data
and its template patches), `anatomy` (the shared, fitted library), `skin` (outline, regions, texture and
the cached per-identity fields), `sampling` (`sample_identity`), `expressions` (`random_expression`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..maps.high_pass import GAUSSIAN_SIGMA
from ..maps.image_ops import gaussian_blur, thin
from ..maps.regions import edge_fade
from ..vocabulary import AGE_MIN, N_CHANNELS
from .anatomy import (ANATOMY_LINE_DEPTH, anatomy_curves, anatomy_response, anatomy_templates, copy_pixels,
                      residue_curves)
from .constants import OLDEST, SIZE, VISIBLE_DEPTH, WRINKLE_DEPTH, channel_number
from .drives import DRIVE_MATRIX
from .elements import Identity, element_template
from .sampling import fine_line
from .skin import face_mask, identity_fields


def anatomy_bases() -> np.ndarray:
    """Every anatomy curve at unit depth on the default face, as a render shows it (`finish`): (n, 256, 256)
    float32. The teacher is linear in the curves' depths, so these are what the calibration fits and what
    the change model's exact anatomy share is made of."""
    mask = face_mask()
    norm, fade = gaussian_blur(mask.astype(np.float32), GAUSSIAN_SIGMA) + 1e-6, edge_fade(mask)
    out = np.zeros((len(anatomy_curves()), SIZE, SIZE), np.float32)
    for i, (r0, c0, patch, _, _) in enumerate(anatomy_templates()):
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


# ---- rendering -----------------------------------------------------------------------------------------------

def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def amplitudes(identity: Identity, expression: np.ndarray, age: float) -> np.ndarray:
    """Signed depth (model units) of every element of `identity` under `expression` and `age`."""
    c = identity_fields(identity)
    e = np.clip(np.asarray(expression, np.float32).reshape(N_CHANNELS), 0.0, 1.0)
    drive = np.clip(DRIVE_MATRIX @ e, 0.0, 1.0)[c["drive_idx"]]
    a = float(np.clip(age, AGE_MIN, OLDEST))
    rest = c["rest0"] + c["rest_max"] * np.clip((a - c["onset"]) / 25.0, 0.0, 1.0)
    dyn = c["dyn"] * _smoothstep((drive - c["thr"]) / 0.5)
    aging = 1.0 + 0.5 * np.clip((a - 25.0) / 45.0, 0.0, 1.0)
    stretch = 1.0 - c["stretched"] * (0.6 * e[channel_number("cheekPuff")] + 0.2 * e[channel_number("jawOpen")])
    return (c["depth"] * (rest + dyn) * aging * stretch).astype(np.float32)


def anatomy_amplitudes(identity: Identity, expression: np.ndarray, features: float = 1.0) -> np.ndarray:
    """Signed depth (model units) of every anatomy curve of `identity` under `expression`; the base-mesh
    residue curves (`residue_curves`) times `features`."""
    rest, per_channel = anatomy_response()
    e = np.clip(np.asarray(expression, np.float32).reshape(N_CHANNELS), 0.0, 1.0)
    scale = np.where(residue_curves(), np.float32(features), np.float32(1.0))
    return ((rest + per_channel @ e) * identity_fields(identity)["anatomy_gain"] * scale).astype(np.float32)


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

    c = identity_fields(identity)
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
        r0, c0, patch, pix, taper = element_template(e)
        if patch.size:
            d[r0:r0 + patch.shape[0], c0:c0 + patch.shape[1]] += amp * patch
        if pix.size and amp < 0:
            lines[pix[-amp * taper >= VISIBLE_DEPTH]] = True
    if anatomy:
        layer = np.zeros((SIZE, SIZE), np.float32)
        templates = anatomy_templates()
        for (r0, c0, patch, _, _), amp in zip(templates, anatomy_amplitudes(identity, expression, features)):
            if patch.size:
                layer[r0:r0 + patch.shape[0], c0:c0 + patch.shape[1]] += amp * patch
        flat = layer.ravel()
        features = np.zeros(SIZE * SIZE, bool)
        order, pixels, segment, sizes, bounds = copy_pixels()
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


# ---- line edits ------------------------------------------------------------------------------------------

def with_line_edit(identity: Identity, rng: np.random.Generator, age: float | None = None) -> Identity:
    """The same person with one static wrinkle line added (at a plausible place) or one removed.

    With `age`, a removed line is one visible at neutral at that age (so the pair differs) and an added
    line is visible at that age; without, the removed line is the earliest-onset static one of a random
    pick of three, and the added line shows from age 16. Texture and the other elements are shared.
    """
    static = [i for i, e in enumerate(identity.elements) if e.kind == "static"]
    if age is not None:  # keep lines that show at neutral with >= 8 pixels no other line covers
        amps = amplitudes(identity, np.zeros(N_CHANNELS, np.float32), age)
        mask = identity_fields(identity)["mask"].ravel()
        vis = {}
        for i, (e, amp) in enumerate(zip(identity.elements, amps)):
            pix, taper = element_template(e)[3:]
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
        new = fine_line(rng, onset=16.0)
        new.depth = WRINKLE_DEPTH * rng.uniform(0.7, 1.1)
        els.append(new)
    cache = {k: v for k, v in identity._cache.items() if k in ("mask", "norm", "young", "old", "hair", "rim",
                                                                "anatomy_gain", "young_smooth", "old_smooth",
                                                                "fade")}
    return dataclasses.replace(identity, elements=tuple(els), _cache=cache)
