"""The rig's material node graph: the frame composed from the identity and fields images, displacing the face.

Its node names (`MATERIAL_NODE_PREFIX`), the build, the textures a bake or the identity swap images in, the
skin tile, the displacement strength, and each face's own copy of a shared material.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import bpy
import numpy as np

from semm_model.maps.detail_maps import LINE_WEIGHT_SCALE, PNG_NEUTRAL

from . import frame_uv, skin_nodes
from .blender_data import UV_LAYER, RigError, face_materials, other_rigs, packed_image
from .rig_settings import METRES, displacement_scale


MATERIAL_NODE_PREFIX = "SEMM "
FRAME_NODE = MATERIAL_NODE_PREFIX + "Frame"  # the material's frame before the edge fade (live or baked)
HEIGHT_NODE = MATERIAL_NODE_PREFIX + "Detail and skin"  # what it displaces by: the frame faded, the skin beyond


def make_own(ob) -> list[str]:
    """Give the face its own copy of each material another object also uses (the eyes sharing the skin, a
    Shift+D copy) and of a fields image another rig writes, so its rig never changes another object; returns an
    info line per material copied (nothing for linked data, which the caller refuses: `require_local`)."""
    if ob.library is not None or ob.data.library is not None:
        return []
    notes, materials = [], ob.data.materials
    for mat in dict.fromkeys(m for m in materials if m is not None and m.library is None):
        if mat.users > mat.use_fake_user + sum(m == mat for m in materials):
            copy = mat.copy()
            for i, m in enumerate(materials):
                if m == mat:
                    materials[i] = copy
            notes.append(f"its material {mat.name} is shared with other objects, so it now has its own copy, "
                         f"{copy.name}")
    old = ob.semm.image
    if old is not None and any(o.semm.image == old and o.data != ob.data for o in other_rigs(ob)):  # Alt+D: one map
        ob.semm.image = old.copy()
        ob.semm.image.use_fake_user = True
        for mat in face_materials(ob):
            for tex in textures(mat.node_tree.nodes, "Detail"):
                if tex.image == old:
                    tex.image = ob.semm.image
    return notes


def check_images(ob: bpy.types.Object) -> None:
    """Refuse when an image the rig's material reads from disk is gone (a layered bake's identity file deleted
    or moved): the face would render without it, and nothing would say so."""
    for mat in face_materials(ob):
        for node in [t for label in ("Identity", "Detail", "Baked") for t in textures(mat.node_tree.nodes, label)]:
            image = node.image  # the textures a bake points at files (the live ones are packed or generated)
            if image is None or image.packed_file is not None or image.source not in {"FILE", "SEQUENCE"}:
                continue
            path = bpy.path.abspath(image.filepath, library=image.library)
            if not os.path.isfile(path) or (image.source == "FILE" and not any(image.size)):
                raise RigError(f"{ob.name}'s material reads {image.name} from {path}, which is missing or "
                               "unreadable; put the file back or bake again")


def apply_strength(ob: bpy.types.Object, strength: float | None = None) -> None:
    """Set the material's displacement (object space) and bump (world space) to `strength` mesh units per
    model unit (default: the rig's own), so the wrinkles keep their depth in millimetres at any object scale."""
    strength = displacement_scale(ob) if strength is None else strength
    world = float(np.mean([abs(x) for x in ob.matrix_world.to_scale()]))
    for mat in face_materials(ob):
        nodes = mat.node_tree.nodes
        for name, socket, value in (("Displacement", "Scale", strength), ("Bump", "Distance", strength * world)):
            node = nodes.get(MATERIAL_NODE_PREFIX + name)
            if node is not None:
                node.inputs[socket].default_value = value


def build(ob, identity_image, image) -> None:
    """The frame composed from the identity and fields images on the SEMM UV (`_composed`) -> Displacement
    (Cycles) and Bump (EEVEE, viewport), in every slot (an empty slot gets a new material, a material without
    an output node gets one)."""
    materials = ob.data.materials
    if not materials or None in list(materials):
        skin = bpy.data.materials.new(f"{ob.name} skin")
        if not materials:
            materials.append(skin)
        for i, mat in enumerate(list(materials)):
            if mat is None:
                materials[i] = skin
    for mat in set(materials):
        if mat.node_tree is None:
            mat.use_nodes = True
        nt = mat.node_tree
        for node in [n for n in nt.nodes if n.name.startswith(MATERIAL_NODE_PREFIX)]:
            nt.nodes.remove(node)
        out = output_node(nt)
        bsdf = next((n for n in nt.nodes if n.type == "BSDF_PRINCIPLED"), None)
        n = frame_uv.Nodes(nt, MATERIAL_NODE_PREFIX)
        uv = n.new("ShaderNodeUVMap", "UV", (-1900, -300), uv_map=UV_LAYER).outputs["UV"]
        weight = frame_uv.fade(n, uv)
        frame = _composed(n, *frame_uv.frame_uvs(n, uv), identity_image, image)
        micro = skin_nodes.micro_height(n, skin_tile_image(ob.semm.identity_age), ob.semm.units_per_mm or METRES)
        beyond = n.math("Frame less skin", "SUBTRACT", frame, micro, at=(-450, -350))
        height = n.math(HEIGHT_NODE[len(MATERIAL_NODE_PREFIX):], "MULTIPLY_ADD", beyond, weight, micro, at=(-300, -300))
        disp = n.new("ShaderNodeDisplacement", "Displacement", (-300, -450), space="OBJECT")
        disp.inputs["Midlevel"].default_value = 0.0
        nt.links.new(height, disp.inputs["Height"])
        nt.links.new(disp.outputs["Displacement"], out.inputs["Displacement"])
        if bsdf is not None:
            bump = n.new("ShaderNodeBump", "Bump", (-300, -150))
            nt.links.new(height, bump.inputs["Height"])
            nt.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
        mat.displacement_method = "BOTH"


def _composed(n, uv_a, uv_b, weight_a, uv_fields, identity_image, fields_image):
    """The frame in nodes, as `change_model.compose`: identity + S + P * weight + D * identity, the identity
    image's R and G read back from 16 bits (value * 65535 / 32768 - 1), each from the two copies of
    `continuation.copies` (`SEMM Identity`, `SEMM Identity B`) blended, the fields image's RGB as they are at
    the continuous fields UV; then FRAME_NODE mixes in a baked full-size sequence (`SEMM Baked`, `SEMM Baked B`;
    its factor 0 while live, 1 baked)."""
    def texture(label, image, uv, y):
        tex = n.new("ShaderNodeTexImage", label, (-1300, y), image=image, interpolation="Linear", extension="EXTEND")
        n.nt.links.new(uv, tex.inputs["Vector"])
        split = n.new("ShaderNodeSeparateColor", label + " channels", (-1100, y))
        n.nt.links.new(tex.outputs["Color"], split.inputs["Color"])
        return split.outputs

    unit = 65535.0 / PNG_NEUTRAL
    own, weight = [], []
    for suffix, uv, y in (("", uv_a, -200), (" B", uv_b, -350)):
        ident = texture("Identity" + suffix, identity_image, uv, y)
        own.append(n.math("Identity map" + suffix, "MULTIPLY_ADD", ident[0], unit, -1.0, at=(-950, y)))
        weight.append(n.math("Line weight" + suffix, "MULTIPLY_ADD", ident[1], unit * LINE_WEIGHT_SCALE,
                             -LINE_WEIGHT_SCALE, at=(-950, y - 60)))
    fields = texture("Detail", fields_image, uv_fields, -500)
    own = frame_uv.blend(n, "Identity copies", *own, weight_a, at=(-800, -150))
    weight = frame_uv.blend(n, "Line weight copies", *weight, weight_a, at=(-800, -400))
    lines = n.math("Change on lines", "MULTIPLY_ADD", fields[1], weight, fields[0], at=(-600, -300))
    grown = n.math("Own map grown", "MULTIPLY_ADD", own, fields[2], own, at=(-600, -450))
    composed = n.math("Composed", "ADD", lines, grown, at=(-500, -350))
    baked = []
    for suffix, uv, y in (("", uv_a, -700), (" B", uv_b, -850)):
        tex = n.new("ShaderNodeTexImage", "Baked" + suffix, (-1300, y), interpolation="Linear", extension="EXTEND")
        n.nt.links.new(uv, tex.inputs["Vector"])
        baked.append(tex.outputs["Color"])
    mix = n.new("ShaderNodeMix", "Frame", (-400, -450), data_type="FLOAT")
    mix.inputs["Factor"].default_value = 0.0
    n.set(mix.inputs["A"], composed)
    n.set(mix.inputs["B"], frame_uv.blend(n, "Baked copies", *baked, weight_a, at=(-800, -750)))
    return mix.outputs["Result"]


def textures(nodes, label: str) -> list:
    """The material's texture nodes `label` and its second copy (`label B`), those it has."""
    return [nodes[n] for n in (MATERIAL_NODE_PREFIX + label, MATERIAL_NODE_PREFIX + label + " B") if n in nodes]


def set_images(nodes, label: str, image) -> None:
    """Put `image` in the material's texture `label` and its second copy (`label B`) where it has one."""
    for tex in textures(nodes, label):
        tex.image = image


def skin_tile_image(age: float) -> bpy.types.Image:
    """The seamless skin tile at `age` (whole years) as a packed half-float image, made once and shared by the
    rigs of that age (`skin_micro.skin_tile`, read by `skin_nodes`)."""
    from semm_model.io.map_files import write_exr_channels
    from semm_model.maps.skin_micro import TILE_PX, skin_tile
    years = int(round(age))
    name = f"SEMM skin tile {years}"
    if bpy.data.images.get(name) is not None:
        return bpy.data.images[name]
    with tempfile.TemporaryDirectory(prefix="semm_skin_") as tmp:
        path = Path(tmp) / "tile.exr"
        write_exr_channels(path, {"Y": skin_tile(float(years))}, half=True)
        return packed_image(name, path.read_bytes(), TILE_PX, ".exr")


def output_node(nt) -> bpy.types.Node:
    """The material's output node (its active one where several), made when it has none."""
    outputs = [n for n in nt.nodes if n.type == "OUTPUT_MATERIAL"]
    if not outputs:
        out = nt.nodes.new("ShaderNodeOutputMaterial")
        out.location = (300, 0)
        return out
    return next((n for n in outputs if n.is_active_output), outputs[0])
