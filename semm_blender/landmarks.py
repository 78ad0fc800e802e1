"""Any face onto the canonical frame: landmarks (a preset, a file, or assigned by hand in Edit Mode) -> the
`SEMM` UV layer (`semm_model.face.canonical_frame`). The mesh's own UV layers are never changed.

Its operators (`landmarks_ops`): `semm.assign_landmark`, `semm.import_landmarks`, `semm.clear_landmarks`, `semm.make_semm_uv`.
Landmarks live on the object as the ID property `semm_landmarks` (name -> vertex index), saved in the .blend.
"""

from __future__ import annotations

import bmesh
import bpy
import numpy as np

from semm_model.face import template_face
from semm_model.face.canonical_frame import (REQUIRED_LANDMARKS, LandmarkError, canonical_uv, face_frame, fit_canonical_uv,
                                        plausibility_problems)

from . import deformation
from .blender_data import UV_LAYER, read_array
from .rig import FACESCAPE_VERTICES
from .template import template_head

PROPERTY = "semm_landmarks"


def _vertices(me: bpy.types.Mesh) -> np.ndarray:
    return read_array(me.vertices, "co", np.float32, 3).astype(np.float64)


def _triangles(me: bpy.types.Mesh) -> tuple[np.ndarray, np.ndarray]:
    """Loop triangles as vertex ids and loop ids (T, 3) each."""
    me.calc_loop_triangles()
    return read_array(me.loop_triangles, "vertices", np.int32, 3), read_array(me.loop_triangles, "loops", np.int32, 3)


def assigned(ob: bpy.types.Object) -> dict[str, int]:
    return {k: int(v) for k, v in ob.get(PROPERTY, {}).items()}


def preset(ob: bpy.types.Object) -> tuple[str, dict[str, int] | None] | None:
    """A known topology by vertex count, checked by geometry: ("template", landmarks) for the template face,
    ("facescape", None) for FaceScape's front face (whose own UVs are already the canonical frame)."""
    me = ob.data
    n = len(me.vertices)
    if n == FACESCAPE_VERTICES and me.uv_layers and any(layer.name != UV_LAYER for layer in me.uv_layers):
        return "facescape", None
    if n != template_face.VERTEX_COUNT:
        return None
    try:
        face = template_head()
    except template_face.TemplateAssetsMissing:
        return None
    v = _vertices(me)
    rot, origin, unit = face_frame({k: v[i] for k, i in face.landmarks.items()})
    if plausibility_problems({k: (v[i] - origin) @ rot.T / unit for k, i in face.landmarks.items()}):
        return None
    return "template", dict(face.landmarks)


def make_semm_uv(ob: bpy.types.Object) -> list[str]:
    """Build (or rebuild) the `SEMM` UV layer of mesh `ob` from its landmarks or a preset; returns the report
    lines (landmark accuracy, folded triangles). Raises LandmarkError saying what is missing."""
    if ob is None or ob.type != "MESH":
        raise LandmarkError("select the face mesh first")
    me = ob.data
    if not me.polygons:
        raise LandmarkError(f"{ob.name} has no faces")
    landmarks, kind = assigned(ob), "assigned"
    if not landmarks:
        found = preset(ob)
        if found is None:
            raise LandmarkError(
                f"{ob.name} ({len(me.vertices)} vertices) matches no preset topology; assign at least the "
                "landmarks " + ", ".join(f"{k} ({n})" for k, n in REQUIRED_LANDMARKS.items())
                + " in Edit Mode (semm.assign_landmark) or import a landmark file (semm.import_landmarks)")
        kind, landmarks = found
    tv, tl = _triangles(me)
    active = me.uv_layers.active.name if me.uv_layers.active else None
    if kind == "facescape":
        own = next(layer for layer in me.uv_layers if layer.name != UV_LAYER)
        loop_uv = read_array(own.uv, "vector", np.float32, 2).ravel()
        report = [f"FaceScape topology: copied the canonical UVs of '{own.name}'"]
    else:
        fit = fit_canonical_uv(_vertices(me), tv, landmarks)
        loops = read_array(me.loops, "vertex_index", np.int32, 1)[:, 0]
        loop_uv = fit.uv[loops].astype(np.float32).ravel()
        worst = max(fit.landmark_errors_px.values())
        report = [f"{kind} landmarks ({len(landmarks)}): the layout passes through each "
                  + (f"(the farthest misses by {worst:.2f} px)" if worst >= 0.005 else "exactly")]
        if len(fit.folded):
            report.append(f"{len(fit.folded)} folded triangles in the face region: move the landmarks nearest to "
                          "them, or add landmarks between")
    layer = me.uv_layers.get(UV_LAYER) or me.uv_layers.new(name=UV_LAYER, do_init=False)
    layer.uv.foreach_set("vector", loop_uv)
    if active is not None and active != UV_LAYER:
        me.uv_layers.active = me.uv_layers[active]  # the mesh's own layout stays the active one
    me.update()
    deformation.forget(ob)  # a deformation rig's strain is read in the new layout from its next frame
    return report


def selected_vertex(ob: bpy.types.Object) -> int:
    """The one vertex selected in Edit Mode (the active one when several are)."""
    if ob is None or ob.type != "MESH" or ob.mode != "EDIT":
        raise LandmarkError("enter Edit Mode on the face and select the landmark's vertex")
    bm = bmesh.from_edit_mesh(ob.data)
    active = bm.select_history.active
    if isinstance(active, bmesh.types.BMVert):
        return active.index
    chosen = [v.index for v in bm.verts if v.select]
    if len(chosen) != 1:
        raise LandmarkError(f"select exactly one vertex for the landmark ({len(chosen)} selected)")
    return chosen[0]


def assign(ob: bpy.types.Object, name: str, vertex: int) -> None:
    canonical_uv(name)  # raises for a name with no canonical position
    marks = assigned(ob)
    marks[name] = int(vertex)
    ob[PROPERTY] = marks
