"""The shader rig: a face's wrinkles from its basis (`face_basis.FaceBasis`) in nodes and drivers, no Python.

The live material's composition stays; its three field sockets are fed from `SHADER + "fields"`, which sums
mean + sum_k a_k C_k from the basis' half-float textures (packed EXRs). a = M x is done in vector math nodes,
three components a node (x_i times M's column, added up), x from one Value node per mapped channel, driven by a
simple expression over its shape keys (`clamp(gain*(k0+k1)/2, 0, 1)`), and one for years (`age - ref`): the
Blender driver evaluator runs them without Python, so the saved .blend renders where SEMM is not installed.
Gains are baked into the expressions (change one: make the shader rig again); age is read from the object's
own custom property `AGE_PROPERTY` (set from the rig's age; `semm.age` is SEMM's, which a Blender without it
cannot read: a driver would take it as 0); the age's keyframes are copied to it when the shader rig is made.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import bpy
import numpy as np

from semm_model.maps.detail_maps import MAP_SIZE
from semm_model.face_basis import FIELDS, N_INPUTS, FaceBasis
from semm_model.io.map_files import write_exr_channels

from . import frame_uv, per_frame, session
from .blender_data import (RigError, face_materials, key_path, owner_id, packed_image, release_image, require_local,
                           require_own_mesh)
from .identity_store import detailed_code
from .material import MATERIAL_NODE_PREFIX, make_own
from .rig_settings import detail_size, mapping, setting, shape_key_values

SHADER = MATERIAL_NODE_PREFIX + "Shader "  # every shader-rig node's name starts with it
FIELDS_NODE = SHADER + "fields"  # a Separate XYZ whose X, Y, Z are S, P, D
CHANNELS = MATERIAL_NODE_PREFIX + "Detail channels"  # the live composition's fields (a Separate Color)
AGE_PROPERTY = "semm_age"  # the object's custom property the years driver reads
IMAGE_TAG = "semm_shader_rig"  # a basis image's custom property: the face it belongs to (`owner_id`)


def channel_expressions(ob) -> list[tuple[int, str, list[str]]]:
    """(channel index, simple driver expression, shape keys k0, k1.. it reads) per channel a present shape key
    drives: `expression_from_keys` in driver form (missing keys count 0, the mean over the mapped ones)."""
    present = set(shape_key_values(ob))
    out = []
    for src in mapping(ob):
        keys = [k for k in src.keys if k in present]
        if keys:
            total = "+".join(f"k{i}" for i in range(len(keys)))
            out.append((src.index, f"clamp({src.gain / len(src.keys)!r}*({total}),0,1)", keys))
    return out


def use_shader_rig(ob, components: int = 8) -> FaceBasis:
    """Make `ob`'s material compute its fields from its basis of `components` (1..52) in nodes and drivers, and
    stop its frame handler; returns the basis."""
    require_local(ob, "make it a shader rig")
    require_own_mesh(ob, "make it a shader rig")
    make_own(ob)
    materials = rig_materials(ob)
    code = detailed_code(ob)
    basis = FaceBasis.from_code(session.model(), code, components=components, features=setting(ob, "features"),
                                per_input=components == N_INPUTS)  # all 52: each input's own maps, no mixing nodes
    remove(ob)
    ob[AGE_PROPERTY] = setting(ob, "age")
    _follow_age(ob)
    ob.update_tag()  # a new custom property reaches the evaluated object (which drivers read) only when tagged
    inputs = channel_expressions(ob)
    cubic = detail_size(ob) != MAP_SIZE  # as the live Detail texture: up() is the cubic B-spline
    try:
        images = _images(ob, basis)
        for mat in materials:
            _build(ob, mat.node_tree, basis, images, inputs, cubic)
    except BaseException:  # no half-built graph, no orphaned basis images
        remove(ob)
        raise
    ob.semm.shader_rig, ob.semm.live, ob.semm.shader_components = True, False, basis.size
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


def _follow_age(ob) -> None:
    """Copy the age's keyframes (`semm.age`) to AGE_PROPERTY, so the shader rig ages over a shot as the live
    rig does (the years driver reads that property; keys made later on `semm.age` need the rig made again)."""
    from bpy_extras import anim_utils
    ad = ob.animation_data
    bag = anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot) if ad and ad.action else None
    source = bag.fcurves.find("semm.age") if bag is not None else None
    if source is None:
        return
    path = f'["{AGE_PROPERTY}"]'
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
    uid = owner_id(ob)
    for image in [im for im in bpy.data.images if im.get(IMAGE_TAG) in (uid, ob.name)]:  # name: older files
        release_image(ob, image)


def _images(ob, basis: FaceBasis) -> list[bpy.types.Image]:
    """The basis' textures as Non-Color, channel-packed images, each a half-float RGBA EXR packed in the .blend."""
    out, uid = [], owner_id(ob)
    with tempfile.TemporaryDirectory(prefix="semm_basis_") as tmp:
        for i, texture in enumerate(basis.textures()):
            name = f"SEMM basis {ob.name} {i}"
            path = Path(tmp) / f"{i}.exr"
            write_exr_channels(path, {"RGBA": texture}, half=True)  # EXR row 0 is the image's top, as the frame's
            # A is a field like R, G, B: never multiplied into them
            image = packed_image(name, path.read_bytes(), MAP_SIZE, ".exr", alpha_mode="CHANNEL_PACKED")
            image[IMAGE_TAG] = uid
            out.append(image)
    return out


