"""Operator `semm.import_capture`: a facial capture file becomes shape-key keyframes (`capture`)."""

from __future__ import annotations

import bpy

from .capture import MAX_GAIN, import_capture
from .reporting import ReportingOperator


class SEMM_OT_import_capture(ReportingOperator, bpy.types.Operator):
    """Import a FaceShift stream or a Live Link Face CSV as shape-key keyframes on the active face"""

    bl_idname = "semm.import_capture"
    bl_label = "Import Facial Capture"

    filepath: bpy.props.StringProperty(subtype="FILE_PATH", options={"PATH_SUPPORTS_BLEND_RELATIVE"})
    filter_glob: bpy.props.StringProperty(default="*.txt;*.csv;*.fs", options={"HIDDEN"})
    frame_start: bpy.props.IntProperty(name="Start frame", default=1)
    fps: bpy.props.FloatProperty(name="Capture fps", default=0.0, min=0.0, max=1000.0,
                                 description="Rate of the capture's frames or time codes; 0 = the scene's")
    gain: bpy.props.FloatProperty(name="Gain", default=1.0, min=0.0, max=MAX_GAIN, soft_max=2.0,
                                  description="Scale every value (captures are often over- or under-driven)")

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def run(self, context, ob):
        r = import_capture(ob, self.filepath, self.frame_start, self.fps or None, self.gain)
        for problem in r["problems"][:5]:
            self.report({"WARNING"}, problem)
        self.report({"INFO"}, f"keyed {r['frames']} frames on {r['curves']} shape keys (frames {r['first']}-{r['last']})"
                    + (f", skipped {len(r['problems'])} bad lines" if r["problems"] else ""))


def register() -> None:
    bpy.utils.register_class(SEMM_OT_import_capture)


def unregister() -> None:
    bpy.utils.unregister_class(SEMM_OT_import_capture)
