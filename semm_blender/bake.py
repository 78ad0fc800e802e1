"""Bake the detail animation to image sequences, and switch the material to the baked frames.

`bake_rig` is shared by the operator `semm.bake` (`bake_ops`) and the command line. A baked file renders
on any machine: the material reads the sequence (full frames, or a layered bake's identity and fields,
which it composes), and the rig is set not to recompute.
"""

from __future__ import annotations

import sys
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import bpy

from semm_model.io.bake_files import (FORMATS, IDENTITY_FILE, BakeFolder, BakeManifest, check_frame_range, frame_bytes,
                                   frame_path, inputs_digest, remove_stale_temporaries, write_fields, write_frame,
                                   write_identity, write_normal_map)

from . import blender_data, identity_store, material, per_frame, rig_settings, session
from .blender_data import RigError


def bake_rig(ob: bpy.types.Object, directory: str, frame_start: int, frame_end: int,
             file_format: str = "OPEN_EXR", normals: bool = False, overwrite: bool = False,
             use_baked: bool = True, progress=None, layered: bool = False) -> dict:
    """Write one map per frame at the face's detail size, or, `layered` (for a farm), its identity image once
    and the change's 256 fields per frame; returns counts. Resuming, a frame is skipped when its files are the
    bake's size (from their headers), decode, and the manifest says they were made from this frame's current
    inputs (unless `overwrite`). The folder is held while baking (`BakeFolder`): a second bake into it is
    refused."""
    if not ob.semm.is_rig:
        raise RigError(f"{ob.name} is not a wrinkle rig; run semm.setup_rig first")
    blender_data.require_local(ob, "bake it")
    if file_format not in FORMATS:
        raise RigError(f"unknown file format {file_format!r}; use OPEN_EXR or PNG16")
    if layered and normals:
        raise RigError("a layered bake writes no normal maps (the material shades the composed map); bake full "
                           "frames for normal maps")
    size = rig_settings.detail_size(ob)
    with BakeFolder(bake_folder(directory)) as folder:
        check_frame_range(frame_start, frame_end, frame_bytes(file_format, normals, size, layered), folder.path)
        remove_stale_temporaries(folder.path)
        if layered:
            code = identity_store.detailed_code(ob)
            write_identity(folder.path, code.detail, code.detail_line_weight)
        counts = _bake_frames(ob, str(folder.path), range(frame_start, frame_end + 1), file_format, normals,
                              overwrite, progress, layered)
    if use_baked:
        use_baked_sequence(ob, str(folder.path), frame_start, frame_end, file_format, layered)
    return counts


def _bake_frames(ob, directory: str, frames: range, file_format: str, normals: bool, overwrite: bool,
                 progress, layered: bool) -> dict:
    """The frame loop: each frame's map is made here while writer threads compress the one before (zlib,
    OpenEXR and numpy leave the interpreter lock), its normal map computed and written beside its
    displacement, so a bake at 2048 keeps both cores busy; a frame is recorded once all its files are written."""
    scene = bpy.context.scene
    manifest = BakeManifest(directory)
    size = rig_settings.detail_size(ob)
    model = (session.model_id(), size, layered)
    was_live, current = ob.semm.live, scene.frame_current
    ob.semm.live = False  # the bake computes each frame itself; no double work in the handler
    t0 = time.perf_counter()
    written, pending = 0, deque()
    try:
        with ThreadPoolExecutor(max_workers=2 if normals else 1, thread_name_prefix="semm-bake") as writer:
            for i, frame in enumerate(frames):
                scene.frame_set(frame)
                inputs = per_frame.frame_inputs(ob)
                depth = rig_settings.setting(ob, "depth_mm")
                digest = inputs_digest(model, inputs[0], file_format, normals, depth if normals else None)
                if overwrite or not manifest.is_current(frame, digest, file_format, normals, layered, size):
                    if layered:
                        jobs = [writer.submit(write_fields, directory, frame, per_frame.current_fields(ob, inputs))]
                    else:
                        displacement = per_frame.current_map(ob, inputs)
                        jobs = [writer.submit(write_frame, directory, frame, displacement, file_format)]
                        if normals:
                            jobs.append(writer.submit(write_normal_map, frame_path(directory, frame, file_format,
                                                                                   normal=True),
                                                      displacement, file_format, depth))
                    pending.append((frame, digest, jobs))
                    written += 1
                    print(f"SEMM bake {ob.name}: frame {frame} ({i + 1}/{len(frames)})", file=sys.stderr)
                while pending and (len(pending) > 1 or all(job.done() for job in pending[0][2])):
                    done, digest_done, jobs = pending.popleft()
                    for job in jobs:
                        job.result()  # a failed write stops the bake here
                    manifest.record(done, digest_done)
                if progress:
                    progress(i + 1, len(frames))
            while pending:
                done, digest_done, jobs = pending.popleft()
                for job in jobs:
                    job.result()
                manifest.record(done, digest_done)
    finally:
        manifest.save()
        ob.semm.live = was_live
        scene.frame_set(current)
    return {"written": written, "skipped": len(frames) - written, "seconds": time.perf_counter() - t0}


def bake_folder(directory: str) -> str:
    """The absolute bake folder: `//` paths relative to the saved .blend; never the working directory by
    accident (an empty path, or `//` in a file never saved, is refused)."""
    return blender_data.blend_path(directory, "a folder to bake the frames into")


def _load(path, sequence: bool) -> bpy.types.Image:
    """A baked file as a Non-Color image, stored relative to a saved .blend (so the project can move and the
    farm can find it)."""
    image = bpy.data.images.load(str(path), check_existing=True)
    if bpy.data.filepath:
        try:
            image.filepath = bpy.path.relpath(str(path))
        except ValueError:  # another drive (Windows): no relative path exists
            pass
    image.source = "SEQUENCE" if sequence else "FILE"
    image.colorspace_settings.name = "Non-Color"
    return image


def use_baked_sequence(ob, directory: str, frame_start: int, frame_end: int, file_format: str,
                       layered: bool = False) -> None:
    """Point the rig's material at the baked files and stop live updates: the full frames straight (`SEMM
    Baked`, mixed in fully by `material.FRAME_NODE`), or a layered bake's identity image and fields sequence, composed as live."""
    first = frame_path(directory, frame_start, file_format, fields=layered)
    if ob.semm.shader_rig:  # the material reads the baked files, not the basis
        from .shader_rig import remove
        remove(ob)
        ob.semm.shader_rig = False
    image = _load(first, sequence=True)
    identity = _load(Path(directory) / IDENTITY_FILE, sequence=False) if layered else ob.semm.identity_image
    for mat in blender_data.face_materials(ob):
        nodes = mat.node_tree.nodes
        sequence, mix = material.textures(nodes, "Detail" if layered else "Baked"), nodes.get(material.FRAME_NODE)
        if not sequence or mix is None:
            continue
        for tex in sequence:
            tex.image = image
            user = tex.image_user
            user.frame_start, user.frame_duration = frame_start, frame_end - frame_start + 1
            user.frame_offset = frame_start - 1
            user.use_auto_refresh = True
        mix.inputs["Factor"].default_value = 0.0 if layered else 1.0
        material.set_images(nodes, "Identity", identity if layered else None)  # full frames need no live images:
        if not layered:  # unread textures still cost a render its lookups
            material.set_images(nodes, "Detail", None)
    ob.semm.live = False
