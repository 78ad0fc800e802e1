"""Grease Pencil sketching over bpy: strokes on the face -> points on the surface -> UVs (`SurfaceStroke`s),
then one library call (`DetailModel.edit_lines`) gives the edited line map and the code that carries it,
which `edit_lines` stores on the face.

The sketch object holds two layers, "Draw" (adds wrinkle lines) and "Erase" (removes them); it is parented
to the face so the strokes follow it. The face is looked up as evaluated (shape keys and modifiers applied),
so a sketch made on a smiling face lands where the user sees it.
"""

from __future__ import annotations

import bpy
import numpy as np
from mathutils import Vector
from mathutils.bvhtree import BVHTree

from semm_model.face.canonical_frame import surface_points
from semm_model.maps.detail_maps import MAP_SIZE
from semm_model.maps.line_maps import SurfaceStroke, lines_from_gray, stroke_on_surface

from . import blender_data, identity_store, rig, session
from .blender_data import RigError

LAYERS = {"Draw": (0.85, 0.1, 0.05), "Erase": (0.1, 0.75, 0.95)}  # layer name -> tint (and material colour)
MISS_FRACTION = 0.02  # a point farther from the face than this share of its size missed it
SURFACE_OFFSET = 0.001  # surface placement: strokes float this far above the skin (scene units)


class SketchError(RigError):
    """A sketch cannot be applied; the message says why and what to do."""


def sketch_face(context) -> bpy.types.Object:
    """The rig a sketch operator works on: the active rig, or the rig the active sketch object belongs to."""
    ob = context.active_object
    if ob is not None and ob.type == "GREASEPENCIL" and ob.parent is not None:
        ob = ob.parent
    if not blender_data.is_rig(ob):
        raise SketchError("select the rigged face (or its sketch); set up the rig first (semm.setup_rig)")
    if blender_data.UV_LAYER not in ob.data.uv_layers:
        raise SketchError(f"{ob.name} has no '{blender_data.UV_LAYER}' UV layer, so strokes cannot be placed in the "
                          "canonical frame; make it (semm.make_semm_uv) and set up the rig again")
    return ob


# ----------------------------------------------------------------------------- the sketch object

def start(face: bpy.types.Object, scene: bpy.types.Scene) -> bpy.types.Object:
    """The face's sketch object, created (Draw and Erase layers, a material each, parented) if missing."""
    gp_ob = face.semm.sketch_object
    if gp_ob is None or gp_ob.type != "GREASEPENCIL" or gp_ob.name not in scene.objects:
        gp = bpy.data.grease_pencils.new(f"SEMM sketch {face.name}")
        gp_ob = bpy.data.objects.new(gp.name, gp)
        for coll in face.users_collection or (scene.collection,):
            coll.objects.link(gp_ob)
        gp_ob.parent = face
        gp_ob.matrix_parent_inverse = face.matrix_world.inverted()
        face.semm.sketch_object = gp_ob
    gp = gp_ob.data
    for name, colour in LAYERS.items():
        mat = bpy.data.materials.get(f"SEMM {name}")
        if mat is None or mat.grease_pencil is None:
            mat = bpy.data.materials.new(f"SEMM {name}")
            bpy.data.materials.create_gpencil_data(mat)
            mat.grease_pencil.color = (*colour, 1.0)
        if mat.name not in gp.materials:
            gp.materials.append(mat)
        layer = gp.layers.get(name) or gp.layers.new(name)
        layer.tint_color, layer.tint_factor = colour, 1.0  # each layer shows in its own colour
        if not layer.frames:
            layer.frames.new(scene.frame_start)
    gp.layers.active = gp.layers["Draw"]
    ts = scene.tool_settings
    ts.gpencil_stroke_placement_view3d = "SURFACE"  # strokes land on the skin in Draw mode
    ts.gpencil_surface_offset = SURFACE_OFFSET
    return gp_ob


