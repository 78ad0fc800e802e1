"""Baking to the mesh's own UVs (operator `semm.bake_to_uv` in `bake_uv_ops`): the detail map (live or a baked
sequence) moved into the mesh's own UV layout with Blender's bake, for game engines and tools that know
nothing of the canonical frame.

Cycles bakes an Emission shader that shows the detail image through the `SEMM` UVs into a float image laid
out on the chosen UV map; values stay in model units (negative ones included). The material is restored.
A mesh with no UV map of its own gets one on request (`unwrap`): an atlas made by Blender's own Smart UV
Project (`unwrap_atlas`), checked for overlapping islands.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import bmesh
import bpy
import numpy as np

from semm_model.io.bake_files import check_frame_range, check_writable
from semm_model.io.map_files import write_exr_channels
from semm_model.input_checks import checked

from . import blender_data, material
from .blender_data import RigError
from .bake import bake_folder

EMISSION, TARGET = material.MATERIAL_NODE_PREFIX + "UV bake emission", material.MATERIAL_NODE_PREFIX + "UV bake target"
MAX_SIZE = 4096  # Blender's bake allocates the whole float image at once: 8192 has crashed it
ATLAS_ANGLES = (66.0, 45.0, 30.0, 15.0)  # Smart UV Project's default (fewest seams), smaller while islands overlap


def uv_bake_path(directory, ob_name: str, uv_map: str, frame: int) -> Path:
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", f"{ob_name}_{uv_map}")
    return Path(directory) / f"{safe}_{frame:04d}.exr"


def own_uv_maps(me: bpy.types.Mesh) -> list[str]:
    """The mesh's own UV maps: all but the rig's `SEMM` layer, which only maps the face onto the canonical frame."""
    return [layer.name for layer in me.uv_layers if layer.name != blender_data.UV_LAYER]


def bake_to_uv(ob: bpy.types.Object, uv_map: str, directory: str, frames: Sequence[int], size: int = 1024,
               margin: int = 8, progress=None, unwrap: bool = False) -> list[Path]:
    """Bake each of `frames` into `uv_map`'s layout at `size` x `size`; returns the EXR paths (one channel Y).

    With `unwrap`, a missing `uv_map` is first made by `unwrap_atlas` (an existing one is never changed); it is
    removed again if the bake fails."""
    if not ob.semm.is_rig:
        raise RigError(f"{ob.name} is not a wrinkle rig; run semm.setup_rig first")
    size = checked(size, "the UV bake size", 16, MAX_SIZE, integer=True)
    margin = checked(margin, "the UV bake margin", 0, 64, integer=True)
    me = ob.data
    if uv_map == blender_data.UV_LAYER:
        raise RigError(f"'{blender_data.UV_LAYER}' is the rig's own layer, not a layout to bake into; name one of "
                           f"{ob.name}'s own UV maps ({', '.join(own_uv_maps(me)) or 'none yet'})")
    make = uv_map not in me.uv_layers
    if make and not unwrap:
        own = own_uv_maps(me)
        if not own:
            raise RigError(f"{ob.name} has no UV map of its own to bake into; turn on Unwrap (unwrap=True) to "
                               f"make {uv_map!r} with Smart UV Project, or unwrap the mesh yourself")
        raise RigError(f"{ob.name} has no UV map {uv_map!r} to bake into; its own maps: {own}")
    mats = [m for m in blender_data.face_materials(ob) if m.node_tree.nodes.get(material.FRAME_NODE)]
    if not mats:
        raise RigError(f"{ob.name}'s materials have no SEMM detail node; run semm.setup_rig again")
    directory = check_writable(bake_folder(directory))
    if frames:
        check_frame_range(frames[0], frames[-1], size * size * 4, directory)  # frames ascend
    if make:
        unwrap_atlas(ob, uv_map, gap=max(margin, 2) / size)  # islands the bake's margin apart
    try:
        return _bake(ob, uv_map, directory, frames, size, margin, mats, progress)
    except BaseException:
        if make and uv_map in me.uv_layers:
            me.uv_layers.remove(me.uv_layers[uv_map])
        raise


def _bake(ob, uv_map: str, directory: Path, frames: Sequence[int], size: int, margin: int, mats, progress):
    """The frames baked into the existing `uv_map`, one EXR each; the scene and materials as they were after."""
    scene = bpy.context.scene
    target = bpy.data.images.new(f"SEMM {uv_map} bake", size, size, alpha=False, float_buffer=True)
    target.colorspace_settings.name = "Non-Color"
    saved = _prepare(scene, ob, uv_map, mats, target)
    written, current = [], scene.frame_current
    try:
        for i, frame in enumerate(frames):
            scene.frame_set(frame)  # the live handler (or the sequence) shows this frame's map
            bpy.ops.object.bake(type="EMIT", margin=margin, use_clear=True, target="IMAGE_TEXTURES")
            px = np.empty(size * size * 4, np.float32)
            target.pixels.foreach_get(px)
            path = uv_bake_path(directory, ob.name, uv_map, frame)
            write_exr_channels(path, {"Y": px.reshape(size, size, 4)[::-1, :, 0]})
            written.append(path)
            if progress:
                progress(i + 1, len(frames))
    finally:
        scene.frame_set(current)
        _restore(scene, ob, mats, saved)
        bpy.data.images.remove(target)
    return written


def unwrap_atlas(ob: bpy.types.Object, name: str, gap: float = 0.01) -> str:
    """Make UV map `name` on `ob` with Blender's Smart UV Project, islands `gap` (a fraction of the layout) apart,
    so the mesh can be baked; returns how it was made.

    Projection can fold a curved island over itself; where Blender's overlap check finds that, a smaller angle
    limit is tried, and Lightmap Pack (every face its own island: never overlapping, but seams everywhere) last.
    Nothing else changes: the other UV maps (the rig's `SEMM` layer among them), the active one, the object's
    mode, the selection and hidden parts of the mesh are as they were."""
    me = ob.data
    if len(me.uv_layers) >= 8:
        raise RigError(f"{ob.name} already has Blender's limit of 8 UV maps; remove one to make {name!r}")
    context, view_layer = bpy.context, bpy.context.view_layer
    saved = {"mode": ob.mode, "active": view_layer.objects.active, "selected": list(context.selected_objects),
             "uv": me.uv_layers.active.name if me.uv_layers.active else None,
             "sync": context.scene.tool_settings.use_uv_select_sync,
             "internal": {a.name for a in me.attributes if a.name.startswith(".uv_select")}}
    with context.temp_override(active_object=ob, object=ob, selected_objects=[ob], selected_editable_objects=[ob]):
        for other in saved["selected"]:
            other.select_set(False)
        ob.select_set(True)
        view_layer.objects.active = ob
        made = ""
        try:
            if ob.mode != "EDIT":
                bpy.ops.object.mode_set(mode="EDIT")
            bm = bmesh.from_edit_mesh(me)  # (mesh foreach_set of edge selection has crashed Blender 5.0)
            flags = [[(e.hide, e.select) for e in seq] for seq in (bm.verts, bm.edges, bm.faces)]
            uv_flags = [(f.uv_select, [(c.uv_select_vert, c.uv_select_edge) for c in f.loops]) for f in bm.faces]
            bpy.ops.mesh.reveal(select=False)  # every face is unwrapped, hidden ones too
            bpy.ops.mesh.select_all(action="SELECT")
            me.uv_layers.active = me.uv_layers.new(name=name, do_init=False)
            context.scene.tool_settings.use_uv_select_sync = False  # the overlap check selects in UV space alone
            for angle in ATLAS_ANGLES:
                bpy.ops.uv.smart_project(angle_limit=np.radians(angle), margin_method="FRACTION", island_margin=gap,
                                         correct_aspect=False, scale_to_bounds=False)
                if not _overlapping(me):
                    made = f"Smart UV Project at {angle:g} degrees"
                    break
            else:
                bpy.ops.uv.lightmap_pack(PREF_CONTEXT="ALL_FACES", PREF_PACK_IN_ONE=True, PREF_NEW_UVLAYER=False,
                                         PREF_MARGIN_DIV=100 * gap)
                made = "Lightmap Pack"
            bm = bmesh.from_edit_mesh(me)
            for seq, states in zip((bm.verts, bm.edges, bm.faces), flags):
                for element, (hide, select) in zip(seq, states):
                    element.hide, element.select = hide, select
            for face, (selected, corners) in zip(bm.faces, uv_flags):  # the overlap check's UV selection
                face.uv_select = selected
                for corner, (vert, edge) in zip(face.loops, corners):
                    corner.uv_select_vert, corner.uv_select_edge = vert, edge
            bmesh.update_edit_mesh(me, loop_triangles=False, destructive=False)
        finally:
            context.scene.tool_settings.use_uv_select_sync = saved["sync"]
            if ob.mode != "OBJECT":
                bpy.ops.object.mode_set(mode="OBJECT")
            if not made and name in me.uv_layers:
                me.uv_layers.remove(me.uv_layers[name])
            for attribute in [a.name for a in me.attributes if a.name.startswith(".uv_select")]:
                if attribute not in saved["internal"]:  # made by the overlap check
                    me.attributes.remove(me.attributes[attribute])
            if saved["uv"]:
                me.uv_layers.active = me.uv_layers[saved["uv"]]
            if saved["mode"] != "OBJECT":
                bpy.ops.object.mode_set(mode=saved["mode"])
            ob.select_set(False)
            for other in saved["selected"]:
                other.select_set(True)
            view_layer.objects.active = saved["active"]
    return made


def _overlapping(me: bpy.types.Mesh) -> int:
    """How many faces of the edit mesh overlap another in the active UV map (Blender's Select Overlap)."""
    bpy.ops.uv.select_all(action="DESELECT")
    bpy.ops.uv.select_overlap()
    return sum(face.uv_select for face in bmesh.from_edit_mesh(me).faces)


def _prepare(scene, ob, uv_map: str, mats, target) -> dict:
    """Emission from the material's height (`material.HEIGHT_NODE`: the frame faded where the detail ends, the skin
    over the rest of the head) to the output, a bake target node, `uv_map` active; what to restore."""
    me = ob.data
    saved = {"engine": scene.render.engine, "samples": scene.cycles.samples, "device": scene.cycles.device,
             "uv": me.uv_layers.active.name, "selected": [o for o in bpy.context.selected_objects],
             "active": bpy.context.view_layer.objects.active, "surface": {}}
    scene.render.engine, scene.cycles.samples, scene.cycles.device = "CYCLES", 1, "CPU"
    for mat in mats:
        nt = mat.node_tree
        out = material.output_node(nt)
        link = out.inputs["Surface"].links[0] if out.inputs["Surface"].is_linked else None
        saved["surface"][mat.name] = (link.from_node.name, link.from_socket.identifier) if link else None
        emission = nt.nodes.new("ShaderNodeEmission")
        emission.name = EMISSION
        nt.links.new(nt.nodes[material.HEIGHT_NODE].outputs[0], emission.inputs["Color"])
        nt.links.new(emission.outputs["Emission"], out.inputs["Surface"])
        node = nt.nodes.new("ShaderNodeTexImage")
        node.name, node.image = TARGET, target
        nt.nodes.active = node
    me.uv_layers.active = me.uv_layers[uv_map]  # Cycles bakes into the active UV map
    for other in saved["selected"]:
        other.select_set(False)
    ob.select_set(True)
    bpy.context.view_layer.objects.active = ob
    return saved


def _restore(scene, ob, mats, saved: dict) -> None:
    for mat in mats:
        nt = mat.node_tree
        for name in (EMISSION, TARGET):
            if name in nt.nodes:
                nt.nodes.remove(nt.nodes[name])
        source = saved["surface"][mat.name]
        if source:
            out = material.output_node(nt)
            node = nt.nodes[source[0]]
            socket = next(s for s in node.outputs if s.identifier == source[1])
            nt.links.new(socket, out.inputs["Surface"])
    ob.data.uv_layers.active = ob.data.uv_layers[saved["uv"]]
    scene.render.engine, scene.cycles.samples, scene.cycles.device = (saved["engine"], saved["samples"],
                                                                      saved["device"])
    ob.select_set(False)
    for other in saved["selected"]:
        other.select_set(True)
    bpy.context.view_layer.objects.active = saved["active"]
