"""Shader-rig operators: `semm.use_shader_rig`, `semm.use_live_rig` (`shader_rig`)."""

from __future__ import annotations

import bpy

from semm_model.face_basis import N_INPUTS

from . import shader_rig
from .reporting import ReportingOperator, needs_rig


class SEMM_OT_use_shader_rig(ReportingOperator, bpy.types.Operator):
    """Compute the active rig's wrinkles in its material from its basis (nodes and drivers, no Python per frame)"""

    bl_idname = "semm.use_shader_rig"
    bl_label = "Use Shader Rig"

    components: bpy.props.IntProperty(name="Components", default=8, min=1, max=N_INPUTS,
                                      description="Basis maps mixed per frame (52: exact, 8: within a few microns)")
    poll = classmethod(needs_rig)

    def run(self, context, ob):
        self.make_own(ob)
        basis = shader_rig.use_shader_rig(ob, self.components)
        self.report({"INFO"}, f"{ob.name}: shader rig with {basis.size} components; no frame handler")


class SEMM_OT_use_live_rig(ReportingOperator, bpy.types.Operator):
    """Back to the live rig: the frame handler computes the active rig's wrinkles again"""

    bl_idname = "semm.use_live_rig"
    bl_label = "Use Live Rig"

    poll = classmethod(needs_rig)

    def run(self, context, ob):
        self.make_own(ob)
        shader_rig.use_live_rig(ob)
        self.report({"INFO"}, f"{ob.name}: live rig")


CLASSES = (SEMM_OT_use_shader_rig, SEMM_OT_use_live_rig)


register, unregister = bpy.utils.register_classes_factory(CLASSES)
