"""A face's whole wrinkle animation as a few field maps mixed linearly from its inputs (`FaceBasis`): what a
game engine composes per frame on the GPU (`engine_export`).

For one face the bundled model's frame is exactly linear in x = [e_0..e_50 (clamped 0..1), years from the
code's age]: frame = map + compose(fields(x)) with fields(x) = sum_i x_i F_i, 52 field maps F_i (3, 256, 256)
(`DetailModel.fields`, `change_model.compose`). A basis keeps K mixes of them, C = U_K^T L^T F, weighted by
a = U_K^T L^-1 x (the mixing matrix M, K x 52): U from the SVD of the frame's own three terms at 256 over the
face (S, line weight x P, map x D), the inputs weighted by L, the Cholesky factor of their second moment over
`random_inputs`, so that cutting at K loses the least frame error for such expressions. With all 52 the
fields are exact (to float rounding). A model without a change model (an official checkpoint) is not linear:
its basis is the least-squares affine fit (`mean` + sum a_k C_k) to the networks' change at sampled inputs,
and only as good as `error` measures. `per_input` keeps the 52 maps themselves (M diagonal); `tiles` packs the
textures in atlases, so 52 components' 156 planes fit 5 textures (the planes all overlap: no two can share a
channel, `scripts/bench/basis_packing.py`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from . import key_names
from . import vocabulary
from .change_model import SIZE, compose
from .maps.detail_maps import MM_PER_MODEL_UNIT
from .errors import InputError
from .input_checks import checked

if TYPE_CHECKING:
    from .model import DetailCode, DetailModel, Expression

N_INPUTS = vocabulary.N_CHANNELS + 1  # the 51 channels, then years from the code's age
FIELDS = ("S", "P", "D")  # added anywhere, per unit of line weight, per unit of the face's own map
RGBA = "RGBA"
AGES = (20.0, 70.0)  # the ages `random_inputs` draws (the change model's fitted range)
MOMENT_SAMPLES = 4096  # inputs whose second moment weights the SVD (drawn with a fixed seed)
FIT_RIDGE = 1e-3  # the least-squares fit's ridge, relative to the mean channel's energy
GUTTER = 4  # texels of edge copies round each tile of an atlas: read at coordinates clamped to 1.5 texels
# beyond the tile (`UV_RANGE`), a cubic filter's 4 x 4 texels stay in them, so a tile reads as its own
# texture with EXTEND does, anywhere
MAX_TILES = 4  # tiles a side: an atlas of 4 x 4 tiles is 1056 texels square
ATLAS_TEXTURES = 6  # the textures `atlased` puts a basis in: EEVEE and engines bind few samplers a material


def random_inputs(rng: np.random.Generator, n: int, ages: tuple[float, float] = AGES) -> tuple[np.ndarray, np.ndarray]:
    """n expressions (n, 51) float32 in 0..1 and ages (n,): a third blends of two key expressions, a third 1 to
    6 random channels, a third each channel on with chance 1/4; ages uniform in `ages`."""
    keys = np.stack(list(vocabulary.KEY_EXPRESSIONS.values()))
    kind = np.arange(n) % 3
    blend = np.minimum((keys[rng.integers(1, len(keys), (n, 2))] * rng.uniform(0, 1, (n, 2, 1))).sum(1), 1)
    sparse = rng.uniform(size=(n, vocabulary.N_CHANNELS)).argsort(1) < rng.integers(1, 7, (n, 1))
    busy = rng.uniform(size=(n, vocabulary.N_CHANNELS)) < 0.25
    values = rng.uniform(0, 1, (n, vocabulary.N_CHANNELS))
    e = np.where((kind == 0)[:, None], blend, values * np.where((kind == 1)[:, None], sparse, busy))
    return e.astype(np.float32), rng.uniform(*ages, n)


def _input_moment(age: float) -> np.ndarray:
    """L (52 x 52, lower): the Cholesky factor of x's second moment over `random_inputs`, years from `age`."""
    e, ages = random_inputs(np.random.default_rng(0), MOMENT_SAMPLES)
    x = np.c_[e, ages - age]
    moment = x.T @ x / len(x)
    return np.linalg.cholesky(moment + 1e-9 * np.trace(moment) / N_INPUTS * np.eye(N_INPUTS))


