"""Channels from the deforming mesh (`object.semm.source = 'DEFORMATION'`): each frame the evaluated mesh's
strain in the canonical frame gives the 51 channel weights (`semm_model.face.strain`), so bones, any shape
keys, modifiers and a Mesh Sequence Cache all drive the wrinkles, whatever their names.

What a face's strain needs besides its positions (triangles, SEMM UVs, rest shape, the map) is prepared once
per mesh (`prepare`, at setup, when the source changes and when a file loads) and kept in
`PREPARED`; a frame reads the evaluated vertex positions with one `foreach_get` of the `position` attribute
into a kept buffer. The rig adds no modifier (its material displaces), so its own wrinkles never feed back
into the strain. Under Subdivision Surface modifiers the strain is read from the subdivided mesh's first
vertices, the coarse ones (against their positions at rest, which a copy shows at setup); another modifier
that changes the vertex count is refused in one sentence.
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
AT_REST = 1e-3  # weights below this are float32 noise of a mesh at rest (~1e-5): 0, so rest is the identity


@dataclass(eq=False)
class Prepared:
    """One face's strain setup: its topologies by evaluated vertex count (the mesh's own; under Subdivision
    Surface modifiers, the same triangles with their limit positions at rest), the map its strain is read with,
    the positions buffer and the last channel weights inferred (what the panel shows)."""

    signature: tuple
    topologies: dict[int, StrainTopology]
    strain_map: StrainMap
    own_keys: int  # channels whose key strain is the face's own (measured from its shape keys)
    buffer: np.ndarray
    last: np.ndarray
    last_keys: np.ndarray | None = None  # the keys' weights last inferred: where the next frame's solve starts


PREPARED: dict[int, Prepared] = {}  # object session uid -> its setup


SUBSURF_SETTINGS = ("subdivision_type", "use_limit_surface", "quality", "boundary_smooth", "use_creases",
                    "uv_smooth")  # what a Subdivision Surface's coarse vertices' positions depend on, beside levels


def signature(ob: bpy.types.Object) -> tuple:
    """What a setup depends on that a frame can check for nothing: the mesh, its vertex and loop counts, and
    its Subdivision Surface modifiers' levels where they are on."""
    me = ob.data
    return (me.session_uid, len(me.vertices), len(me.loops), _subdivisions(ob))


def _subdivisions(ob: bpy.types.Object) -> tuple:
    """Per Subdivision Surface modifier: its settings, viewport levels (0 where off) and render levels."""
    return tuple((tuple(getattr(m, k) for k in SUBSURF_SETTINGS), m.levels * m.show_viewport,
                  m.render_levels * m.show_render) for m in ob.modifiers if m.type == "SUBSURF")


def prepare(ob: bpy.types.Object) -> Prepared:
    """Make (again) the face's strain setup from its mesh as it is, undeformed: the rest shape is its vertices'
    own positions (the basis), its triangles' SEMM UVs the canonical frame. The channels whose shape keys the
    rig maps take their key strain from the face's own keys (its proportions, not the template's); the rest
    keep the shipped map's (`strain.default_map`: the template's keys)."""
    me = ob.data
    if UV_LAYER not in me.uv_layers:
        raise RigError(f"{ob.name} has no '{UV_LAYER}' UV layer, which the strain is measured in; make it from "
                       "the face's landmarks (semm.make_semm_uv)")
    try:
        rest, tv, corner_uv = mesh_triangles(me)
        topology = StrainTopology.prepare(rest, tv, corner_uv)
        strain_map, own = _face_map(ob, topology, rest)
        topologies = {len(rest): topology}
        for count, limit in _subdivided_rests(ob, rest).items():
            topologies[count] = StrainTopology.prepare(limit, tv, corner_uv)
    except SEMMError as exc:
        raise RigError(f"{ob.name}: {exc}") from None
    PREPARED[ob.session_uid] = p = Prepared(signature(ob), topologies, strain_map, own,
                                            np.empty(max(topologies) * 3, np.float32),
                                            np.zeros(len(CHANNELS), np.float32))
    return p


