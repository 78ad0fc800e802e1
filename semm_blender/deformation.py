"""Channels from the deforming mesh (`object.semm.source = 'DEFORMATION'`): each frame the evaluated mesh's
strain in the canonical frame gives the 51 channel weights (`semm_model.face.strain`), so bones, any shape
keys, modifiers and a Mesh Sequence Cache all drive the wrinkles, whatever their names.

What a face's strain needs besides its positions (triangles, SEMM UVs, rest shape, the map) is prepared once
per mesh (`prepare`, at setup and when the source changes; after a file load on first use) and kept in
`PREPARED`; a frame reads the evaluated vertex positions with one `foreach_get` of the `position` attribute
into a kept buffer. The rig adds no modifier (its material displaces), so its own wrinkles never feed back
into the strain; a modifier that changes the vertex count (Subdivision Surface) is refused in one sentence.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

from semm_model.errors import SEMMError
from semm_model.face.strain import StrainMap, StrainTopology, default_map
from semm_model.vocabulary import CHANNELS

from .blender_data import UV_LAYER, RigError, mesh_triangles, read_array
from .rig_settings import mapping

SHOWN = 4  # the panel lists this many inferred channels (the strongest)


@dataclass(eq=False)
class Prepared:
    """One face's strain setup: its topology, the map its strain is read with, the positions buffer and the
    last channel weights inferred (what the panel shows)."""

    signature: tuple
    topology: StrainTopology
    strain_map: StrainMap
    own_keys: int  # channels whose key strain is the face's own (measured from its shape keys)
    buffer: np.ndarray
    last: np.ndarray


PREPARED: dict[int, Prepared] = {}  # object session uid -> its setup


def signature(ob: bpy.types.Object) -> tuple:
    """What a setup depends on that a frame can check for nothing: the mesh, its vertex and loop counts."""
    me = ob.data
    return (me.session_uid, len(me.vertices), len(me.loops))


def prepare(ob: bpy.types.Object) -> Prepared:
    """Make (again) the face's strain setup from its mesh as it is, undeformed: the rest shape is its vertices'
    own positions (the basis), its triangles' SEMM UVs the canonical frame. The channels whose shape keys the
    rig maps take their key strain from the face's own keys (its proportions, not the template's); the rest
    keep the template's (`strain.default_map`)."""
    me = ob.data
    if UV_LAYER not in me.uv_layers:
        raise RigError(f"{ob.name} has no '{UV_LAYER}' UV layer, which the strain is measured in; make it from "
                       "the face's landmarks (semm.make_semm_uv)")
    try:
        rest, tv, corner_uv = mesh_triangles(me)
        topology = StrainTopology.prepare(rest, tv, corner_uv)
        strain_map, own = _face_map(ob, topology, rest)
    except SEMMError as exc:
        raise RigError(f"{ob.name}: {exc}") from None
    PREPARED[ob.session_uid] = p = Prepared(signature(ob), topology, strain_map, own,
                                            np.empty(len(rest) * 3, np.float32), np.zeros(len(CHANNELS), np.float32))
    return p


def _face_map(ob: bpy.types.Object, topology: StrainTopology, rest: np.ndarray) -> tuple[StrainMap, int]:
    """The template's map with each mapped channel's key strain measured on the face's own keys (their mean,
    each key against its own reference key), and how many channels that is."""
    keys = ob.data.shape_keys
    base = default_map()
    if keys is None or not ob.semm.channels:
        return base, 0
    columns, own = base.keys.copy(), 0
    for src in mapping(ob):
        blocks = [keys.key_blocks[k] for k in src.keys if k in keys.key_blocks]
        if not blocks:
            continue
        offsets = [read_array(kb.data, "co", np.float32, 3) - read_array(kb.relative_key.data, "co", np.float32, 3)
                   for kb in blocks]
        columns[:, src.index] = topology.features(rest + np.mean(offsets, 0))
        own += 1
    return (StrainMap(columns, base.ridge), own) if own else (base, 0)


def setup_for(ob: bpy.types.Object) -> Prepared:
    """The face's strain setup, made on first use (a file just opened) or when its mesh changed."""
    p = PREPARED.get(ob.session_uid)
    return p if p is not None and p.signature == signature(ob) else prepare(ob)


def forget(ob: bpy.types.Object) -> None:
    """Drop the face's setup (its source changed, it is no longer a rig)."""
    PREPARED.pop(ob.session_uid, None)


def channel_weights(ob: bpy.types.Object, depsgraph=None) -> np.ndarray:
    """The 51 weights (0..1) the evaluated mesh's strain infers for this frame, before the rig's gains, from
    `depsgraph` (during a render, the render's: the view layer's is not evaluated for its frames)."""
    p = setup_for(ob)
    evaluated = ob.evaluated_get(depsgraph or bpy.context.evaluated_depsgraph_get()).data
    if len(evaluated.vertices) != p.topology.n_vertices:
        where = "render" if getattr(depsgraph, "mode", "VIEWPORT") == "RENDER" else "viewport"
        raise RigError(f"{ob.name}'s modifiers change its vertex count in the {where} ({p.topology.n_vertices} -> "
                       f"{len(evaluated.vertices)}), so its strain cannot be read vertex by vertex; turn the "
                       f"Subdivision Surface (or other topology) modifier off in the {where}, or use the Shape keys "
                       "source")
    evaluated.attributes["position"].data.foreach_get("vector", p.buffer)  # 50x faster than vertices' "co"
    p.last = p.strain_map.infer(p.topology.features(p.buffer))
    return p.last


def expression(ob: bpy.types.Object, depsgraph=None) -> np.ndarray:
    """The 51-vector a DEFORMATION rig's frame uses: the inferred weights times each channel's gain, in 0..1."""
    gains = np.array([src.gain for src in sorted(mapping(ob), key=lambda s: s.index)], np.float32)
    w = channel_weights(ob, depsgraph)
    return np.clip(w * gains if len(gains) == len(w) else w, 0.0, 1.0).astype(np.float32)


def shown_channels(ob: bpy.types.Object) -> list[tuple[str, float]]:
    """The strongest inferred channels of the last frame (ARKit name, weight), SHOWN at most, above 0.01."""
    p = PREPARED.get(ob.session_uid)
    if p is None:
        return []
    order = np.argsort(-p.last, kind="stable")[:SHOWN]
    return [(CHANNELS[i].arkit, float(p.last[i])) for i in order if p.last[i] > 0.01]
