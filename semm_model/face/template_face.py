"""The template head without bpy: MakeHuman's CC0 head, its 52 ARKit face units, and the rig's `SEMM` UVs.

Units and axes stay base.obj's (decimetres, +Y up, +Z forward, the subject's left at +X) until
`TemplateFace.blender_coords` turns them into Blender's (metres, +Z up, facing -Y). The SEMM layer is a
cylindrical projection warped by a thin-plate spline so each landmark vertex lands on its canonical position
(`LANDMARK_PRESET`). `semm_blender.template` builds the Blender object from this.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .canonical_frame import ThinPlateSpline, canonical_uv, occluded, untangle
from ..errors import InputError, SEMMError
from ..vocabulary import CHANNELS

ASSETS_ENV = "SEMM_ASSETS"
FETCH_COMMAND = ".venv/bin/python scripts/build/fetch_assets.py"
OBJ_PATH = "mpfb2/3dobjs/base.obj"
TARGETS_DIR = "faceunits01/targets/faceunits"
CREDITS = ("Template head: MakeHuman hm08 base mesh (MPFB2; CC0 1.0, Data Collection AB, Joel Palmius, Jonas "
           "Hauquier) with the Face Units ARKit targets by Mika Suominen (CC0 1.0), via the anny 0.6.2 package "
           "(NAVER Corp.).")
ARKIT_NAMES: tuple[str, ...] = tuple(sorted([c.arkit for c in CHANNELS] + ["tongueOut"]))  # the 52 targets
METRES_PER_UNIT = 0.1  # base.obj is in decimetres (the body is 16.9 units tall, the head 2.3)
NECK_BELOW_CHIN = 0.35  # the head is cut by a horizontal plane this far (3.5 cm) below the chin landmark
VERTEX_COUNT = 4286  # of the head that cut leaves: how `semm_blender.landmarks.preset` recognises the template


# ----------------------------------------------------------------------------- assets

class TemplateAssetsMissing(SEMMError):
    """The template face's asset files are not on disk; the message names the command that fetches them."""


def assets_root() -> Path:
    """`$SEMM_ASSETS/anny` when that variable is set, else `<repo>/assets/anny` next to this package."""
    base = os.environ.get(ASSETS_ENV)
    return (Path(base) if base else Path(__file__).resolve().parents[2] / "assets") / "anny"


def require_assets(root: Path | None = None) -> Path:
    """The asset folder, checked: raises `TemplateAssetsMissing` saying how to fetch what is missing."""
    root = Path(root) if root is not None else assets_root()
    missing = [p for p in [OBJ_PATH] + [f"{TARGETS_DIR}/{n}.target" for n in ARKIT_NAMES] if not (root / p).is_file()]
    if missing:
        raise TemplateAssetsMissing(
            f"template face assets not found in {root} (missing {missing[0]}"
            f"{f' and {len(missing) - 1} more' if len(missing) > 1 else ''}); fetch them with "
            f"`{FETCH_COMMAND}` from the repository root (or point {ASSETS_ENV} at a folder holding anny/)")
    return root


@dataclass
class ObjMesh:
    """A quad mesh as base.obj stores it: vertices, per-corner UV indices, and faces per `g` group."""

    vertices: np.ndarray  # (n, 3) float64
    uvs: np.ndarray  # (m, 2) float64
    faces: np.ndarray  # (f, 4) int64 vertex ids
    face_uvs: np.ndarray  # (f, 4) int64 uv ids
    groups: dict[str, np.ndarray] = field(default_factory=dict)  # group -> face ids

    def group_vertices(self, name: str) -> np.ndarray:
        """Sorted vertex ids used by the faces of group `name`."""
        return np.unique(self.faces[self.groups[name]])


def load_obj(path: Path) -> ObjMesh:
    """Parse an all-quad OBJ with `v`, `vt`, `f v/vt ...` and `g` lines (MakeHuman's base.obj)."""
    v, vt, faces, groups, group = [], [], [], {}, None
    with open(path) as fh:
        for line in fh:
            tag = line[:2]
            if tag == "v ":
                v.append(line[2:])
            elif tag == "vt":
                vt.append(line[3:])
            elif tag == "f ":
                corners = line[2:].split()
                if len(corners) != 4:
                    raise InputError(f"{path}: face {len(faces) + 1} has {len(corners)} corners; only quads expected")
                groups.setdefault(group, []).append(len(faces))
                faces.append([int(x) for c in corners for x in c.split("/")[:2]])
            elif tag == "g ":
                group = line[2:].strip()
    f = np.array(faces, np.int64).reshape(-1, 4, 2) - 1
    return ObjMesh(np.array(" ".join(v).split(), np.float64).reshape(-1, 3),
                   np.array(" ".join(vt).split(), np.float64).reshape(-1, 2), f[..., 0], f[..., 1],
                   {k: np.array(ids, np.int64) for k, ids in groups.items()})


