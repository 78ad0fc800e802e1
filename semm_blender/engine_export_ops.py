"""Engine-export operator: `semm.export_engine` (`engine_export`)."""

from __future__ import annotations

import bpy

from semm_model.face_basis import N_INPUTS

from .blender_data import blend_path
from .engine_export import export_engine
from .reporting import ReportingOperator, needs_rig


class SEMM_OT_export_engine(ReportingOperator, bpy.types.Operator):
    """Write the active rig's identity, basis textures and mixing (semm_engine.json) for a game engine"""

    bl_idname = "semm.export_engine"
    bl_label = "Export for Engine"

    directory: bpy.props.StringProperty(name="Folder", subtype="DIR_PATH", options={"PATH_SUPPORTS_BLEND_RELATIVE"})
    components: bpy.props.IntProperty(name="Components", default=8, min=1, max=N_INPUTS)
    poll = classmethod(needs_rig)

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def run(self, context, ob):
        path = export_engine(ob, blend_path(self.directory, "a folder for the engine export"), self.components)
        self.report({"INFO"}, f"{ob.name}: engine export written to {path.parent}")


CLASSES = (SEMM_OT_export_engine,)


register, unregister = bpy.utils.register_classes_factory(CLASSES)
