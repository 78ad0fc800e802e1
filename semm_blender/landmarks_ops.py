"""Landmark operators: `semm.assign_landmark`, `semm.import_landmarks`, `semm.clear_landmarks`, `semm.make_semm_uv`."""

from __future__ import annotations

from pathlib import Path

import bpy

from semm_model.canonical_frame import REQUIRED_LANDMARKS, LandmarkError, canonical_uv, read_landmark_file

from .landmarks import PROPERTY, assign, assigned, make_semm_uv, selected_vertex
from .rig import blend_path
from .reporting import ReportingOperator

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

    filepath: bpy.props.StringProperty(subtype="FILE_PATH", options={"PATH_SUPPORTS_BLEND_RELATIVE"})

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def run(self, context, ob):
        if ob is None or ob.type != "MESH":
            raise LandmarkError("select the face mesh first")
        path = Path(blend_path(self.filepath, "a landmark file (`NAME VERTEX_ID` per line)"))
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
