"""Operators under `bpy.ops.semm.*`: thin wrappers that turn library errors into reports."""

from __future__ import annotations

import bpy

from semm_model.errors import SEMMError

from . import rig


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
        ob = context.active_object
        return ob is not None and ob.type == "MESH" and ob.semm.is_rig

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


CLASSES = (SEMM_OT_setup_rig, SEMM_OT_update)


def register() -> None:
    for cls in CLASSES:
        bpy.utils.register_class(cls)


def unregister() -> None:
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