def layer_strokes(gp_ob: bpy.types.Object, name: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """Every stroke of one layer (all its keyframes) as (world points (N, 3), world radii (N,))."""
    layer = gp_ob.data.layers.get(name)
    if layer is None:
        return []
    to_world = np.array(gp_ob.matrix_world @ layer.matrix_local)
    scale = float(np.cbrt(abs(np.linalg.det(to_world[:3, :3]))))
    out = []
    for frame in layer.frames:
        d = frame.drawing
        n = len(d.attributes["position"].data) if "position" in d.attributes else 0
        if n == 0:
            continue
        pos = np.empty(n * 3, np.float32)
        d.attributes["position"].data.foreach_get("vector", pos)
        pos = pos.reshape(-1, 3).astype(np.float64) @ to_world[:3, :3].T + to_world[:3, 3]
        radius = np.full(n, 0.01, np.float32)  # Blender's default when the attribute is absent
        if "radius" in d.attributes:
            d.attributes["radius"].data.foreach_get("value", radius)
        offsets = np.empty(len(d.curve_offsets), np.int32)
        d.curve_offsets.foreach_get("value", offsets)
        for a, b in zip(offsets[:-1], offsets[1:]):
            out.append((pos[a:b], radius[a:b].astype(np.float64) * scale))
    return out


def clear(gp_ob: bpy.types.Object) -> None:
    """Remove every stroke from the sketch's layers (the layers and their frames stay)."""
    for name in LAYERS:
        layer = gp_ob.data.layers.get(name)
        for frame in layer.frames if layer else ():
            if len(frame.drawing.strokes):
                frame.drawing.remove_strokes()


# ----------------------------------------------------------------------------- strokes onto the face

class FaceSurface:
    """The evaluated face as a BVH over its loop triangles, with the `SEMM` UVs of their corners."""

    def __init__(self, face: bpy.types.Object, depsgraph):

        co, tv, corner_uv = evaluated_triangles(face, depsgraph)
        if not len(tv):
            raise SketchError(f"{face.name} has no faces to sketch on")
        self.bvh = BVHTree.FromPolygons(co.tolist(), tv.tolist(), all_triangles=True)
        self.corners, self.corner_uv = co[tv], corner_uv  # (T, 3, 3), (T, 3, 2)
        self.to_local = np.array(face.matrix_world.inverted())
        self.scale = float(np.cbrt(abs(np.linalg.det(np.array(face.matrix_world)[:3, :3])))) or 1.0
        self.tolerance = MISS_FRACTION * float(np.linalg.norm(co.max(0) - co.min(0)))

    def place(self, points_world: np.ndarray, radii_world: np.ndarray) -> tuple[list[SurfaceStroke], int]:
        """One stroke -> its runs of points on the face as `SurfaceStroke`s, and how many points missed."""

        local = points_world @ self.to_local[:3, :3].T + self.to_local[:3, 3]
        found = [self.bvh.find_nearest(Vector(p)) for p in local]
        hit = np.array([f[0] is not None and f[3] <= self.tolerance for f in found], bool)
        runs, start = [], None
        for i, ok in enumerate(np.append(hit, False)):
            if ok and start is None:
                start = i
            elif not ok and start is not None:
                runs.append(np.arange(start, i))
                start = None
        strokes = [stroke_on_surface(np.array([tuple(found[i][0]) for i in idx]), np.array([found[i][2] for i in idx]),
                                     self.corners, self.corner_uv, radii_world[idx] / self.scale) for idx in runs]
        return strokes, int((~hit).sum())


def points_on_face(face: bpy.types.Object, depsgraph, xy: np.ndarray, offset: float = SURFACE_OFFSET) -> np.ndarray:
    """World points on the evaluated face at canonical map pixels `xy` ((x, y), row 0 at the top), lifted
    `offset` along the surface normal: what Blender's surface placement makes of a stroke drawn there. For
    scripted sketches; raises SketchError for a pixel no part of the face maps to."""
    co, tv, uv = evaluated_triangles(face, depsgraph)
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    targets = np.stack([(xy[:, 0] + 0.5) / MAP_SIZE, 1 - (xy[:, 1] + 0.5) / MAP_SIZE], axis=1)
    points, tris = surface_points(uv, co[tv], targets)
    if (tris < 0).any():
        x, y = xy[np.argmax(tris < 0)]
        raise SketchError(f"no part of {face.name} maps to pixel ({x:.0f}, {y:.0f}) of the canonical frame")
    a, b, c = (co[tv[tris, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    points = points + offset * n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    world = np.array(face.matrix_world)
    return points @ world[:3, :3].T + world[:3, 3]


def add_stroke(gp_ob: bpy.types.Object, layer: str, world_points: np.ndarray, radius: float = 0.002) -> None:
    """Append one stroke (world points) to a layer of the sketch, as drawing it would."""
    lay = gp_ob.data.layers[layer]
    drawing = (lay.current_frame() or lay.frames[0]).drawing
    to_layer = np.array((gp_ob.matrix_world @ lay.matrix_local).inverted())
    local = np.asarray(world_points, np.float64) @ to_layer[:3, :3].T + to_layer[:3, 3]
    drawing.add_strokes([len(local)])
    stroke = drawing.strokes[len(drawing.strokes) - 1]
    for point, co in zip(stroke.points, local):
        point.position = tuple(co)
        point.radius = radius


def evaluated_triangles(face: bpy.types.Object, depsgraph) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The evaluated face (shape keys and modifiers applied) as vertices (V, 3), loop triangles' vertex ids
    (T, 3) and their corners' `SEMM` UVs (T, 3, 2), in the object's local space."""
    evaluated = face.evaluated_get(depsgraph)
    try:
        return blender_data.mesh_triangles(evaluated.to_mesh())
    finally:
        evaluated.to_mesh_clear()


# ----------------------------------------------------------------------------- applying

def apply(face: bpy.types.Object, depsgraph, keep_strokes: bool = False) -> list[str]:
    """Turn the face's sketch into its new identity; returns warnings. Raises SketchError with nothing
    changed when there is nothing to apply or every stroke missed the face."""
    gp_ob = face.semm.sketch_object
    if gp_ob is None:
        raise SketchError(f"{face.name} has no sketch yet; start one (semm.sketch_start) and draw on it")
    placed, warnings = placed_strokes(face, gp_ob, depsgraph)
    if not edit_lines(face, draw=placed["Draw"], erase=placed["Erase"]):
        warnings.append("the strokes changed no line pixel (erasing where there is no line?)")
    if not keep_strokes:
        clear(gp_ob)
    return warnings


def placed_strokes(face: bpy.types.Object, gp_ob: bpy.types.Object, depsgraph) -> tuple[dict, list[str]]:
    """Every stroke of the sketch's layers placed on the evaluated face ({layer: [SurfaceStroke]}), and a
    warning for the points that missed it; raises SketchError when the sketch is empty or all missed."""
    raw = {name: layer_strokes(gp_ob, name) for name in LAYERS}
    total = sum(len(p) for strokes in raw.values() for p, _ in strokes)
    if total == 0:
        raise SketchError("the sketch is empty: draw on the 'Draw' layer to add wrinkles or on 'Erase' to remove them")
    surface = FaceSurface(face, depsgraph)
    placed, missed = {}, 0
    for name, strokes in raw.items():
        placed[name] = []
        for points, radii in strokes:
            runs, m = surface.place(points, radii)
            placed[name] += runs
            missed += m
    if missed == total:
        raise SketchError(f"all {total} stroke points lie more than {surface.tolerance * surface.scale:.3g} from "
                          f"{face.name}'s surface; draw with Placement set to Surface, on the face")
    return placed, [f"{missed} of {total} stroke points missed the face and were ignored"] if missed else []


def edit_lines(face: bpy.types.Object, **change) -> bool:
    """The one trip of a line edit: the face's identity and its sketched lines down to the library
    (`DetailModel.edit_lines`: strokes `draw`/`erase`, or a whole line map `after`), and the code it returns
    onto the face, its map updated and the lines before and after shown. False, changing nothing, when the
    lines stay as they are."""
    edit = session.model().edit_lines(identity_store.identity_source(face), identity_store.sketched_lines(face), **change)
    if edit.changed:
        identity_store.store_identity(face, edit.code, edit.after)
        rig.refresh(face)
        show_lines(face, edit.before, "before")
        show_lines(face, edit.after, "after")
    return edit.changed


def show_lines(face: bpy.types.Object, lines: np.ndarray, which: str) -> bpy.types.Image:
    """The line map as an image "SEMM lines <which> <face>" (white lines on black), packed into the file."""
    image = blender_data.map_image(f"SEMM lines {which} {face.name}", float_buffer=False)
    write_line_image(image, lines)
    return image


def write_line_image(image: bpy.types.Image, lines: np.ndarray) -> None:
    rgba = np.ones((MAP_SIZE, MAP_SIZE, 4), np.float32)
    rgba[..., :3] = np.asarray(lines, np.float32)[::-1, :, None]  # Blender's row 0 is the bottom
    image.pixels.foreach_set(rgba.ravel())
    image.update()
    image.pack()  # generated pixels are only saved with the .blend when packed


def read_line_image(image: bpy.types.Image) -> np.ndarray:
    """An image datablock (painted in the Image Editor, say) as a line map."""
    w, h = image.size
    if w == 0 or h == 0:
        raise SketchError(f"image {image.name} has no pixels (is its file missing?)")
    px = np.empty(w * h * image.channels, np.float32)
    image.pixels.foreach_get(px)
    return lines_from_gray(px.reshape(h, w, image.channels)[::-1])
