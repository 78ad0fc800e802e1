"""The canonical detail frame's geometry, with no Blender: where each landmark belongs, and the warp that puts
a mesh's (or a scan's) landmarks there.

A face gets its `SEMM` coordinates in three steps: a frontal projection in the face's own frame (from its eye,
nose and mouth landmarks), a thin-plate spline that moves every landmark exactly onto its canonical position,
and `untangle`, which unfolds the few slivers the warp's curvature flips. Used by the template face, by
`semm.make_semm_uv` for any mesh, and by `semm_model.face.scan` for scans. Landmark files are `landmark_files`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SEMMError
from ..landmarks import LANDMARKS_UV
from ..maps.detail_maps import EYE_CORNERS_MM

# Landmark name -> the iBUG-68 points whose mean is its canonical position (LANDMARKS_UV). iBUG's 36-41 and
# 48 are the subject's right (-X in base.obj), shown at small u. The inner-lip points 60-67 are not used one
# by one: the canonical mean face has its lips 12 px apart while the template's are closed, so the mouth's
# midline slit ("stomion") goes to the mean of 62 and 66.
LANDMARK_TARGETS: dict[str, tuple[int, ...]] = {
    "8": (8,), "19": (19,), "21": (21,), "22": (22,), "24": (24,),
    "27": (27,), "28": (28,), "29": (29,), "30": (30,), "33": (33,),
    "36": (36,), "39": (39,), "42": (42,), "45": (45,),
    "upper_lid_r": (37, 38), "lower_lid_r": (40, 41), "upper_lid_l": (43, 44), "lower_lid_l": (46, 47),
    "48": (48,), "51": (51,), "54": (54,), "57": (57,), "stomion": (62, 66),
    **{str(i): (i,) for i in range(3, 14) if i != 8},
}
JAW = tuple(str(i) for i in range(3, 14) if i != 8)

# The fewest landmarks a face needs (iBUG numbers): eye corners, nose tip, mouth corners, brow middles, chin.
REQUIRED_LANDMARKS: dict[str, str] = {
    "36": "right eye, outer corner", "39": "right eye, inner corner", "42": "left eye, inner corner",
    "45": "left eye, outer corner", "30": "nose tip", "48": "mouth, right corner", "54": "mouth, left corner",
    "19": "right brow, middle", "24": "left brow, middle", "8": "chin"}
INNER_LIPS = tuple(str(i) for i in range(60, 68))  # open and closed mouths put these far from the mean face's
# The face region real maps cover, in pixels of the 256 px frame: a superellipse (centre x, centre y, half
# width, half height above and below the centre, exponent) fitted to the FaceScape sample's neutral maps
# (IoU 0.976 with their mean coverage; the maps agree with each other to 0.990). Ears and neck lie outside.
FACE_REGION = (123.5, 112.7, 117.9, 119.9, 170.2, 2.48)


class LandmarkError(SEMMError):
    """Landmarks that cannot place a face in the canonical frame; the message says which and what to do."""


def canonical_uv(name: str) -> np.ndarray:
    """The (u, v) a landmark maps to in the canonical 256 x 256 frame: a name of `LANDMARK_TARGETS`, or any
    iBUG-68 number whose point lies inside the frame."""
    if name in LANDMARK_TARGETS:
        return LANDMARKS_UV[list(LANDMARK_TARGETS[name])].mean(0)
    if name.isdigit() and int(name) < len(LANDMARKS_UV) and not np.isnan(LANDMARKS_UV[int(name)]).any():
        return LANDMARKS_UV[int(name)]
    raise LandmarkError(f"landmark {name!r} has no canonical position; use an iBUG-68 number (0-67, except the "
                        "ear-level jaw points 0, 1, 14, 15, 16) or one of " + ", ".join(sorted(LANDMARK_TARGETS)))


def face_region(size: int = 256) -> np.ndarray:
    """(size, size) bool: the part of the canonical frame a face's detail map covers (FACE_REGION)."""
    *lengths, exponent = FACE_REGION
    cx, cy, half_width, above, below = (v * size / 256 for v in lengths)
    y, x = np.mgrid[0:size, 0:size] + 0.5
    half_height = np.where(y < cy, above, below)
    return (np.abs(x - cx) / half_width) ** exponent + (np.abs(y - cy) / half_height) ** exponent <= 1


