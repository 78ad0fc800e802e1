"""The CC0 template head (MakeHuman + Face Units, `semm_model.face.template_face`) as a ready-to-rig Blender object
with 52 ARKit shape keys and both UV layers. Its operator is in `template_ops`."""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from semm_model.face import template_face

from .blender_data import UV_LAYER

OBJECT_NAME = "SEMM Template Face"
ASSETS: Path | None = None  # where the installed extension keeps the template's assets (set by `register`)
MESH_UV = "UVMap"


def template_head() -> template_face.TemplateFace:
    """The template head from the extension's own assets when installed, else the checkout's (`assets/`)."""
    return template_face.template(ASSETS)


def add_template_face(context: bpy.types.Context) -> bpy.types.Object:
    """Build the template head object at the 3D cursor, select it and make it active.

    Raises `template_face.TemplateAssetsMissing` (naming the fetch command) when the assets are not there."""
    face = template_head()
    n, nf = len(face.vertices), len(face.faces)
    me = bpy.data.meshes.new(OBJECT_NAME)
    me.vertices.add(n)
    me.vertices.foreach_set("co", face.blender_coords().ravel())
    me.loops.add(4 * nf)
    me.loops.foreach_set("vertex_index", face.faces.astype(np.int32).ravel())
    me.polygons.add(nf)
    me.polygons.foreach_set("loop_start", np.arange(0, 4 * nf, 4, dtype=np.int32))
    me.update(calc_edges=True)
    me.uv_layers.new(name=MESH_UV).uv.foreach_set("vector", face.uv.astype(np.float32).ravel())
    semm = me.uv_layers.new(name=UV_LAYER)
    semm.uv.foreach_set("vector", face.semm_uv[face.faces].astype(np.float32).ravel())
    me.uv_layers.active = me.uv_layers[MESH_UV]
    me.polygons.foreach_set("use_smooth", np.ones(nf, bool))
    ob = bpy.data.objects.new(OBJECT_NAME, me)
    context.collection.objects.link(ob)
    ob.location = context.scene.cursor.location
    ob.shape_key_add(name="Basis", from_mix=False)
    for name in template_face.ARKIT_NAMES:
        kb = ob.shape_key_add(name=name, from_mix=False)
        kb.data.foreach_set("co", face.blender_coords(face.targets[name]).ravel())
        kb.value = 0.0  # Blender 5.0 starts a new key at 1.0
    ob["semm_credits"] = template_face.CREDITS
    for other in context.selected_objects:
        other.select_set(False)
    ob.select_set(True)
    context.view_layer.objects.active = ob
    return ob
