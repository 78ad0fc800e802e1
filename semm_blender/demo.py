"""The main job: `python -m semm_blender demo --out DIR`.

Template face, a few sketched wrinkles (Grease Pencil, applied as a user would), a 48-frame animation
(smile, brow raise, frown, squint; age 25 -> 70), all frames baked, a few frames rendered with Cycles on the
CPU in a subsurface skin and in clay, 3x close-ups of the forehead, eye and nose/mouth at 30 and 67, a contact sheet,
and a .blend that reopens and plays (it reads the baked
frames, so it needs no model).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import bpy
import numpy as np
from mathutils import Vector

from semm_model.io.bake_files import frame_path
from semm_model.io.map_files import read_exr

from . import material, per_frame, session
from .bake import bake_rig
from .sketch import add_stroke, points_on_face
from .template import template_head

FRAMES = 48
RENDER_FRAMES = (6, 18, 30, 42)
CLOSEUP_FRAMES = (6, 44)  # the smile at 30 and the squint at 67, 3x closer
CLOSEUP_REGIONS = ("forehead", "eye", "nose and mouth")  # where artists look: each at both frames
CLOSEUP_ZOOM = 3.0
# A skin as users render one: subsurface scattering (Principled BSDF, Burley) with skin's mean free path,
# red reaching furthest (Jensen HW et al. 2001, "A practical model for subsurface light transport", SIGGRAPH:
# skin's measured scattering, red about 1.2 mm, green 0.5, blue 0.3); and a grey clay without it for relief.
# (Burley: 0.6x a random walk's render time here, with the same look at this distance)
SKIN = {"Base Color": (0.72, 0.52, 0.42, 1.0), "Roughness": 0.45, "Subsurface Weight": 1.0,
        "Subsurface Radius": (1.2, 0.5, 0.3), "Subsurface Scale": 0.001}
CLAY = {"Base Color": (0.5, 0.5, 0.5, 1.0), "Roughness": 0.6, "Subsurface Weight": 0.0}
DETAIL_SIZE = "2048"  # the face's own detail: pores and crisp lines hold up in the 3x close-up
# (first frame, last frame, {shape key: peak value}): each expression rises and falls within its span
ACTS = [
    (1, 12, "smile", {"mouthSmileLeft": 0.9, "mouthSmileRight": 0.9, "cheekSquintLeft": 0.4, "cheekSquintRight": 0.4}),
    (13, 24, "brow raise", {"browInnerUp": 1.0, "browOuterUpLeft": 0.8, "browOuterUpRight": 0.8}),
    (25, 36, "frown", {"browDownLeft": 1.0, "browDownRight": 1.0, "noseSneerLeft": 0.4, "noseSneerRight": 0.4}),
    (37, 48, "squint", {"eyeSquintLeft": 1.0, "eyeSquintRight": 1.0, "cheekSquintLeft": 0.8, "cheekSquintRight": 0.8}),
]
AGES = (25.0, 70.0)
# Wrinkles sketched before animating, as canonical-frame polylines ((x, y) pixels, row 0 at the top): crow's
# feet fanning out from the subject's right eye, and a line down the left cheek. They animate with the rest.
SKETCH = [
    ("Draw", [(66, 76), (58, 73), (50, 71)]),
    ("Draw", [(66, 80), (57, 80), (48, 81)]),
    ("Draw", [(66, 84), (58, 88), (51, 92)]),
    ("Draw", [(178, 128), (183, 142), (187, 156), (189, 170)]),
]


def act_at(frame: int) -> str:
    return next(name for a, b, name, _ in ACTS if a <= frame <= b)


def animate(ob) -> None:
    """Keyframe the acts on the shape keys and the age ramp on `object.semm.age`."""
    keys = ob.data.shape_keys.key_blocks
    for a, b, _, peaks in ACTS:
        mid = (a + b) // 2
        for name, peak in peaks.items():
            kb = keys.get(name)
            if kb is None:
                continue
            for frame, value in ((a, 0.0), (mid, peak), (b, 0.0)):
                kb.value = value
                kb.keyframe_insert("value", frame=frame)
    ob.semm.age = AGES[0]
    ob.keyframe_insert("semm.age", frame=1)
    ob.semm.age = AGES[1]
    ob.keyframe_insert("semm.age", frame=FRAMES)


def stage(scene, ob, size: int = 640, samples: int = 16) -> None:
    """Camera, key light and Cycles settings for a head-and-shoulders portrait of `ob`."""

    corners = [ob.matrix_world @ Vector(c) for c in ob.bound_box]
    lo = Vector([min(c[i] for c in corners) for i in range(3)])
    hi = Vector([max(c[i] for c in corners) for i in range(3)])
    centre, height = (lo + hi) / 2, hi.z - lo.z
    cam = bpy.data.objects.new("SEMM Camera", bpy.data.cameras.new("SEMM Camera"))
    cam.data.lens = 85
    cam.location = centre + Vector((0.0, -height * 2.3, height * 0.02))
    cam.rotation_euler = (math.radians(90), 0, 0)
    scene.collection.objects.link(cam)
    scene.camera = cam
    # a key low on the side rakes across the skin, so the wrinkles read by their shading; a faint fill
    for name, energy, offset in (("Key", 16.0, (-1.3, -0.45, 0.55)), ("Fill", 1.2, (0.9, -0.9, 0.0))):
        light = bpy.data.objects.new(f"SEMM {name}", bpy.data.lights.new(name, "AREA"))
        light.data.energy, light.data.size = energy, height
        light.location = centre + Vector(offset) * height * 2.5
        light.rotation_euler = (centre - light.location).to_track_quat("-Z", "Y").to_euler()
        scene.collection.objects.link(light)
    use_cycles_cpu(scene, size, samples)
    world = scene.world or bpy.data.worlds.new("World")
    scene.world = world
    world.color = (0.02, 0.02, 0.025)
    wear(ob, SKIN)


def wear(ob, surface: dict) -> None:
    """Set the face's Principled BSDF inputs (SKIN or CLAY); Subsurface Scale is in metres of the scene, so it is
    taken per millimetre of the face (its measured size)."""
    per_mm = (ob.semm.units_per_mm or 0.001) * float(np.mean([abs(x) for x in ob.matrix_world.to_scale()]))
    for mat in ob.data.materials:  # a plain tone: wrinkles read by shading, not by colour
        bsdf = next((n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED"), None)
        if bsdf is None:
            continue
        bsdf.subsurface_method = "BURLEY"
        for name, value in surface.items():
            bsdf.inputs[name].default_value = value * per_mm / 0.001 if name == "Subsurface Scale" else value


def add_eyes(ob) -> None:
    """Eyeballs behind the template's lids (its mesh has eye openings, not eyes): a sclera and an iris each,
    placed from the eye-corner landmarks, parented to the face."""


    materials = {}
    for name, colour, roughness in (("SEMM sclera", (0.85, 0.82, 0.78, 1.0), 0.2),
                                    ("SEMM iris", (0.06, 0.035, 0.02, 1.0), 0.1)):
        mat = bpy.data.materials.new(name)
        if mat.node_tree is None:  # Blender 4.x; from 5.0 a material always has its node tree
            mat.use_nodes = True
        bsdf = mat.node_tree.nodes["Principled BSDF"]
        bsdf.inputs["Base Color"].default_value, bsdf.inputs["Roughness"].default_value = colour, roughness
        materials[name] = mat
    world, verts, landmarks = ob.matrix_world, ob.data.vertices, template_head().landmarks
    for side, (a, b) in (("R", ("36", "39")), ("L", ("42", "45"))):
        p, q = world @ verts[landmarks[a]].co, world @ verts[landmarks[b]].co
        r = (p - q).length * 0.6
        centre = (p + q) / 2 + Vector((0.0, r * 0.8, 0.0))  # behind the lids; the camera looks along +Y
        for part, radius, offset, mat in (("eye", r, 0.0, "SEMM sclera"), ("iris", r * 0.5, -r * 0.72, "SEMM iris")):
            bpy.ops.mesh.primitive_uv_sphere_add(radius=radius, location=centre + Vector((0.0, offset, 0.0)),
                                                 segments=32, ring_count=16)
            eye = bpy.context.active_object
            eye.name = f"SEMM {part} {side}"
            if part == "iris":
                eye.scale.y = 0.45
            eye.data.materials.append(materials[mat])
            bpy.ops.object.shade_smooth()
            eye.parent = ob
            eye.matrix_parent_inverse = world.inverted()
    bpy.context.view_layer.objects.active = ob
    ob.select_set(True)


def use_cycles_cpu(scene, size: int, samples: int) -> None:
    """Square PNG renders with Cycles on the CPU, no denoiser (the same on every machine)."""
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.render.resolution_x = scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"


def run(out: Path, size: int = 400, samples: int = 10, detail_size: str = DETAIL_SIZE) -> dict:

    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    step = lambda what: print(f"demo: {what} ({time.perf_counter() - t0:.0f} s)", flush=True)  # noqa: E731
    bpy.ops.wm.read_homefile(use_empty=True)
    step("template face")
    bpy.ops.semm.add_template_face()
    ob = bpy.context.active_object
    ob.semm.identity_age = AGES[0]
    ob.semm.identity_seed = 3
    bpy.ops.semm.setup_rig()
    step(f"rig set up; identity at {detail_size}")
    ob.semm.detail_size = detail_size
    if SKETCH:
        step("sketching wrinkles")
        sketch_wrinkles(ob)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, FRAMES
    animate(ob)
    add_eyes(ob)
    stage(scene, ob, size, samples)
    step(f"baking {FRAMES} frames")
    bake = bake_rig(ob, str(out / "maps"), 1, FRAMES, "OPEN_EXR", normals=False, overwrite=True)
    step(f"rendering {len(RENDER_FRAMES)} frames in skin and clay")
    renders = render_pairs(scene, ob, out, "render", RENDER_FRAMES)
    step(f"rendering {len(CLOSEUP_REGIONS) * len(CLOSEUP_FRAMES)} close-ups")
    renders += closeups(scene, ob, out)
    rows = [(f"closeup_{i}", f"template {_age(f):.0f}, {act_at(f)}") for i, f in enumerate(CLOSEUP_FRAMES)]
    sheet = contact_sheet(out)
    step("sheets drawn; saving the .blend")
    bpy.ops.wm.save_as_mainfile(filepath=str(out / "demo.blend"))
    ict = ict_folder()
    if ict is not None:
        step(f"the ICT-FaceKit head ({ict}): rig and {len(CLOSEUP_REGIONS) * len(CLOSEUP_FRAMES)} close-ups")
        paths, captions = ict_closeups(ict, out, size, samples, str(min(int(detail_size), 1024)))  # its close-ups
        # are half the renders' size: 1024 holds their pores
        renders += paths
        rows += captions
    closeup_sheet(out, rows)
    step("done")
    report = {"frames": FRAMES, "bake": bake, "renders": renders, "contact_sheet": str(sheet),
              "blend": str(out / "demo.blend"), "model": session.model().config.name,
              "seconds": round(time.perf_counter() - t0, 1)}
    (out / "demo.json").write_text(json.dumps(report, indent=2) + "\n")
    return report


def closeups(scene, ob, out: Path, marks: dict[str, int] | None = None, frames=CLOSEUP_FRAMES,
             name: str = "closeup") -> list[str]:
    """Renders CLOSEUP_ZOOM x closer on CLOSEUP_REGIONS (the forehead, the subject's right eye where the
    crow's feet are sketched, the nose and mouth) of the face with landmark vertices `marks` (default the
    template's), at each of `frames` (frame numbers, or callables that pose the face),
    in skin; at half the main renders' size, which is the main renders' own pixel size on the face."""
    main = scene.camera
    world, verts, marks = ob.matrix_world, ob.data.vertices, marks or template_head().landmarks
    at = {k: world @ verts[marks[k]].co for k in ("19", "24", "36", "48", "30")}
    brows = (at["19"] + at["24"]) / 2
    targets = {"forehead": brows + (brows - at["30"]) * 0.4, "eye": at["36"].lerp(at["48"], 0.2),
               "nose and mouth": at["30"].lerp(at["48"], 0.5)}
    cam = bpy.data.objects.new("SEMM Close-up", main.data.copy())
    cam.data.lens = main.data.lens * CLOSEUP_ZOOM
    cam.rotation_euler = main.rotation_euler
    scene.collection.objects.link(cam)
    scene.camera = cam
    size = scene.render.resolution_x
    scene.render.resolution_x = scene.render.resolution_y = max(size // 2, 16)
    paths = []
    try:
        for i, frame in enumerate(frames):
            if callable(frame):
                frame()
            else:
                scene.frame_set(frame)
            for k, region in enumerate(CLOSEUP_REGIONS):
                cam.location = Vector((targets[region].x, main.location.y, targets[region].z))
                scene.render.filepath = str(out / f"{name}_{i}_{k}.png")
                bpy.ops.render.render(write_still=True)
                paths.append(scene.render.filepath)
        return paths
    finally:
        scene.camera = main
        scene.render.resolution_x = scene.render.resolution_y = size


ICT_FOLDER = Path(__file__).resolve().parents[2] / "shared" / "data" / "ict_facekit"  # the team's data, if here
ICT_POSES = ((30.0, "smile", {"mouthSmile_L": 0.9, "mouthSmile_R": 0.9, "cheekSquint_L": 0.4, "cheekSquint_R": 0.4}),
             (66.0, "squint", {"eyeSquint_L": 1.0, "eyeSquint_R": 1.0, "cheekSquint_L": 0.8, "cheekSquint_R": 0.8}))


def ict_folder() -> Path | None:
    """The ICT-FaceKit face (MIT, USC ICT) beside the checkout, or None: a head nobody here made, shown when the
    team's data folder is present (`SEMM_ICT_FACEKIT` names another)."""
    import os
    folder = Path(os.environ.get("SEMM_ICT_FACEKIT", ICT_FOLDER))
    return folder if (folder / "face_only.obj").is_file() and (folder / "expression_deltas.npz").is_file() else None


def ict_closeups(folder: Path, out: Path, size: int, samples: int, detail_size: str):
    """The ICT face in a new scene: its landmark file -> SEMM layout, its expression deltas as shape keys, rigged
    with the same identity, staged and close-ups rendered at ICT_POSES (live). Returns (paths, sheet rows)."""
    from .landmarks import assigned
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.wm.obj_import(filepath=str(folder / "face_only.obj"))
    ob = bpy.context.selected_objects[0]
    ob.name = "ICT face"
    bpy.context.view_layer.objects.active = ob
    deltas = np.load(folder / "expression_deltas.npz")
    ob.shape_key_add(name="Basis")
    base = np.empty(len(ob.data.vertices) * 3, np.float32)
    ob.data.vertices.foreach_get("co", base)
    to_blender = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], np.float32)  # the importer's Y-up to Z-up
    for name, delta in zip(deltas["names"], deltas["deltas"]):
        key = ob.shape_key_add(name=str(name))
        key.data.foreach_set("co", base + (delta.astype(np.float32) @ to_blender.T).ravel())
    bpy.ops.semm.import_landmarks(filepath=str(folder / "landmarks68_vertex_ids.txt"))
    bpy.ops.semm.make_semm_uv()
    ob.semm.identity_age, ob.semm.identity_seed = AGES[0], 3
    bpy.ops.semm.setup_rig()
    ob.scale = [0.001 / ob.semm.units_per_mm] * 3  # its file is in centimetres: metres, as the template and lights
    bpy.context.view_layer.update()
    material.apply_strength(ob)
    ob.semm.detail_size = detail_size
    scene = bpy.context.scene
    stage(scene, ob, size, samples)
    keys = ob.data.shape_keys.key_blocks

    def pose(age, shape):
        def apply():
            for kb in keys[1:]:
                kb.value = 0.0
            for name, value in shape.items():
                if name in keys:
                    keys[name].value = value
            ob.semm.age = age
            per_frame.write(ob)
        return apply

    paths = closeups(scene, ob, out, assigned(ob), [pose(age, shape) for age, _, shape in ICT_POSES], name="ict")
    return paths, [(f"ict_{i}", f"ICT {age:.0f}, {act}") for i, (age, act, _) in enumerate(ICT_POSES)]


