"""The benchmarks' face: a 0.2 m grid with a SEMM UV layer and keyed shape keys, rigged, in an empty scene;
and the frame-change timing they share."""

from __future__ import annotations

import time


def rigged_grid(bpy, keys: dict[str, list[tuple[int, float]]]):
    """A 64 x 64 grid face with the shape keys `keys` (name -> (frame, value) keys), set up as a wrinkle rig."""
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=64, y_subdivisions=64, size=0.2, calc_uvs=True)
    ob = bpy.context.active_object
    ob.data.uv_layers[0].name = "SEMM"
    ob.shape_key_add(name="Basis")
    for name, points in keys.items():
        kb = ob.shape_key_add(name=name)
        for frame, value in points:
            kb.value = value
            kb.keyframe_insert("value", frame=frame)
    bpy.ops.semm.setup_rig()
    return ob


def frame_times(scene, frames) -> list[float]:
    """Milliseconds of each `scene.frame_set` over `frames`."""
    times = []
    for frame in frames:
        t0 = time.perf_counter()
        scene.frame_set(frame)
        times.append((time.perf_counter() - t0) * 1000)
    return times