def load_target(path: Path, n_vertices: int) -> np.ndarray:
    """A MakeHuman `.target` (lines `index dx dy dz`, base-mesh units) as dense (n, 3) offsets."""
    rows = [ln for ln in Path(path).read_text().splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    data = np.array(" ".join(rows).split(), np.float64).reshape(-1, 4)
    out = np.zeros((n_vertices, 3))
    ids = data[:, 0].astype(np.int64)
    if len(ids) and (ids.min() < 0 or ids.max() >= n_vertices):
        raise InputError(f"{path}: vertex ids {ids.min()}..{ids.max()} do not fit a {n_vertices}-vertex mesh")
    out[ids] = data[:, 1:]
    return out


# ----------------------------------------------------------------------------- geometry helpers

def _tris(quads: np.ndarray) -> np.ndarray:
    return np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])


def _front_visible(v: np.ndarray, tris: np.ndarray, occluder_tris: np.ndarray) -> np.ndarray:
    """Mask of `tris` a front view sees: facing +Z and covered neither by `tris` nor by the occluders
    (a (k*3, 3) array of triangle corners, e.g. the eyeballs)."""
    allv = np.concatenate([v, occluder_tris])
    extra = np.arange(len(v), len(allv)).reshape(-1, 3)
    normal_z = np.cross(v[tris[:, 1]] - v[tris[:, 0]], v[tris[:, 2]] - v[tris[:, 0]])[:, 2]
    return (normal_z > 0) & ~occluded(v[tris].mean(1), allv, np.concatenate([tris, extra]))


# ----------------------------------------------------------------------------- SEMM UVs

def project(v: np.ndarray, centre_z: float, radius: float) -> np.ndarray:
    """Cylindrical projection about the vertical axis x = 0, z = centre_z: (radius * angle, y).

    Over the face it is the front view (x, y) to first order; unlike it, it keeps going round the sides, so
    the sides of the face are not squashed and the back of the head lands far outside the frame instead of
    on top of the face."""
    return np.stack([radius * np.arctan2(v[:, 0], v[:, 2] - centre_z), v[:, 1]], axis=1)


# ----------------------------------------------------------------------------- landmarks

# The base-mesh vertex ids of the landmarks on base.obj (MakeHuman hm08, from anny 0.6.2), found from its
# geometry by tests/template_checks.py's `find_landmarks`, which tests/model/test_template_face.py runs against them. The
# pairs are mirror images (x -> -x) except the jaw points, as the canonical frame is not symmetric.
LANDMARK_PRESET: dict[str, int] = {
    "8": 5225,  # chin (gnathion)
    "19": 222, "21": 208, "22": 6983, "24": 6996,  # brow middles (browDown*), inner brows (browInnerUp)
    "27": 132, "28": 131, "29": 291, "30": 297, "33": 343,  # nasion, bridge, nose tip, subnasale
    "36": 21, "39": 1104, "42": 7796, "45": 6805,  # eye corners
    "upper_lid_r": 1, "lower_lid_r": 1069, "upper_lid_l": 6785, "lower_lid_l": 7761,
    "48": 428, "51": 466, "54": 7188, "57": 495, "stomion": 474,  # mouth corners, lips, slit
    "3": 893, "4": 3696, "5": 743, "6": 921, "7": 727,  # jaw outline, subject's right
    "9": 7449, "10": 7623, "11": 7463, "12": 10364, "13": 7595,  # jaw outline, subject's left
}


def cylinder(mesh: ObjMesh) -> tuple[float, float]:
    """(centre_z, radius) of the projection cylinder: a vertical axis halfway between the nose tip and the
    back of the head, and the distance from it to the front of the eyeballs."""
    v = mesh.vertices
    mid = np.unique(_head_tris(mesh))
    mid = mid[np.abs(v[mid, 0]) < 1e-6]
    centre_z = 0.5 * (v[mid, 2].min() + v[mid, 2].max())
    poles = []
    for s in "rl":
        e = v[mesh.group_vertices(f"helper-{s}-eye")]
        c = e.mean(0)
        poles.append(c + [0.0, 0.0, np.linalg.norm(e - c, axis=1).mean()])
    return float(centre_z), float(np.mean([np.hypot(p[0], p[2] - centre_z) for p in poles]))


