"""A procedural face as plain data (`Element`: one wrinkle, crease or blob; `Identity`: a person) and the
geometry that turns an element into its unit-depth template patch."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..maps.image_ops import distance_to, draw_polyline, gaussian_blur
from .constants import MID_COL, SIZE, WRINKLE_DEPTH


# ---- data --------------------------------------------------------------------------------------------------

@dataclass(eq=False)
class Element:
    """One wrinkle line, crease or blob of a face, as data.

    `points` (N, 2) row/col polyline for lines (`width` = valley sigma in px); blobs give `points` (1, 2) centre
    and `radius` (r_rows, r_cols, angle). Depth: `sign * depth * (rest(age) + dyn * s(drive))` with
    rest(age) = rest_max * clip((age - onset) / 25, 0, 1) (+ `rest0` from birth) and s a smoothstep from
    drive = `threshold` to `threshold + 0.5`. `kind` is "static" (editable wrinkle), "dynamic" or "blob";
    only lines (not blobs) appear in the line map. (The eyes, nose and lips are the shared anatomy library.)
    """

    kind: str
    family: str
    drive: str
    points: np.ndarray
    width: float = 1.5
    depth: float = WRINKLE_DEPTH
    sign: float = -1.0
    rest0: float = 0.0
    rest_max: float = 0.0
    onset: float = 40.0
    dyn: float = 1.0
    threshold: float = 0.0
    shoulder: float = 0.25
    radius: tuple[float, float, float] | None = None
    taper_power: float = 0.6
    _template: tuple | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.kind == "blob" and self.drive == "none" and self.rest0 == 0 and self.rest_max == 0:
            self.rest0 = 1.0  # a static blob is there from birth

    @property
    def is_line(self) -> bool:
        return self.radius is None and self.kind != "blob"


@dataclass(eq=False)
class Identity:
    """All per-person parameters of a procedural face (plain data plus seeds; geometry is cached lazily).

    `elements`: wrinkles/creases/blobs; `gains`: per-family response strength; `texture_seed` and the skin
    parameters make the pore and fine-noise fields; `edge_jitter` perturbs the face outline; `brow_hair` and
    `beard` add hair-like noise in those regions; `rim` the scan-edge rim.
    """

    seed: int
    elements: tuple[Element, ...]
    gains: dict[str, float]
    texture_seed: int
    noise_amp: float
    noise_slope: float
    pore_density: float
    pore_depth: float
    pore_size: float
    brow_hair: float
    beard: float
    rim: float
    edge_jitter: tuple[float, ...]
    asymmetry: float
    anatomy_gains: dict[str, float] = field(default_factory=dict)
    _cache: dict = field(default_factory=dict, repr=False)


DRAWN_LINE_BLUR = 0.7  # px: the anatomy's templates (drawn centrelines, as fitted) are smoothed this much

# ---- geometry helpers --------------------------------------------------------------------------------------

def mirror(p: np.ndarray) -> np.ndarray:
    q = np.array(p, np.float64)
    q[..., 1] = 2 * MID_COL - q[..., 1]
    return q


def bezier(p0, p1, p2, n: int = 24) -> np.ndarray:
    t = np.linspace(0, 1, n)[:, None]
    return (1 - t) ** 2 * np.asarray(p0, float) + 2 * (1 - t) * t * np.asarray(p1, float) + t**2 * np.asarray(p2, float)


def wobble(pts: np.ndarray, rng: np.random.Generator, amp: float) -> np.ndarray:
    """Low-frequency sideways wobble along a polyline (amp in px)."""
    if amp <= 0 or len(pts) < 3:
        return pts
    t = np.linspace(0, 1, len(pts))
    tang = np.gradient(pts, axis=0)
    normal = np.stack([-tang[:, 1], tang[:, 0]], 1) / (np.linalg.norm(tang, axis=1, keepdims=True) + 1e-9)
    off = sum(amp * rng.uniform(0.3, 1) * np.sin(2 * np.pi * (f * t + rng.uniform())) for f in (0.5, 1.3))
    return pts + normal * off[:, None]


def arc(center, direction_deg: float, start: float, length: float, bend: float, n: int = 16) -> np.ndarray:
    """A gently curved stroke starting `start` px from `center` along `direction_deg` (0 = +col, 90 = -row)."""
    a = np.deg2rad(direction_deg)
    d = np.array([-np.sin(a), np.cos(a)])
    nrm = np.array([-d[1], d[0]])
    s = np.linspace(0, 1, n)[:, None]
    return np.asarray(center, float) + d * (start + length * s) + nrm * (bend * length * (s * (1 - s)) * 4)


def build_template(e: Element, exact: bool = True) -> tuple:
    """(r0, c0, patch float32 unit-depth, centreline flat indices, centreline taper) for an element; `exact`:
    the valley from the exact distance to its polyline, else from the distance to its drawn 1-px centreline."""

    pts = np.asarray(e.points, np.float64)
    if not e.is_line:
        ry, rx, ang = e.radius
        reach = 3.0 * max(ry, rx) + 2
        r0, c0 = int(np.floor(pts[0, 0] - reach)), int(np.floor(pts[0, 1] - reach))
        h = w = int(2 * reach + 2)
        rr, cc = np.mgrid[r0:r0 + h, c0:c0 + w].astype(np.float64)
        y, x = rr - pts[0, 0], cc - pts[0, 1]
        ca, sa = np.cos(np.deg2rad(ang)), np.sin(np.deg2rad(ang))
        u, v = (x * ca - y * sa) / rx, (x * sa + y * ca) / ry
        patch = np.exp(-0.5 * (u * u + v * v)).astype(np.float32)
        return _clip_patch(r0, c0, patch) + (np.zeros(0, np.int64), np.zeros(0, np.float32))
    margin = int(np.ceil(4.5 * e.width + 3))
    r0, c0 = int(np.floor(pts[:, 0].min())) - margin, int(np.floor(pts[:, 1].min())) - margin
    h = int(np.ceil(pts[:, 0].max())) + margin - r0 + 1
    w = int(np.ceil(pts[:, 1].max())) + margin - c0 + 1
    canvas = np.zeros((h, w), np.uint8)
    xy = np.round((pts[:, ::-1] - [c0, r0]) * 16).astype(np.int32)
    draw_polyline(canvas, xy)
    rows, cols = np.nonzero(canvas)
    # arc-length parameter of each centreline pixel from the nearest densified polyline sample
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    dense_s = np.linspace(0, s[-1], max(int(s[-1] * 2), 2))
    dense = np.stack([np.interp(dense_s, s, pts[:, 0]), np.interp(dense_s, s, pts[:, 1])], 1) - [r0, c0]
    near = np.argmin((rows[:, None] - dense[None, :, 0]) ** 2 + (cols[:, None] - dense[None, :, 1]) ** 2, axis=1)
    t_pix = dense_s[near] / max(s[-1], 1e-6)
    taper_pix = np.clip(np.sin(np.pi * t_pix), 0, 1) ** e.taper_power
    if exact:
        dist, t_near = _polyline_distance(np.mgrid[0:h, 0:w].astype(np.float64), pts - [r0, c0])
        taper = np.clip(np.sin(np.pi * t_near), 0, 1) ** e.taper_power  # the valley is smooth along its length
    else:  # the distance to the drawn centreline, as the anatomy library was fitted with
        dist, nearest = distance_to(canvas > 0, with_nearest=True)
        along = np.zeros(canvas.size, np.float32)
        along[rows * w + cols] = taper_pix
        taper = along[nearest]  # each pixel takes the taper of its nearest centreline pixel
    sig = e.width
    profile = np.exp(-0.5 * (dist / sig) ** 2) - e.shoulder * np.exp(-0.5 * ((dist - 2.4 * sig) / sig) ** 2)
    patch = (profile * taper).astype(np.float32)
    if not exact:  # the drawn centreline's pixel steps would bead the valley's floor
        patch = gaussian_blur(patch, DRAWN_LINE_BLUR)
    r0c, c0c, patch_c = _clip_patch(r0, c0, patch)
    rr, cc = rows + r0, cols + c0
    ok = (rr >= 0) & (rr < SIZE) & (cc >= 0) & (cc < SIZE)
    return r0c, c0c, patch_c, (rr[ok] * SIZE + cc[ok]).astype(np.int64), taper_pix[ok].astype(np.float32)


def _polyline_distance(grid: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact distance from each (row, col) of `grid` (2, H, W) to the polyline `pts`, and the arc-length
    fraction (0..1) of its nearest point: a valley drawn from it has no pixel steps along its floor."""
    p = np.moveaxis(grid, 0, -1)
    lengths = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    start = np.concatenate([[0.0], np.cumsum(lengths)])
    best, where = np.full(grid.shape[1:], np.inf), np.zeros(grid.shape[1:])
    for a, b, s0, length in zip(pts[:-1], pts[1:], start, lengths):
        t = np.clip(((p - a) @ (b - a)) / max(length * length, 1e-12), 0.0, 1.0)
        d2 = ((p - (a + t[..., None] * (b - a))) ** 2).sum(-1)
        closer = d2 < best
        best, where = np.where(closer, d2, best), np.where(closer, s0 + t * length, where)
    return np.sqrt(best), where / max(start[-1], 1e-12)


def _clip_patch(r0: int, c0: int, patch: np.ndarray) -> tuple[int, int, np.ndarray]:
    h, w = patch.shape
    a, b = max(0, -r0), max(0, -c0)
    e, f = min(h, SIZE - r0), min(w, SIZE - c0)
    return r0 + a, c0 + b, np.ascontiguousarray(patch[a:e, b:f]) if e > a and f > b else np.zeros((0, 0), np.float32)


def element_template(e: Element) -> tuple:
    if e._template is None:
        e._template = build_template(e)
    return e._template
