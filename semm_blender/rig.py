"""Rig setup over bpy: make a mesh a wrinkle rig, add its expression keys, and `refresh` it after a change.

The material composes the frame (`change_model.compose`) from two images: the face's static identity at
its detail size (`identity_store`; R its map, G its line weight at that size; a 16-bit PNG packed in the
.blend, made once) and the change's three smooth 256 x 256 fields (`per_frame`), the one image a frame change
writes. `refresh` rebuilds what a settings change needs (the frame, a shader rig's basis); the frame handler
(`live.py`) only writes frames. Operators (`rig_ops.py`) are thin callers.
"""

from __future__ import annotations

import bpy

from semm_model.face.channel_mapping import auto_mapping, join_keys
from semm_model.maps.detail_maps import MAP_SIZE
from semm_model.errors import SEMMError

from . import deformation, identity_store, material, per_frame, shader_rig
from .blender_data import (UV_LAYER, RigError, blend_path, map_image, mesh_triangles, other_rigs, owner_id,
                           require_local, require_own_mesh)
from .rig_settings import GENERATED_DETAIL_SIZE


FACESCAPE_VERTICES = 11806  # FaceScape's front-face topology (its own UVs are the canonical frame)


def setup(ob: bpy.types.Object, notes: list | None = None) -> list[str]:
    """Make `ob` a wrinkle rig: image, material nodes, channel mapping, identity code. Returns warnings; `notes`
    gets a line per shared material the face was given its own copy of."""
    if ob is None or ob.type != "MESH":
        raise RigError("select a mesh object (the face) first")
    require_local(ob, "set it up as a wrinkle rig")
    require_own_mesh(ob, "set it up as a wrinkle rig")
    (notes if notes is not None else []).extend(material.make_own(ob))
    if ob.semm.shader_rig:  # set up again: live, as a new rig
        shader_rig.remove(ob)
        ob.semm.shader_rig = False
    me = ob.data
    if not me.uv_layers:
        raise RigError(f"{ob.name} has no UV map; the rig needs a '{UV_LAYER}' UV layer in the canonical frame: "
                       "make it from the face's landmarks (semm.make_semm_uv)")
    if UV_LAYER not in me.uv_layers:
        raise RigError(f"{ob.name} has no '{UV_LAYER}' UV layer mapping the face onto the canonical frame; "
                       "make it from the face's landmarks (semm.make_semm_uv) or use the template face")
    warnings = []
    names = [kb.name for kb in me.shape_keys.key_blocks[1:]] if me.shape_keys else []
    deforming = ob.semm.source == "DEFORMATION"
    if not names and not deforming:
        warnings.append(f"{ob.name} has no shape keys: the wrinkles follow age only until you add the 51 "
                        "expression keys (Add the 51 Expression Keys) and sculpt or key them")
    s = ob.semm
    owner_id(ob)  # the id that tags what the rig owns (a copy made later gets its own)
    s.channels.clear()
    for src in auto_mapping(names):
        c = s.channels.add()
        c.index, c.shape_keys, c.gain = src.index, join_keys(src.keys), src.gain
        c.name = src.name
    matched = sum(1 for c in s.channels if c.shape_keys)
    if names and matched == 0 and not deforming:
        warnings.append("no shape key name matched an expression channel; map them by hand in the panel, or set "
                        "Channels from to Deformation (the channels are then read from the mesh's strain)")
    # FaceScape's own topology shows its base-mesh residue (lid, lip, nostril outlines) as its scans do;
    # a mesh that models its own features would get them engraved
    s.features = 1.0 if len(me.vertices) == FACESCAPE_VERTICES else 0.0
    if not s.is_rig:  # set up again: the detail size chosen (and a scan's map written at) stays
        s.detail_size = default_detail_size(ob)
    try:
        s.units_per_mm = measure_face(ob)
    except SEMMError as exc:
        s.units_per_mm = 0.0
        warnings.append(f"{exc}; until then the wrinkle depth assumes a head modelled in metres")
    if s.image is None or any(o.semm.image == s.image for o in other_rigs(ob)):  # never another rig's image
        s.image = bpy.data.images.new(f"SEMM detail {ob.name}", MAP_SIZE, MAP_SIZE, alpha=True, float_buffer=True)
    s.image = map_image(s.image.name, float_buffer=True)
    material.build(ob, None, s.image)
    identity_store.encode_identity(ob)  # makes the identity image, which the material's Identity node then reads
    material.apply_strength(ob)
    if deforming:
        deformation.prepare(ob)
    s.is_rig = True
    per_frame.write(ob)
    return warnings


