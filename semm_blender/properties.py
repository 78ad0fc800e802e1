"""The rig's settings, stored on the object as `object.semm` (so they save with the .blend and animate)."""

from __future__ import annotations

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty,
                       StringProperty)

from semm_model.maps.detail_maps import MM_PER_MODEL_UNIT
from semm_model import region_strengths
from semm_model.errors import SEMMError

from . import deformation, identity_store, material, per_frame, rig, rig_settings, shader_regions
from .blender_data import RigError


def strength(s: "SEMMSettings") -> float:
    """Mesh units of displacement per model unit (`rig_settings.displacement_scale`); 0 while Depth is not a number."""
    try:
        return rig_settings.displacement_scale(s.id_data)
    except SEMMError:
        return 0.0


def _depth_changed(s, context) -> None:
    try:
        material.apply_strength(s.id_data)
    except SEMMError as exc:  # a NaN set by a script: said on the panel, not as a traceback
        s.last_error = str(exc)


def _features_changed(s, context) -> None:
    rig.features_changed(s.id_data)


def _code_changed(s, context) -> None:
    s.identity_digest = identity_store.digest_of(s.identity_code)


def _source_changed(s, context) -> None:
    """The channels' source changed: the strain setup is made again (or dropped) and a live rig writes its frame;
    a shader rig's drivers read shape keys, so it says it cannot follow the mesh's strain."""
    ob = s.id_data
    deformation.forget(ob)
    if not s.is_rig:
        return
    try:
        if s.shader_rig and s.source == "DEFORMATION":
            raise RigError(f"{ob.name} is a shader rig, whose drivers read shape keys; switch to the live rig "
                           "(Live rig) for channels from the deformation")
        if s.source == "DEFORMATION":
            deformation.prepare(ob)
        if s.live and not s.shader_rig:
            per_frame.write(ob)
        s.last_error = ""
    except SEMMError as exc:  # said on the panel, not as a traceback
        s.last_error = str(exc)


def _detail_size_changed(s, context) -> None:
    try:
        rig.detail_size_changed(s.id_data)
    except SEMMError as exc:  # said on the panel, not as a traceback
        s.last_error = str(exc)


class SEMMChannel(bpy.types.PropertyGroup):
    """One of the 51 expression channels: which shape keys drive it, and a gain."""

    index: IntProperty(name="Channel", min=0, max=50)
    shape_keys: StringProperty(name="Shape keys", description="Comma-separated shape keys, averaged (a comma or "
                                                          "backslash in a key's name: type \\, or \\\\)")
    gain: FloatProperty(name="Gain", default=1.0, min=0.0, max=rig_settings.GAIN_MAX, soft_max=2.0,
                        description="Multiplies the key value (captures are often over- or under-driven)")


def _regions_changed(group, context) -> None:
    """A region weight moved in the panel: a live rig writes its frame now (playback and keys need nothing:
    the frame handler reads them); a shader rig's custom properties take them (its drivers read those)."""
    ob = group.id_data
    if ob.semm.is_rig and ob.semm.shader_rig:  # its drivers read the weights from custom properties
        try:
            ob.semm.last_error = shader_regions.apply_settings(ob)
        except SEMMError as exc:
            ob.semm.last_error = str(exc)
    elif ob.semm.is_rig and ob.semm.live:
        try:
            per_frame.write(ob)
        except SEMMError as exc:  # said on the panel, not as a traceback
            ob.semm.last_error = str(exc)


class SEMMRegion(bpy.types.PropertyGroup):
    """One region's weights on the change (`region_strengths.RegionStrengths`): a strength and a power curve."""

    strength: FloatProperty(name="Strength", default=1.0, min=0.0, max=region_strengths.STRENGTH_MAX,
                            update=_regions_changed,
                            description="How strongly this region's wrinkles change: 0 none, 1 as the model makes "
                                        "them, 2 double (the face at rest stays)")
    curve: FloatProperty(name="Curve", default=1.0, min=region_strengths.CURVE_MIN, max=region_strengths.CURVE_MAX,
                         update=_regions_changed,
                         description="A power on the region's activation: above 1 its wrinkles come in late, "
                                     "below 1 early; 1 as the channels drive them")


def _region_pointers() -> dict:
    """One PointerProperty per region of `region_strengths.REGIONS`, named as it (e.g. `regions.forehead`)."""
    return {name: PointerProperty(type=SEMMRegion, name=name.replace("_", " ").capitalize())
            for name in region_strengths.REGIONS}


SEMMRegions = type("SEMMRegions", (bpy.types.PropertyGroup,), {
    "__doc__": "The change's weights by region: an overall strength and one `SEMMRegion` per region.",
    "__annotations__": {
        "strength": FloatProperty(name="Overall strength", default=1.0, min=0.0, max=region_strengths.STRENGTH_MAX,
                                  update=_regions_changed,
                                  description="Multiplies every region's change (0-2); the face at rest stays"),
        "show": BoolProperty(name="Region strength", default=False, description="Show the per-region weights"),
        **_region_pointers()}})


