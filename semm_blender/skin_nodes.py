"""Skin micro relief in nodes over the whole head: pores and the fine furrow network where the SEMM map does not
reach (scalp, ears, temples, neck), so no region boundary shows; the SEMM map's own micro detail takes over
where it is present (`frame_uv.fade` mixes the two).

Cellular noise in object space (Voronoi, 3-D, so no UV layout or seam is needed): a pit at each cell's
centre (a follicle opening), a furrow along the cell edges (the primary lines cross where follicles open).
Densities and depths are `semm_model.skin_micro`'s, which cites the measurements; the layer is drawn at that
module's display strength (`identity.MICRO_STRENGTH`), as the generated identities' micro detail is.
"""

from __future__ import annotations

import math

from semm_model import skin_micro as M
from semm_model.detail_maps import MM_PER_MODEL_UNIT
from semm_model.identity import MICRO_STRENGTH

PORES_PER_CM2 = M.PORES_PER_CM2["other"]  # temples, jaw, scalp and neck: the face's lower reading
PORE_RADIUS = 0.18  # a pit's 1/e radius in cell spacings: a 0.12-0.14 mm opening (skin_micro's medians)
FURROW_HALF_WIDTH = 0.1  # a furrow's 1/e half width in cell spacings: about skin_micro's 0.1 mm at half depth
PORE_DEPTH_MM = 0.03  # a typical small opening's depth (skin_micro: depth grows with the opening's area)


def spacing_mm() -> float:
    """The mean distance between neighbouring follicles, mm: one per cell at PORES_PER_CM2."""
    return math.sqrt(100.0 / PORES_PER_CM2)


def micro_height(n, units_per_mm: float, age: float, at=(-700, -1000)):
    """A height socket (model units, <= 0) of pores and furrows at `age` for a face of `units_per_mm` mesh
    units per millimetre (`n`: a `frame_uv.Nodes`)."""
    x, y = at
    coords = n.new("ShaderNodeTexCoord", "Skin coordinates", (x, y))
    cells = n.new("ShaderNodeTexVoronoi", "Skin follicles", (x + 200, y), voronoi_dimensions="3D",
                  feature="F1", distance="EUCLIDEAN")
    edges = n.new("ShaderNodeTexVoronoi", "Skin furrows", (x + 200, y - 250), voronoi_dimensions="3D",
                  feature="DISTANCE_TO_EDGE")
    scale = 1.0 / (spacing_mm() * units_per_mm)  # cells per mesh unit
    for tex in (cells, edges):
        n.nt.links.new(coords.outputs["Object"], tex.inputs["Vector"])
        tex.inputs["Scale"].default_value = scale
        tex.inputs["Randomness"].default_value = 0.9
    furrow_mm = M.FURROW_DEPTH_MM + M.FURROW_DEEPENING_MM_PER_YEAR * max(age - 40.0, 0.0)  # Corcuff 1983
    unit = MICRO_STRENGTH / MM_PER_MODEL_UNIT

    def pit(label, distance, radius, depth_mm, dy):  # -depth * exp(-(d / r)^2)
        r2 = n.math(f"{label} r2", "MULTIPLY", n.math(f"{label} d", "DIVIDE", distance, radius, at=(x + 400, y + dy)),
                    n.math(f"{label} d'", "DIVIDE", distance, radius, at=(x + 400, y + dy - 40)), at=(x + 550, y + dy))
        return n.math(f"{label} depth", "MULTIPLY", n.math(f"{label} profile", "EXPONENT",
                                                           n.math(f"{label} -r2", "MULTIPLY", r2, -1.0,
                                                                  at=(x + 700, y + dy)), at=(x + 850, y + dy)),
                      -depth_mm * unit, at=(x + 1000, y + dy))

    pores = pit("Skin pore", cells.outputs["Distance"], PORE_RADIUS, PORE_DEPTH_MM, 0)
    furrows = pit("Skin furrow", edges.outputs["Distance"], FURROW_HALF_WIDTH, furrow_mm, -250)
    return n.math("Skin micro relief", "ADD", pores, furrows, at=(x + 1150, y))
