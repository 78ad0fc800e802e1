"""`bpy.ops.semm.import_capture(filepath, frame_start=1, fps=0)`: a capture becomes shape-key keyframes.

One F-curve per shape key, filled in bulk (`keyframe_points.add` + `foreach_set`), through the same name
mapping as the rig (the object's channel table when it is rigged, else matched from the key names).
"""

from __future__ import annotations

from typing import Mapping

import bpy
import numpy as np

from semm_model.vocabulary import channel_index

from .capture import read_capture
from .channel_mapping import auto_mapping
from .rig import RigError, mapping
from .operators import ReportingOperator


def import_capture(ob, filepath: str, frame_start: int = 1, fps: float | None = None, gain: float = 1.0,
                   channel_gains: Mapping[str, float] | None = None) -> dict:
    """Key the capture onto `ob`'s shape keys; returns counts and the problems found in the file.

    `gain` scales every channel; `channel_gains` ({channel name in any spelling: gain}) scales single ones
    on top, for captures that over- or under-drive some channels."""
    if ob is None or ob.type != "MESH" or ob.data.shape_keys is None:
        raise RigError("select a mesh with shape keys (the face) to import a capture onto")
    key = ob.data.shape_keys
    sources = mapping(ob) if ob.semm.is_rig else auto_mapping(kb.name for kb in key.key_blocks[1:])
    sources = [s for s in sources if s.keys]
    if not sources:
        raise RigError(f"no shape key of {ob.name} matches an expression channel; nothing to key")
    per_channel = np.full(51, gain, np.float32)
    for name, value in (channel_gains or {}).items():
        index = channel_index(name)
        if index is None:
            raise RigError(f"--channel-gain: {name!r} names no expression channel")
        per_channel[index] *= value
    scene = bpy.context.scene
    capture = read_capture(bpy.path.abspath(filepath), timecode_fps=fps or scene.render.fps)
    frames = capture.frames(frame_start, scene.render.fps / scene.render.fps_base, fps)
    sources = [s for s in sources if capture.channels[s.index]]  # only what the file carries: keep the rest
    if not sources:
        raise RigError(f"{filepath} carries none of the channels {ob.name}'s shape keys drive; nothing to key")
    ad = key.animation_data or key.animation_data_create()
    if ad.action is None:
        ad.action = bpy.data.actions.new(f"{ob.name} capture")
    n = len(frames)
    co = np.empty(2 * n, np.float32)
    co[0::2] = frames
    curves = 0
    for src in sources:
        co[1::2] = np.clip(capture.expressions[:, src.index] * per_channel[src.index], 0.0, 1.0)
        for name in src.keys:
            fc = ad.action.fcurve_ensure_for_datablock(key, f'key_blocks["{name}"].value')
            fc.keyframe_points.clear()
            fc.keyframe_points.add(n)
            fc.keyframe_points.foreach_set("co", co)
            fc.keyframe_points.foreach_set("interpolation", np.full(n, 1, np.int32))  # LINEAR
            fc.update()
            curves += 1
    last = int(np.ceil(frames[-1]))
    scene.frame_end = max(scene.frame_end, last)
    for problem in capture.problems:
        print(f"SEMM capture {capture.source}: {problem}")
    return {"frames": n, "curves": curves, "first": int(frames[0]), "last": last, "problems": capture.problems}


class SEMM_OT_import_capture(ReportingOperator, bpy.types.Operator):
    """Import a FaceShift stream or a Live Link Face CSV as shape-key keyframes on the active face"""

    bl_idname = "semm.import_capture"
    bl_label = "Import Facial Capture"

    filepath: bpy.props.StringProperty(subtype="FILE_PATH")
    filter_glob: bpy.props.StringProperty(default="*.txt;*.csv;*.fs", options={"HIDDEN"})
    frame_start: bpy.props.IntProperty(name="Start frame", default=1)
    fps: bpy.props.FloatProperty(name="Capture fps", default=0.0, min=0.0,
                                 description="Rate of the capture's frames or time codes; 0 = the scene's")
    gain: bpy.props.FloatProperty(name="Gain", default=1.0, min=0.0, soft_max=2.0,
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