def render_pairs(scene, ob, out: Path, name: str, frames) -> list[str]:
    """Render each of `frames` in skin and in clay (for the relief), as OUT/NAME_FF_skin.png and _clay.png."""
    paths = []
    for frame in frames:
        scene.frame_set(frame)
        for label, surface in (("skin", SKIN), ("clay", CLAY)):
            wear(ob, surface)
            scene.render.filepath = str(out / f"{name}_{frame:02d}_{label}.png")
            bpy.ops.render.render(write_still=True)
            paths.append(scene.render.filepath)
        wear(ob, SKIN)
    return paths


def sketch_wrinkles(ob) -> None:
    """Draw `SKETCH` on the face's Grease Pencil sketch and apply it, as a user would (strokes on the skin)."""

    bpy.ops.semm.sketch_start()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    for layer, corners in SKETCH:
        corners = np.asarray(corners, float)
        t = np.linspace(0, len(corners) - 1, 8 * len(corners))
        xy = np.stack([np.interp(t, np.arange(len(corners)), corners[:, k]) for k in (0, 1)], axis=1)
        add_stroke(ob.semm.sketch_object, layer, points_on_face(ob, depsgraph, xy))
    bpy.ops.semm.sketch_apply()
    bpy.context.view_layer.objects.active = ob


