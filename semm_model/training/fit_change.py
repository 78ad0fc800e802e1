"""Fitting the change model (`change_model.ChangeModel`) to the procedural teacher, and adding it to a model file:

    python -m semm_model.training.fit_change --out MODEL.safetensors [--model BASE] [--pairs 1200] [--identities 150]

The anatomy library's mean change exactly (it is linear in the channels), the rest by least squares on exact
teacher pairs. On real faces the population part is what carries: a scan's extracted line map is noisy, so
the person parts are shrunk hard (PERSON_RIDGE) and cost little.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from ..vocabulary import REFERENCE_AGE
from ..change_model import PERSON_SIZE, SIZE, ChangeModel, age_reach, line_weight, upsample_cells
from ..maps.image_ops import gaussian_blur
from ..model import DetailModel
from ..teacher import procedural as P
from ..teacher.anatomy import ANATOMY_SHARPNESS, anatomy_response, residue_curves
from ..teacher.expressions import mirror_channels, random_expression
from ..teacher.sampling import sample_identity
from ..vocabulary import N_CHANNELS

PERSON_RIDGE = 10.0  # the person parts, fitted per cell from few pairs, shrunk: on real faces, whose extracted
# line maps are noisy, their near-unshrunk fit (1e-3) cost 0.03 of the skin contrast in sample; shrunk, 0.005.
# Harder (30) costs 0.002 but leaves a generated face's forehead lines barely deepening with a brow raise
EXPRESSION_AGES = (20.0, 70.0)  # the expression pairs' ages (20 to 50 scored 0.002 more on real skin in sample)
FAMILY_PAIRS = 3  # wrinkle-family pairs per person-part pair: rendered without the anatomy, they are cheap
FAMILIES_BLUR_PX = 2.0  # the families' mean is smooth (lines at every person's own places); a fit from a few
# thousand pairs still holds single persons' lines, which this blur averages out


def _down(x: np.ndarray) -> np.ndarray:
    f = SIZE // PERSON_SIZE
    return x.reshape(PERSON_SIZE, f, PERSON_SIZE, f).mean((1, 3)).ravel()


def _fit_cells(inputs: list[tuple[np.ndarray, np.ndarray]], residuals: list[np.ndarray]) -> np.ndarray:
    """Per 64 x 64 cell, the per-channel gains (51, 64, 64) on a feature map that best predict the
    residuals: residual(x) ~ feature(x) * sum_c e_c gain_c(cell of x), least squares with a ridge of
    PERSON_RIDGE times the mean cell's."""
    cells = PERSON_SIZE * PERSON_SIZE
    M, rhs = np.zeros((cells, N_CHANNELS, N_CHANNELS)), np.zeros((cells, N_CHANNELS))
    for (e, feature), residual in zip(inputs, residuals):
        e = e.astype(np.float64)
        M += _down(feature * feature)[:, None, None] * np.outer(e, e)[None]
        rhs += _down(residual * feature)[:, None] * e[None]
    lam = PERSON_RIDGE * np.trace(M, axis1=1, axis2=2).mean() / N_CHANNELS + 1e-12
    gains = np.linalg.solve(M + lam * np.eye(N_CHANNELS)[None], rhs[..., None])[..., 0]
    return gains.T.reshape(N_CHANNELS, PERSON_SIZE, PERSON_SIZE).astype(np.float32)


def _single_channel(rng: np.random.Generator) -> np.ndarray:
    """One channel (and, half the time, its mirror partner) at a random strength: pairs that say what each
    channel does alone, so the fit does not lend one channel the changes of those it usually comes with."""

    e = np.zeros(N_CHANNELS, np.float32)
    e[int(rng.integers(N_CHANNELS))] = rng.uniform(0.3, 1.0)
    return np.maximum(e, mirror_channels(e)) if rng.uniform() < 0.5 else e


def anatomy_change() -> tuple[np.ndarray, np.ndarray]:
    """The teacher's mean change per unit of each channel from its anatomy library, exactly: (skin layer,
    base-mesh residue layer), each (51, 256, 256). The library is linear in the channels, and a person's
    anatomy gains average to ANATOMY_SHARPNESS, so its mean over people needs no sampling (a fit from a
    few hundred pairs carried their per-person gains as noise): the curves' bases (`anatomy_bases`)
    weighted by their fitted change per channel."""
    _, per_channel = anatomy_response()
    residue, bases = residue_curves(), P.anatomy_bases()
    return tuple(np.tensordot(per_channel[layer].T, bases[layer], 1) * np.float32(ANATOMY_SHARPNESS)
                 for layer in (~residue, residue))