@dataclass(frozen=True, eq=False)
class FaceBasis:
    """One face's fields as mean + sum_k a_k C_k with a = M x (see the module doc); immutable. `components`
    (K, 3, 256, 256) float32 are each scaled to a largest value of 1 (for half floats), M in `mixing`."""

    mean: np.ndarray  # (3, 256, 256) float32: the fields at x = 0 (zero for a change model: rest is the map)
    components: np.ndarray  # (K, 3, 256, 256) float32
    mixing: np.ndarray  # (K, 52) float64: a = mixing @ [e_0..e_50, years]
    age: float  # the code's age: years are counted from it
    features: float = 1.0  # the base-mesh residue layer's strength the fields were taken at
    tiles: int = 1  # `textures` as atlases of tiles x tiles RGBA tiles (fewer textures: EEVEE's and engines'
    # samplers), each tile one texture's 4 channels of `packing` with a GUTTER of edge copies

    def __post_init__(self) -> None:
        k = len(self.components)
        shapes = {"mean": (3, SIZE, SIZE), "components": (k, 3, SIZE, SIZE), "mixing": (k, N_INPUTS)}
        for name, shape in shapes.items():
            dtype = np.float64 if name == "mixing" else np.float32
            value = np.array(getattr(self, name), dtype)
            if value.shape != shape or not np.isfinite(value).all():
                raise InputError(f"a face basis' {name} must be finite {shape}, got {value.shape}")
            value.flags.writeable = False
            object.__setattr__(self, name, value)
        if k < 1:
            raise InputError("a face basis needs at least one component")
        object.__setattr__(self, "age", vocabulary.check_age(self.age, "the basis' age"))
        object.__setattr__(self, "features", checked(self.features, "features", 0.0, 1.0))
        object.__setattr__(self, "tiles", checked(self.tiles, "tiles", 1, MAX_TILES, integer=True))

    @classmethod
    def from_code(cls, model: "DetailModel", code: "DetailCode", components: int | None = None,
                  features: float = 1.0, samples: int = 200, seed: int = 0, per_input: bool = False) -> "FaceBasis":
        """The basis of `code`'s animation with `components` (1..52; None keeps all, exact for a change model);
        without a change model, fitted to the networks at `samples` random inputs (at least 53). `per_input`:
        the 52 inputs' own field maps as the components (`per_input`), as exact as all 52 and mixed with no
        matrix (a = scale * x), for the shader rig and engines; `components` must then be None or 52."""
        if code.displacement is None or not np.any(code.displacement):
            raise InputError("a face basis needs a code made by `encode` from a face's map (its non-zero pixels "
                             "are the face); encode the face's map first")
        k = N_INPUTS if components is None else checked(components, "components", 1, N_INPUTS, integer=True)
        if per_input and k != N_INPUTS:
            raise InputError(f"a per-input basis holds all {N_INPUTS} inputs' maps, not {k}; ask for "
                             f"components=None (or {N_INPUTS}), or per_input=False for {k} mixed components")
        features = checked(features, "features", 0.0, 1.0)
        if model.change_model is None:
            maps, mean = _fitted(model, code, features, samples, seed)
        else:  # exactly linear: one field map per input
            step = 1.0 if code.age + 1 <= vocabulary.AGE_LIMITS[1] else -1.0
            eye = np.eye(vocabulary.N_CHANNELS, dtype=np.float32)
            maps = np.stack([model.fields(code, e, code.age, features) for e in eye]
                            + [model.fields(code, None, code.age + step, features) / np.float32(step)])
            mean = np.zeros((3, SIZE, SIZE), np.float32)
        if per_input:  # each input's three fields scaled to a largest value of 1 (half floats), the scale in M
            scale = np.abs(maps).reshape(N_INPUTS, -1).max(1).astype(np.float64)
            scale[scale == 0] = 1.0
            return cls(mean, (maps / scale[:, None, None, None]).astype(np.float32), np.diag(scale), code.age,
                       features)
        face = code.displacement != 0
        terms = maps[:, :, face] * np.stack([np.ones(face.sum()), code.line_weight[face], code.displacement[face]])
        moment = _input_moment(code.age)
        g = moment.T @ terms.reshape(N_INPUTS, -1)
        values, u = np.linalg.eigh(g @ g.T)  # the SVD's left vectors, from the 52 x 52 Gram matrix (10 x faster)
        u = u[:, np.argsort(values)[::-1][:k]]
        comps = np.tensordot(u.T @ moment.T, maps, 1)
        scale = np.abs(comps).reshape(k, -1).max(1)
        scale[scale == 0] = 1.0
        mixing = (u.T @ np.linalg.inv(moment)) * scale[:, None]
        return cls(mean, (comps / scale[:, None, None, None]).astype(np.float32), mixing, code.age, features)

    @property
    def per_input(self) -> bool:
        """Whether component k is input k's fields (M diagonal, 52 x 52: `from_code(per_input=True)`)."""
        return self.mixing.shape == (N_INPUTS, N_INPUTS) and not np.any(self.mixing - np.diag(np.diag(self.mixing)))

    @property
    def size(self) -> int:
        """K, the number of components."""
        return len(self.components)

    def inputs(self, expression: "Expression | None" = None, age: float | None = None) -> np.ndarray:
        """x (52,): the expression clamped to 0..1 as `DetailModel.frame` does, then years from the basis' age."""
        e = (np.zeros(vocabulary.N_CHANNELS, np.float32) if expression is None
             else np.clip(key_names.expression_vector(expression), 0.0, 1.0))
        return np.r_[e.astype(np.float64), 0.0 if age is None else vocabulary.check_age(age) - self.age]

    def weights(self, expression: "Expression | None" = None, age: float | None = None) -> np.ndarray:
        """a (K,) float64: the components' weights for an expression and an age in years (None: the code's)."""
        return self.mixing @ self.inputs(expression, age)

    def fields(self, expression: "Expression | None" = None, age: float | None = None) -> np.ndarray:
        """The change's three fields (3, 256, 256) float32, mean + sum_k a_k C_k: `compose` them for the frame."""
        return (self.mean + np.tensordot(self.weights(expression, age), self.components, 1)).astype(np.float32)

    def error(self, model: "DetailModel", code: "DetailCode", samples: int = 64, seed: int = 0) -> dict:
        """The frame error against `model` over `samples` `random_inputs` (ages 20..70): {size: {"max_mm",
        "rms_mm"}} at 256 and at the code's detail size, max over every pixel, RMS over the face's."""
        e, ages = random_inputs(np.random.default_rng([seed, 2]), checked(samples, "samples", 1, integer=True))
        maps = {SIZE: (code.displacement, code.line_weight)}
        if code.detail is not None:
            maps[code.size] = (code.detail, code.detail_line_weight)
        worst, squares, count = dict.fromkeys(maps, 0.0), dict.fromkeys(maps, 0.0), dict.fromkeys(maps, 0)
        for x, age in zip(e, ages):
            diff = model.fields(code, x, age, self.features) - self.fields(x, age)
            for size, (d, w) in maps.items():
                err = compose(diff, d, w) - d
                worst[size] = max(worst[size], float(np.abs(err).max()))
                squares[size] += float(np.square(err[d != 0], dtype=np.float64).sum())
                count[size] += int(np.count_nonzero(d))
        return {s: {"max_mm": worst[s] * MM_PER_MODEL_UNIT, "rms_mm": (squares[s] / max(count[s], 1)) ** 0.5
                    * MM_PER_MODEL_UNIT} for s in maps}

    @property
    def packing(self) -> list[dict]:
        """What each texture channel of `textures` holds, in order: component k's fields S, P, D for k = 0..K-1,
        then the mean's (only where it is non-zero), 4 channels a tile (R, G, B, A), `tiles` x `tiles` tiles a
        texture, row by row from the top ("tile": [row, column], only in atlases); the last tile's unused
        channels are 0 and unlisted."""
        held = [(k, f) for k in range(self.size) for f in FIELDS] + ([("mean", f) for f in FIELDS]
                                                                    if self.mean.any() else [])
        n = self.tiles ** 2
        return [{"texture": i // 4 // n, "channel": RGBA[i % 4], "component": k, "field": f,
                 **({"tile": [i // 4 % n // self.tiles, i // 4 % self.tiles]} if n > 1 else {})}
                for i, (k, f) in enumerate(held)]

    @property
    def texture_size(self) -> int:
        """The side of each of `textures`: 256, or an atlas' tiles x (256 + 2 GUTTER)."""
        return SIZE if self.tiles == 1 else self.tiles * (SIZE + 2 * GUTTER)

    def textures(self) -> list[np.ndarray]:
        """The components' (and a non-zero mean's) fields as RGBA float16 (side, side, 4) arrays (`texture_size`),
        in `packing` order, row 0 the top."""
        planes = [self.components[k, FIELDS.index(f)] if k != "mean" else self.mean[FIELDS.index(f)]
                  for k, f in ((p["component"], p["field"]) for p in self.packing)]
        planes += [np.zeros((SIZE, SIZE), np.float32)] * (-len(planes) % 4)
        tiles = [np.stack(planes[i:i + 4], -1).astype(np.float16) for i in range(0, len(planes), 4)]
        if self.tiles == 1:
            return tiles
        side, step, n = self.texture_size, SIZE + 2 * GUTTER, self.tiles ** 2
        out = []
        for t, tile in enumerate(tiles):
            if t % n == 0:
                out.append(np.zeros((side, side, 4), np.float16))
            row, col = divmod(t % n, self.tiles)
            out[-1][row * step:(row + 1) * step, col * step:(col + 1) * step] = np.pad(
                tile, ((GUTTER, GUTTER), (GUTTER, GUTTER), (0, 0)), mode="edge")
        return out

    def atlased(self, most: int = ATLAS_TEXTURES) -> "FaceBasis":
        """The same basis with the fewest `tiles` a side (up to MAX_TILES) that put its `textures` in `most`."""
        planes = 4 * -(-len(self.packing) // 4)
        tiles = next((t for t in range(1, MAX_TILES + 1) if -(-planes // (4 * t * t)) <= most), MAX_TILES)
        return self if tiles == self.tiles else dataclasses.replace(self, tiles=tiles)

    def truncated(self, components: int) -> "FaceBasis":
        """The same basis keeping its first `components` (they come in order of the frame error they carry)."""
        k = checked(components, "components", 1, self.size, integer=True)
        if self.per_input and k < self.size:
            raise InputError("a per-input basis' components are the inputs, not in order of the error they carry; "
                             f"make a basis with components={k} instead")
        return dataclasses.replace(self, components=self.components[:k], mixing=self.mixing[:k])


def texture_plane(texture: np.ndarray, entry: dict) -> np.ndarray:
    """The (256, 256) plane a `FaceBasis.packing` entry names, cut from its texture (a `textures` array)."""
    y, x = (np.asarray(entry["tile"]) * (SIZE + 2 * GUTTER) + GUTTER) if "tile" in entry else (0, 0)
    return texture[y:y + SIZE, x:x + SIZE, RGBA.index(entry["channel"])]


def tile_uv(tile: tuple[int, int], tiles: int) -> tuple[float, tuple[float, float]]:
    """(scale, offset): a tile's own coordinates uv (0..1, v up, clamped to `UV_RANGE`) read in its atlas at
    uv * scale + offset."""
    side, step = tiles * (SIZE + 2 * GUTTER), SIZE + 2 * GUTTER
    x0, y0 = tile[1] * step + GUTTER, tile[0] * step + GUTTER  # texels from the left, and from the top
    return SIZE / side, (x0 / side, (side - y0 - SIZE) / side)


UV_RANGE = (-1.5 / SIZE, 1.0 + 1.5 / SIZE)  # where a tile's coordinates are clamped to (GUTTER)


def _fitted(model: "DetailModel", code: "DetailCode", features: float, samples: int,
            seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The least-squares affine fit of `model.fields` (the networks' change) over random inputs: the 52 maps
    per input (52, 3, 256, 256) and the mean (3, 256, 256), float32."""
    n = checked(samples, "samples", N_INPUTS + 1, integer=True)
    e, ages = random_inputs(np.random.default_rng([seed, 1]), n)
    x = np.c_[e, ages - code.age, np.ones(n)]
    rhs = np.zeros((N_INPUTS + 1, 3 * SIZE * SIZE))
    for i in range(0, n, 16):  # a few samples at a time: 200 frames of fields would hold 157 MB
        chunk = np.stack([model.fields(code, e[j], ages[j], features).ravel() for j in range(i, min(i + 16, n))])
        rhs += x[i:i + 16].T @ chunk
    gram = x.T @ x
    ridge = np.zeros(N_INPUTS + 1)
    ridge[:-1] = FIT_RIDGE * np.trace(gram[:-1, :-1]) / N_INPUTS
    b = np.linalg.solve(gram + np.diag(ridge), rhs).reshape(N_INPUTS + 1, 3, SIZE, SIZE).astype(np.float32)
    return b[:-1], b[-1]
