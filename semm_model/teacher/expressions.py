"""Random expressions for the teacher's training pairs: a key expression, a blend, or sparse channels, and
the left/right mirror of a channel vector."""

from __future__ import annotations

import functools

import numpy as np

from ..vocabulary import CHANNELS, KEY_EXPRESSIONS, N_CHANNELS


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