def fit(pairs: int = 1200, identities: int = 150, seed: int = 0, ridge: float = 1e-2, log=print) -> ChangeModel:
    """Least squares on exact teacher pairs (same person, neutral and another expression, or another age).

    Population and features: the anatomy library's mean change, exactly (`anatomy_change`), plus, for the
    population, the per-channel maps that best predict the rest of the teacher's change (its per-person
    wrinkle families, rendered without the anatomy) over FAMILY_PAIRS x `pairs` pairs at EXPRESSION_AGES,
    blurred by FAMILIES_BLUR_PX. Half the pairs move one channel (or a mirrored pair), half are
    `random_expression` blends. Person: on `pairs` of them, per 64 x 64 cell, the per-channel gains of the
    face's own line weight, then of its own map, that best predict what the population part leaves of the
    families' change, shrunk by PERSON_RIDGE.
    Age: see `fit_age`.
    """

    rng = np.random.default_rng(seed)
    people = [sample_identity(np.random.default_rng(seed * 100_003 + i)) for i in range(identities)]
    zero = np.zeros(N_CHANNELS, np.float32)
    start = time.perf_counter()
    samples, gram, rhs = [], np.zeros((N_CHANNELS, N_CHANNELS)), np.zeros((N_CHANNELS, SIZE * SIZE))
    for k in range(FAMILY_PAIRS * pairs):
        person, age = people[k % identities], float(rng.uniform(*EXPRESSION_AGES))
        e = random_expression(rng) if k % 2 else _single_channel(rng)
        rest = P.render(person, e, age, anatomy=False)[0] - P.render(person, zero, age, anatomy=False)[0]
        active = np.flatnonzero(e)
        gram[np.ix_(active, active)] += np.outer(e[active], e[active])
        rhs[active] += e[active, None] * rest.ravel()
        if k % FAMILY_PAIRS == 0:  # the person parts' pairs: the face's map and lifetime lines
            own, lines = P.render(person, zero, age, features=0.0)
            samples.append((e, rest, line_weight(P.lifetime_lines(person, age, now=lines)), own))
        if log and (k + 1) % 600 == 0:
            log(f"change model: {k + 1}/{FAMILY_PAIRS * pairs} expression pairs ({time.perf_counter() - start:.0f} s)")
    families = np.linalg.solve(gram + ridge * np.trace(gram) / N_CHANNELS * np.eye(N_CHANNELS), rhs)
    families = np.stack([gaussian_blur(f, FAMILIES_BLUR_PX) for f in families.reshape(N_CHANNELS, SIZE, SIZE)
                         .astype(np.float32)])
    residuals = [change - np.tensordot(e, families, 1) for e, change, _, _ in samples]
    person = _fit_cells([(e, w) for e, _, w, _ in samples], residuals)
    residuals = [r - upsample_cells(np.tensordot(e, person, 1)) * w for (e, _, w, _), r in zip(samples, residuals)]
    detail = _fit_cells([(e, m) for e, _, _, m in samples], residuals)
    skin, features = anatomy_change()
    age = fit_age(people, rng, max(pairs // 6, 8))
    if log:
        log(f"change model: fitted in {time.perf_counter() - start:.0f} s (age gains per year: map "
            f"{age['age_detail']:.4f}, lines {age['age_lines']:.4f})")
    return ChangeModel(skin + families, person, detail, **age, features=features)


def fit_age(people: list, rng: np.random.Generator, pairs: int) -> dict:
    """The age part, from one person at rest at REFERENCE_AGE and at another age: the mean change per year,
    and by least squares the per-year gain on the person's own lines (`procedural.lifetime_lines`, as a
    generated identity's line map holds them). The gain on the person's own map (which applies near its
    lines, `age_reach`) is set so that the map's energy there grows from 20 to 70 as the teacher's does: new wrinkles appear at places
    no one can predict from a young face, so a least-squares fit would regress that growth to the mean."""

    zero = np.zeros(N_CHANNELS, np.float32)
    ages, energy = [], {20.0: [], 70.0: []}
    for k in range(pairs):
        p = people[k % len(people)]
        base = P.render(p, zero, REFERENCE_AGE, features=0.0)[0]
        years = float(rng.uniform(16, 75)) - REFERENCE_AGE
        lines = P.lifetime_lines(p, REFERENCE_AGE)
        ages.append((years, P.render(p, zero, REFERENCE_AGE + years, features=0.0)[0] - base, line_weight(lines)))
        if k < len(people):  # near its lines, where the age part deepens a face's own map (`age_reach`)
            reach = age_reach(lines) * (base != 0)
            for a in energy:
                d = P.render(p, zero, a, features=0.0)[0]
                energy[a].append(float((d * d * reach).sum() / max(reach.sum(), 1e-9)))
    t = np.array([a[0] for a in ages])
    change = np.stack([a[1] for a in ages])
    age_population = (np.tensordot(t, change, 1) / (t @ t)).astype(np.float32)
    rest = change - t[:, None, None] * age_population
    lines = np.stack([a[0] * a[2] for a in ages])
    age_lines = float((rest * lines).sum() / max((lines * lines).sum(), 1e-12))
    growth = np.sqrt(np.mean(energy[70.0]) / np.mean(energy[20.0]))  # amplitude ratio, 70 against 20
    age_detail = float((growth - 1) / ((70 - REFERENCE_AGE) - growth * (20 - REFERENCE_AGE)))
    return {"age_population": age_population, "age_detail": age_detail, "age_lines": age_lines}


def main(argv: list[str] | None = None) -> int:
    """Fit a change model and add it to a model file (the bundled default by default)."""
    parser = argparse.ArgumentParser(prog="python -m semm_model.training.fit_change", description=main.__doc__)
    parser.add_argument("--model", help="model file to read (default: the bundled default)")
    parser.add_argument("--out", required=True, help="model file to write (.safetensors)")
    parser.add_argument("--pairs", type=int, default=1200)
    parser.add_argument("--identities", type=int, default=150)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    model = DetailModel.load(args.model)
    change = fit(args.pairs, args.identities, args.seed, log=lambda m: print(m, file=sys.stderr))
    recipe = f"python -m semm_model.training.fit_change --pairs {args.pairs} --identities {args.identities} --seed {args.seed}"
    model.with_change_model(change).save(args.out, info={"change_model": recipe})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