class SEMMSettings(bpy.types.PropertyGroup):
    is_rig: BoolProperty(name="Rigged", default=False, options={"HIDDEN"})
    live: BoolProperty(name="Live", default=True, description="Update the wrinkle map on every frame change")
    shader_rig: BoolProperty(name="Shader rig", default=False, options={"HIDDEN"},
                             description="The material computes the fields from the face's basis (nodes and "
                                         "drivers); the frame handler skips the face")
    shader_components: IntProperty(name="Components", default=8, min=1, max=52, options={"HIDDEN"},
                                   description="The shader rig's basis size (kept to remake it)")
    source: EnumProperty(name="Channels from", default="SHAPE_KEYS", update=_source_changed, items=[
        ("SHAPE_KEYS", "Shape keys", "The channel table's shape keys, by name"),
        ("DEFORMATION", "Deformation", "The evaluated mesh's strain, whatever drives it (bones, shape keys of any "
                                       "name, modifiers, a Mesh Sequence Cache): the channels are inferred")],
                          description="Where the 51 expression channels come from each frame")
    age: FloatProperty(name="Age", default=30.0, min=0.0, max=120.0, soft_min=16.0, soft_max=80.0,
                       description="Age in years; keyframe it to age the face over a shot")
    depth_mm: FloatProperty(name="Depth", default=MM_PER_MODEL_UNIT, min=0.0, max=100.0, soft_max=10.0,
                            precision=2, update=_depth_changed,
                            description="Millimetres of displacement per model unit (a deep wrinkle is about 0.2 "
                                        "units), the same on any head whatever its units or scale. The material "
                                        "displaces and bumps (Displacement and Bump); true displacement moves "
                                        "vertices, so add a Subdivision Surface modifier (Adaptive in Cycles)")
    features: FloatProperty(name="Feature outlines", default=0.0, min=0.0, max=1.0, update=_features_changed,
                            description="Outlines of the lids, lips and nostrils and their changes, as FaceScape's "
                                        "scans show them (residue of its smooth base mesh): 1 on FaceScape's "
                                        "topology, 0 for a mesh that models its own features")
    units_per_mm: FloatProperty(name="Mesh units per mm", default=0.0, min=0.0, options={"HIDDEN"},
                                description="The face's size measured at setup between its eye corners (0: unknown)")
    strength: FloatProperty(name="Strength", get=strength, precision=6,
                            description="Mesh units of displacement per model unit (from Depth and the face's size)")
    identity_source: EnumProperty(name="Identity", default="GENERATED", items=[
        ("GENERATED", "Generated", "A procedural identity from an age and a seed"),
        ("FILE", "Map file", "A displacement map in the canonical frame (16-bit PNG or EXR)")])
    identity_file: StringProperty(name="Map file", subtype="FILE_PATH",
                                  options={"PATH_SUPPORTS_BLEND_RELATIVE"})
    identity_seed: IntProperty(name="Seed", default=0, min=0)
    identity_age: FloatProperty(name="Identity age", default=30.0, min=16.0, max=90.0,
                                description="Age of the generated identity when it is encoded")
    identity_code: StringProperty(name="Identity code", options={"HIDDEN"}, update=_code_changed,
                                  description="The encoded identity (base64), saved so files reopen without encoding")
    identity_digest: StringProperty(options={"HIDDEN"},
                                    description="A digest of the identity code, kept by its setter (read per frame)")
    identity_lines: StringProperty(name="Identity lines", options={"HIDDEN"},
                                   description="The sketched line map (packed bits, base64); empty: the source's own")
    identity_code_previous: StringProperty(options={"HIDDEN"}, description="The identity code before the last edit")
    identity_lines_previous: StringProperty(options={"HIDDEN"}, description="The line map before the last edit")
    sketch_object: PointerProperty(name="Sketch", type=bpy.types.Object,
                                   description="The Grease Pencil object whose strokes edit this face's wrinkle lines")
    detail_size: EnumProperty(name="Detail size", default=rig_settings.GENERATED_DETAIL_SIZE, update=_detail_size_changed,
                              items=[(n, f"{n} x {n}", f"The face's own detail at {n} x {n} pixels") for n in rig_settings.DETAIL_SIZES],
                              description="Resolution of the face's own detail (its identity image, packed in the "
                                          ".blend): pores and crisp lines at 1024 and above; the change stays 256")
    identity_image: PointerProperty(name="Identity image", type=bpy.types.Image,
                                    description="The face's static detail at its detail size (R map, G line weight)")
    image: PointerProperty(name="Detail image", type=bpy.types.Image,
                           description="The change's three fields (RGB), written on every frame change")
    channels: CollectionProperty(type=SEMMChannel)
    regions: PointerProperty(type=SEMMRegions, name="Regions",
                             description="The change's strength by region (forehead, crow's feet, ...), keyframable")
    last_error: StringProperty(name="Last error", options={"HIDDEN"})
    uid: StringProperty(options={"HIDDEN"}, description="The rig's own id, which tags what it owns (`blender_data.owner_id`)")
    uid_session: StringProperty(options={"HIDDEN"}, description="The session id of the object holding `uid`")


CLASSES = (SEMMChannel, SEMMRegion, SEMMRegions, SEMMSettings)


def register() -> None:
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Object.semm = PointerProperty(type=SEMMSettings)


def unregister() -> None:
    del bpy.types.Object.semm
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
