"""How a face's detail map changes with expression and age: a population part and person parts.

Why: on a CPU a convolutional network learns slowly to draw thin, position-specific lines, while "where does
this channel put wrinkles, on average" is nearly linear and cheap to fit. So a model file may carry a
`ChangeModel` beside its networks, and `DetailModel.frame` uses it for every frame's change:

    change = sum_c e_c * population_c                       where this channel changes faces on average
           + line_weight(own lines) * sum_c e_c * person_c  how much this face's own lines deepen there
           + map * sum_c e_c * detail_c                     how much this face's own detail grows there
           + dt * (age_population + age_detail * reach * map + (age_lines - rate * depth) * line_weight)
           + features * sum_c e_c * features_c                   FaceScape's base-mesh residue (lids, lips, nose)

with `e` the 51 channels, `dt` the years from the code's age, `map` the face's own detail map, `reach` 1 near
its lines and 0 a few mm away (`age_reach`: skin between lines grows no lumps with age), `depth` each line's own
depth and `rate` the share it deepens by a year (published: `regions.WRINKLE_AGEING_PER_YEAR`), and
`line_weight` 1 on the face's wrinkle lines, falling off as a real wrinkle of the region does, the tissue
beside it raised (`regions.wrinkle_valley`). The person part follows the
lines a code carries, so a sketched line deepens with the channels that drive its region. The residue
layer is apart from the rest: 1 on FaceScape's own topology, 0 for a mesh that models its own lids, lips
and nostrils (which would otherwise get their outlines engraved). The change fades out over the outer
FADE_PX of the face's map (`regions.edge_fade`), so it ends softly. Fitted to the procedural teacher by
`semm_model.training.fit_change`; this module is the prediction half, which the runtime needs.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .maps.detail_maps import upsample_smooth
from .errors import InputError
from .maps.image_ops import distance_to
from .maps.line_edit import own_line_depth
from .maps.regions import (WRINKLE_AGEING_PER_YEAR, ageing_weight, edge_fade, feature_band, region_masks,
                           wrinkle_valley)
from .vocabulary import N_CHANNELS

if TYPE_CHECKING:
    from .region_strengths import RegionStrengths

SIZE = 256
LIMIT = 16.0  # maps are in [-1, 1]: no field or gain changes a map by 16 of them (the default's reach 1.05)
PERSON_SIZE = 64  # the person part varies smoothly: stored at 64 x 64, upsampled cubically
PREFIX = "change."


def line_weight(lines: np.ndarray | None, size: int = SIZE) -> np.ndarray:
    """(size, size): 1 on the lines (256 x 256 bool), falling off as a wrinkle of the region does, the tissue
    beside it raised (`regions.wrinkle_valley`, drawn at `size`); zeros without lines."""
    if lines is None or not np.any(lines):
        return np.zeros((size, size), np.float32)
    return wrinkle_valley(lines, size)


def upsample_cells(cells: np.ndarray) -> np.ndarray:
    """A person part's 64 x 64 cells at SIZE, cubic (Catmull-Rom: through the cells, slopes continuous).
    Bilinear had slope kinks on the 4-px cell grid, which shading shows as straight axis-aligned edges."""
    return upsample_smooth(cells, SIZE)


def line_depth(displacement: np.ndarray, lines: np.ndarray | None) -> np.ndarray:
    """(256, 256) model units (>= 0), where age deepens lines: `own_line_depth` in the regions where lines
    fold with expression (`regions.ageing_weight`)."""
    return (own_line_depth(displacement, lines) * ageing_weight()).astype(np.float32)


AGE_REACH_PX = 3.0  # px at 256 (2.5 mm): how far from its lines age deepens a face's own map, a fold's valley
# and raised sides (wrinkle sigmas 0.8-1.75 mm, `regions`); beyond, skin does not grow lumps with age (assumed:
# DESIGN "smooth at the 2-8 mm scale at every age"). Deepening the whole map doubled its 2-8 mm relief by 70.


def age_reach(lines: np.ndarray | None) -> np.ndarray:
    """(256, 256) float32 0..1: 1 on the lines (256 x 256 bool), a Gaussian of AGE_REACH_PX away; zeros
    without lines. Where the age part deepens the face's own map."""
    if lines is None or not np.any(lines):
        return np.zeros((SIZE, SIZE), np.float32)
    dist = distance_to(np.asarray(lines, bool), limit=4 * AGE_REACH_PX)
    return np.where(dist < 4 * AGE_REACH_PX, np.exp(-0.5 * (dist / AGE_REACH_PX) ** 2), 0.0).astype(np.float32)


