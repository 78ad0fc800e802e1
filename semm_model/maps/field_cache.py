"""Cache of a frame's change fields keyed on rounded inputs, so equal frames never recompute.

What it holds: the field pixels the rig writes each frame (`rig`'s `CACHE`). Plain Python (no bpy). Inputs
are rounded (expression to 1/1000, age to 1/100 year) before they form the key: differences below that are
invisible in a 256 x 256 map, and rounding makes cache hits reliable across F-curve evaluation noise.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Callable

import numpy as np


def cache_key(identity: bytes, expression: np.ndarray, age: float, features: float = 1.0) -> tuple:
    """Hashable key of one frame's inputs: the identity (its code's bytes or their digest), the rounded
    expression, age and base-mesh residue strength."""
    return (identity, tuple(np.round(np.asarray(expression, np.float64), 3).tolist()), round(float(age), 2),
            round(float(features), 3))


class MapCache:
    """Least-recently-used cache of arrays (a frame's field pixels); `get(key, compute)` computes on a miss."""

    def __init__(self, capacity: int = 256):
        self.capacity = capacity
        self._maps: OrderedDict[tuple, np.ndarray] = OrderedDict()
        self.hits = self.misses = 0

    def get(self, key: tuple, compute: Callable[[], np.ndarray]) -> np.ndarray:
        if key in self._maps:
            self.hits += 1
            self._maps.move_to_end(key)
            return self._maps[key]
        self.misses += 1
        value = compute()
        self._maps[key] = value
        if len(self._maps) > self.capacity:
            self._maps.popitem(last=False)
        return value

    def clear(self) -> None:
        self._maps.clear()

    def __len__(self) -> int:
        return len(self._maps)
