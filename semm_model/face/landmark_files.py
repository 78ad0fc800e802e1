"""Landmark files: the one reader of `NAME X Y Z` / `NAME VERTEX_ID` / bare-id landmark files, and the snapping
of their points to a mesh's vertices, shared by the scan and Blender so both take the same files the same way."""

from __future__ import annotations

from collections import Counter

import numpy as np

from .canonical_frame import INNER_LIPS, REQUIRED_LANDMARKS, LandmarkError
from ..io.files import read_regular
from ..landmarks import LANDMARKS_UV


LANDMARK_FILE_BYTES = 1 << 20  # a landmark file is a few hundred lines; /dev/zero or a scan given by mistake is not
SNAP_TOLERANCE = 0.05  # a landmark point farther from the mesh than this share of its size is in other units
SNAP_HELP = "add them to the landmark file, one `NAME X Y Z` or `NAME VERTEX_ID` line each"
GLTF_TO_BLENDER = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # (x, y, z) glTF/OBJ, Y up -> (x, -z, y), Z up


def read_landmark_file(path) -> dict[str, int] | dict[str, np.ndarray]:
    """Landmarks from a text file: `NAME VERTEX_ID` or `NAME X Y Z` per line, or (ICT-FaceKit's layout) just the
    68 vertex ids in iBUG order, one per line. `#` starts a comment. The iBUG layout drops the points with no
    canonical position and the inner lips (`INNER_LIPS`). The one reader of `semm_model.face.scan`,
    `semm.identity_from_scan` and `semm.import_landmarks`; `landmark_vertices` turns its points into vertices.

    Axes: points are in the mesh file's own frame, as `semm_model.face.scan` reads it: glTF (and OBJ) are Y up.
    Blender is Z up, and its glTF and OBJ importers turn a file's (x, y, z) into (x, -z, y), so in Blender a
    glTF file's points are compared in world space after that turn (`semm.import_landmarks(y_up=True)`)."""
    try:
        text = read_regular(path, LANDMARK_FILE_BYTES, LandmarkError, "landmark file").decode()
    except UnicodeDecodeError:
        raise LandmarkError(f"{path} is not a text file; a landmark file holds `NAME X Y Z` or `NAME VERTEX_ID` "
                            "lines") from None
    rows = [line.split("#")[0].split() for line in text.splitlines()]
    rows = [r for r in rows if r]
    if not rows:
        raise LandmarkError(f"{path}: no landmarks in the file")
    try:
        if all(len(r) == 1 for r in rows):
            if len(rows) != len(LANDMARKS_UV):
                raise LandmarkError(f"{path}: {len(rows)} vertex ids; a bare list must hold the 68 iBUG landmarks")
            return {str(i): int(r[0]) for i, r in enumerate(rows)
                    if not np.isnan(LANDMARKS_UV[i]).any() and str(i) not in INNER_LIPS}
        if all(len(r) in (2, 4) for r in rows) and len({len(r) for r in rows}) == 1:
            names = [r[0] for r in rows]
            twice = sorted(n for n, k in Counter(names).items() if k > 1)
            if twice:
                raise LandmarkError(f"{path}: landmarks {twice} are given more than once; keep one line each")
            if len(rows[0]) == 2:
                marks = {r[0]: int(r[1]) for r in rows}
                negative = sorted(k for k, i in marks.items() if i < 0)
                if negative:
                    raise LandmarkError(f"{path}: landmarks {negative} name negative vertex ids")
                return marks
            points = {r[0]: np.array([float(x) for x in r[1:]]) for r in rows}
            broken = sorted(k for k, p in points.items() if not np.isfinite(p).all())
            if broken:
                raise LandmarkError(f"{path}: landmarks {broken} are not numbers (NaN or infinite)")
            return points
    except ValueError as exc:
        raise LandmarkError(f"{path}: {exc}") from None
    raise LandmarkError(f"{path}: each line must be `NAME VERTEX_ID` or `NAME X Y Z` (the same on every line)")


def landmark_vertices(vertices, faces, landmarks: dict, what: str = "mesh") -> dict[str, int]:
    """Landmarks (`read_landmark_file`) as vertex ids of the mesh `vertices` (V, 3), `faces` (F, 3): ids are
    checked against it; points snap to the nearest vertex a face uses, and a point far off the mesh (in other
    units, or another frame: see `read_landmark_file` on axes) is refused rather than snapped. Shared by the
    scan and Blender's `semm.import_landmarks`, so both take the same files the same way."""
    vertices = np.asarray(vertices, np.float64).reshape(-1, 3)
    used = np.unique(np.asarray(faces, np.int64))  # points snap to the surface, not to loose vertices
    surface = vertices[used] if len(used) else np.zeros((0, 3))
    size = float(np.linalg.norm(np.ptp(surface, axis=0))) if len(surface) else 0.0
    out = {}
    for name, value in landmarks.items():
        if np.ndim(value) == 0:
            if not 0 <= int(value) < len(vertices):
                raise LandmarkError(f"landmark {name} names vertex {value}, which the {what} does not have "
                                    f"({len(vertices)} vertices); give a vertex id of this {what}")
            out[name] = int(value)
            continue
        if not len(surface):
            raise LandmarkError(f"landmark {name} is a point, but the {what} has no faces to snap it to")
        p = np.asarray(value, np.float64)
        nearest = _nearest(surface, p)
        distance = float(np.linalg.norm(surface[nearest] - p))
        if distance > SNAP_TOLERANCE * size:
            raise LandmarkError(f"landmark {name} is {distance:.4g} units from the nearest point of the {what}, "
                                f"which is {size:.4g} units across: give the landmarks in the {what}'s own "
                                "units and frame (or as vertex ids)")
        out[name] = int(used[nearest])
    points = np.array([v for v in landmarks.values() if np.ndim(v)], np.float64).reshape(-1, 3)
    if len(points) >= 2 and np.linalg.norm(np.ptp(points, axis=0)) < 0.02 * size:
        raise LandmarkError(f"the landmarks span {np.linalg.norm(np.ptp(points, axis=0)):.4g} units, the {what} "
                            f"{size:.4g}: give the landmarks in the {what}'s own units (or as vertex ids)")
    shared = {}
    for name in REQUIRED_LANDMARKS:
        if name in out:
            shared.setdefault(out[name], []).append(name)
    twice = [names for names in shared.values() if len(names) > 1]
    if twice:
        raise LandmarkError(f"landmarks {' and '.join(twice[0])} land on the same vertex {out[twice[0][0]]}; "
                            f"give each its own point (are the landmarks in the {what}'s units and frame?)")
    return out


def _nearest(points: np.ndarray, p: np.ndarray) -> int:
    """The index of the row of `points` nearest `p`, in blocks (no KD-tree: Blender's Python has no SciPy)."""
    best, where = np.inf, 0
    for i in range(0, len(points), 1 << 18):
        d = ((points[i:i + (1 << 18)] - p) ** 2).sum(1)
        j = int(d.argmin())
        if d[j] < best:
            best, where = d[j], i + j
    return where
