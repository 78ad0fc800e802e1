"""A face's identity before it is encoded: its neutral displacement map, its wrinkle-line map and its age.

One home for where identities come from, whatever the front end: a generated (procedural) person, or a map
file such as a scan's (`semm_model.scan`). `DetailModel.encode_identity` turns one into a code.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .data.procedural import lifetime_lines, render, sample_identity
from .detail_maps import check_line_map, check_map, read_map
from .errors import InputError
from .vocabulary import N_CHANNELS
from .wrinkle_lines import extract_lines


@dataclass(frozen=True, eq=False)
class IdentityMaps:
    """A neutral displacement map (256, 256, model units), its line map (bool) and the age it shows (None:
    unknown, as for a scan)."""

    displacement: np.ndarray
    lines: np.ndarray
    age: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "displacement", check_map(self.displacement))
        object.__setattr__(self, "lines", check_line_map(self.lines))

    @classmethod
    def generated(cls, seed: int, age: float = 30.0, features: float = 1.0) -> "IdentityMaps":
        """A generated person (the procedural teacher's), the same for the same seed, age and `features` (the
        strength of FaceScape's base-mesh residue at the lids, lips and nostrils, 0..1; 0 for a mesh that
        models its own features). Its skin is the clean display texture, with nothing finer than about 2 px
        (`procedural.render`'s `fine`). The few in use are kept, so a sketch does not render it again."""
        features = float(features)
        if not 0.0 <= features <= 1.0:
            raise InputError(f"features must be between 0 and 1, got {features}")
        return _generated(int(seed), float(age), features)

    @classmethod
    def from_file(cls, path: str | os.PathLike) -> "IdentityMaps":
        """A displacement map file in the canonical frame (16-bit PNG or EXR), with the lines it shows."""
        path = Path(path)
        if not path.is_file():
            raise InputError(f"identity map not found: {path}; choose a 16-bit PNG or EXR file")
        displacement = read_map(path)
        return cls(displacement, extract_lines(displacement))


@functools.lru_cache(maxsize=8)
def _generated(seed: int, age: float, features: float) -> IdentityMaps:
    person = sample_identity(np.random.default_rng(seed))
    displacement, lines = render(person, np.zeros(N_CHANNELS, np.float32), age, features=features, fine=0.0)
    lines = lines | lifetime_lines(person, age)  # so age deepens where this face's lines will come
    maps = IdentityMaps(displacement, lines, age)
    maps.displacement.flags.writeable = maps.lines.flags.writeable = False  # shared: nobody may change them
    return maps
