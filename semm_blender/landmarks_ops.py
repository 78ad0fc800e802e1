"""Landmark operators: `semm.assign_landmark`, `semm.import_landmarks`, `semm.clear_landmarks`, `semm.make_semm_uv`."""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from semm_model.face.canonical_frame import REQUIRED_LANDMARKS, LandmarkError, canonical_uv
from semm_model.face.landmark_files import GLTF_TO_BLENDER, landmark_vertices, read_landmark_file

from .landmarks import PROPERTY, _triangles, _vertices, assign, assigned, make_semm_uv, selected_vertex
from .blender_data import blend_path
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
    """Read landmarks from a text file (`NAME VERTEX_ID` or `NAME X Y Z` lines, or 68 vertex ids in iBUG
    order), as `semm_model.face.scan` does: points snap to the nearest vertex, in world space"""

    bl_idname = "semm.import_landmarks"
    bl_label = "Import Landmarks"

    filepath: bpy.props.StringProperty(subtype="FILE_PATH", options={"PATH_SUPPORTS_BLEND_RELATIVE"})
    y_up: bpy.props.BoolProperty(
        name="glTF Axes (Y Up)", default=False,
        description="The points are in a glTF or OBJ file's own axes (Y up), as semm_model.face.scan reads the file; "
                    "Blender's importers turned that file Z up, (x, y, z) to (x, -z, y)")

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def run(self, context, ob):
        if ob is None or ob.type != "MESH":
            raise LandmarkError("select the face mesh first")
        path = Path(blend_path(self.filepath, "a landmark file (`NAME VERTEX_ID` or `NAME X Y Z` per line)"))
        marks = read_landmark_file(path)
        for k in marks:
            canonical_uv(k)
        matrix = np.array(ob.matrix_world, np.float64)
        world = _vertices(ob.data) @ matrix[:3, :3].T + matrix[:3, 3]
        tris = _triangles(ob.data)[0]

        def snapped(turn):
            return landmark_vertices(world, tris, {k: v if np.ndim(v) == 0 else turn @ v for k, v in marks.items()},
                                     f"mesh {ob.name}")
        try:
            ids = snapped(GLTF_TO_BLENDER if self.y_up else np.eye(3))
        except LandmarkError as exc:
            if not self.y_up and any(np.ndim(v) for v in marks.values()):
                try:
                    snapped(GLTF_TO_BLENDER)
                except LandmarkError:
                    pass
                else:
                    raise LandmarkError(f"{path.name}: {exc}; they fit in a glTF file's axes (Y up), so import them "
                                        "with glTF Axes (y_up) on") from None
            raise LandmarkError(f"{path.name}: {exc}") from None
        ob[PROPERTY] = ids
        points = sum(np.ndim(v) > 0 for v in marks.values())
        self.report({"INFO"}, f"{len(ids)} landmarks read from {path.name}"
                              + (f" ({points} points snapped to vertices)" if points else ""))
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
