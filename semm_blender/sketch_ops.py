"""Sketch operators: `semm.sketch_start`, `semm.sketch_apply`, `semm.sketch_clear`, `semm.sketch_undo`, and the
2-D path `semm.export_line_map` / `semm.import_line_map` (a line-map image painted anywhere)."""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from semm_model.io import png
from semm_model.io.map_files import atomic_write, read_line_image

from . import identity_store, rig, sketch
from .blender_data import RigError, blend_path
from .identity_store import identity_lines
from .reporting import ReportingOperator


class _SketchOperator(ReportingOperator):
    def target(self, context):
        return sketch.sketch_face(context)


class SEMM_OT_sketch_start(_SketchOperator, bpy.types.Operator):
    """Add a Grease Pencil sketch on the rigged face: draw wrinkles on "Draw", remove them on "Erase\""""

    bl_idname = "semm.sketch_start"
    bl_label = "Start Sketch"

    def run(self, context, face):
        gp_ob = sketch.start(face, context.scene)
        self.report({"INFO"}, f"{gp_ob.name}: draw on the face (layer 'Draw' adds wrinkles, 'Erase' removes "
                              "them), then Apply Sketch")
        return {"FINISHED"}


class SEMM_OT_sketch_apply(_SketchOperator, bpy.types.Operator):
    """Turn the strokes into an edited wrinkle-line map and re-encode the face's identity with it"""

    bl_idname = "semm.sketch_apply"
    bl_label = "Apply Sketch"

    keep_strokes: bpy.props.BoolProperty(name="Keep strokes", default=False,
                                         description="Leave the strokes in place for further editing")

    def run(self, context, face):
        for w in sketch.apply(face, context.evaluated_depsgraph_get(), self.keep_strokes):
            self.report({"WARNING"}, w)
        self.report({"INFO"}, f"{face.name}: sketch applied (Undo Sketch goes back)")
        return {"FINISHED"}


class SEMM_OT_sketch_clear(_SketchOperator, bpy.types.Operator):
    """Remove every stroke from the face's sketch (the wrinkles already applied stay)"""

    bl_idname = "semm.sketch_clear"
    bl_label = "Clear Strokes"

    def run(self, context, face):
        if face.semm.sketch_object is not None:
            sketch.clear(face.semm.sketch_object)
        return {"FINISHED"}


class SEMM_OT_sketch_undo(_SketchOperator, bpy.types.Operator):
    """Go back to the identity before the last sketch or re-encode (run it again to redo)"""

    bl_idname = "semm.sketch_undo"
    bl_label = "Undo Sketch"

    def run(self, context, face):
        identity_store.restore_previous_identity(face)
        rig.refresh(face)
        return {"FINISHED"}


class SEMM_OT_export_line_map(_SketchOperator, bpy.types.Operator):
    """Save the face's current wrinkle-line map as a PNG (white lines on black) to paint on"""

    bl_idname = "semm.export_line_map"
    bl_label = "Export Line Map"

    filepath: bpy.props.StringProperty(subtype="FILE_PATH", options={"PATH_SUPPORTS_BLEND_RELATIVE"})
    filter_glob: bpy.props.StringProperty(default="*.png", options={"HIDDEN"})

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def run(self, context, face):
        path = Path(blend_path(self.filepath, "a file path for the line map (.png)"))
        if path.is_dir() or self.filepath.endswith(("/", "\\")):
            raise RigError(f"{path} is a folder; give a file name for the line map, such as {path / 'lines.png'}")
        if path.suffix.lower() != ".png":  # never write another file than the one named
            raise RigError(f"the line map is written as a PNG: name the file {path.with_suffix('.png').name}, "
                           f"not {path.name}")
        lines = identity_lines(face)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write(path, png.encode(lines.astype(np.uint8) * 255))
        except OSError as exc:
            raise RigError(f"cannot write {path}: {exc.strerror or exc}") from None
        self.report({"INFO"}, f"line map written to {path}")
        return {"FINISHED"}


class SEMM_OT_import_line_map(_SketchOperator, bpy.types.Operator):
    """Apply an edited line-map image (a file, or an image painted in Blender) as the face's wrinkle lines"""

    bl_idname = "semm.import_line_map"
    bl_label = "Import Line Map"

    filepath: bpy.props.StringProperty(subtype="FILE_PATH", options={"PATH_SUPPORTS_BLEND_RELATIVE"})
    image: bpy.props.StringProperty(name="Image", description="An image datablock to read instead of a file")

    def invoke(self, context, event):
        if self.image:
            return self.execute(context)
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def run(self, context, face):
        if self.image:
            image = bpy.data.images.get(self.image)
            if image is None:
                raise RigError(f"no image named {self.image!r} in this file")
            lines = sketch.read_line_image(image)
        else:
            lines = read_line_image(blend_path(self.filepath, "a line-map image file"))
        if not sketch.edit_lines(face, after=lines):
            self.report({"WARNING"}, "the line map equals the current one; nothing changed")
        return {"FINISHED"}


CLASSES = (SEMM_OT_sketch_start, SEMM_OT_sketch_apply, SEMM_OT_sketch_clear, SEMM_OT_sketch_undo,
           SEMM_OT_export_line_map, SEMM_OT_import_line_map)


register, unregister = bpy.utils.register_classes_factory(CLASSES)
