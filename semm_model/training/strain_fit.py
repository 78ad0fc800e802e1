"""The strain map shipped with the model (`semm_model/weights/strain_map.npz`), fitted from the template face's
51 ARKit keys (MakeHuman with the Face Units, CC0), and ICT-FaceKit's head (the team's
`../shared/data/ict_facekit`) to evaluate it on another artist's keys: the team's data is for tests and
evaluation only, so no map fitted to it ships. Build time only (`scripts/build/fit_strain_map.py`); the rig
loads the file."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..face.canonical_frame import fit_canonical_uv
from ..face.channel_mapping import auto_mapping
from ..face.landmark_files import read_landmark_file
from ..face.strain import StrainMap, face_map, template_map
from ..face.template_face import load_obj
from ..vocabulary import CHANNELS

ICT_FOLDER = Path(__file__).resolve().parents[3] / "shared" / "data" / "ict_facekit"


def ict_face(folder: Path = ICT_FOLDER) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """ICT-FaceKit's face (`face_only.obj`) as (vertices, triangles, per-vertex SEMM UVs from its 68 landmarks
    as the rig makes them, {ARKit name: offsets} from its 53 expression deltas matched as the rig matches
    names, the split halves averaged)."""
    folder = Path(folder)
    mesh = load_obj(folder / "face_only.obj")
    tris = np.concatenate([mesh.faces[:, [0, 1, 2]], mesh.faces[:, [0, 2, 3]]])  # its quads split
    fit = fit_canonical_uv(mesh.vertices, tris, read_landmark_file(folder / "landmarks68_vertex_ids.txt"))
    with np.load(folder / "expression_deltas.npz") as data:
        names, deltas = [str(n) for n in data["names"]], data["deltas"]
    offsets = {CHANNELS[src.index].arkit: deltas[[names.index(k) for k in src.keys]].mean(0)
               for src in auto_mapping(names) if src.keys}
    return mesh.vertices, tris, fit.uv, offsets


def ict_map(folder: Path = ICT_FOLDER) -> StrainMap:
    """ICT-FaceKit's own strain map (`ict_face`)."""
    return face_map(*ict_face(folder))


def shipped_map(template_root: Path | None = None) -> StrainMap:
    """The map that ships: the template's keys (CC0)."""
    return template_map(template_root)
