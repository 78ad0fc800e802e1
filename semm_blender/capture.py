"""A capture (parsed by `semm_model.io.capture`) becomes shape-key keyframes; its operator is in `capture_ops`.

One F-curve per shape key, filled in bulk (`keyframe_points.add` + `foreach_set`), through the same name
mapping as the rig (the object's channel table when it is rigged, else matched from the key names).
"""

from __future__ import annotations

from typing import Mapping

import bpy
import numpy as np

from semm_model.io.capture import read_capture
from semm_model.face.channel_mapping import auto_mapping
from semm_model.input_checks import checked
from semm_model.key_names import channel_index

from .blender_data import RigError, blend_path, key_path, require_local
from .rig_settings import mapping

MAX_GAIN = 10.0  # a capture's values are clipped to 0..1 after the gain: more than this only saturates


def import_capture(ob, filepath: str, frame_start: int = 1, fps: float | None = None, gain: float = 1.0,
                   channel_gains: Mapping[str, float] | None = None) -> dict:
    """Key the capture onto `ob`'s shape keys; returns counts and the problems found in the file.

    `gain` scales every channel; `channel_gains` ({channel name in any spelling: gain}) scales single ones
    on top, for captures that over- or under-drive some channels. The whole file and every setting are
    checked before the first key is written, so a bad file leaves the curves as they were."""
    if ob is None or ob.type != "MESH" or ob.data.shape_keys is None:
        raise RigError("select a mesh with shape keys (the face) to import a capture onto")
    require_local(ob, "key a capture onto it")
    key = ob.data.shape_keys
    sources = mapping(ob) if ob.semm.is_rig else auto_mapping(kb.name for kb in key.key_blocks[1:])
    sources = [s for s in sources if s.keys]
    if not sources:
        raise RigError(f"no shape key of {ob.name} matches an expression channel; nothing to key")
    per_channel = np.full(51, checked(gain, "the capture's gain", 0.0, MAX_GAIN), np.float32)
    for name, value in (channel_gains or {}).items():
        index = channel_index(name)
        if index is None:
            raise RigError(f"--channel-gain: {name!r} names no expression channel")
        per_channel[index] *= checked(value, f"the gain of {name}", 0.0, MAX_GAIN)
    scene = bpy.context.scene
    capture = read_capture(blend_path(filepath, "a capture file"), timecode_fps=fps or scene.render.fps)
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
            fc = ad.action.fcurve_ensure_for_datablock(key, key_path(name) + ".value")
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
