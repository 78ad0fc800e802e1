"""The Blender rig in-process (bpy module): setup, live update from shape keys and age, cache, reopening,
and clear errors. Uses a small seeded model; `test_rig_default_model.py` checks what the trained one does."""

import numpy as np
import pytest

from helpers import detail_pixels as pixels, linked_face, make_face, shown_map
from semm_model.maps.detail_maps import downsample

bpy = pytest.importorskip("bpy")
from semm_blender import identity_store, material, per_frame, session  # noqa: E402


pytestmark = pytest.mark.usefixtures("blender", "empty_scene")


def test_setup_builds_image_material_and_mapping():
    ob = make_face()
    assert bpy.ops.semm.setup_rig() == {"FINISHED"}
    s = ob.semm
    assert s.is_rig and s.identity_code
    assert tuple(s.image.size) == (256, 256) and s.image.is_float
    assert s.image.colorspace_settings.name == "Non-Color"
    by_name = {c.name: c.shape_keys for c in s.channels}
    assert len(s.channels) == 51
    assert by_name["browInnerUp"] == "browInnerUp" and by_name["mouthSmileLeft"] == "mouthSmile_L"
    assert by_name["eyeBlinkLeft"] == ""  # unmapped channels stay visible, empty
    s.channels[0].gain = 1e6  # a typo in the panel: the gain stops at the model's range, not at a million
    assert s.channels[0].gain == 4.0
    nt = ob.data.materials[0].node_tree
    uv = next(n for n in nt.nodes if n.type == "UVMAP")
    assert uv.uv_map == "SEMM"
    out = next(n for n in nt.nodes if n.type == "OUTPUT_MATERIAL")
    assert out.inputs["Displacement"].is_linked
    assert np.abs(pixels(ob)).max() > 0  # the current frame's map is written at once


def test_a_frame_change_reads_the_identity_and_never_makes_its_image(monkeypatch):
    ob = make_face()
    bpy.ops.semm.setup_rig()
    ob.data.shape_keys.key_blocks["browInnerUp"].value = 0.0
    shown = pixels(ob)
    session.set_model(session.model())  # a new session: nothing decoded or cached
    monkeypatch.setattr(identity_store, "_make_identity_image", lambda *_: pytest.fail("made in the frame handler"))
    ob.data.shape_keys.key_blocks["browInnerUp"].value = 1.0
    bpy.context.scene.frame_set(2)
    assert not ob.semm.last_error and not np.allclose(pixels(ob), shown)
    monkeypatch.undo()
    ob.semm.detail_size = "512"  # the identity changed size: its image is made there, not per frame
    assert tuple(ob.semm.identity_image.size) == (512, 512)


def test_shape_key_animation_drives_the_map_and_equal_frames_hit_the_cache():
    ob = make_face()
    bpy.ops.semm.setup_rig()
    kb = ob.data.shape_keys.key_blocks["browInnerUp"]
    kb.value = 0.0
    kb.keyframe_insert("value", frame=1)
    kb.value = 1.0
    kb.keyframe_insert("value", frame=10)
    scene = bpy.context.scene
    scene.frame_set(1)
    rest = pixels(ob).copy()
    scene.frame_set(10)
    raised = pixels(ob).copy()
    assert not np.allclose(rest, raised)
    assert np.array_equal(raised, downsample(per_frame.current_map(ob)))  # what the material shows, composed
    misses = session.FIELD_CACHE.misses
    scene.frame_set(1)
    scene.frame_set(10)
    assert session.FIELD_CACHE.misses == misses  # both frames came from the cache
    assert np.array_equal(pixels(ob), raised)
    ob.semm.live = False
    scene.frame_set(1)
    assert np.array_equal(pixels(ob), raised)  # the off switch holds the map


def test_age_is_keyframable_and_changes_the_map():
    ob = make_face(keys=())
    assert bpy.ops.semm.setup_rig() == {"FINISHED"}  # no shape keys: a warning, the rig runs on age
    ob.semm.age = 20
    ob.keyframe_insert("semm.age", frame=1)
    ob.semm.age = 70
    ob.keyframe_insert("semm.age", frame=20)
    bpy.context.scene.frame_set(1)
    young = pixels(ob).copy()
    bpy.context.scene.frame_set(20)
    assert abs(ob.semm.age - 70) < 1e-5
    assert not np.allclose(young, pixels(ob))


