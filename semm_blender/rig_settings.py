"""The rig's settings as the rig uses them: clamped to their limits, refused when not a number.

An F-curve key or a script can set anything; every reader of a rig's numbers (the frame, the shader rig, a
bake) goes through these, so the panel, the handler and the drivers agree.
"""

from __future__ import annotations

import math

import bpy

from semm_model.face.channel_mapping import ChannelSource, split_keys
from semm_model.region_strengths import REGIONS, RegionStrengths

from .blender_data import RigError


GAIN_MAX = 4.0  # a channel's gain, as the panel allows
METRES = 0.001  # mesh units per millimetre assumed for a rig whose face was never measured (older files)
DETAIL_SIZES = ("256", "512", "1024", "2048", "4096")
GENERATED_DETAIL_SIZE = "1024"  # a generated face's default: pores show on a close-up, 2 MB in the .blend


def detail_size(ob: bpy.types.Object) -> int:
    """The side of the face's static identity image: its detail size setting."""
    return int(ob.semm.detail_size)


def mapping(ob: bpy.types.Object) -> list[ChannelSource]:
    """The rig's channel table: each channel's shape keys and its gain, clamped as the panel clamps (0 to
    GAIN_MAX), refused when an F-curve key or a script made it NaN."""
    out, names = [], ob.data.shape_keys.key_blocks if ob.data.shape_keys else {}
    for c in ob.semm.channels:
        if not math.isfinite(c.gain):
            raise RigError(f"{ob.name}'s gain of channel {c.name} is {c.gain} (set by an F-curve key or a script); "
                           f"key a number between 0 and {GAIN_MAX:g}")
        text = c.shape_keys  # a text from before the escaping that names one key whole ("mouth,Smile") is it
        keys = (text,) if "\\" not in text and "," in text and text in names else split_keys(text)
        out.append(ChannelSource(c.index, keys, min(max(c.gain, 0.0), GAIN_MAX)))
    return out


def shape_key_values(ob: bpy.types.Object) -> dict[str, float]:
    keys = ob.data.shape_keys
    return {kb.name: kb.value for kb in keys.key_blocks[1:]} if keys else {}


def setting(ob: bpy.types.Object, name: str) -> float:
    """A number setting of the rig as the rig uses it: clamped to its property's limits, as the panel clamps
    (an F-curve key or a script can set anything), and refused when it is not a number."""
    value, prop = getattr(ob.semm, name), ob.semm.bl_rna.properties[name]
    if not math.isfinite(value):
        raise RigError(f"{ob.name}'s {prop.name} is {value} (set by an F-curve key or a script); key a number "
                       f"between {prop.hard_min:g} and {prop.hard_max:g}")
    return min(max(value, prop.hard_min), prop.hard_max)


def displacement_scale(ob: bpy.types.Object) -> float:
    """Mesh units of displacement per model unit: Depth times the face's measured mesh units per millimetre."""
    return setting(ob, "depth_mm") * (ob.semm.units_per_mm or METRES)


def _clamped(owner, name: str, what: str) -> float:
    """`owner`'s number property `name` clamped to its limits, refused (naming `what`) when not a number."""
    value, prop = getattr(owner, name), owner.bl_rna.properties[name]
    if not math.isfinite(value):
        raise RigError(f"{what} is {value} (set by an F-curve key or a script); key a number between "
                       f"{prop.hard_min:g} and {prop.hard_max:g}")
    return min(max(value, prop.hard_min), prop.hard_max)


def region_strengths(ob: bpy.types.Object) -> RegionStrengths:
    """The rig's per-region weights on the change (`object.semm.regions`), clamped as the panel clamps."""
    r = ob.semm.regions
    return RegionStrengths(
        _clamped(r, "strength", f"{ob.name}'s overall strength"),
        {n: _clamped(getattr(r, n), "strength", f"{ob.name}'s {n} strength") for n in REGIONS},
        {n: _clamped(getattr(r, n), "curve", f"{ob.name}'s {n} curve") for n in REGIONS})
