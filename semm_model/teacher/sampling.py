"""Seeded people: where each wrinkle family's lines are placed on a face, and `sample_identity`, a random
person (outline, skin, wrinkles, per-family gains)."""

from __future__ import annotations

import numpy as np

from .anatomy import ANATOMY_GAIN_SIGMA, ANATOMY_SHARPNESS, anatomy_curves
from .constants import (FACE_EDGE_RIGHT, FACE_EDGE_ROWS, MID_COL, PORE_DENSITY, PORE_DEPTH, RIM_AMP, SKIN_NOISE_AMP,
                        SKIN_SLOPE, WRINKLE_DEPTH, landmark as _L)
from .elements import Element, Identity, arc, bezier, mirror, wobble


def _side_points(pts: np.ndarray, side: str, rng: np.random.Generator, asym: float) -> np.ndarray:
    """Points designed on the image-left (subject-right, "R") side, mirrored for "L" with a small jitter."""
    if side == "R":
        return pts
    return mirror(pts) + rng.normal(0, asym, 2)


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
        pts = wobble(np.stack([rows, cols], 1), rng, rng.uniform(0.3, 1.5))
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
            p = bezier((top, x - tilt), (0.5 * (top + bot), x - tilt * 0.3 + rng.uniform(-2, 2)), (bot, x))
            out.append(Element("dynamic", "glabella", "glabella_" + side, _side_points(p, side, rng, asym),
                               width=rng.uniform(1.2, 2.0), depth=WRINKLE_DEPTH * rng.uniform(0.8, 1.4),
                               rest_max=0.45, onset=rng.uniform(28, 50), threshold=rng.uniform(0, 0.35) + 0.1 * k,
                               shoulder=0.35))
    if rng.uniform() < 0.7:  # the procerus line: across the nasal root, below and between the glabellar lines
        y = rng.uniform(81, 87)
        half = 5.0 + 0.5 * (y - 81)  # 5-8 px: it spanned MID_COL +-10 on the row where the glabellar lines
        # end (70-80), at the columns where they run (4-13 px out), so the three drew a box (issue 29, point 4)
        p = bezier((y, MID_COL - half), (y - rng.uniform(-2, 2) - 1.5, MID_COL), (y, MID_COL + half), 12)
        out.append(Element("dynamic", "glabella", "procerus", p, width=1.4, depth=WRINKLE_DEPTH * 0.8,
                           rest_max=0.3, onset=45, threshold=rng.uniform(0.1, 0.4), taper_power=1.0))


def _crows_feet(rng, out: list, asym: float) -> None:
    canthus = _L(36) + [0, -3]
    for side in "RL":
        n = int(rng.integers(3, 7))
        angles = np.sort(rng.uniform(-50, 50, n)) + 180  # pointing to image-left (outward for R side)
        for k, a in enumerate(angles):
            p = arc(canthus, a, rng.uniform(4, 9), rng.uniform(10, 24), rng.uniform(-0.15, 0.15))
            p = wobble(p, rng, 0.5)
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
            p = bezier(lid[0] + [first * 0.6 + step, -3], 0.5 * (lid[1] + lid[2]) + [first + 2 + step, 0],
                        lid[3] + [first * 0.7 + step, 2])
            out.append(Element("dynamic", "undereye", "undereye_" + side, _side_points(wobble(p, rng, 0.3), side, rng, asym),
                               width=rng.uniform(1.0, 1.6), depth=WRINKLE_DEPTH * rng.uniform(0.5, 0.9),
                               rest_max=0.7, onset=rng.uniform(25, 55), threshold=rng.uniform(0, 0.4)))


