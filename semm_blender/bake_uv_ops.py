"""Operator `semm.bake_to_uv`: the detail map baked into one of the mesh's own UV layouts (`bake_uv`), made by
Blender's Smart UV Project first where the mesh has none."""

from __future__ import annotations

import bpy

from .blender_data import RigError
from .bake_uv import MAX_SIZE, bake_to_uv, own_uv_maps
from .reporting import ReportingOperator, needs_rig


class SEMM_OT_bake_to_uv(ReportingOperator, bpy.types.Operator):
    """Bake the wrinkle map into one of the mesh's own UV layouts (EXR per frame), for game engines"""

    bl_idname = "semm.bake_to_uv"
    bl_label = "Bake to Own UV"
    bl_options = {"REGISTER", "UNDO"}  # undo takes back a UV map that Unwrap made; the files stay

    uv_map: bpy.props.StringProperty(name="UV map", default="UVMap")
    directory: bpy.props.StringProperty(name="Folder", subtype="DIR_PATH", default="//semm_uv_bake/",
                                        options={"PATH_SUPPORTS_BLEND_RELATIVE"})
    size: bpy.props.IntProperty(name="Size", default=1024, min=16, max=MAX_SIZE)
    margin: bpy.props.IntProperty(name="Margin", default=8, min=0, max=64, description="Pixels of padding")
    frame_start: bpy.props.IntProperty(name="Start", default=0, description="0 with End 0: the current frame")
    frame_end: bpy.props.IntProperty(name="End", default=0)
    unwrap: bpy.props.BoolProperty(name="Unwrap", description="Make a missing UV map with Smart UV Project first; "
                                   "on by default when the mesh has no UV map of its own")

    poll = classmethod(needs_rig)

    def run(self, context, ob):
        wm = context.window_manager
        if not self.properties.is_property_set("unwrap"):
            self.unwrap = not own_uv_maps(ob.data)
        made = self.unwrap and self.uv_map not in ob.data.uv_layers
        if self.frame_start == 0 and self.frame_end == 0:
            frames = [context.scene.frame_current]
        elif self.frame_end < self.frame_start:
            raise RigError(f"End {self.frame_end} is before Start {self.frame_start}; swap them")
        else:
            frames = range(self.frame_start, self.frame_end + 1)
        wm.progress_begin(0, 100)
        try:
            paths = bake_to_uv(ob, self.uv_map, self.directory, frames, self.size, self.margin,
                               progress=lambda i, n: wm.progress_update(int(100 * i / max(n, 1))), unwrap=self.unwrap)
        except RuntimeError as exc:  # Blender's own bake
            raise RigError(f"Blender's bake failed: {str(exc).strip()}") from None
        finally:
            wm.progress_end()
        into = f"a new UV map {self.uv_map!r} (Smart UV Project)" if made else self.uv_map
        self.report({"INFO"}, f"baked {len(paths)} frame(s) into {into}: {paths[0].parent}")


def register() -> None:
    bpy.utils.register_class(SEMM_OT_bake_to_uv)


def unregister() -> None:
    bpy.utils.unregister_class(SEMM_OT_bake_to_uv)