def surface_points(corner_uv: np.ndarray, corner_points: np.ndarray, targets) -> tuple[np.ndarray, np.ndarray]:
    """The mesh points laid out at canonical (u, v) `targets` (N, 2): `corner_uv` (T, 3, 2) and `corner_points`
    (T, 3, 3) are each triangle's corners in the frame and in space. Returns the points (N, 3) and their
    triangles (N,), NaN and -1 where no triangle covers a target. A frontal layout also covers a target
    with the back of the head, the eye sockets or the inner lips: the front-most hit along the layout's
    viewing direction wins (each normal, flipped where the layout flips its triangle, points there)."""
    uv, points = np.asarray(corner_uv, np.float64), np.asarray(corner_points, np.float64)
    a, b, c = uv[:, 0], uv[:, 1], uv[:, 2]
    den = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    ok = np.abs(den) > 1e-15
    den = np.where(ok, den, 1.0)
    normals = np.cross(points[:, 1] - points[:, 0], points[:, 2] - points[:, 0]) * np.sign(den)[:, None]
    forward = normals[ok & ((uv >= 0) & (uv <= 1)).all((1, 2))].sum(0)
    targets = np.asarray(targets, np.float64).reshape(-1, 2)
    out, tris = np.full((len(targets), 3), np.nan), np.full(len(targets), -1)
    for n, t in enumerate(targets):
        w1 = ((t[0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (t[1] - a[:, 1])) / den
        w2 = ((b[:, 0] - a[:, 0]) * (t[1] - a[:, 1]) - (t[0] - a[:, 0]) * (b[:, 1] - a[:, 1])) / den
        w = np.stack([1 - w1 - w2, w1, w2], axis=1)
        inside = np.flatnonzero(ok & (w >= -1e-4).all(1))  # float32 layouts put a landmark on its vertex to ~1e-5
        if len(inside):
            hits = np.einsum("tk,tkd->td", w[inside], points[inside])
            best = np.argmax(hits @ forward)
            out[n], tris[n] = hits[best], inside[best]
    return out, tris


def units_per_mm(corner_uv: np.ndarray, corner_points: np.ndarray) -> float:
    """A face's mesh units per millimetre, measured between the points its layout puts at the canonical outer
    eye corners (an adult's are EYE_CORNERS_MM apart), so any head, in any units, gets the same wrinkle depth.
    Raises LandmarkError when the layout does not cover both corners."""
    ends, tris = surface_points(corner_uv, corner_points, [canonical_uv("36"), canonical_uv("45")])
    if (tris < 0).any():
        raise LandmarkError("the face's SEMM layout does not cover its eye corners, so its size cannot be measured; "
                            "rebuild the layout from the face's landmarks (semm.make_semm_uv)")
    distance = float(np.linalg.norm(ends[1] - ends[0]))
    if not np.isfinite(distance) or distance <= 0:
        raise LandmarkError("the face's eye corners sit on one point in space; rebuild the layout from its landmarks")
    return distance / EYE_CORNERS_MM


def require_landmarks(names, how: str = "assign them in Edit Mode (semm.assign_landmark) or import a landmark "
                                        "file") -> None:
    """Raise LandmarkError naming the REQUIRED_LANDMARKS missing from `names`, and `how` to add them."""
    missing = [k for k in REQUIRED_LANDMARKS if k not in names]
    if missing:
        raise LandmarkError("missing landmarks: " + ", ".join(f"{k} ({REQUIRED_LANDMARKS[k]})" for k in missing)
                            + f"; {how}")


def face_frame(points: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, float]:
    """The face's own axes from its landmarks: rows (towards the subject's left, up, towards the viewer), the
    nose tip as origin, and the eye-corner distance as unit. Raises LandmarkError when some of the required
    landmarks are missing or they do not span a face (collinear, or all at one point)."""
    require_landmarks(points)
    p = {k: np.asarray(v, np.float64) for k, v in points.items()}
    right, left = (p["36"] + p["39"]) / 2, (p["42"] + p["45"]) / 2
    x = left - right
    width = float(np.linalg.norm(x))
    up = (right + left) / 2 - (p["48"] + p["54"]) / 2
    if width < 1e-9 or np.linalg.norm(up) < 1e-9:
        raise LandmarkError("the eye and mouth landmarks coincide; assign each to its own vertex")
    x /= width
    sine = np.linalg.norm(np.cross(x, up / np.linalg.norm(up)))
    if sine < 0.3:
        raise LandmarkError("the eye and mouth landmarks are (nearly) collinear, so they span no face; check that "
                            "the eye corners, and the mouth corners below them, are the right vertices")
    up = up - (up @ x) * x
    up /= np.linalg.norm(up)
    return np.stack([x, up, np.cross(x, up)]), p["30"], width


def front_visible(local: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Mask of `tris` a front view sees, with vertices `local` in the face frame (+Z towards the viewer)."""
    normal_z = np.cross(local[tris[:, 1]] - local[tris[:, 0]], local[tris[:, 2]] - local[tris[:, 0]])[:, 2]
    return (normal_z > 0) & ~occluded(local[tris].mean(1), local, tris)


@dataclass
class CanonicalFit:
    """A mesh's coordinates in the canonical frame, and how well they came out."""

    uv: np.ndarray  # (n, 2) per vertex
    local: np.ndarray  # (n, 3) vertices in the face frame, in eye-corner distances (x, y projected; z depth)
    region: np.ndarray  # (t,) bool: triangles of the visible face inside the frame
    folded: np.ndarray  # indices of region triangles whose orientation the warp flipped
    landmark_errors_px: dict[str, float]


def fit_canonical_uv(vertices: np.ndarray, tris: np.ndarray, landmarks: dict[str, int],
                     fix_folds: bool = True) -> CanonicalFit:
    """Frontal projection in the face frame, then a thin-plate spline putting every landmark vertex on its
    canonical position, then `untangle` over the visible face (landmarks never move). Raises LandmarkError
    for missing, degenerate or implausible landmarks (see `face_frame`, `plausibility_problems`)."""
    vertices, tris = np.asarray(vertices, np.float64), np.asarray(tris, np.int64)
    bad = {k: i for k, i in landmarks.items() if not 0 <= int(i) < len(vertices)}
    if bad:
        raise LandmarkError(f"landmarks {sorted(bad)} name vertices the mesh does not have ({len(vertices)})")
    names = list(landmarks)
    targets = np.array([canonical_uv(k) for k in names])
    rot, origin, unit = face_frame({k: vertices[int(i)] for k, i in landmarks.items()})
    local = (vertices - origin) @ rot.T / unit
    problems = plausibility_problems({k: local[int(landmarks[k])] for k in REQUIRED_LANDMARKS})
    if problems:
        raise LandmarkError("the landmarks look wrong: " + "; ".join(problems))
    ids = np.array([int(landmarks[k]) for k in names])
    projected = local[:, :2]
    _, first = np.unique(np.round(projected[ids], 9), axis=0, return_index=True)
    if len(first) < len(ids):
        dup = sorted(set(range(len(ids))) - set(first.tolist()))
        raise LandmarkError(f"landmarks {[names[i] for i in dup]} sit on the same point as others; give each "
                            "landmark its own vertex")
    uv = ThinPlateSpline(projected[ids], targets)(projected)
    region = front_visible(local, tris)
    region &= ((uv[tris] >= 0) & (uv[tris] <= 1)).all((1, 2))
    if fix_folds:
        uv = untangle(uv, projected, tris[region], fixed=ids)
    flip = np.sign(signed_area(uv, tris)) != np.sign(signed_area(projected, tris))
    errors = {k: float(np.linalg.norm(uv[int(landmarks[k])] - t) * 256) for k, t in zip(names, targets)}
    return CanonicalFit(uv, local, region, np.flatnonzero(region & flip), errors)


def signed_area(p: np.ndarray, tris: np.ndarray) -> np.ndarray:
    a, b, c = p[tris[:, 0]], p[tris[:, 1]], p[tris[:, 2]]
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1]))