@dataclass(frozen=True, eq=False)
class ChangeModel:
    """The fitted change maps (see the module doc); immutable, float32."""

    population: np.ndarray  # (51, 256, 256): change per unit of each channel
    person: np.ndarray  # (51, 64, 64): change per unit of each channel, per unit of line weight
    detail: np.ndarray  # (51, 64, 64): change per unit of each channel, per unit of the face's own map
    age_population: np.ndarray  # (256, 256): change per year
    age_detail: float  # per year, the fraction by which the face's own map deepens
    age_lines: float  # per year, change per unit of line weight
    features: np.ndarray | None = None  # (51, 256, 256): the base-mesh residue's change per unit of each channel

    def __post_init__(self) -> None:
        if self.features is None:  # a model file from before the residue layer: it has none apart
            object.__setattr__(self, "features", np.zeros((N_CHANNELS, SIZE, SIZE), np.float32))
        shapes = {"population": (N_CHANNELS, SIZE, SIZE), "person": (N_CHANNELS, PERSON_SIZE, PERSON_SIZE),
                  "detail": (N_CHANNELS, PERSON_SIZE, PERSON_SIZE), "age_population": (SIZE, SIZE),
                  "features": (N_CHANNELS, SIZE, SIZE)}
        for name, shape in shapes.items():
            value = getattr(self, name)
            if value.shape != shape or not np.isfinite(value).all():
                raise InputError(f"change model: {name} must be finite {shape}, got {value.shape}")
            if np.abs(value).max(initial=0) > LIMIT:
                raise InputError(f"change model: {name} reaches {np.abs(value).max():g}, past +-{LIMIT:g} (a "
                                 "corrupt model file?); download or train it again")
        if not all(math.isfinite(g) and abs(g) <= LIMIT for g in (self.age_detail, self.age_lines)):
            raise InputError(f"change model: its age gains {self.age_detail:g}, {self.age_lines:g} must be "
                             f"finite and within +-{LIMIT:g}")

    def predict(self, expression: np.ndarray, years: float, displacement: np.ndarray,
                weight: np.ndarray, fade: np.ndarray | None = None, features: float = 1.0,
                reach: np.ndarray | None = None, depth: np.ndarray | None = None,
                regions: "RegionStrengths | None" = None) -> np.ndarray:
        """The change (256, 256) float32 for the 51-vector `expression`, `years` from the code's age, the
        code's own map, its `line_weight`, its `regions.edge_fade` (computed when not given), its lines'
        `age_reach` (None: the whole map ages) and `line_depth`, with the base-mesh residue layer at
        `features` (0..1), weighted by `regions` where given: `compose` of `fields`."""
        fade = edge_fade(displacement != 0) if fade is None else fade
        smooth, lines, own = self.fields(expression, years, fade, features, reach, depth, regions)
        return smooth + lines * weight + own * displacement

    def fields(self, expression: np.ndarray, years: float, fade: np.ndarray, features: float = 1.0,
               reach: np.ndarray | None = None, depth: np.ndarray | None = None,
               regions: "RegionStrengths | None" = None) -> np.ndarray:
        """The change as three (256, 256) float32 fields, each faded out by `fade`: what it adds anywhere, what
        it adds per unit of line weight, and per unit of the face's own map (with age, only within `reach`
        of its lines, `age_reach`; None: everywhere; and its lines by WRINKLE_AGEING_PER_YEAR of their own
        `line_depth` a year, where given). They vary smoothly, so a map of any size composes its
        frame from them upsampled (`compose`), keeping its own lines and pores crisp. `regions`
        (`region_strengths.RegionStrengths`) weights the expression's and the age's parts by region; None or
        all 1: untouched."""
        e = np.asarray(expression, np.float32).reshape(N_CHANNELS)
        active = np.flatnonzero(e)
        out = np.zeros((3, SIZE, SIZE), np.float32)
        if regions is not None and not regions.is_default:
            ageing = self.fields(np.zeros(N_CHANNELS, np.float32), years, fade, features, reach, depth)
            moving = self.fields(e, 0.0, fade, features, reach, depth) if active.size else out
            expression_gain, age_gain = regions.gains(e, self.region_drive)
            return (moving * expression_gain + ageing * age_gain).astype(np.float32)
        if active.size:
            out[0] = np.tensordot(e[active], self.population[active], 1)
            if features:
                out[0] += np.float32(features) * np.tensordot(e[active], self.features[active], 1)
            out[1] = upsample_cells(np.tensordot(e[active], self.person[active], 1))
            out[2] = upsample_cells(np.tensordot(e[active], self.detail[active], 1))
        if years:
            out[0] += years * self.age_population
            out[1] += np.float32(years * self.age_lines)
            if depth is not None:  # and as published: by a share of its own depth a year
                out[1] -= np.float32(years * WRINKLE_AGEING_PER_YEAR) * depth
            out[2] += np.float32(years * self.age_detail) * (np.float32(1.0) if reach is None else reach)
        return out * fade

    @functools.cached_property
    def region_drive(self) -> np.ndarray:
        """(51, regions) 0..1: how much each channel drives each region of `regions.region_masks` at full
        activation, against the channel that drives it most (the mask-weighted mean size of its population
        change); a region's activation is the most its active channels drive it (`RegionStrengths`)."""
        masks = region_masks().reshape(len(region_masks()), -1).astype(np.float64)
        size = np.abs(self.population.reshape(N_CHANNELS, -1)).astype(np.float64) @ masks.T
        top = size.max(0)
        return np.where(top > 0, size / np.where(top > 0, top, 1.0), 0.0)

    def population_only(self) -> "ChangeModel":
        """The same model without its person parts (own lines and own detail): "where faces change" alone."""
        return dataclasses.replace(self, person=np.zeros_like(self.person), detail=np.zeros_like(self.detail),
                                   age_detail=0.0, age_lines=0.0)

    def to_tensors(self) -> dict[str, np.ndarray]:
        """Arrays for the model file (float16 maps; the two age gains as float32)."""
        return {PREFIX + "population": self.population.astype(np.float16),
                PREFIX + "person": self.person.astype(np.float16),
                PREFIX + "detail": self.detail.astype(np.float16),
                PREFIX + "age_population": self.age_population.astype(np.float16),
                **_cropped(self.features),
                PREFIX + "age_gains": np.array([self.age_detail, self.age_lines], np.float32)}

    @classmethod
    def from_tensors(cls, tensors: dict[str, np.ndarray]) -> "ChangeModel | None":
        """The change model stored in a model file's tensors, or None when it has none."""
        if not any(k.startswith(PREFIX) for k in tensors):
            return None
        try:
            gains = np.asarray(tensors[PREFIX + "age_gains"], np.float32)
            return cls(np.asarray(tensors[PREFIX + "population"], np.float32),
                       np.asarray(tensors[PREFIX + "person"], np.float32),
                       np.asarray(tensors[PREFIX + "detail"], np.float32),
                       np.asarray(tensors[PREFIX + "age_population"], np.float32), *map(float, gains[:2]),
                       features=_uncropped(tensors))
        except (KeyError, IndexError) as exc:
            raise InputError(f"the model file's change model is incomplete ({exc})") from None


