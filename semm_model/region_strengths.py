"""`RegionStrengths`: how strongly each region of the face changes, as animators shape wrinkles per region.

Why: an animator tones a face's wrinkles down on the forehead and up round the eyes without touching its
channels (Reallusion's CC Blender Tools: an overall strength 0-2, per region a strength 0-2 and a power curve
0.25-2 on the region's activation). The weights shape the change only (`ChangeModel.fields`), never the face
at rest; the regions are `regions.region_masks` (smooth, summing to at most 1), so no edge shows.

Per region k with strength s_k and curve p_k, and the expression's activation a_k of it (0..1: the most any
active channel drives the region, each channel by its share of the region's largest change,
`ChangeModel.region_drive`), the expression's change there is scaled by s_k * a_k ** (p_k - 1): the region
changes as if its activation were a_k ** p_k. The age part is scaled by s_k alone (age has no activation).
Between regions the gains blend by the masks; the overall strength multiplies everything.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from .errors import InputError
from .input_checks import checked
from .maps.regions import STRENGTH_REGIONS, region_masks

REGIONS = tuple(STRENGTH_REGIONS)
STRENGTH_MAX = 2.0  # CC Blender Tools' range: 0 (off) to 2 (double)
CURVE_MIN, CURVE_MAX = 0.25, 2.0  # its power curve's range
ACTIVATION_FLOOR = 1e-3  # a ** (p - 1) for p < 1 grows without bound as a -> 0: the change (~a) stays ~a ** p


@dataclass(frozen=True)
class RegionStrengths:
    """Overall `strength` (0-2) and per region (`REGIONS`) a strength (0-2) and curve (0.25-2), all 1 by
    default; give the regions as {name: strength} / {name: curve} (the rest stay 1). Immutable, validated."""

    strength: float = 1.0
    strengths: Mapping[str, float] = field(default_factory=dict)
    curves: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "strength", checked(self.strength, "the overall strength", 0.0, STRENGTH_MAX))
        for name, lo, hi in (("strengths", 0.0, STRENGTH_MAX), ("curves", CURVE_MIN, CURVE_MAX)):
            given = getattr(self, name)
            if not isinstance(given, Mapping):
                raise InputError(f"region {name} must be a mapping of region names to numbers, not "
                                 f"{type(given).__name__}")
            unknown = sorted(set(given) - set(REGIONS))
            if unknown:
                raise InputError(f"unknown region {unknown[0]!r} in the region {name}; the regions are {list(REGIONS)}")
            values = tuple(checked(given.get(r, 1.0), f"the {r} region's {name[:-1]}", lo, hi) for r in REGIONS)
            object.__setattr__(self, name, dict(zip(REGIONS, values)))

    def __hash__(self) -> int:
        return hash(self.key())

    def key(self) -> tuple:
        """A hashable, rounded form (a frame cache's key part): equal for settings that give equal frames."""
        return (round(self.strength, 4), tuple(round(self.strengths[r], 4) for r in REGIONS),
                tuple(round(self.curves[r], 4) for r in REGIONS))

    @property
    def is_default(self) -> bool:
        """True when every weight is 1: the change is left exactly as it is."""
        return self.strength == 1.0 and all(v == 1.0 for v in (*self.strengths.values(), *self.curves.values()))

    def to_dict(self) -> dict:
        """{"strength": s, "regions": {name: {"strength": s, "curve": p}}} (JSON-ready)."""
        return {"strength": self.strength,
                "regions": {r: {"strength": self.strengths[r], "curve": self.curves[r]} for r in REGIONS}}

    @classmethod
    def from_dict(cls, data) -> "RegionStrengths":
        """The inverse of `to_dict`; regions left out stay 1."""
        if not isinstance(data, Mapping) or not isinstance(data.get("regions", {}), Mapping):
            raise InputError("region strengths must be {'strength': s, 'regions': {name: {'strength', 'curve'}}}")
        regions = data.get("regions", {})
        if not all(isinstance(v, Mapping) for v in regions.values()):
            raise InputError("each region's entry must be {'strength': s, 'curve': p}")
        return cls(data.get("strength", 1.0), {r: v.get("strength", 1.0) for r, v in regions.items()},
                   {r: v.get("curve", 1.0) for r, v in regions.items()})

    def activation(self, expression: np.ndarray, drive: np.ndarray | None) -> np.ndarray:
        """(len(REGIONS),) 0..1: how strongly the 51-vector `expression` drives each region, by `drive`
        ((51, regions), `ChangeModel.region_drive`); ones without a drive (the curves then do nothing)."""
        if drive is None:
            return np.ones(len(REGIONS))
        e = np.clip(np.asarray(expression, np.float64).reshape(-1), 0.0, 1.0)
        return np.clip((e[:, None] * drive).max(0, initial=0.0), 0.0, 1.0)

    def gains(self, expression: np.ndarray, drive: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Two float32 (256, 256) gain maps: the expression part's (strength times the curve at each region's
        activation) and the age part's (strength only), blended by `regions.region_masks`, times the overall
        strength; 1 everywhere when `is_default`."""
        a = np.maximum(self.activation(expression, drive), ACTIVATION_FLOOR)
        s = np.array([self.strengths[r] for r in REGIONS])
        p = np.array([self.curves[r] for r in REGIONS])
        masks = region_masks()
        expression_gain = s * a ** (p - 1.0)
        out = []
        for g in (expression_gain, s):
            m = np.float32(1.0) + np.tensordot((g - 1.0).astype(np.float32), masks, 1)
            out.append((np.float32(self.strength) * m).astype(np.float32))
        return out[0], out[1]


def mask_textures() -> list[np.ndarray]:
    """The region masks (`regions.region_masks`) as RGBA float16 (256, 256, 4) arrays, 4 a texture in `REGIONS`
    order, the last one's unused channels 0: what the shader rig and an engine export read the masks from."""
    m = region_masks()
    out = []
    for i in range(0, len(REGIONS), 4):
        planes = np.zeros((*m.shape[1:], 4), np.float16)
        planes[..., :len(m[i:i + 4])] = m[i:i + 4].transpose(1, 2, 0)
        out.append(planes)
    return out