def _subdivided_rests(ob: bpy.types.Object, rest: np.ndarray) -> dict[int, np.ndarray]:
    """{evaluated vertex count: the coarse vertices' rest positions there} under the face's Subdivision Surface
    modifiers, at their viewport and at their render levels. A subdivided mesh keeps the coarse vertices
    first, moved (to the limit surface by default): their strain is read against where its modifiers put
    them at rest, which a copy of the undeformed mesh with those modifiers alone shows."""
    found = _subdivisions(ob)
    out = {}
    for levels in {tuple(v for _, v, _ in found), tuple(r for _, _, r in found)}:
        if not any(levels):
            continue
        copy = bpy.data.objects.new("SEMM rest", ob.data.copy())
        try:
            if copy.data.shape_keys is not None:
                copy.shape_key_clear()
            copy.data.vertices.foreach_set("co", rest.astype(np.float32).ravel())
            bpy.context.scene.collection.objects.link(copy)
            for m, level in zip((m for m in ob.modifiers if m.type == "SUBSURF"), levels):
                if level:
                    t = copy.modifiers.new(m.name, "SUBSURF")
                    for k in SUBSURF_SETTINGS:
                        setattr(t, k, getattr(m, k))
                    t.levels = level
            evaluated = copy.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
            out[len(evaluated.vertices)] = read_array(evaluated.attributes["position"].data, "vector", np.float32,
                                                      3)[:len(rest)].astype(np.float64)
        finally:
            mesh = copy.data
            bpy.data.objects.remove(copy)
            bpy.data.meshes.remove(mesh)
    return out


def _face_map(ob: bpy.types.Object, topology: StrainTopology, rest: np.ndarray) -> tuple[StrainMap, int]:
    """The shipped map with each mapped channel's keys replaced by the face's own (its keys' mean, each against
    its own reference key), and how many channels that is."""
    keys = ob.data.shape_keys
    base = default_map()
    if keys is None or not ob.semm.channels:
        return base, 0
    columns = {}
    for src in mapping(ob):
        blocks = [keys.key_blocks[k] for k in src.keys if k in keys.key_blocks]
        if blocks:
            offsets = [read_array(kb.data, "co", np.float32, 3) - read_array(kb.relative_key.data, "co", np.float32,
                                                                              3) for kb in blocks]
            columns[src.index] = topology.features(rest + np.mean(offsets, 0))
    return (base.replaced(columns), len(columns)) if columns else (base, 0)


def setup_for(ob: bpy.types.Object, depsgraph=None) -> Prepared:
    """The face's strain setup, made on first use (a file just opened) or when its mesh or subdivision changed;
    never during a render (making it evaluates a copy of the face in the scene)."""
    p = PREPARED.get(ob.session_uid)
    if p is not None and p.signature == signature(ob):
        return p
    if getattr(depsgraph, "mode", "VIEWPORT") == "RENDER":
        raise RigError(f"{ob.name}'s mesh or Subdivision Surface modifiers changed since its strain was set up; "
                       "press Update (or change the frame once) before rendering")
    return prepare(ob)


def forget(ob: bpy.types.Object) -> None:
    """Drop the face's setup (its source changed, it is no longer a rig)."""
    PREPARED.pop(ob.session_uid, None)


def channel_weights(ob: bpy.types.Object, depsgraph=None) -> np.ndarray:
    """The 51 weights (0..1) the evaluated mesh's strain infers for this frame, before the rig's gains, from
    `depsgraph` (during a render, the render's: the view layer's is not evaluated for its frames)."""
    p = setup_for(ob, depsgraph)
    evaluated = ob.evaluated_get(depsgraph or bpy.context.evaluated_depsgraph_get()).data
    topology = p.topologies.get(len(evaluated.vertices))
    if topology is None:
        where = "render" if getattr(depsgraph, "mode", "VIEWPORT") == "RENDER" else "viewport"
        raise RigError(f"{ob.name}'s modifiers change its vertex count in the {where} ({min(p.topologies)} -> "
                       f"{len(evaluated.vertices)}), so its strain cannot be read vertex by vertex; turn the "
                       f"modifier that does (other than Subdivision Surface) off in the {where}, or use the Shape "
                       "keys source")
    buffer = p.buffer[:len(evaluated.vertices) * 3]
    evaluated.attributes["position"].data.foreach_get("vector", buffer)  # 50x faster than vertices' "co"
    p.last_keys = p.strain_map.key_weights(topology.features(buffer[:topology.n_vertices * 3]), p.last_keys)
    w = p.strain_map.channel_weights(p.last_keys)
    w[w < AT_REST] = 0.0
    p.last = w
    return w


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