def compose(fields: np.ndarray, displacement: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """A frame at the size of `displacement` (N x N): the map plus the change `fields` (3, 256, 256) upsampled
    (cubic B-spline, as a texture's Cubic interpolation reads them: no grid of 256 pixels in the shading),
    the second times the line weight `weight` (N x N, `regions.wrinkle_valley` at N), the third times the
    map itself. Exactly `displacement` when the fields are 0; at 256 it is `predict`."""
    size = displacement.shape[0]
    smooth, lines, own = (upsample_smooth(f, size, "b-spline") for f in fields)
    out = displacement + smooth
    out += lines * weight
    out += own * displacement
    return out.astype(np.float32, copy=False)


FEATURES_REACH = 30.0  # px: the residue layer's change lies this near the features (its high-pass halo)


def _cropped(features: np.ndarray) -> dict[str, np.ndarray]:
    """The residue layer's maps cut to the box FEATURES_REACH around the features (outside it they are below
    0.002), float16, and where the box starts: a model file 2.8 MB larger instead of 6.7."""
    near = feature_band(FEATURES_REACH)
    rows, cols = np.flatnonzero(near.any(1)), np.flatnonzero(near.any(0))
    r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    return {PREFIX + "features": features[:, r0:r1, c0:c1].astype(np.float16),
            PREFIX + "features_origin": np.array([r0, c0], np.int32)}


def _uncropped(tensors: dict[str, np.ndarray]) -> np.ndarray | None:
    """The residue layer's maps (51, 256, 256) from a model file's crop; None for a file without them."""
    if PREFIX + "features" not in tensors:
        return None
    crop = np.asarray(tensors[PREFIX + "features"], np.float32)
    r0, c0 = (int(v) for v in np.asarray(tensors.get(PREFIX + "features_origin", (0, 0))).ravel()[:2])
    out = np.zeros((N_CHANNELS, SIZE, SIZE), np.float32)
    if crop.ndim != 3 or crop.shape[0] != N_CHANNELS or not (0 <= r0 <= SIZE - crop.shape[1]
                                                             and 0 <= c0 <= SIZE - crop.shape[2]):
        raise InputError(f"the model file's change model has a residue layer of shape {crop.shape} at "
                         f"({r0}, {c0}), which does not fit the 256 x 256 frame")
    out[:, r0:r0 + crop.shape[1], c0:c0 + crop.shape[2]] = crop
    return out