def refresh(ob: bpy.types.Object) -> None:
    """After a change of the rig's settings (identity, detail size, features, gains, keys): make its identity
    image where it is out of date, write its frame now and, on a shader rig, make its basis and drivers again
    (the frame handler only writes frames); a DEFORMATION rig's strain setup is made again (its rest shape or
    channel table may have changed)."""
    identity_store.sync_identity_image(ob)
    if ob.semm.source == "DEFORMATION":
        deformation.prepare(ob)
    per_frame.write(ob)
    if ob.semm.shader_rig:
        shader_rig.use_shader_rig(ob, ob.semm.shader_components)


def features_changed(ob: bpy.types.Object) -> None:
    """After the Feature outlines slider moved: a generated identity is rendered again at the new strength
    (its sketched lines kept), and the map updates."""
    s = ob.semm
    if not s.is_rig:
        return
    if s.identity_source == "GENERATED":
        identity_store.encode_identity(ob, lines=identity_store.sketched_lines(ob))
    refresh(ob)


def detail_size_changed(ob: bpy.types.Object) -> None:
    """After the Detail size setting changed: the identity image is made again at the new size (the code,
    which is 256, stays), and the map updates."""
    if ob.semm.is_rig:
        refresh(ob)


def add_expression_keys(ob: bpy.types.Object) -> int:
    """Add an empty shape key, named as its channel (ARKit), for each channel no key of the face drives, and map
    them on a rig: a head without shape keys previews expressions once they are sculpted or keyed. Returns how
    many were added."""
    from semm_model.vocabulary import CHANNELS
    if ob is None or ob.type != "MESH":
        raise RigError("select a mesh object (the face) first")
    require_local(ob, "add shape keys to it")
    if ob.data.shape_keys is None:
        ob.shape_key_add(name="Basis", from_mix=False)
    driven = {src.index for src in auto_mapping(kb.name for kb in ob.data.shape_keys.key_blocks[1:]) if src.keys}
    if ob.semm.is_rig:
        driven |= {c.index for c in ob.semm.channels if c.shape_keys}
    added = []
    for c in CHANNELS:
        if c.index not in driven:
            kb = ob.shape_key_add(name=c.arkit, from_mix=False)
            kb.value = 0.0  # a new key starts at 1: 51 at once would show every expression at full strength
            added.append(kb.name)
    if ob.semm.is_rig:
        found = {src.index: src.keys for src in auto_mapping(added)}
        for c in ob.semm.channels:
            if not c.shape_keys and found.get(c.index):
                c.shape_keys = join_keys(found[c.index])
        refresh(ob)  # a shader rig's drivers are made again for the new keys
    return len(added)


def default_detail_size(ob: bpy.types.Object) -> str:
    """A face's detail size at setup: a map file's own size (a scan's), else GENERATED_DETAIL_SIZE."""
    from semm_model.identity import IdentityMaps
    s = ob.semm
    if s.identity_source == "FILE" and s.identity_file:
        return str(IdentityMaps.from_file(blend_path(s.identity_file, "an identity map file (16-bit PNG or EXR)")).size)
    return GENERATED_DETAIL_SIZE


def measure_face(ob: bpy.types.Object) -> float:
    """The face's mesh units per millimetre, from where its SEMM layout puts the eye corners (see
    `canonical_frame.units_per_mm`)."""
    from semm_model.face.canonical_frame import units_per_mm
    co, tv, corner_uv = mesh_triangles(ob.data)
    return units_per_mm(corner_uv, co[tv])
