"""A face's identity before it is encoded: its neutral displacement map, its wrinkle-line map and its age.

One home for where identities come from, whatever the front end: a generated (procedural) person, or a map
file such as a scan's (`semm_model.face.scan`). `DetailModel.encode_identity` turns one into a code. Above 256 an
identity also holds its own detail at N x N (`detail`): a file's own pixels, or a generated face's map
upsampled with its micro detail (pores, fine lines) drawn at N; the model sees the 256 version.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .maps.detail_maps import MAP_SIZE, check_line_map, check_map, check_size, downsample, upsample, upsample_smooth
from .errors import InputError
from .maps.line_edit import edited_map, upsampled
from .io.map_files import read_map
from .maps.regions import edge_fade
from .vocabulary import N_CHANNELS
from .maps.wrinkle_lines import extract_lines


@dataclass(frozen=True, eq=False)
class IdentityMaps:
    """A neutral displacement map (256, 256, model units), its line map (bool), the age it shows (None:
    unknown, as for a scan) and, for a finer face, its own detail at N x N (`detail`, any MAP_SIZES)."""

    displacement: np.ndarray
    lines: np.ndarray
    age: float | None = None
    detail: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "displacement", check_map(self.displacement))
        object.__setattr__(self, "lines", check_line_map(self.lines))
        if self.detail is not None:
            object.__setattr__(self, "detail", check_map(self.detail, "the identity's detail", size=None))

    @property
    def size(self) -> int:
        """The side of its finest map: `detail`'s, else 256."""
        return MAP_SIZE if self.detail is None else self.detail.shape[0]

    def detail_with(self, lines: np.ndarray | None) -> np.ndarray:
        """Its finest map (`detail`, else the 256 map) carrying `lines` instead of its own (a sketch): edited at
        its own size (`line_edit.edited_map`); the map itself for None or its own lines."""
        fine = self.displacement if self.detail is None else self.detail
        if lines is None or np.array_equal(lines, self.lines):
            return fine
        return edited_map(fine, self.lines, check_line_map(lines, "lines after"), age=self.age)

    def resized(self, size: int) -> "IdentityMaps":
        """The same identity with its detail at `size` (any MAP_SIZES): its finest map block-averaged or
        upsampled smoothly; itself when it is that size already (256: no detail)."""
        if check_size(size, "a detail size") == self.size:
            return self
        if size == MAP_SIZE:
            detail = None
        elif self.detail is None:  # a 256 map: its own lines drawn again at `size`
            detail = upsampled(self.displacement, self.lines, size)
        else:
            detail = downsample(self.detail, size) if size < self.size else upsample_smooth(self.detail, size)
        return IdentityMaps(self.displacement, self.lines, self.age, detail)

    @classmethod
    def generated(cls, seed: int, age: float = 30.0, features: float = 1.0, size: int = MAP_SIZE) -> "IdentityMaps":
        """A generated person (the procedural teacher's), the same for the same seed, age and `features` (the
        strength of FaceScape's base-mesh residue at the lids, lips and nostrils, 0..1; 0 for a mesh that
        models its own features). Its skin is the clean display texture, with nothing finer than about 2 px
        (`procedural.render`'s `fine`). Above 256 (`size`, any MAP_SIZES) that map is upsampled smoothly and
        the skin's micro detail is drawn at `size` (`skin_micro`). The few in use are kept, so a sketch does
        not render it again."""
        features = float(features)
        if not 0.0 <= features <= 1.0:
            raise InputError(f"features must be between 0 and 1, got {features}")
        maps = _generated(int(seed), float(age), features)
        size = check_size(size, "a detail size")
        return maps if size == MAP_SIZE else _generated_detail(maps, int(seed), float(age), size)

    @classmethod
    def from_file(cls, path: str | os.PathLike) -> "IdentityMaps":
        """A displacement map file in the canonical frame (16-bit PNG or EXR, 256 to 4096 square), with the
        lines it shows; a finer file is the identity's `detail`, its block mean the 256 map."""
        path = Path(path)
        if not path.is_file():
            raise InputError(f"identity map not found: {path}; choose a 16-bit PNG or EXR file")
        fine = check_map(read_map(path, size=None), str(path), size=None, limit=1.0)  # what its 16-bit image holds
        displacement = downsample(fine)
        return cls(displacement, extract_lines(displacement), detail=None if fine.shape[0] == MAP_SIZE else fine)


@functools.lru_cache(maxsize=8)
def _generated(seed: int, age: float, features: float) -> IdentityMaps:
    """The teacher's person for `seed` at rest: the one place the runtime loads the teacher, when first asked."""
    from .teacher import procedural
    from .teacher.sampling import sample_identity

    person = sample_identity(np.random.default_rng(seed))
    displacement, lines = procedural.render(person, np.zeros(N_CHANNELS, np.float32), age, features=features,
                                            fine=0.0)
    lines = lines | procedural.lifetime_lines(person, age)  # so age deepens where this face's lines will come
    maps = IdentityMaps(displacement, lines, age)
    maps.displacement.flags.writeable = maps.lines.flags.writeable = False  # shared: nobody may change them
    return maps


@functools.lru_cache(maxsize=2)
def _generated_detail(maps: IdentityMaps, seed: int, age: float, size: int) -> IdentityMaps:
    """`maps` with its detail at `size`: the map upsampled with its lines drawn again at `size`
    (`line_edit.upsampled`), plus the micro detail inside the face (`skin_micro`, MICRO_STRENGTH)."""
    from .maps.skin_micro import MICRO_STRENGTH, micro_detail
    support = maps.displacement != 0
    detail = upsampled(maps.displacement, maps.lines, size) * upsample(support.astype(np.float32), size)
    detail += np.float32(MICRO_STRENGTH) * micro_detail(seed, size, age, mask=support) * upsample(edge_fade(support), size)
    detail.flags.writeable = False
    return IdentityMaps(maps.displacement, maps.lines, maps.age, detail)
