"""The strain of a deforming face in the canonical frame, and the 51 channel weights inferred from it.

Why: a face driven by bones, renamed shape keys or a cache has no channel values to read, but its skin still
folds where it compresses; measuring that strain in the canonical frame (the `SEMM` UV layer) and explaining
it by the template's ARKit keys gives the channels, whatever drives the mesh.

`StrainTopology` holds what a mesh's strain needs that never changes per frame (its triangles, their UV
charts' coefficients over the rest shape, grid cells); `features(deformed)` is a fixed-length vector: per
cell of a GRID x GRID grid over the frame and per frame direction (u, v), the area-weighted mean stretch and
compression, as strains (scale-free: the deformed length over the rest length, less 1, along u or v of each
triangle's deformation gradient in its UV chart; not their log, so a key's strain grows as its value does).
`StrainMap` holds the strain of each of the 51 keys alone and infers the weights that explain a frame's
strain best: a ridge least squares, bounded to 0..1.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..input_checks import checked
from ..vocabulary import CHANNELS, N_CHANNELS

GRID = 16  # cells per side of the canonical frame (13 mm cells on its ~214 mm width): apart the brows, lids, lips
N_FEATURES = GRID * GRID * 4  # per cell: stretch u, compression u, stretch v, compression v
PER_CELL = 48  # triangles measured per cell at most (the template has about 40 in a cell of the face)
RIDGE = 1e-3  # the ridge, relative to the keys' mean squared strain: channels no strain tells apart share
MAP_FILE = Path(__file__).resolve().parents[1] / "weights" / "strain_map.npz"


class StrainError(InputError):
    """Vertex positions, triangles or UVs that no strain can be measured from."""


@dataclass(frozen=True, eq=False)
class StrainTopology:
    """What a mesh's strain needs besides its positions: the triangles measured (corner vertex ids), each one's
    coefficients from its squared edge lengths to its squared stretch along u and v over the rest shape's, its
    grid cell and its weight (its UV area over its cell's: a cell's weights sum to 1). Made once per mesh."""

    n_vertices: int
    corners: np.ndarray  # (3, T) intp vertex ids, the triangles sorted by cell
    coefficients: np.ndarray  # (2, 3, T) float32: on |e1|^2, e1.e2, |e2|^2 (e = edges from corner 0)
    cell: np.ndarray  # (T,) grid cell of the triangle's UV centroid, row-major, row 0 at the top (forehead)
    weight: np.ndarray  # (T,) float32

    @classmethod
    def prepare(cls, rest: np.ndarray, triangles: np.ndarray, triangle_uv: np.ndarray) -> "StrainTopology":
        """From rest positions (V, 3), triangles (T, 3) and their corners' canonical UVs (T, 3, 2): the
        triangles whose UV centroid lies inside the frame and whose UV chart and rest shape are not degenerate,
        at most PER_CELL per cell (evenly through the mesh's own order: a fine mesh costs what a coarse one
        does, and 13 mm cells hold a smooth strain)."""
        rest = _array(rest, "rest positions", (-1, 3))
        tris = np.asarray(triangles)
        if tris.ndim != 2 or tris.shape[1] != 3 or (len(tris) and (tris.min() < 0 or tris.max() >= len(rest))):
            raise StrainError(f"triangles must be (T, 3) vertex ids below {len(rest)}, not shape {tris.shape}")
        uv = _array(triangle_uv, "triangle UVs", (len(tris), 3, 2))
        du = np.stack([uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]], axis=2)  # (T, 2, 2), edges as columns
        det = du[:, 0, 0] * du[:, 1, 1] - du[:, 0, 1] * du[:, 1, 0]
        centre = uv.mean(1)
        keep = (np.abs(det) > 1e-12) & ((centre > 0) & (centre < 1)).all(1)
        tris, du, det, centre = tris[keep], du[keep], det[keep], centre[keep]
        inv = np.stack([np.stack([du[:, 1, 1], -du[:, 0, 1]], 1), np.stack([-du[:, 1, 0], du[:, 0, 0]], 1)],
                       1) / det[:, None, None]  # d/du = a e1 + c e2, d/dv = b e1 + d e2 with [[a, b], [c, d]]
        coef = np.stack([np.stack([inv[:, 0, k] ** 2, 2 * inv[:, 0, k] * inv[:, 1, k], inv[:, 1, k] ** 2])
                         for k in (0, 1)])  # (2, 3, T)
        rest_g = np.einsum("dkt,kt->dt", coef, _edge_products(rest, tris.T))
        scale = np.median(rest_g) if rest_g.size else 0.0
        ok = (rest_g > 1e-12 * scale).all(0)
        if ok.sum() < 3:
            raise StrainError(f"only {int(ok.sum())} triangles lie inside the canonical frame with a sound UV chart "
                              "and rest shape; give the face a SEMM UV layer that maps it onto the frame")
        col = np.minimum((centre[:, 0] * GRID).astype(np.int64), GRID - 1)
        row = np.minimum(((1 - centre[:, 1]) * GRID).astype(np.int64), GRID - 1)
        cell = np.where(ok, row * GRID + col, -1)
        order = np.argsort(cell, kind="stable")
        order = order[cell[order] >= 0]
        pick = np.concatenate([run if len(run) <= PER_CELL else run[np.linspace(0, len(run) - 1, PER_CELL).round()
                                                                   .astype(np.int64)]
                               for run in np.split(order, np.flatnonzero(np.diff(cell[order])) + 1)])
        cell, area = cell[pick], 0.5 * np.abs(det[pick])
        weight = area / np.bincount(cell, area, GRID * GRID)[cell]
        return cls(len(rest), np.ascontiguousarray(tris[pick].T).astype(np.intp),
                   np.ascontiguousarray((coef[:, :, pick] / rest_g[:, None, pick]).astype(np.float32)), cell,
                   weight.astype(np.float32))

    def __post_init__(self) -> None:
        starts = np.flatnonzero(np.r_[True, self.cell[1:] != self.cell[:-1]])
        object.__setattr__(self, "_starts", starts)
        object.__setattr__(self, "_cells", self.cell[starts])

    def features(self, deformed: np.ndarray) -> np.ndarray:
        """The strain feature (N_FEATURES,) float64 of `deformed` (V, 3) against the rest shape: per cell,
        stretch u, compression u, stretch v, compression v (area-weighted means of the strain's positive and
        negative parts; 0 in cells with no triangle)."""
        x = np.asarray(deformed, np.float32).reshape(-1, 3)
        if len(x) != self.n_vertices:
            raise StrainError(f"the deformed mesh has {len(x)} vertices, its rest shape {self.n_vertices}; a "
                              "modifier that changes the vertex count hides the strain")
        products = _edge_products(x, self.corners)
        s = np.empty((4, len(self.cell)), np.float32)  # strain along u, v; then their sizes
        for d in (0, 1):
            c = self.coefficients[d]
            s[d] = c[0] * products[0] + c[1] * products[1] + c[2] * products[2]
        np.sqrt(s[:2], out=s[:2])  # stretch ratios
        if not np.isfinite(s[:2]).all():
            raise StrainError("the deformed mesh has vertex positions that are not finite numbers")
        s[:2] -= 1.0
        s[:2] *= self.weight
        np.abs(s[:2], out=s[2:])
        sums = np.zeros((4, GRID * GRID), np.float32)
        sums[:, self._cells] = np.add.reduceat(s, self._starts, axis=1)
        mean, size = sums[:2], sums[2:]  # a cell's mean strain and mean |strain|, per direction
        return (0.5 * np.stack([size + mean, size - mean], axis=1)).T.reshape(-1).astype(np.float64)


def _array(a, what: str, shape: tuple) -> np.ndarray:
    """`a` as float64 of `shape` (-1 free), finite; else StrainError."""
    out = np.asarray(a, np.float64)
    try:
        out = out.reshape(shape)
    except ValueError:
        raise StrainError(f"{what} must have shape {shape} (-1: any), not {np.shape(a)}") from None
    if not np.isfinite(out).all():
        raise StrainError(f"{what} hold values that are not finite numbers")
    return out


def _edge_products(x: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """(3, T): each triangle's |e1|^2, e1.e2, |e2|^2 for its edges e1, e2 from corner 0 (`corners` (3, T))."""
    p = np.take(x, corners, axis=0)  # (3, T, 3)
    e1, e2 = p[1] - p[0], p[2] - p[0]
    return np.stack([np.einsum("ij,ij->i", e1, e1), np.einsum("ij,ij->i", e1, e2), np.einsum("ij,ij->i", e2, e2)])


