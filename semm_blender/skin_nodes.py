"""Skin micro relief in nodes over the whole head: pores and the fine furrow network where the SEMM map does not
reach (scalp, ears, temples, neck), so no region boundary shows; the SEMM map's own micro detail takes over
where it is present (`frame_uv.fade` mixes the two).

A seamless tile of the skin (`semm_model.maps.skin_micro.skin_tile`: its densities and depths, which that module
cites) read by box projection in object space, so no UV layout or seam is needed: three texture reads, a
fraction of the cost of procedural cellular noise.
"""

from __future__ import annotations

from semm_model.maps.skin_micro import TILE_MM

BOX_BLEND = 0.3  # the box projection's blend between faces: no seam where the surface turns


def micro_height(n, tile_image, units_per_mm: float, at=(-700, -1000)):
    """A height socket (model units) of the skin tile `tile_image` (a half-float EXR of `skin_tile`) laid over
    a face of `units_per_mm` mesh units per millimetre (`n`: a `frame_uv.Nodes`)."""
    x, y = at
    coords = n.new("ShaderNodeTexCoord", "Skin coordinates", (x, y))
    scale = n.new("ShaderNodeVectorMath", "Skin scale", (x + 200, y), operation="SCALE")
    n.nt.links.new(coords.outputs["Object"], scale.inputs[0])
    scale.inputs["Scale"].default_value = 1.0 / (TILE_MM * units_per_mm)  # tiles per mesh unit
    tex = n.new("ShaderNodeTexImage", "Skin tile", (x + 400, y), image=tile_image, interpolation="Linear",
                extension="REPEAT", projection="BOX", projection_blend=BOX_BLEND)
    n.nt.links.new(scale.outputs["Vector"], tex.inputs["Vector"])
    split = n.new("ShaderNodeSeparateColor", "Skin tile channels", (x + 650, y))
    n.nt.links.new(tex.outputs["Color"], split.inputs["Color"])
    return split.outputs[0]