OCCLUSION_PAIRS = 1 << 20  # (point, triangle) candidates tested at a time: about 150 MB of temporaries
OCCLUSION_CELL = 1.0  # grid cells this many times a triangle's median XY extent: fewer candidates per point,
# more cells per triangle (measured fastest from 0.6 to 1.0 on a 2.6M-vertex sphere)


def occluded(points: np.ndarray, v: np.ndarray, tris: np.ndarray, eps: float = 1e-4) -> np.ndarray:
    """True where a ray from each point towards +Z (the viewer of a front view) hits one of `tris`. A uniform
    grid over XY pairs each point with the triangles over its cell, OCCLUSION_PAIRS at a time: memory grows
    linearly with the mesh, 8 bytes per (cell, triangle) entry (a 5M-vertex head stays under 2 GB)."""
    points, v = np.asarray(points, np.float64), np.asarray(v, np.float64)
    tris = np.asarray(tris, np.int64)
    out = np.zeros(len(points), bool)
    if not len(points) or not len(tris):
        return out
    lo, hi = np.empty((len(tris), 2), np.float32), np.empty((len(tris), 2), np.float32)
    for s in range(0, len(tris), OCCLUSION_PAIRS):
        corners = v[tris[s:s + OCCLUSION_PAIRS], :2]
        lo[s:s + OCCLUSION_PAIRS], hi[s:s + OCCLUSION_PAIRS] = corners.min(1), corners.max(1)
    org = lo.min(0).astype(np.float64)
    cell = OCCLUSION_CELL * float(np.median(hi - lo)) or float(np.max(hi - lo)) or 1.0
    while True:  # coarser when a few huge triangles (a ground plane) would fill millions of cells
        i0 = np.floor((lo - org) / cell).astype(np.int64)
        span = np.floor((hi - org) / cell).astype(np.int64) - i0 + 1
        count = span[:, 0] * span[:, 1]
        nx = int((i0[:, 0] + span[:, 0]).max()) + 1
        cells = nx * (int((i0[:, 1] + span[:, 1]).max()) + 1)
        if count.sum() <= 8 * len(tris) + OCCLUSION_PAIRS and cells < 2**31:
            break
        cell *= 2.0
    del lo, hi
    # the grid as one sorted int64 array: cell << 32 | triangle, built a run of triangles at a time
    table = np.empty(int(count.sum()), np.int64)
    ends = np.cumsum(count)
    step = max(1, OCCLUSION_PAIRS // 8)
    for a in range(0, len(tris), step):
        b = min(a + step, len(tris))
        c = count[a:b]
        t = np.repeat(np.arange(a, b), c)
        k = np.arange(int(c.sum())) - np.repeat(np.cumsum(c) - c, c)
        key = (i0[t, 1] + k // span[t, 0]) * nx + i0[t, 0] + k % span[t, 0]
        table[ends[a] - count[a]:ends[b - 1]] = (key << 32) | t
    del i0, span, count, ends
    table.sort()
    pc = np.floor((points[:, :2] - org) / cell).astype(np.int64)
    pkey = np.where((pc >= 0).all(1) & (pc[:, 0] < nx), pc[:, 1] * nx + pc[:, 0], -1)
    start, stop = np.searchsorted(table, pkey << 32, "left"), np.searchsorted(table, (pkey + 1) << 32, "left")
    n = np.where(pkey >= 0, stop - start, 0)
    del pc, pkey, stop
    cum = np.cumsum(n)
    i = 0
    while i < len(points):  # points in runs of at most OCCLUSION_PAIRS candidates (or one point)
        j = max(i + 1, int(np.searchsorted(cum, (cum[i - 1] if i else 0) + OCCLUSION_PAIRS, "right")))
        out[i:j] = _hits(points[i:j], v, tris, table, start[i:j], n[i:j], eps)
        i = j
    return out


def _hits(points, v, tris, table, start, n, eps) -> np.ndarray:
    """Whether each point lies under one of its candidate triangles (`table[start:start + n]`'s low bits)."""
    out = np.zeros(len(points), bool)
    pid = np.repeat(np.arange(len(points)), n)
    t = table[np.repeat(start, n) + np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)] & 0xFFFFFFFF
    A, B, C, Q = v[tris[t, 0]], v[tris[t, 1]], v[tris[t, 2]], points[pid]
    d = (B[:, 0] - A[:, 0]) * (C[:, 1] - A[:, 1]) - (C[:, 0] - A[:, 0]) * (B[:, 1] - A[:, 1])
    ok = np.abs(d) > 1e-14
    d = np.where(ok, d, 1.0)
    w1 = ((Q[:, 0] - A[:, 0]) * (C[:, 1] - A[:, 1]) - (C[:, 0] - A[:, 0]) * (Q[:, 1] - A[:, 1])) / d
    w2 = ((B[:, 0] - A[:, 0]) * (Q[:, 1] - A[:, 1]) - (Q[:, 0] - A[:, 0]) * (B[:, 1] - A[:, 1])) / d
    w0 = 1.0 - w1 - w2
    z = w0 * A[:, 2] + w1 * B[:, 2] + w2 * C[:, 2]
    hit = ok & (w0 >= 0) & (w1 >= 0) & (w2 >= 0) & (z > Q[:, 2] + eps)
    out[pid[hit]] = True
    return out


def vertex_normals(v: np.ndarray, tris: np.ndarray) -> np.ndarray:
    fn = np.cross(v[tris[:, 1]] - v[tris[:, 0]], v[tris[:, 2]] - v[tris[:, 0]])
    vn = np.zeros_like(v)
    for k in range(3):
        np.add.at(vn, tris[:, k], fn)
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-12)