def _nasolabial(rng, out: list, asym: float) -> None:
    for side in "RL":
        top = _L(31) + [rng.uniform(-7, -2), rng.uniform(-9, -5)]
        end = _L(48) + [rng.uniform(8, 18), rng.uniform(-12, -5)]
        ctrl = 0.5 * (top + end) + [0, -rng.uniform(4, 10)]
        p = wobble(bezier(top, ctrl, end, 30), rng, 0.5)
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
            p = arc(start, 200 + 8 * k + rng.uniform(-3, 3), 0, rng.uniform(7, 12), rng.uniform(-0.1, 0.1), 10)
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
            p = arc((y0, c), 90 + rng.uniform(-20, 20) + (c - MID_COL) * 0.4, 0, rng.uniform(5, 11), rng.uniform(-0.2, 0.2), 8)
        else:
            y0 = np.interp(c, [92, 114, 128, 138, 162], [180, 188, 190, 188, 180]) + 1.5
            p = arc((y0, c), -90 + rng.uniform(-20, 20) - (c - MID_COL) * 0.4, 0, rng.uniform(4, 9), rng.uniform(-0.2, 0.2), 8)
        out.append(Element("dynamic", "perioral", "perioral", p, width=rng.uniform(0.9, 1.3),
                           depth=WRINKLE_DEPTH * rng.uniform(0.5, 0.9), rest_max=0.6, onset=rng.uniform(40, 65),
                           threshold=rng.uniform(0, 0.4), shoulder=0.3))


def _chin(rng, out: list) -> None:
    y = _L(57)[0] + rng.uniform(11, 16)
    p = bezier((y + 3, MID_COL - 18), (y - 3, MID_COL), (y + 3, MID_COL + 18), 16)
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
        p = arc(start, rng.uniform(-110, -95), 0, rng.uniform(16, 28), rng.uniform(-0.15, 0.1), 14)
        out.append(Element("dynamic", "marionette", "marionette_" + side, _side_points(p, side, rng, asym),
                           width=rng.uniform(1.4, 2.2), depth=WRINKLE_DEPTH * rng.uniform(0.7, 1.1),
                           rest_max=0.7, onset=rng.uniform(35, 55), threshold=rng.uniform(0, 0.2)))
        d = _L(48) + [rng.uniform(-6, 4), -rng.uniform(6, 10)]
        q = arc(d, rng.uniform(-100, -70), -5, rng.uniform(10, 16), rng.uniform(-0.2, 0.2), 10)
        out.append(Element("dynamic", "dimple", "dimple_" + side, _side_points(q, side, rng, asym),
                           width=rng.uniform(1.3, 2.0), depth=WRINKLE_DEPTH * rng.uniform(0.6, 1.0),
                           rest_max=0.2, onset=45, threshold=rng.uniform(0, 0.3)))


def _eyelid_crinkles(rng, out: list, asym: float) -> None:
    """Short lines on the upper lids that show when the eyes close (the lids themselves are anatomy)."""
    for side, idx in (("R", (36, 37, 38, 39)), ("L", (45, 44, 43, 42))):
        upper = np.array([_L(i) for i in idx])
        up = bezier(upper[0], 0.5 * (upper[1] + upper[2]) + [-3, 0], upper[3])
        for k in range(3):
            p = bezier(up[4] + [-2.0 - 1.5 * k, 0], up[12] + [-3.5 - 1.5 * k, 0], up[20] + [-2.0 - 1.5 * k, 0], 10)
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


def fine_line(rng: np.random.Generator, onset: float | None = None) -> Element:
    """One short static line at a plausible place (fine wrinkles; also what `with_line_edit` adds)."""
    cy, cx, hy, hx, ang, spread = _FINE_AREAS[int(rng.integers(len(_FINE_AREAS)))]
    c = np.array([cy + rng.uniform(-hy, hy), cx + rng.uniform(-hx, hx)])
    a = ang + rng.uniform(-spread, spread) + (180 if rng.uniform() < 0.5 else 0)
    p = arc(c, a, -rng.uniform(3, 8), rng.uniform(7, 18), rng.uniform(-0.25, 0.25), 10)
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
    els += [fine_line(g) for _ in range(int(g.integers(40, 100)))]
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
