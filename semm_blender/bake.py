"""Bake the detail animation to image sequences, and switch the material to the baked frames.

`bake_rig` is shared by the operator `semm.bake` (`bake_ops`) and the command line. A baked file renders
on any machine: the material reads the sequence, and the rig is set not to recompute.
"""

from __future__ import annotations

import sys
import time

import bpy

from semm_model.bake_files import (FORMATS, BakeFolder, BakeManifest, check_frame_range, frame_bytes, frame_path,
                                   inputs_digest, remove_stale_temporaries, write_frame)

from . import rig


def bake_rig(ob: bpy.types.Object, directory: str, frame_start: int, frame_end: int,
             file_format: str = "OPEN_EXR", normals: bool = False, overwrite: bool = False,
             use_baked: bool = True, progress=None) -> dict:
    """Write one map per frame; returns counts. Resuming, a frame is skipped when its files decode and the
    manifest says they were made from this frame's current inputs (unless `overwrite`). The folder is held
    while baking (`BakeFolder`): a second bake into it is refused."""
    if not ob.semm.is_rig:
        raise rig.RigError(f"{ob.name} is not a wrinkle rig; run semm.setup_rig first")
    rig.require_local(ob, "bake it")
    if file_format not in FORMATS:
        raise rig.RigError(f"unknown file format {file_format!r}; use OPEN_EXR or PNG16")
    with BakeFolder(bake_folder(directory)) as folder:
        check_frame_range(frame_start, frame_end, frame_bytes(file_format, normals), folder.path)
        remove_stale_temporaries(folder.path)
        counts = _bake_frames(ob, str(folder.path), range(frame_start, frame_end + 1), file_format, normals,
                              overwrite, progress)
    if use_baked:
        use_baked_sequence(ob, str(folder.path), frame_start, frame_end, file_format)
    return counts


def _bake_frames(ob, directory: str, frames: range, file_format: str, normals: bool, overwrite: bool,
                 progress) -> dict:
    scene = bpy.context.scene
    manifest = BakeManifest(directory)
    model = rig.model_id()
    was_live, current = ob.semm.live, scene.frame_current
    ob.semm.live = False  # the bake computes each frame itself; no double work in the handler
    t0 = time.perf_counter()
    written = 0
    try:
        for i, frame in enumerate(frames):
            scene.frame_set(frame)
            inputs = rig.frame_inputs(ob)
            depth = rig.setting(ob, "depth_mm")
            digest = inputs_digest(model, inputs[0], file_format, normals, depth if normals else None)
            if overwrite or not manifest.is_current(frame, digest, file_format, normals):
                write_frame(directory, frame, rig.current_map(ob, inputs), file_format, normals, depth)
                manifest.record(frame, digest)
                written += 1
                print(f"SEMM bake {ob.name}: frame {frame} ({i + 1}/{len(frames)})", file=sys.stderr)
            if progress:
                progress(i + 1, len(frames))
    finally:
        manifest.save()
        ob.semm.live = was_live
        scene.frame_set(current)
    return {"written": written, "skipped": len(frames) - written, "seconds": time.perf_counter() - t0}


def bake_folder(directory: str) -> str:
    """The absolute bake folder: `//` paths relative to the saved .blend; never the working directory by
    accident (an empty path, or `//` in a file never saved, is refused)."""
    return rig.blend_path(directory, "a folder to bake the frames into")


def use_baked_sequence(ob, directory: str, frame_start: int, frame_end: int, file_format: str) -> None:
    """Point the rig's Image Texture nodes at the baked sequence and stop live updates. In a saved .blend
    the sequence is stored relative to it (`//...`), so the project can move and the farm can find it."""
    first = frame_path(directory, frame_start, file_format)
    image = bpy.data.images.load(str(first), check_existing=True)
    if bpy.data.filepath:
        try:
            image.filepath = bpy.path.relpath(str(first))
        except ValueError:  # another drive (Windows): no relative path exists
            pass
    image.source = "SEQUENCE"
    image.colorspace_settings.name = "Non-Color"
    for mat in {m for m in ob.data.materials if m is not None}:
        tex = mat.node_tree.nodes.get(rig.MATERIAL_NODE_PREFIX + "Detail")
        if tex is None:
            continue
        tex.image = image
        user = tex.image_user
        user.frame_start, user.frame_duration = frame_start, frame_end - frame_start + 1
        user.frame_offset = frame_start - 1
        user.use_auto_refresh = True
    ob.semm.live = False


def use_live(ob) -> None:
    """Back from a baked sequence to the live detail image."""
    for mat in {m for m in ob.data.materials if m is not None}:
        tex = mat.node_tree.nodes.get(rig.MATERIAL_NODE_PREFIX + "Detail")
        if tex is not None:
            tex.image = ob.semm.image
    ob.semm.live = True
    rig.update(ob)
