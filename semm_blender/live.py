"""The persistent frame handler: every frame change recomputes (or fetches from the cache) each rig's map.

An exception is reported once per object (console and `object.semm.last_error`) and never stops playback or
rendering; the next successful frame clears it.
"""

from __future__ import annotations

import bpy
from bpy.app.handlers import persistent

from . import blender_data, deformation, identity_store, material, per_frame, session, shader_rig
from .blender_data import RigError


def rigs(scene: bpy.types.Scene):
    return [ob for ob in scene.objects if blender_data.is_rig(ob)]


def copies(found) -> dict:
    """Each rig of `found` that shares a material or detail image with another on its own mesh (a Shift+D copy
    not yet made its own), with that other: writing it would show its map on both faces."""
    holder, out = {}, {}
    for ob in sorted(found, key=lambda o: o.semm.uid_session != str(o.session_uid)):  # the ids' holders first
        for data in [*ob.data.materials, ob.semm.image]:
            other = holder.setdefault(data, ob) if data is not None else ob
            if other != ob and other.data != ob.data:  # a linked duplicate (Alt+D) shares its mesh: the same map
                out[ob] = other
    return out


@persistent
def on_frame_change(scene, depsgraph=None) -> None:
    found = rigs(scene)
    shared = copies(found) if len(found) > 1 else {}
    for ob in found:
        if not ob.semm.live and not ob.semm.shader_rig:
            continue
        try:
            if ob in shared:
                raise RigError(f"{ob.name} shares its material or detail image with {shared[ob].name} (a copy "
                                   "made with Shift+D); click Update to give it its own")
            if ob.semm.shader_rig:  # its drivers do its frame: only whether its nodes are still there
                shader_rig.check(ob)
            else:
                per_frame.write(ob, depsgraph)  # a render's frame is in its own depsgraph, not the view layer's
            if ob.semm.last_error:
                ob.semm.last_error = ""
        except Exception as exc:  # never break playback or a render
            message = f"SEMM: {ob.name}: {exc}"
            if ob.semm.last_error != message:
                ob.semm.last_error = message
                print(message)
    _redraw_views()


def _redraw_views() -> None:
    """Ask open 3D views and image editors to redraw (nothing to do headless)."""
    screen = getattr(bpy.context, "screen", None)
    for area in screen.areas if screen else ():
        if area.type in {"VIEW_3D", "IMAGE_EDITOR"}:
            area.tag_redraw()


@persistent
def on_load(*_args) -> None:
    """A reopened file animates at once: drop maps cached for the previous file, refresh the current frame."""
    session.FIELD_CACHE.clear()
    deformation.PREPARED.clear()  # the objects' session ids are new: each face's strain setup is made here
    for ob in [ob for ob in rigs(bpy.context.scene) if ob.library is None]:
        if ob.semm.uid:  # it holds its id this session: a copy made from it gets a new one
            blender_data.owner_id(ob)
        try:  # a baked rig's files, which its frames do not check; a deformation rig's strain setup, not in a frame
            material.check_images(ob)
            if ob.semm.source == "DEFORMATION":
                deformation.prepare(ob)
        except RigError as exc:
            ob.semm.last_error = f"SEMM: {ob.name}: {exc}"
    sync_identity_images(bpy.context.scene)
    on_frame_change(bpy.context.scene)


@persistent
def on_undo(scene, *_args) -> None:
    """Blender's undo and redo bring back an earlier identity code (a sketch, say): show its map."""
    sync_identity_images(scene)
    on_frame_change(scene)


def sync_identity_images(scene: bpy.types.Scene) -> None:
    """Make each live rig's identity image again where it is not its stored identity's (an undo brought back an
    earlier code, a file from before the image): the identity changed, so not in the frame handler."""
    for ob in rigs(scene):
        if ob.semm.live and not ob.semm.shader_rig:
            try:
                identity_store.sync_identity_image(ob)
            except RigError:  # a corrupt or missing code: its frame says so
                pass


def _handlers():
    h = bpy.app.handlers
    return ((h.frame_change_post, on_frame_change), (h.load_post, on_load), (h.undo_post, on_undo),
            (h.redo_post, on_undo))


def register() -> None:
    for handlers, fn in _handlers():
        if fn not in handlers:
            handlers.append(fn)


def unregister() -> None:
    for handlers, fn in _handlers():
        while fn in handlers:
            handlers.remove(fn)