@dataclass(frozen=True, eq=False)
class StrainMap:
    """Strain features -> the 51 channel weights: key strains (N_FEATURES, A), one a column, each of the channel
    `channels[a]` (a face's key alone at 1; a channel may have keys from several faces), and the ridge. A
    frame's channel weight is the sum of its keys' weights (each 0..1), at most 1."""

    keys: np.ndarray  # (N_FEATURES, A)
    channels: np.ndarray | None = None  # (A,) channel index of each key; None: key a is channel a (A = 51)
    ridge: float = RIDGE

    def __post_init__(self) -> None:
        keys = np.array(self.keys, np.float64)
        channels = np.arange(N_CHANNELS) if self.channels is None else np.array(self.channels, np.int64)
        if (keys.ndim != 2 or keys.shape[0] != N_FEATURES or channels.shape != (keys.shape[1],)
                or not np.isfinite(keys).all() or (len(channels) and not 0 <= channels.min() <= channels.max()
                                                   < N_CHANNELS)):
            raise StrainError(f"a strain map's key strains must be finite ({N_FEATURES}, keys) with a channel "
                              f"index (0-{N_CHANNELS - 1}) per key, not {np.shape(self.keys)} and "
                              f"{np.shape(channels)}; fit it again (StrainMap.fit)")
        keys.flags.writeable = channels.flags.writeable = False
        object.__setattr__(self, "keys", keys)
        object.__setattr__(self, "channels", channels)
        object.__setattr__(self, "ridge", checked(self.ridge, "the strain map's ridge", 0.0, 1e3))
        gram = keys.T @ keys
        lam = self.ridge * max(float(np.trace(gram)) / max(len(channels), 1), 1e-30)
        object.__setattr__(self, "_gram", gram + lam * np.eye(len(channels)))

    @classmethod
    def fit(cls, topology: StrainTopology, rest: np.ndarray, offsets: dict[str, np.ndarray],
            ridge: float = RIDGE) -> "StrainMap":
        """From a face's key offsets ({ARKit name: (V, 3)}; the channels it has no key for have none) on `rest`."""
        rest = _array(rest, "rest positions", (-1, 3))
        have = [c for c in CHANNELS if c.arkit in offsets]
        keys = np.zeros((N_FEATURES, len(have)))
        for k, c in enumerate(have):
            keys[:, k] = topology.features(rest + _array(offsets[c.arkit], c.arkit, rest.shape))
        return cls(keys, [c.index for c in have], ridge)

    def replaced(self, columns: dict[int, np.ndarray]) -> "StrainMap":
        """This map with the given channels' keys ({channel: key strain (N_FEATURES,)}) instead of its own."""
        keep = ~np.isin(self.channels, list(columns))
        return StrainMap(np.concatenate([self.keys[:, keep], np.array(list(columns.values())).reshape(
            -1, N_FEATURES).T], 1), np.concatenate([self.channels[keep], list(columns)]).astype(np.int64), self.ridge)

    def infer(self, features: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
        """The 51 weights (float32, 0..1) whose keys' strains, added, explain `features` best: the ridge least
        squares over the keys' weights bounded to 0..1, solved exactly (`bounded_least_squares`), summed per
        channel. `start`: the keys' weights of a similar strain (the frame before), which makes it quicker."""
        return self.channel_weights(self.key_weights(features, start))

    def key_weights(self, features: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
        """The keys' weights (A,) that `infer` sums per channel."""
        f = np.asarray(features, np.float64)
        if f.shape != (N_FEATURES,):
            raise StrainError(f"strain features must have shape ({N_FEATURES},), not {f.shape}")
        return bounded_least_squares(self._gram, self.keys.T @ f, None if start is None else np.asarray(start) > 0)

    def channel_weights(self, key_weights: np.ndarray) -> np.ndarray:
        """The 51 channel weights (float32) of the keys' weights: each channel's sum, at most 1."""
        return np.minimum(np.bincount(self.channels, key_weights, N_CHANNELS), 1.0).astype(np.float32)

    def save(self, path: Path) -> None:
        """As a compressed .npz (the key strains as float32, their channels, the ridge, the grid)."""
        np.savez_compressed(path, keys=self.keys.astype(np.float32), channels=self.channels.astype(np.int16),
                            ridge=np.float64(self.ridge), grid=np.int64(GRID))

    @classmethod
    def load(cls, path: Path = MAP_FILE) -> "StrainMap":
        """A map `save` wrote (default: the one shipped with the model)."""
        try:
            with np.load(path) as data:
                if int(data["grid"]) != GRID:
                    raise StrainError(f"{path} is a strain map for a {int(data['grid'])}-cell grid, this code "
                                      f"measures {GRID}; fit it again (scripts/build/fit_strain_map.py)")
                return cls(data["keys"], data["channels"], float(data["ridge"]))
        except (OSError, KeyError, ValueError) as exc:
            raise StrainError(f"{path} is not a strain map ({exc}); fit it again (scripts/build/fit_strain_map.py)"
                              ) from None


@functools.lru_cache(maxsize=1)
def default_map() -> StrainMap:
    """The strain map shipped with the model (`MAP_FILE`: the template's keys)."""
    return StrainMap.load()


def face_map(vertices: np.ndarray, triangles: np.ndarray, semm_uv: np.ndarray,
             offsets: dict[str, np.ndarray]) -> StrainMap:
    """A face's own strain map from its vertices, triangles, per-vertex SEMM UVs and ARKit key offsets."""
    topology = StrainTopology.prepare(vertices, triangles, np.asarray(semm_uv)[triangles])
    return StrainMap.fit(topology, vertices, offsets)


def template_map(root: Path | None = None) -> StrainMap:
    """The strain map of the template face's 51 ARKit keys (needs the template's assets)."""
    from .template_face import template
    face = template(root)
    return face_map(face.vertices, face.triangles(), face.semm_uv, face.targets)


def bounded_least_squares(gram: np.ndarray, b: np.ndarray, free: np.ndarray | None = None,
                          tol: float = 1e-10) -> np.ndarray:
    """argmin over 0 <= w <= 1 of w'Gw/2 - b'w for a positive definite G: a primal active set (Lawson and
    Hanson's NNLS with an upper bound), from w = 0 freeing the bound variable whose gradient pulls hardest
    inward until none does; exact, so deterministic whatever it starts from. It starts with `free` free (the
    support of a similar problem's solution; default: where the unbounded solution is above 0), so a call
    takes a few small solves."""
    n = len(b)
    w = np.zeros(n)
    free = np.linalg.solve(gram, b) > 0.0 if free is None else np.array(free, bool)
    for _ in range(3 * n):
        for _ in range(n):
            z = w.copy()
            F = np.flatnonzero(free)
            z[F] = np.linalg.solve(gram[np.ix_(F, F)], b[F] - gram[np.ix_(F, ~free)] @ w[~free])
            out = (z[F] < 0.0) | (z[F] > 1.0)
            if not out.any():
                w = z
                break
            d = z[F] - w[F]
            room = np.where(z[F] < 0.0, -w[F] / np.where(d < 0, d, -1.0), (1.0 - w[F]) / np.where(d > 0, d, 1.0))
            alpha = float(np.min(np.where(out, room, np.inf)))
            w[F] = np.clip(w[F] + alpha * d, 0.0, 1.0)
            hit = F[out & (room <= alpha + 1e-12)]
            w[hit] = np.round(w[hit])  # on its bound exactly
            free[hit] = False
        g = gram @ w - b
        pull = np.where(free, 0.0, np.where(w <= 0.0, -g, g))
        j = int(np.argmax(pull))
        if pull[j] <= tol * (1.0 + np.abs(b).max()):
            break
        free[j] = True
    return w
