"""ICT-FaceKit's head (the team's `../shared/data/ict_facekit`) as strain: how the shipped map (the template's
keys, `face.strain.template_map`) reads another artist's keys. The team's data is for tests and evaluation
only, so no map fitted to it ships."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..face.canonical_frame import fit_canonical_uv
from ..face.channel_mapping import auto_mapping
from ..face.landmark_files import read_landmark_file
from ..face.strain import StrainMap, face_map
from ..face.template_face import load_obj
from ..vocabulary import CHANNELS

def ict_face(folder: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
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


def ict_map(folder: Path) -> StrainMap:
    """ICT-FaceKit's own strain map (`ict_face`)."""
    return face_map(*ict_face(folder))
