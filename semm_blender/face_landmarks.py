"""Any face onto the canonical frame: landmarks (a preset, a file, or assigned by hand in Edit Mode) -> the
`SEMM` UV layer (`semm_model.canonical_frame`). The mesh's own UV layers are never changed.

Operators: `semm.assign_landmark`, `semm.import_landmarks`, `semm.clear_landmarks`, `semm.make_semm_uv`.
Landmarks live on the object as the ID property `semm_landmarks` (name -> vertex index), saved in the .blend.
"""

from __future__ import annotations

from pathlib import Path

import bmesh
import bpy
import numpy as np

from semm_model.canonical_frame import (REQUIRED_LANDMARKS, LandmarkError, canonical_uv, face_frame,
                                        fit_canonical_uv, plausibility_problems, read_landmark_file)

from .operators import ReportingOperator
from .rig import UV_LAYER, read_array

PROPERTY = "semm_landmarks"
FACESCAPE_VERTICES = 11806  # FaceScape's front-face topology: its own UVs are the canonical frame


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
    from . import template_face
    if n != template_face.VERTEX_COUNT:
        return None
    try:
        face = template_face.template()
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
        report = [f"{kind} landmarks ({len(landmarks)}): the farthest is {worst:.2f} px from its canonical place"]
        if len(fit.folded):
            report.append(f"{len(fit.folded)} folded triangles in the face region: move the landmarks nearest to "
                          "them, or add landmarks between")
    layer = me.uv_layers.get(UV_LAYER) or me.uv_layers.new(name=UV_LAYER, do_init=False)
    layer.uv.foreach_set("vector", loop_uv)
    if active is not None and active != UV_LAYER:
        me.uv_layers.active = me.uv_layers[active]  # the mesh's own layout stays the active one
    me.update()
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


# ----------------------------------------------------------------------------- operators

class SEMM_OT_assign_landmark(ReportingOperator, bpy.types.Operator):
    """Make the selected vertex a landmark (an iBUG-68 number: eye corners, nose tip, mouth corners, ...)"""

    bl_idname = "semm.assign_landmark"
    bl_label = "Assign Landmark"

    name: bpy.props.StringProperty(name="Landmark", default="30",
                                   description="iBUG-68 number, e.g. " + ", ".join(f"{k} {n}" for k, n in
                                                                                 REQUIRED_LANDMARKS.items()))

    def run(self, context, ob):
        vertex = selected_vertex(ob)
        assign(ob, self.name, vertex)
        missing = [k for k in REQUIRED_LANDMARKS if k not in assigned(ob)]
        self.report({"INFO"}, f"landmark {self.name} = vertex {vertex}"
                              + (f"; still needed: {', '.join(missing)}" if missing else ""))
        return {"FINISHED"}


class SEMM_OT_import_landmarks(ReportingOperator, bpy.types.Operator):
    """Read landmarks from a text file (`NAME VERTEX_ID` lines, or 68 vertex ids in iBUG order)"""

    bl_idname = "semm.import_landmarks"
    bl_label = "Import Landmarks"

    filepath: bpy.props.StringProperty(subtype="FILE_PATH")

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def run(self, context, ob):
        if ob is None or ob.type != "MESH":
            raise LandmarkError("select the face mesh first")
        path = Path(bpy.path.abspath(self.filepath))
        if not path.is_file():
            raise LandmarkError(f"landmark file not found: {path}")
        marks = read_landmark_file(path)
        if any(not isinstance(v, int) for v in marks.values()):
            raise LandmarkError(f"{path} gives points, not vertex ids; a mesh needs `NAME VERTEX_ID` lines")
        n = len(ob.data.vertices)
        bad = sorted(k for k, i in marks.items() if not 0 <= i < n)
        if bad:
            raise LandmarkError(f"{path}: landmarks {bad} name vertices {ob.name} does not have ({n})")
        for k in marks:
            canonical_uv(k)
        ob[PROPERTY] = marks
        self.report({"INFO"}, f"{len(marks)} landmarks read from {path.name}")
        return {"FINISHED"}


class SEMM_OT_clear_landmarks(ReportingOperator, bpy.types.Operator):
    """Forget the landmarks assigned to the active mesh (presets still apply)"""

    bl_idname = "semm.clear_landmarks"
    bl_label = "Clear Landmarks"

    def run(self, context, ob):
        if ob is not None and PROPERTY in ob:
            del ob[PROPERTY]
        return {"FINISHED"}


class SEMM_OT_make_semm_uv(ReportingOperator, bpy.types.Operator):
    """Map the face onto the canonical frame: the SEMM UV layer from its landmarks or a preset topology"""

    bl_idname = "semm.make_semm_uv"
    bl_label = "Make SEMM UV Layer"

    def run(self, context, ob):
        was_edit = ob is not None and ob.mode == "EDIT"
        if was_edit:
            bpy.ops.object.mode_set(mode="OBJECT")
        try:
            report = make_semm_uv(ob)
        finally:
            if was_edit:
                bpy.ops.object.mode_set(mode="EDIT")
        self.report({"INFO"}, report[0])
        for line in report[1:]:
            self.report({"WARNING"}, line)
        return {"FINISHED"}


CLASSES = (SEMM_OT_assign_landmark, SEMM_OT_import_landmarks, SEMM_OT_clear_landmarks, SEMM_OT_make_semm_uv)


register, unregister = bpy.utils.register_classes_factory(CLASSES)
