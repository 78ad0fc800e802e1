"""Operator `semm.add_template_face` (also in Add > Mesh): the CC0 template head (`template`)."""

from __future__ import annotations

import bpy

from .reporting import ReportingOperator
from .template import add_template_face


class SEMM_OT_add_template_face(ReportingOperator, bpy.types.Operator):
    """Add a CC0 template head (MakeHuman base mesh, Face Units ARKit shape keys) with a SEMM UV layer"""

    bl_idname = "semm.add_template_face"
    bl_label = "SEMM Template Face"

    @classmethod
    def poll(cls, context):
        if context.mode == "OBJECT":
            return True
        cls.poll_message_set("switch to Object Mode to add the template face")
        return False

    def run(self, context, _active):
        ob = add_template_face(context)
        self.report({"INFO"}, f"{ob.name}: {len(ob.data.vertices)} vertices, "
                              f"{len(ob.data.shape_keys.key_blocks) - 1} ARKit shape keys; run Setup Wrinkle Rig")


def _menu(self, context):
    self.layout.operator(SEMM_OT_add_template_face.bl_idname, icon="USER")


def register() -> None:
    bpy.utils.register_class(SEMM_OT_add_template_face)
    bpy.types.VIEW3D_MT_mesh_add.append(_menu)


def unregister() -> None:
    bpy.types.VIEW3D_MT_mesh_add.remove(_menu)
    bpy.utils.unregister_class(SEMM_OT_add_template_face)