def _build(ob, nt, basis: FaceBasis, images, inputs, cubic: bool) -> None:
    """The nodes in `nt`: textures -> per component a (S, P, D) vector; Value nodes x (driven) -> a = M x three
    components a node; fields = mean + sum_k a_k C_k into the composition's field sockets. A per-input basis'
    Value nodes are a_k = scale_k * x_k themselves (the scale in the driver), summed over the driven inputs
    only: 5 nodes an input instead of 52 x 52 / 3 mixing nodes (which took 20 s to build)."""
    def node(kind, label, at, **props):
        n = nt.nodes.new(kind)
        n.name = n.label = SHADER + label
        n.location = at
        for key, value in props.items():
            setattr(n, key, value)
        return n

    def vmath(label, operation, a, b, c, at):
        n = node("ShaderNodeVectorMath", label, at, operation=operation)
        for socket, value in zip(n.inputs, (a, b, c)):
            if isinstance(value, bpy.types.NodeSocket):
                nt.links.new(value, socket)
            elif value is not None:
                socket.default_value = value
        return n.outputs[0]

    xs = [(i, expr, keys, f"x {i}") for i, expr, keys in inputs] + [(-1, f"age-{basis.age!r}", [], "years")]
    if basis.per_input:
        xs = [(i, f"{basis.mixing[i, i]!r}*({expr})", keys, label) for i, expr, keys, label in xs]
    values = []
    for row, (index, expression, keys, label) in enumerate(xs):
        value = node("ShaderNodeValue", label, (-3400, 400 + 60 * row))
        values.append((value.outputs[0], index))
    a = dict(zip((i % basis.size for _, i in values), (v for v, _ in values))) if basis.per_input else {}
    for g in range(0, 0 if basis.per_input else basis.size, 3):  # (a_g, a_g+1, a_g+2) = sum_i x_i * M[g:g+3, i]
        acc = None
        for row, (x, index) in enumerate(values):
            column = np.zeros(3)
            rows = basis.mixing[g:g + 3, index]
            column[:len(rows)] = rows
            acc = vmath(f"mix {g} {row}", "MULTIPLY_ADD", x, tuple(column), acc or (0.0, 0.0, 0.0),
                        (-3000 + 150 * row, 400 + 60 * g))
        split = node("ShaderNodeSeparateXYZ", f"weights {g}", (-3000 + 150 * len(values), 400 + 60 * g))
        nt.links.new(acc, split.inputs[0])
        a.update(zip(range(g, basis.size), split.outputs))
    uv = nt.nodes[MATERIAL_NODE_PREFIX + frame_uv.FIELDS_UV_LABEL].outputs[0]  # the fields' own coordinates
    planes = {}
    for i in sorted({p["texture"] for p in basis.packing if p["component"] in a or p["component"] == "mean"}):
        tex = node("ShaderNodeTexImage", f"basis {i}", (-3400, -200 * i), image=images[i],
                   interpolation="Cubic" if cubic else "Linear", extension="EXTEND")
        nt.links.new(uv, tex.inputs["Vector"])
        split = node("ShaderNodeSeparateColor", f"basis {i} channels", (-3200, -200 * i))
        nt.links.new(tex.outputs["Color"], split.inputs["Color"])
        planes[i] = [*split.outputs[:3], tex.outputs["Alpha"]]
    held = {(p["component"], p["field"]): planes[p["texture"]]["RGBA".index(p["channel"])]
            for p in basis.packing if p["texture"] in planes}
    total = tuple(0.0 for _ in FIELDS)
    if basis.mean.any():
        mean = node("ShaderNodeCombineXYZ", "mean", (-2900, 0))
        for f, socket in zip(FIELDS, mean.inputs):
            nt.links.new(held[("mean", f)], socket)
        total = mean.outputs[0]
    for k in a:
        comp = node("ShaderNodeCombineXYZ", f"component {k}", (-2900, -100 * k))
        for f, socket in zip(FIELDS, comp.inputs):
            nt.links.new(held[(k, f)], socket)
        total = vmath(f"sum {k}", "MULTIPLY_ADD", comp.outputs[0], a[k], total, (-2700, -100 * k))
    fields = node("ShaderNodeSeparateXYZ", "fields", (-1100, -600))
    nt.links.new(total, fields.inputs[0])
    channels = nt.nodes[CHANNELS]
    for link in [l for l in nt.links if l.from_node == channels]:
        nt.links.new(fields.outputs[list(channels.outputs).index(link.from_socket)], link.to_socket)
    for (socket, index), (_, expression, keys, _) in zip(values, xs):  # the drivers last, once the nodes are in
        drv = socket.driver_add("default_value").driver
        drv.type = "SCRIPTED"
        for j, key in enumerate(keys):
            _variable(drv, f"k{j}", "KEY", ob.data.shape_keys, key_path(key) + ".value")
        if index < 0:
            _variable(drv, "age", "OBJECT", ob, f'["{AGE_PROPERTY}"]')
        drv.expression = expression


def _variable(drv, name: str, id_type: str, target, path: str) -> None:
    v = drv.variables.new()
    v.name, v.type = name, "SINGLE_PROP"
    v.targets[0].id_type, v.targets[0].id, v.targets[0].data_path = id_type, target, path