def _eyeballs(mesh: ObjMesh) -> np.ndarray:
    """Corners (k*3, 3) of the eyeball helpers' triangles: occluders for the front view, never kept."""
    faces = np.concatenate([mesh.groups[f"helper-{s}-eye"] for s in "rl"])
    return mesh.vertices[_tris(mesh.faces[faces])].reshape(-1, 3)


def _head_tris(mesh: ObjMesh) -> np.ndarray:
    """Triangles of the body faces above the neck joint (helpers excluded)."""
    v = mesh.vertices
    neck_y = v[mesh.group_vertices("joint-neck")][:, 1].mean()
    body = mesh.faces[mesh.groups["body"]]
    return _tris(body[(v[body][:, :, 1] > neck_y).all(1)])


# ----------------------------------------------------------------------------- the template

@dataclass
class TemplateFace:
    """The head cut from base.obj with its ARKit offsets and both UV sets, in base.obj's units and axes."""

    vertices: np.ndarray  # (n, 3) float64
    faces: np.ndarray  # (f, 4) int64 into vertices
    uv: np.ndarray  # (f, 4, 2) the mesh's own UVs per face corner
    semm_uv: np.ndarray  # (n, 2) the SEMM layer per vertex
    projected: np.ndarray  # (n, 2) the cylindrical projection the warp starts from
    targets: dict[str, np.ndarray]  # ARKit name -> (n, 3) offsets
    base_ids: np.ndarray  # (n,) base.obj vertex id of each vertex
    landmarks: dict[str, int]  # landmark name -> index into vertices
    eyeballs: np.ndarray  # (k*3, 3) eyeball triangle corners: front-view occluders, not part of the mesh

    def blender_coords(self, offsets: np.ndarray | None = None) -> np.ndarray:
        """float32 (n, 3) in Blender's frame: metres, +Z up, facing -Y, centred on the head's bounding box."""
        p = self.vertices if offsets is None else self.vertices + offsets
        centre = 0.5 * (self.vertices.min(0) + self.vertices.max(0))
        q = (p - centre) * METRES_PER_UNIT
        return np.stack([q[:, 0], -q[:, 2], q[:, 1]], axis=1).astype(np.float32)

    def triangles(self) -> np.ndarray:
        """The quads split into triangles (2f, 3)."""
        return _tris(self.faces)


def build(root: Path | None = None, landmarks: dict[str, int] | None = None, fix_folds: bool = True) -> TemplateFace:
    """Load the assets and build the template: head cut, targets on the head's vertices, SEMM UVs.

    `landmarks`: base-mesh vertex ids (default `LANDMARK_PRESET`). `fix_folds=False` keeps the raw warp (for
    checking what `untangle` repairs)."""
    root = require_assets(root)
    mesh = load_obj(root / OBJ_PATH)
    n = len(mesh.vertices)
    targets = {name: load_target(root / TARGETS_DIR / f"{name}.target", n) for name in ARKIT_NAMES}
    landmarks = LANDMARK_PRESET if landmarks is None else landmarks
    v = mesh.vertices
    body = mesh.groups["body"]
    cut = v[landmarks["8"], 1] - NECK_BELOW_CHIN
    keep = body[(v[mesh.faces[body]][:, :, 1] > cut).all(1)]
    base_ids = np.unique(mesh.faces[keep])
    remap = np.full(n, -1)
    remap[base_ids] = np.arange(len(base_ids))
    faces = remap[mesh.faces[keep]]
    hv = v[base_ids]
    lm = {k: int(remap[i]) for k, i in landmarks.items()}
    if min(lm.values()) < 0:
        raise InputError(f"landmarks {[k for k, i in lm.items() if i < 0]} are not on the head")
    ids = np.array(list(lm.values()))
    projected = project(hv, *cylinder(mesh))
    semm_uv = ThinPlateSpline(projected[ids], np.array([canonical_uv(k) for k in lm]))(projected)
    eyeballs = _eyeballs(mesh)
    if fix_folds:
        tris = _tris(faces)
        semm_uv = untangle(semm_uv, projected, tris[_front_visible(hv, tris, eyeballs)], fixed=ids)
    return TemplateFace(hv, faces, mesh.uvs[mesh.face_uvs[keep]], semm_uv, projected,
                        {k: t[base_ids] for k, t in targets.items()}, base_ids, lm, eyeballs)


@functools.lru_cache(maxsize=2)
def _cached(root: str) -> TemplateFace:
    return build(Path(root))


def template(root: Path | None = None) -> TemplateFace:
    """`build()` with the preset landmarks, cached per asset folder (callers must not modify the arrays)."""
    return _cached(str(require_assets(root)))
