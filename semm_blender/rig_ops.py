"""Rig operators: `semm.setup_rig`, `semm.update`, `semm.identity_from_scan` (`rig`)."""

from __future__ import annotations

from pathlib import Path

import bpy

from semm_model.face.landmark_files import read_landmark_file
from semm_model.io.map_files import write_map

from . import blender_data, identity_store, material, rig, rig_settings
from .reporting import ReportingOperator, needs_rig


class SEMM_OT_setup_rig(ReportingOperator, bpy.types.Operator):
    """Make the active mesh a wrinkle rig: detail image, material, channel mapping and identity"""

    bl_idname = "semm.setup_rig"
    bl_label = "Setup Wrinkle Rig"

    def run(self, context, ob):
        copied = []
        for w in rig.setup(ob, copied):
            self.report({"WARNING"}, w)
        self.report({"INFO"}, "; ".join([f"{ob.name}: wrinkle rig ready", *copied]))


class SEMM_OT_update(ReportingOperator, bpy.types.Operator):
    """Recompute the active rig's wrinkle map now (re-encodes the identity when asked)"""

    bl_idname = "semm.update"
    bl_label = "Update Wrinkles"

    reencode: bpy.props.BoolProperty(name="Re-encode identity", default=False)
    poll = classmethod(needs_rig)

    def run(self, context, ob):
        self.make_own(ob)
        if self.reencode:
            blender_data.require_local(ob, "re-encode its identity")
            identity_store.encode_identity(ob)
        material.check_images(ob)
        rig.refresh(ob)
        ob.semm.last_error = ""  # what the panel showed (a baked file missing, say) is mended


class SEMM_OT_identity_from_scan(ReportingOperator, bpy.types.Operator):
    """Turn a detailed head scan into the active rig's identity (its displacement map in the canonical frame, at
    the rig's detail size)"""

    bl_idname = "semm.identity_from_scan"
    bl_label = "Identity from Scan"

    filepath: bpy.props.StringProperty(name="Scan", subtype="FILE_PATH", description="OBJ, PLY or GLB",
                                        options={"PATH_SUPPORTS_BLEND_RELATIVE"})
    landmarks: bpy.props.StringProperty(name="Landmarks", subtype="FILE_PATH",
                                        options={"PATH_SUPPORTS_BLEND_RELATIVE"},
                                        description="`NAME X Y Z` (scan units) or `NAME VERTEX_ID` per line")
    output: bpy.props.StringProperty(name="Map file", subtype="FILE_PATH", default="",
                                     options={"PATH_SUPPORTS_BLEND_RELATIVE"},
                                     description="Where to write the map (default: beside the scan, .exr)")
    mm_per_unit: bpy.props.FloatProperty(name="mm per scan unit", default=0.0, min=0.0,
                                         description="0: from the eye-corner distance")

    poll = classmethod(needs_rig)

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def run(self, context, ob):
        from semm_model.face.scan import scan_to_displacement
        blender_data.require_local(ob, "give it an identity from a scan")
        scan = Path(blender_data.blend_path(self.filepath, "a scan file (OBJ, PLY or GLB)"))
        out = Path(blender_data.blend_path(self.output, "a map file")) if self.output else scan.with_name(scan.stem + "_detail.exr")
        marks = read_landmark_file(blender_data.blend_path(self.landmarks, "a landmark file (`NAME X Y Z` per line)"))
        notes = []  # how fine a detail the scan's edges carry
        write_map(out, scan_to_displacement(scan, marks, self.mm_per_unit or None, size=rig_settings.detail_size(ob),
                                            notes=notes))
        ob.semm.identity_source, ob.semm.identity_file = "FILE", str(out)
        identity_store.encode_identity(ob)
        rig.refresh(ob)
        self.report({"INFO"}, f"{ob.name}: identity from {scan.name} (map written to {out}); {' '.join(notes)}")


class SEMM_OT_add_expression_keys(ReportingOperator, bpy.types.Operator):
    """Add an empty shape key for each expression channel no key drives (named as the rig maps them): sculpt or
    key them to preview expressions on a head that has none"""

    bl_idname = "semm.add_expression_keys"
    bl_label = "Add the 51 Expression Keys (empty)"

    def run(self, context, ob):
        added = rig.add_expression_keys(ob)
        self.report({"INFO"}, f"{ob.name}: added {added} empty expression shape keys; sculpt or key them to preview "
                              "expressions")


CLASSES = (SEMM_OT_setup_rig, SEMM_OT_update, SEMM_OT_identity_from_scan, SEMM_OT_add_expression_keys)


register, unregister = bpy.utils.register_classes_factory(CLASSES)
