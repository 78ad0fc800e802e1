"""The sidebar panel (3D View > N panel > "SEMM"): landmarks, age, identity, sketching, baking, live switch,
channel mapping."""

from __future__ import annotations

import bpy

from semm_model.maps.detail_maps import EYE_CORNERS_MM
from semm_model.region_strengths import REGIONS

from . import deformation, rig_settings

SUBDIVISION_HINT = ("Displacement moves the mesh's vertices: add a Subdivision Surface modifier (Adaptive in Cycles) "
                    "for wrinkles finer than the mesh; the bump shows them until then")


def depth_text(ob) -> str:
    """The panel's deep-wrinkle line: millimetres on the face (scaled to its measured size) and the scene units
    they come to, which differ on a head modelled or scaled to another size."""
    s = ob.semm
    world = sum(abs(x) for x in ob.matrix_world.to_scale()) / 3  # as the viewport shows it, scale included
    mm = 0.2 * s.depth_mm
    size = (f"eyes {EYE_CORNERS_MM * s.units_per_mm * world:.4g} scene units apart" if s.units_per_mm
            else "size not measured: a head in metres assumed")
    return f"Deep wrinkle: {mm:.2f} mm, about {mm * (s.units_per_mm or rig_settings.METRES) * world:#.2g} units ({size})"


def displacement_hint(ob) -> str | None:
    """What the face needs for true displacement, or None: the rig sets its materials to Displacement and Bump
    and adds no modifier, so a mesh without a Subdivision Surface modifier displaces only at its vertices."""
    if any(m.type == "SUBSURF" and m.show_render for m in ob.modifiers):
        return None
    return SUBDIVISION_HINT


def shape_key_hint(ob) -> str | None:
    """A hint for a head without expression shape keys (it can only preview age), or None."""
    keys = ob.data.shape_keys
    if keys is not None and len(keys.key_blocks) > 1:
        return None
    return "No shape keys: the wrinkles follow age only; add the 51 expression keys, then sculpt or key them"


def inferred_text(ob) -> str:
    """The panel's line for a DEFORMATION rig: the strongest channels its last frame's strain inferred."""
    shown = deformation.shown_channels(ob)
    return "Inferred: " + (", ".join(f"{n} {w:.2f}" for n, w in shown) if shown else "none (at rest)")


def draw_regions(layout, regions) -> None:
    """The collapsible box of the change's weights by region: the overall strength, then each region's
    strength and curve (all keyframable: hover and press I)."""
    box = layout.box()
    row = box.row()
    row.prop(regions, "show", icon="TRIA_DOWN" if regions.show else "TRIA_RIGHT", emboss=False)
    row.prop(regions, "strength", text="Overall")
    if not regions.show:
        return
    for name in REGIONS:
        row = box.row(align=True)
        row.label(text=name.replace("_", " ").capitalize())
        row.prop(getattr(regions, name), "strength", text="")
        row.prop(getattr(regions, name), "curve", text="Curve")


class SEMM_PT_rig(bpy.types.Panel):
    bl_label = "Wrinkle Rig"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "SEMM"

    def draw(self, context):
        layout, ob = self.layout, context.active_object
        if ob is None or ob.type != "MESH":
            layout.label(text="Select the face mesh")
            return
        s = ob.semm
        if not s.is_rig:
            box = layout.box()
            box.label(text="Any face: landmarks to the SEMM UV layer", icon="UV")
            row = box.row(align=True)
            row.operator("semm.assign_landmark")
            row.operator("semm.import_landmarks", text="Import")
            row = box.row(align=True)
            row.operator("semm.make_semm_uv")
            row.operator("semm.clear_landmarks", text="", icon="X")
            layout.prop(s, "source")
            layout.operator("semm.setup_rig")
            if s.source == "SHAPE_KEYS" and shape_key_hint(ob):
                layout.label(text=shape_key_hint(ob), icon="INFO")
                layout.operator("semm.add_expression_keys")
            return
        if s.last_error:
            layout.label(text=s.last_error, icon="ERROR")
        row = layout.row()
        row.prop(s, "live")
        row.operator("semm.update", text="Update")
        if s.shader_rig:  # its years driver reads the object's own property (keyable without SEMM)
            layout.prop(ob, '["semm_age"]', text="Age (shader rig)")
        else:
            layout.prop(s, "age")
        layout.prop(s, "depth_mm", text="Depth (mm per unit)")
        layout.prop(s, "features", slider=True)
        layout.prop(s, "detail_size")
        layout.label(text=depth_text(ob))
        if displacement_hint(ob):
            layout.label(text=displacement_hint(ob), icon="MOD_SUBSURF")
        draw_regions(layout, s.regions)
        box = layout.box()
        box.prop(s, "identity_source")
        if s.identity_source == "FILE":
            box.prop(s, "identity_file")
        else:
            box.prop(s, "identity_seed")
            box.prop(s, "identity_age")
        box.operator("semm.update", text="Re-encode identity (drops sketch edits)").reencode = True
        box.operator("semm.identity_from_scan", icon="MESH_MONKEY")
        box = layout.box()
        box.label(text="Sketch wrinkles", icon="GREASEPENCIL")
        row = box.row(align=True)
        row.operator("semm.sketch_start", text="Start")
        row.operator("semm.sketch_apply", text="Apply")
        row.operator("semm.sketch_clear", text="Clear")
        row = box.row(align=True)
        row.operator("semm.sketch_undo", text="Undo sketch")
        row.operator("semm.export_line_map", text="Export lines")
        row.operator("semm.import_line_map", text="Import lines")
        box = layout.box()
        box.label(text="Bake", icon="RENDER_ANIMATION")
        row = box.row(align=True)
        row.operator("semm.bake", text="Image sequence")
        row.operator("semm.bake_to_uv", text="Into own UVs")
        box = layout.box()
        box.label(text="Shader rig (no Python per frame)" if s.shader_rig else "Live rig", icon="NODETREE")
        row = box.row(align=True)
        row.operator("semm.use_shader_rig", text="Shader rig")
        row.operator("semm.use_live_rig", text="Live rig")
        box.operator("semm.export_engine", text="Export for engine", icon="EXPORT")
        box = layout.box()
        box.prop(s, "source")
        if s.source == "DEFORMATION":
            box.label(text=inferred_text(ob), icon="MOD_SIMPLEDEFORM")
        elif shape_key_hint(ob):
            box.label(text=shape_key_hint(ob), icon="INFO")
            box.operator("semm.add_expression_keys")
        unmapped = [c.name for c in s.channels if not c.shape_keys]
        box.label(text=f"Channels: {len(s.channels) - len(unmapped)} mapped, {len(unmapped)} unmapped")
        for c in s.channels:
            row = box.row(align=True)
            row.label(text=c.name, icon="CHECKMARK" if c.shape_keys else "BLANK1")
            row.prop(c, "shape_keys", text="")
            row.prop(c, "gain", text="")


def register() -> None:
    bpy.utils.register_class(SEMM_PT_rig)


def unregister() -> None:
    bpy.utils.unregister_class(SEMM_PT_rig)