def _grey(path: Path) -> np.ndarray:
    """A render (8-bit PNG) as uint8 grey, weighted as OpenCV's and Blender's luminance (0.299, 0.587, 0.114)."""
    from semm_model.io import png

    image = png.decode(path.read_bytes(), path.name)
    return image if image.ndim == 2 else np.round(image[..., :3] @ (0.299, 0.587, 0.114)).astype(np.uint8)


def contact_sheet(out: Path) -> Path:
    """One row per rendered frame: in skin, in clay, and the baked map as shaded relief."""
    from semm_model.maps.image_ops import resize_area, resize_linear
    from semm_model.io.preview import grid, shade, write_png

    tiles, labels = [], []
    for frame in RENDER_FRAMES:
        with_, without = (_grey(out / f"render_{frame:02d}_{k}.png") for k in ("skin", "clay"))
        relief = shade(read_exr(frame_path(out / "maps", frame, "OPEN_EXR"), size=None))
        resize = resize_area if relief.shape[0] > with_.shape[0] else resize_linear  # renders are square
        tiles.append([with_, without, np.clip(np.round(resize(relief.astype(np.float32), with_.shape[0])), 0, 255)
                      .astype(np.uint8)])
        labels.append([f"frame {frame}: {act_at(frame)}, age {_age(frame):.0f}", "clay", "detail map"])
    return write_png(out / "contact_sheet.png", grid(tiles, labels))


def closeup_sheet(out: Path, rows: list[tuple[str, str]]) -> Path:
    """The close-ups side by side: one row per (file name, caption) of `rows`, one column per region."""
    from semm_model.io.preview import grid, write_png

    tiles = [[_grey(out / f"{name}_{k}.png") for k in range(len(CLOSEUP_REGIONS))] for name, _ in rows]
    labels = [[f"{caption}: {region}" if k == 0 else region for k, region in enumerate(CLOSEUP_REGIONS)]
              for _, caption in rows]
    return write_png(out / "closeup.png", grid(tiles, labels))


def _age(frame: int) -> float:
    return AGES[0] + (AGES[1] - AGES[0]) * (frame - 1) / (FRAMES - 1)
