"""The shader rig: a face's wrinkles from its basis (`face_basis.FaceBasis`) in nodes and drivers, no Python.

The live material's composition stays; its three field sockets are fed from `SHADER + "fields"`, which sums
mean + sum_k a_k C_k from the basis' half-float textures (packed EXRs). a = M x is done in vector math nodes,
three components a node (x_i times M's column, added up), x from one Value node per mapped channel, driven by a
simple expression over its shape keys (`clamp(gain*(k0+k1)/2, 0, 1)`), and one for years (`age - ref`): the
Blender driver evaluator runs them without Python, so the saved .blend renders where SEMM is not installed.
With all 52 the basis is per input (`FaceBasis.per_input`): the Value nodes are a itself, no mixing nodes.
Region weights (`object.semm.regions`) are `shader_regions`' nodes after the sum: gain maps from the region
masks, over custom properties that take the panel's values and keys; with a curve the age's part is summed
apart. The masks multiply the filtered fields, where the live rig filters the weighted fields: within 0.03 mm
at a detail size. Gains are baked into the expressions (change one: make the shader rig again); age is read
from the object's own custom property `AGE_PROPERTY` (set from the rig's age; `semm.age` is SEMM's, which a
Blender without it cannot read: a driver would take it as 0); the keyframes of the age and of the region
weights are copied to such properties when the shader rig is made.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import bpy
import numpy as np

from semm_model.maps.detail_maps import MAP_SIZE
from semm_model.face_basis import FIELDS, N_INPUTS, UV_RANGE, FaceBasis, tile_uv
from semm_model.io.map_files import write_exr_channels
from semm_model.maps.regions import region_masks

from . import frame_uv, per_frame, session, shader_regions
from .blender_data import (RigError, channelbag, face_materials, key_path, owner_id, packed_image,
                           release_image, require_local, require_own_mesh, scripted_driver)
from .identity_store import detailed_code
from .material import MATERIAL_NODE_PREFIX, make_own
from .rig_settings import detail_size, mapping, setting, shape_key_values

SHADER = MATERIAL_NODE_PREFIX + "Shader "  # every shader-rig node's name starts with it
FIELDS_NODE = SHADER + "fields"  # a Separate XYZ whose X, Y, Z are S, P, D
CHANNELS = MATERIAL_NODE_PREFIX + "Detail channels"  # the live composition's fields (a Separate Color)
AGE_PROPERTY = "semm_age"  # the object's custom property the years driver reads
IMAGE_TAG = "semm_shader_rig"  # a basis image's custom property: the face it belongs to (`owner_id`)


def channel_expressions(ob) -> list[tuple[int, float, list[str]]]:
    """(channel index, factor, the present shape keys it reads) per channel a present shape key drives:
    `expression_from_keys` in driver form, `shader_regions.weight_expression` (missing keys count 0, the mean
    over the mapped ones)."""
    present = set(shape_key_values(ob))
    out = []
    for src in mapping(ob):
        keys = [k for k in src.keys if k in present]
        if keys:
            out.append((src.index, src.gain / len(src.keys), keys))
    return out


def use_shader_rig(ob, components: int = 8) -> FaceBasis:
    """Make `ob`'s material compute its fields from its basis of `components` (1..52) in nodes and drivers, and
    stop its frame handler; returns the basis. Its region weights (`object.semm.regions`) and their keys are
    copied to custom properties its drivers read (`shader_regions`)."""
    require_local(ob, "make it a shader rig")
    require_own_mesh(ob, "make it a shader rig")
    if ob.semm.source == "DEFORMATION":
        raise RigError(f"{ob.name}'s channels come from its deformation, which only the live rig measures (the "
                       "shader rig's drivers read shape keys); set Channels from to Shape keys first")
    make_own(ob)
    materials = rig_materials(ob)
    code, model = detailed_code(ob), session.model()
    basis = FaceBasis.from_code(model, code, components=components, features=setting(ob, "features"),
                                per_input=components == N_INPUTS).atlased()  # all 52: each input's own maps
    remove(ob)
    ob[AGE_PROPERTY] = setting(ob, "age")
    shader_regions.copy_settings(ob)
    for source, prop in {"semm.age": AGE_PROPERTY, **shader_regions.property_names()}.items():
        _follow_keys(ob, source, prop)
    ob.update_tag()  # a new custom property reaches the evaluated object (which drivers read) only when tagged
    inputs = channel_expressions(ob)
    cubic = detail_size(ob) != MAP_SIZE  # as the live Detail texture: up() is the cubic B-spline
    needs = shader_regions.level(ob)
    try:
        images = _images(ob, basis.textures(), "basis")
        per_year, per_year_scale = shader_regions.age_part(basis) if needs == "CURVES" else (None, 1.0)
        region_images = [] if needs == "NONE" else _images(ob, shader_regions.textures(per_year, region_masks()),
                                                           "regions")
        drive = model.change_model.region_drive if model.change_model is not None else None
        gains = shader_regions.drive_activations(ob, inputs, drive) if needs == "CURVES" else None
        for mat in materials:
            nt = mat.node_tree
            _build(ob, nt, basis, images, inputs, cubic, years=needs != "CURVES")
            if needs != "NONE":
                fields = nt.nodes[FIELDS_NODE].inputs[0]
                uv = nt.nodes[MATERIAL_NODE_PREFIX + frame_uv.FIELDS_UV_LABEL].outputs[0]
                weighted = shader_regions.build(ob, nt, fields.links[0].from_socket, uv, region_images, cubic, gains,
                                                AGE_PROPERTY, basis.age, per_year_scale, needs)
                nt.links.new(weighted, fields)
    except BaseException:  # no half-built graph, no orphaned basis images
        remove(ob)
        raise
    ob.semm.shader_rig, ob.semm.live, ob.semm.shader_components = True, False, basis.size
    ob.semm.last_error = ""  # a hint to make it again is answered
    return basis


def check(ob) -> None:
    """Refuse a shader rig whose nodes or basis images are gone (deleted by hand, or by a copy sharing its
    material before copies got their own): its map would stay frozen with no word."""
    nts = [m.node_tree for m in face_materials(ob)]
    if not any(FIELDS_NODE in nt.nodes for nt in nts) or any(
            n.image is None for nt in nts for n in nt.nodes if n.type == "TEX_IMAGE" and n.name.startswith(SHADER)):
        raise RigError(f"{ob.name}'s shader-rig nodes or basis images were removed, so its map is frozen; "
                           "run Setup Wrinkle Rig again to rebuild its material")


def rig_materials(ob) -> list:
    """The face's materials that hold the rig's nodes, refused when a node the shader rig feeds from was deleted."""
    out = []
    for mat in face_materials(ob):
        nodes = mat.node_tree.nodes
        if any(n.name.startswith(MATERIAL_NODE_PREFIX) for n in nodes):
            for name in (CHANNELS, MATERIAL_NODE_PREFIX + frame_uv.FIELDS_UV_LABEL, FIELDS_NODE):
                if name == FIELDS_NODE and (name in nodes or any(o.is_linked for o in nodes[CHANNELS].outputs)):
                    continue  # the fields feed the composition, from the live image or from the shader rig
                if name not in nodes:
                    raise RigError(f"the node {name} of {mat.name} was deleted; run Setup Wrinkle Rig again to "
                                       "rebuild the material")
            out.append(mat)
    if not out:
        raise RigError(f"{ob.name}'s materials have no wrinkle nodes; run Setup Wrinkle Rig again")
    return out


def _follow_keys(ob, source_path: str, prop: str) -> None:
    """Copy the keyframes of `source_path` (`semm.age`, a region weight) to the custom property `prop`, so the
    shader rig ages and shapes its regions over a shot as the live rig does (its drivers read those
    properties; keys made later on `semm.age` or `semm.regions` need the rig made again)."""
    bag = channelbag(ob)
    source = bag.fcurves.find(source_path) if bag is not None else None
    if source is None:
        return
    path = f'["{prop}"]'
    if bag.fcurves.find(path) is not None:
        bag.fcurves.remove(bag.fcurves.find(path))
    copy = bag.fcurves.new(path)
    copy.keyframe_points.add(len(source.keyframe_points))
    for a, b in zip(source.keyframe_points, copy.keyframe_points):
        b.co, b.interpolation, b.easing = a.co, a.interpolation, a.easing
        b.handle_left_type, b.handle_right_type = a.handle_left_type, a.handle_right_type
        b.handle_left, b.handle_right = a.handle_left, a.handle_right
    copy.extrapolation = source.extrapolation
    copy.update()


def use_live_rig(ob) -> None:
    """Back to the live rig: the composition reads the fields image again, the handler writes it."""
    require_local(ob, "switch it to the live rig")
    require_own_mesh(ob, "switch it to the live rig")
    make_own(ob)
    remove(ob)
    ob.semm.shader_rig, ob.semm.live = False, True
    per_frame.write(ob)


def remove(ob) -> None:
    """Remove the face's shader-rig nodes, their drivers and its basis images, relinking the live fields (the
    flag stays: `use_live_rig`, a setup or a bake clear it)."""
    for mat in face_materials(ob):
        nt = mat.node_tree
        ours, channels = nt.nodes.get(FIELDS_NODE), nt.nodes.get(CHANNELS)
        if ours is not None and channels is not None:
            for link in [l for l in nt.links if l.from_node == ours]:
                nt.links.new(channels.outputs[list(ours.outputs).index(link.from_socket)], link.to_socket)
        if nt.animation_data is not None:
            for fc in [fc for fc in nt.animation_data.drivers if fc.data_path.startswith(f'nodes["{SHADER}')]:
                nt.animation_data.drivers.remove(fc)
        for node in [n for n in nt.nodes if n.name.startswith(SHADER)]:
            nt.nodes.remove(node)
    shader_regions.remove(ob)
    uid = owner_id(ob)
    for image in [im for im in bpy.data.images if im.get(IMAGE_TAG) in (uid, ob.name)]:  # name: older files
        release_image(ob, image)


def _images(ob, textures: list[np.ndarray], what: str) -> list[bpy.types.Image]:
    """`textures` (the basis', the region masks') as Non-Color, channel-packed images, each a half-float RGBA EXR
    packed in the .blend."""
    out, uid = [], owner_id(ob)
    with tempfile.TemporaryDirectory(prefix="semm_basis_") as tmp:
        for i, texture in enumerate(textures):
            name = f"SEMM {what} {ob.name} {i}"
            path = Path(tmp) / f"{i}.exr"
            write_exr_channels(path, {"RGBA": texture}, half=True)  # EXR row 0 is the image's top, as the frame's
            # A is a field like R, G, B: never multiplied into them
            image = packed_image(name, path.read_bytes(), len(texture), ".exr", alpha_mode="CHANNEL_PACKED")
            image[IMAGE_TAG] = uid
            out.append(image)
    return out


def _build(ob, nt, basis: FaceBasis, images, inputs, cubic: bool, years: bool = True) -> None:
    """The nodes in `nt`: textures -> per component a (S, P, D) vector; Value nodes x (driven) -> a = M x three
    components a node; fields = mean + sum_k a_k C_k into the composition's field sockets. A per-input basis'
    Value nodes are a_k = scale_k * x_k themselves (the scale in the driver), summed over the driven inputs
    only: 5 nodes an input instead of 52 x 52 / 3 mixing nodes (which took 20 s to build). Without `years` the
    age's part is left out (`shader_regions` adds it, weighted apart). An atlas' tiles (`FaceBasis.tiles`) are
    read at the fields' UVs clamped and moved to them (`tile_uv`)."""
    n = frame_uv.Nodes(nt, SHADER)
    uv, clamped = nt.nodes[MATERIAL_NODE_PREFIX + frame_uv.FIELDS_UV_LABEL].outputs[0], []

    def textures(chosen, at):
        """The planes (R, G, B, A) of each chosen (key, image, tile), read at the fields' UVs: a whole image
        (tile None), or its tile [row, column] of an atlas, at the UVs clamped to UV_RANGE and moved there."""
        out = {}
        for row, (key, image, tile) in enumerate(chosen):
            name, coords = f"basis {key[0]}", uv
            if tile is not None:
                if not clamped:
                    low = n.vector_math("uv low", "MAXIMUM", uv, (UV_RANGE[0],) * 2 + (0.0,), at=(at - 600, 0))
                    clamped.append(n.vector_math("uv clamped", "MINIMUM", low, (UV_RANGE[1],) * 2 + (0.0,),
                                                 at=(at - 400, 0)))
                scale, offset = tile_uv(tile, basis.tiles)
                name += f" tile {tile[0]} {tile[1]}"
                coords = n.vector_math(f"{name} uv", "MULTIPLY_ADD", clamped[0], (scale, scale, 0.0),
                                       (*offset, 0.0), at=(at - 200, -200 * row))
            tex = n.new("ShaderNodeTexImage", name, (at, -200 * row), image=image,
                       interpolation="Cubic" if cubic else "Linear", extension="EXTEND")
            nt.links.new(coords, tex.inputs["Vector"])
            split = n.new("ShaderNodeSeparateColor", f"{name} channels", (at + 200, -200 * row))
            nt.links.new(tex.outputs["Color"], split.inputs["Color"])
            out[key] = [*split.outputs[:3], tex.outputs["Alpha"]]
        return out

    xs = [(i, shader_regions.weight_expression(f, [f"k{j}" for j in range(len(keys))]), keys, f"x {i}")
          for i, f, keys in inputs]
    if years:
        xs.append((-1, f"age-{basis.age!r}", [], "years"))
    if basis.per_input:
        xs = [(i, f"{basis.mixing[i, i]!r}*({expr})", keys, label) for i, expr, keys, label in xs]
    values = []
    for row, (index, expression, keys, label) in enumerate(xs):
        value = n.new("ShaderNodeValue", label, (-3400, 400 + 60 * row))
        values.append((value.outputs[0], index))
    a = dict(zip((i % basis.size for _, i in values), (v for v, _ in values))) if basis.per_input else {}
    for g in range(0, 0 if basis.per_input else basis.size, 3):  # (a_g, a_g+1, a_g+2) = sum_i x_i * M[g:g+3, i]
        acc = None
        for row, (x, index) in enumerate(values):
            column = np.zeros(3)
            rows = basis.mixing[g:g + 3, index]
            column[:len(rows)] = rows
            acc = n.vector_math(f"mix {g} {row}", "MULTIPLY_ADD", x, tuple(column), acc or (0.0, 0.0, 0.0),
                                at=(-3000 + 150 * row, 400 + 60 * g))
        if acc is None:  # no channel is mapped (and the age apart)
            continue
        split = n.new("ShaderNodeSeparateXYZ", f"weights {g}", (-3000 + 150 * len(values), 400 + 60 * g))
        nt.links.new(acc, split.inputs[0])
        a.update(zip(range(g, basis.size), split.outputs))
    place = lambda p: (p["texture"], *p.get("tile", ()))  # noqa: E731  (a tile of the basis' textures)
    chosen = sorted({place(p) for p in basis.packing if p["component"] in a or p["component"] == "mean"})
    planes = textures([(t, images[t[0]], t[1:] or None) for t in chosen], -3800)
    held = {(p["component"], p["field"]): planes[place(p)]["RGBA".index(p["channel"])]
            for p in basis.packing if place(p) in planes}
    total = n.new("ShaderNodeCombineXYZ", "mean" if basis.mean.any() else "zero", (-2900, 200))
    if basis.mean.any():
        for f, socket in zip(FIELDS, total.inputs):
            nt.links.new(held[("mean", f)], socket)
    total = total.outputs[0]
    for row, (k, weight) in enumerate(a.items()):
        comp = n.new("ShaderNodeCombineXYZ", f"component {k}", (-2900, -100 * row))
        for f, socket in zip(FIELDS, comp.inputs):
            nt.links.new(held[(k, f)], socket)
        total = n.vector_math(f"sum {k}", "MULTIPLY_ADD", comp.outputs[0], weight, total, at=(-2700, -100 * row))
    fields = n.new("ShaderNodeSeparateXYZ", "fields", (-1100, -600))
    nt.links.new(total, fields.inputs[0])
    channels = nt.nodes[CHANNELS]
    for link in [l for l in nt.links if l.from_node == channels]:
        nt.links.new(fields.outputs[list(channels.outputs).index(link.from_socket)], link.to_socket)
    for (socket, index), (_, expression, keys, _) in zip(values, xs):  # the drivers last, once the nodes are in
        scripted_driver(socket, "default_value", expression, [
            (f"k{j}", "KEY", ob.data.shape_keys, key_path(key) + ".value") for j, key in enumerate(keys)] + (
            [("age", "OBJECT", ob, f'["{AGE_PROPERTY}"]')] if index < 0 else []))
