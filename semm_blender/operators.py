"""Operators under `bpy.ops.semm.*`: thin wrappers that turn library errors into reports."""

from __future__ import annotations

import bpy

from semm_model.errors import SEMMError

from . import rig


class ReportingOperator:
    """Mixin for operators whose work is `run(context, target)`: a library error becomes an error report and
    CANCELLED. `target` is the active object unless a subclass says otherwise."""

    bl_options = {"REGISTER", "UNDO"}

    def target(self, context):
        return context.active_object

    def execute(self, context):
        try:
            return self.run(context, self.target(context))
        except SEMMError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}


class SEMM_OT_setup_rig(bpy.types.Operator):
    """Make the active mesh a wrinkle rig: detail image, material, channel mapping and identity"""

    bl_idname = "semm.setup_rig"
    bl_label = "Setup Wrinkle Rig"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        try:
            warnings = rig.setup(context.active_object)
        except SEMMError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        for w in warnings:
            self.report({"WARNING"}, w)
        self.report({"INFO"}, f"{context.active_object.name}: wrinkle rig ready")
        return {"FINISHED"}


class SEMM_OT_update(bpy.types.Operator):
    """Recompute the active rig's wrinkle map now (re-encodes the identity when asked)"""

    bl_idname = "semm.update"
    bl_label = "Update Wrinkles"
    bl_options = {"REGISTER", "UNDO"}

    reencode: bpy.props.BoolProperty(name="Re-encode identity", default=False)

    @classmethod
    def poll(cls, context):
        return rig.is_rig(context.active_object)

    def execute(self, context):
        ob = context.active_object
        try:
            if self.reencode:
                rig.encode_identity(ob)
            rig.update(ob)
        except SEMMError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"FINISHED"}


class SEMM_OT_identity_from_scan(bpy.types.Operator):
    """Turn a detailed head scan into the active rig's identity (its displacement map in the canonical frame)"""

    bl_idname = "semm.identity_from_scan"
    bl_label = "Identity from Scan"
    bl_options = {"REGISTER", "UNDO"}

    filepath: bpy.props.StringProperty(name="Scan", subtype="FILE_PATH", description="OBJ, PLY or GLB")
    landmarks: bpy.props.StringProperty(name="Landmarks", subtype="FILE_PATH",
                                        description="`NAME X Y Z` (scan units) or `NAME VERTEX_ID` per line")
    output: bpy.props.StringProperty(name="Map file", subtype="FILE_PATH", default="",
                                     description="Where to write the map (default: beside the scan, .exr)")
    mm_per_unit: bpy.props.FloatProperty(name="mm per scan unit", default=0.0, min=0.0,
                                         description="0: from the eye-corner distance")

    @classmethod
    def poll(cls, context):
        return rig.is_rig(context.active_object)

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        from pathlib import Path

        from semm_model.canonical_frame import read_landmark_file
        from semm_model.detail_maps import write_map
        from semm_model.scan import scan_to_displacement
        ob = context.active_object
        scan = Path(bpy.path.abspath(self.filepath))
        out = Path(bpy.path.abspath(self.output)) if self.output else scan.with_name(scan.stem + "_detail.exr")
        try:
            marks = read_landmark_file(bpy.path.abspath(self.landmarks))
            d = scan_to_displacement(scan, marks, self.mm_per_unit or None)
            write_map(out, d)
            ob.semm.identity_source, ob.semm.identity_file = "FILE", str(out)
            rig.encode_identity(ob)
            rig.update(ob)
        except (SEMMError, OSError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"{ob.name}: identity from {scan.name} (map written to {out})")
        return {"FINISHED"}


CLASSES = (SEMM_OT_setup_rig, SEMM_OT_update, SEMM_OT_identity_from_scan)


register, unregister = bpy.utils.register_classes_factory(CLASSES)