def test_a_saved_file_reopens_with_the_same_map_at_the_same_frame(tmp_path):
    ob = make_face()
    bpy.ops.semm.setup_rig()
    kb = ob.data.shape_keys.key_blocks["mouthSmile_L"]
    kb.value = 0.2
    kb.keyframe_insert("value", frame=1)
    kb.value = 0.9
    kb.keyframe_insert("value", frame=5)
    bpy.context.scene.frame_set(4)
    before = pixels(ob).copy()
    path = str(tmp_path / "rig.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.read_homefile(use_empty=True)
    session.FIELD_CACHE.clear()
    bpy.ops.wm.open_mainfile(filepath=path)
    ob = bpy.data.objects["Face"]
    code = ob.semm.identity_code
    bpy.context.scene.frame_set(4)
    assert ob.semm.identity_code == code  # no re-encoding on open
    assert np.array_equal(pixels(ob), before)


def test_errors_are_clear_and_never_break_playback():
    make_face(name="NoUV", uv=None)
    with pytest.raises(RuntimeError, match="no UV map"):
        bpy.ops.semm.setup_rig()
    make_face(name="OtherUV", uv="UVMap")
    with pytest.raises(RuntimeError, match="no 'SEMM' UV layer"):
        bpy.ops.semm.setup_rig()
    for op in (bpy.ops.semm.identity_from_scan, bpy.ops.semm.update, bpy.ops.semm.bake, bpy.ops.semm.bake_to_uv):
        with pytest.raises(RuntimeError, match="set up as a wrinkle rig"):  # a sentence, not a bare poll failure
            op()
    ob = make_face(name="Rigged")
    bpy.ops.semm.setup_rig()
    ob.semm.image.scale(128, 128)  # someone resized the detail image
    bpy.context.scene.frame_set(3)  # must not raise
    assert "must be 256 x 256" in ob.semm.last_error


def test_identity_from_a_map_file_and_re_encoding(tmp_path):
    from semm_model.io.map_files import write_png16
    rng = np.random.default_rng(4)
    d = rng.normal(0, 0.05, (256, 256)).astype(np.float32)
    d[100:103, 40:200] -= 0.3
    write_png16(tmp_path / "scan.png", d)
    ob = make_face()
    ob.semm.identity_source = "FILE"
    ob.semm.identity_file = str(tmp_path / "missing.png")
    with pytest.raises(RuntimeError, match="identity map not found"):
        bpy.ops.semm.setup_rig()
    ob.semm.identity_file = str(tmp_path / "scan.png")
    assert bpy.ops.semm.setup_rig() == {"FINISHED"}
    from_file = ob.semm.identity_code
    ob.semm.identity_source = "GENERATED"
    assert bpy.ops.semm.update(reencode=True) == {"FINISHED"}
    assert ob.semm.identity_code != from_file


def test_every_panel_button_names_a_registered_operator():
    import re
    from pathlib import Path
    source = (Path(__file__).resolve().parents[2] / "semm_blender" / "panel.py").read_text()
    ids = re.findall(r'operator\("([a-z_]+)\.([a-z_]+)"', source)
    assert len(ids) >= 15
    for module, name in ids:
        assert getattr(getattr(bpy.ops, module), name).get_rna_type() is not None, f"{module}.{name}"


def _world_depth(ob):
    """World-space displacement and bump distance per model unit that the rig's material applies."""
    nodes = ob.data.materials[0].node_tree.nodes
    return (nodes[material.MATERIAL_NODE_PREFIX + "Displacement"].inputs["Scale"].default_value * ob.scale.x,
            nodes[material.MATERIAL_NODE_PREFIX + "Bump"].inputs["Distance"].default_value)


def test_a_head_in_any_units_and_scale_gets_the_same_wrinkle_depth_in_millimetres():
    from mathutils import Matrix
    from semm_model.face.canonical_frame import canonical_uv
    from semm_model.maps.detail_maps import EYE_CORNERS_MM
    metres = make_face("Metres")
    bpy.ops.semm.setup_rig()
    eyes = 0.2 * np.linalg.norm(canonical_uv("45") - canonical_uv("36"))  # the 0.2 m grid's "eye corners"
    assert metres.semm.units_per_mm * EYE_CORNERS_MM == pytest.approx(eyes, rel=1e-3)
    big = make_face("Tenth millimetres")  # the mesh in 0.1 mm units, shown at metre size by the object scale
    big.data.transform(Matrix.Scale(5000, 4))
    big.scale = (0.0002,) * 3
    bpy.context.view_layer.update()
    bpy.ops.semm.setup_rig()
    assert big.semm.units_per_mm == pytest.approx(5000 * metres.semm.units_per_mm, rel=1e-3)
    assert _world_depth(big) == pytest.approx(_world_depth(metres), rel=1e-3)
    assert _world_depth(metres)[0] == pytest.approx(3.0 * eyes / EYE_CORNERS_MM, rel=1e-3)  # 3 mm per unit
    big.semm.depth_mm = 6.0  # the panel's Depth takes effect at once, in millimetres
    assert _world_depth(big)[0] == pytest.approx(2 * _world_depth(metres)[0], rel=1e-3)


def test_every_operator_reports_through_the_one_mixin():
    import importlib
    import pkgutil

    import semm_blender
    from semm_blender.reporting import ReportingOperator
    ops = [cls for info in pkgutil.iter_modules(semm_blender.__path__) if info.name != "__main__"
           for cls in vars(importlib.import_module(f"semm_blender.{info.name}")).values()
           if isinstance(cls, type) and issubclass(cls, bpy.types.Operator) and cls.__module__.startswith("semm_blender")]
    assert len(ops) >= 17
    assert [c.__name__ for c in ops if not issubclass(c, ReportingOperator)] == []
    assert [c.__name__ for c in ops if "execute" in vars(c)] == []  # errors become reports in one place


def test_a_nan_age_or_depth_never_reaches_the_image():
    ob = make_face()
    bpy.ops.semm.setup_rig()
    good = pixels(ob)
    ob.semm.age = float("nan")  # what an F-curve key or a script can set: the property's limits do not stop it
    bpy.context.scene.frame_set(2)
    assert "Age is nan" in ob.semm.last_error and "between 0 and 120" in ob.semm.last_error
    assert np.isfinite(pixels(ob)).all() and np.array_equal(pixels(ob), good)
    with pytest.raises(RuntimeError, match="Age is nan"):
        bpy.ops.semm.update()
    ob.semm.age = 30.0
    ob.semm.channels[0].gain = float("nan")  # a channel gain keyed NaN
    with pytest.raises(RuntimeError, match="gain of channel .* is nan"):
        bpy.ops.semm.update()
    ob.semm.channels[0].gain = 1.0
    ob.semm.depth_mm = float("nan")
    with pytest.raises(RuntimeError, match="Depth is nan"):
        bpy.ops.semm.bake(directory=str(__import__("tempfile").mkdtemp()), frame_start=1, frame_end=1, normals=True)


def test_setup_copes_with_odd_materials_and_a_deleted_image():
    ob = make_face()
    bare = bpy.data.materials.new("no output")
    nodes = bare.node_tree.nodes
    for node in [n for n in nodes if n.type == "OUTPUT_MATERIAL"]:
        nodes.remove(node)
    ob.data.materials.append(bare)
    ob.data.materials.append(None)  # an empty slot
    assert bpy.ops.semm.setup_rig() == {"FINISHED"}
    for mat in ob.data.materials:
        assert mat is not None and mat.node_tree.nodes.get("SEMM Detail") is not None
        out = next(n for n in mat.node_tree.nodes if n.type == "OUTPUT_MATERIAL")
        assert out.inputs["Displacement"].is_linked
    bpy.data.images.remove(ob.semm.image)
    with pytest.raises(RuntimeError, match="detail image was deleted; run Setup Wrinkle Rig again"):
        bpy.ops.semm.update()
    assert bpy.ops.semm.setup_rig() == {"FINISHED"} and ob.semm.image is not None


def test_a_linked_rig_is_refused_with_what_to_do(tmp_path):
    ob = make_face()
    bpy.ops.semm.setup_rig()
    linked = linked_face(tmp_path)
    code = linked.semm.identity_code
    for op, kwargs in ((bpy.ops.semm.setup_rig, {}), (bpy.ops.semm.bake, {"directory": str(tmp_path / "b")}),
                       (bpy.ops.semm.import_capture, {"filepath": str(tmp_path / "x.csv")})):
        with pytest.raises(RuntimeError, match="is linked from .*make it local first"):
            op(**kwargs)
    assert linked.semm.identity_code == code and not (tmp_path / "b").exists()


def test_blend_relative_paths_in_a_file_never_saved_are_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # `//` must not quietly mean the working folder
    (tmp_path / "take.csv").write_text("Timecode,BlendShapeCount,JawOpen\n00:00:00:00,1,0.5\n")
    ob = make_face()
    bpy.ops.semm.setup_rig()
    with pytest.raises(RuntimeError, match="//take.csv is relative to the .blend, which is not saved yet"):
        bpy.ops.semm.import_capture(filepath="//take.csv")
    ob.semm.identity_source, ob.semm.identity_file = "FILE", "//scan.png"
    with pytest.raises(RuntimeError, match="not saved yet"):
        bpy.ops.semm.update(reencode=True)
    ob.semm.depth_mm = float("nan")  # a script's NaN: the panel says so, no traceback, the material keeps its value
    assert "Depth is nan" in ob.semm.last_error
    node = ob.data.materials[0].node_tree.nodes["SEMM Displacement"]
    assert np.isfinite(node.inputs["Scale"].default_value)


def test_a_layered_bake_whose_identity_file_was_deleted_says_so_on_reopening(tmp_path):
    from semm_model.io.bake_files import IDENTITY_FILE
    make_face()
    bpy.ops.semm.setup_rig()
    path = tmp_path / "face.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    assert bpy.ops.semm.bake(directory="//maps", frame_start=1, frame_end=2, layered=True) == {"FINISHED"}
    bpy.ops.wm.save_mainfile()
    bpy.ops.wm.open_mainfile(filepath=str(path))  # all there: no word, and Update works
    assert bpy.data.objects["Face"].semm.last_error == "" and bpy.ops.semm.update() == {"FINISHED"}
    (tmp_path / "maps" / IDENTITY_FILE).write_bytes(b"\x89PNG truncated")
    bpy.ops.wm.open_mainfile(filepath=str(path))
    with pytest.raises(RuntimeError, match="which is missing or unreadable"):
        bpy.ops.semm.update()
    (tmp_path / "maps" / IDENTITY_FILE).unlink()
    bpy.ops.wm.open_mainfile(filepath=str(path))
    ob = bpy.data.objects["Face"]
    assert IDENTITY_FILE in ob.semm.last_error and "missing or unreadable; put the file back" in ob.semm.last_error
    with pytest.raises(RuntimeError, match=f"reads .* from .*{IDENTITY_FILE}, which is missing or unreadable"):
        bpy.ops.semm.update()


def test_setup_gives_the_face_its_own_copy_of_a_material_the_eyes_share(capfd):
    ob = make_face()
    skin = bpy.data.materials.new("Skin")
    ob.data.materials.append(skin)
    eyes = bpy.data.objects.new("Eyes", bpy.data.meshes.new("Eyes"))
    eyes.data.materials.append(skin)
    bpy.context.scene.collection.objects.link(eyes)
    assert bpy.ops.semm.setup_rig() == {"FINISHED"}
    assert ob.data.materials[0] != skin and eyes.data.materials[0] == skin
    assert not [n for n in skin.node_tree.nodes if n.name.startswith(material.MATERIAL_NODE_PREFIX)]
    assert ob.data.materials[0].node_tree.nodes.get("SEMM Detail") is not None
    assert "Face: wrinkle rig ready; its material Skin is shared with other objects, so it now has its own copy" \
        in capfd.readouterr().out
    assert bpy.ops.semm.setup_rig() == {"FINISHED"} and ob.data.materials[0].users == 1  # no copy of the copy


def test_a_head_without_shape_keys_gets_the_51_expression_keys():
    from semm_blender import panel
    ob = make_face(keys=())
    assert panel.shape_key_hint(ob)
    assert bpy.ops.semm.add_expression_keys() == {"FINISHED"}  # before setup: setup maps them
    assert len(ob.data.shape_keys.key_blocks) == 52 and panel.shape_key_hint(ob) is None
    assert {kb.value for kb in ob.data.shape_keys.key_blocks[1:]} == {0.0}  # the face at rest
    bpy.ops.semm.setup_rig()
    assert all(c.shape_keys for c in ob.semm.channels)
    rest = pixels(ob).copy()
    ob.data.shape_keys.key_blocks["browInnerUp"].value = 1.0
    bpy.ops.semm.update()
    assert not np.array_equal(pixels(ob), rest)
    assert bpy.ops.semm.add_expression_keys() == {"FINISHED"} and len(ob.data.shape_keys.key_blocks) == 52
    other = make_face("Other")  # a rig with 4 keys: the 47 others are added and mapped at once
    bpy.ops.semm.setup_rig()
    assert bpy.ops.semm.add_expression_keys() == {"FINISHED"}
    assert len(other.data.shape_keys.key_blocks) == 52 and all(c.shape_keys for c in other.semm.channels)
    assert other.semm.channels[30].shape_keys == "mouthSmile_L"


def test_setup_again_keeps_the_detail_size_a_scan_identity_was_made_at(tmp_path):
    from semm_model.io.map_files import write_map
    ob = make_face()
    bpy.ops.semm.setup_rig()
    write_map(tmp_path / "scan_detail.exr", np.zeros((256, 256), np.float32))  # Identity from Scan at 256
    ob.semm.identity_source, ob.semm.identity_file = "FILE", str(tmp_path / "scan_detail.exr")
    ob.semm.detail_size = "512"
    assert bpy.ops.semm.setup_rig() == {"FINISHED"}  # e.g. after adding shape keys: the order does not matter
    assert ob.semm.detail_size == "512" and tuple(ob.semm.identity_image.size) == (512, 512)


def test_the_deep_wrinkle_line_gives_scene_units_and_the_subdivision_hint():
    from semm_blender import panel
    ob = make_face()
    bpy.ops.semm.setup_rig()
    mm = 0.2 * ob.semm.depth_mm
    units = mm * ob.semm.units_per_mm
    assert f"Deep wrinkle: {mm:.2f} mm, about {units:#.2g} units" in panel.depth_text(ob)
    ob.scale = (10.0,) * 3  # a 10x head: the same millimetres on the face, ten times the scene units
    bpy.context.view_layer.update()
    assert f"Deep wrinkle: {mm:.2f} mm, about {10 * units:#.2g} units" in panel.depth_text(ob)
    assert {m.displacement_method for m in ob.data.materials} == {"BOTH"} and not ob.modifiers
    assert "Subdivision Surface modifier" in panel.displacement_hint(ob)
    ob.modifiers.new("Subdivision", "SUBSURF")
    assert panel.displacement_hint(ob) is None


def test_a_shift_d_copy_of_a_live_rig_never_writes_the_originals_image_and_update_makes_it_its_own():
    ob = make_face()
    bpy.ops.semm.setup_rig()
    bpy.ops.object.duplicate()  # Shift+D: a new mesh and its shape keys, the same material and detail image
    copy = bpy.context.active_object
    copy.data.shape_keys.key_blocks["browInnerUp"].value = 1.0
    bpy.context.scene.frame_set(2)
    assert "Face.001 shares its material or detail image with Face" in copy.semm.last_error and not ob.semm.last_error
    assert np.array_equal(shown_map(ob), per_frame.current_map(ob))  # the original's map, not the copy's
    assert bpy.ops.semm.update() == {"FINISHED"} and not copy.semm.last_error
    assert copy.semm.image != ob.semm.image and copy.data.materials[0] != ob.data.materials[0]
    bpy.context.scene.frame_set(3)
    for face in (ob, copy):
        assert not face.semm.last_error and np.array_equal(shown_map(face), per_frame.current_map(face))
    assert not np.array_equal(shown_map(ob), shown_map(copy))