class ThinPlateSpline:
    """2-D thin-plate spline through control points (exact interpolation, affine part included)."""

    def __init__(self, src: np.ndarray, dst: np.ndarray):
        self.src = np.asarray(src, np.float64)
        n = len(self.src)
        a = np.zeros((n + 3, n + 3))
        a[:n, :n] = self._kernel(self.src, self.src)
        a[:n, n], a[:n, n + 1:] = 1.0, self.src
        a[n, :n], a[n + 1:, :n] = 1.0, self.src.T
        rhs = np.zeros((n + 3, 2))
        rhs[:n] = dst
        self.coef = np.linalg.solve(a, rhs)

    @staticmethod
    def _kernel(p: np.ndarray, q: np.ndarray) -> np.ndarray:
        r2 = ((p[:, None, :] - q[None, :, :]) ** 2).sum(-1)
        return 0.5 * r2 * np.log(np.where(r2 > 0, r2, 1.0))  # r^2 log r

    def __call__(self, p: np.ndarray) -> np.ndarray:
        """Warp points `p` (k, 2)."""
        n = len(self.src)
        return self._kernel(p, self.src) @ self.coef[:n] + self.coef[n] + p @ self.coef[n + 1:]


def untangle(uv: np.ndarray, reference: np.ndarray, tris: np.ndarray, fixed: np.ndarray,
             iterations: int = 20) -> np.ndarray:
    """Unfold `tris` whose orientation in `uv` differs from `reference`'s (slivers the warp's curvature
    flips): mirror the apex opposite the longest edge across that edge (a move of twice its tiny distance to
    it) until no triangle is folded; vertices in `fixed` (the landmarks) never move."""
    uv = uv.copy()
    want = np.sign(signed_area(reference, tris))
    free = np.ones(len(uv), bool)
    free[fixed] = False
    for _ in range(iterations):
        bad = np.flatnonzero(np.sign(signed_area(uv, tris)) != want)
        if not len(bad):
            break
        for t in bad:
            tri = tris[t]
            p = uv[tri]
            edge_len = np.linalg.norm(p[[1, 2, 0]] - p[[2, 0, 1]], axis=1)  # edge opposite each corner
            for k in np.argsort(-edge_len):
                if free[tri[k]]:
                    a, b = p[(k + 1) % 3], p[(k + 2) % 3]
                    d = (b - a) / max(np.linalg.norm(b - a), 1e-12)
                    rel = p[k] - a
                    uv[tri[k]] = a + 2 * (rel @ d) * d - rel
                    break
    return uv


def plausibility_problems(local_points: dict[str, np.ndarray]) -> list[str]:
    """What looks wrong about landmarks given in the face frame (x to the subject's left, y up, z to the
    viewer): a quick geometric check that a preset fits the mesh and that hand-assigned points are in order."""
    p = local_points
    problems = []
    if not p["36"][0] < p["39"][0] < p["42"][0] < p["45"][0]:
        problems.append("the eye corners are not in order across the face (36, 39, 42, 45)")
    if not (p["19"][1] > p["36"][1] and p["24"][1] > p["45"][1]):
        problems.append("the brow middles are not above the eyes")
    if not p["8"][1] < min(p["48"][1], p["54"][1]):
        problems.append("the chin is not below the mouth corners")
    if not p["30"][2] > (p["39"][2] + p["42"][2]) / 2:  # the face's z comes from its left-right axis
        problems.append("the nose tip comes out behind the inner eye corners, so the subject's right and left "
                        "landmarks are probably swapped (36-41, 48 and 19 are the subject's own right eye, mouth "
                        "corner and brow, on the viewer's left) or the nose tip (30) is on the wrong vertex")
    return problems
