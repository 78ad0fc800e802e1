"""The shader rig (issue 22, Blender half): a face's basis in nodes and simple-expression drivers matches the
live rig's fields, needs no frame handler nor SEMM to play, and switches back in one click; the engine export
of a face evaluates to its live map."""

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from helpers import linked_face, make_face, shown_fields, shown_map

bpy = pytest.importorskip("bpy")
from semm_blender import (blender_data, identity_store, per_frame, rig_settings, session, shader_regions,  # noqa: E402
                          shader_rig)
from semm_blender.engine_export import export_engine  # noqa: E402
from semm_model import engine_export  # noqa: E402
from semm_model.change_model import compose  # noqa: E402
from semm_model.face.channel_mapping import expression_from_keys  # noqa: E402
from semm_model.face_basis import FaceBasis  # noqa: E402
from semm_model.region_strengths import REGIONS  # noqa: E402

pytestmark = pytest.mark.usefixtures("blender", "default_model", "empty_scene")
KEYS = ("mouthSmile_L", "mouthSmile_R", "browInnerUp", "jawOpen")
FRAMES = {1: (0.0, 0.0, 0.0, 0.0), 5: (1.0, 0.6, 0.3, 0.0), 9: (0.4, 1.0, 1.0, 0.8)}


def animated_face():
    ob = make_face(keys=KEYS)
    bpy.ops.semm.setup_rig()
    ob.semm.detail_size = "256"
    ob.semm.age = 45.0
    for i, name in enumerate(KEYS):
        kb = ob.data.shape_keys.key_blocks[name]
        for frame, values in FRAMES.items():
            kb.value = values[i]
            kb.keyframe_insert("value", frame=frame)
    return ob


def shown(ob, frame):
    bpy.context.scene.frame_set(frame)
    return shown_fields(ob)


def test_all_components_give_the_live_fields_and_8_stay_within_the_basis_error():
    ob = animated_face()
    assert bpy.ops.semm.use_shader_rig(components=52) == {"FINISHED"}
    assert ob.semm.shader_rig and not ob.semm.live
    for frame in FRAMES:
        got = shown(ob, frame)
        want = per_frame.current_fields(ob)
        scale = float(np.abs(want).max()) + 1e-3
        assert np.abs(got - want).max() <= 2e-3 * scale + 1e-4, frame  # half-float textures
    ob.semm.detail_size = "512"  # a new identity image: the basis is made again, read cubic as the fields are
    assert ob.semm.shader_rig and len([im for im in bpy.data.images if im.get(shader_rig.IMAGE_TAG)]) == 5  # atlases
    nodes = ob.data.materials[0].node_tree.nodes
    textures = [n for n in nodes if n.name.startswith(shader_rig.SHADER + "basis") and n.type == "TEX_IMAGE"]
    assert {n.interpolation for n in textures} == {"Cubic"}
    got = shown(ob, 9)
    fields = per_frame.current_fields(ob)
    assert np.abs(got - fields).max() <= 2e-3 * np.abs(fields).max() + 1e-4
    assert bpy.ops.semm.use_shader_rig(components=8) == {"FINISHED"}
    assert len([im for im in bpy.data.images if im.get(shader_rig.IMAGE_TAG)]) == 6  # 8 x 3 planes, 4 a texture
    basis = FaceBasis.from_code(session.model(), identity_store.detailed_code(ob), components=8,
                                features=ob.semm.features)
    for frame in FRAMES:
        got = shown(ob, frame)
        e = expression_from_keys(rig_settings.mapping(ob), rig_settings.shape_key_values(ob))
        assert np.abs(got - basis.fields(e, ob.semm.age)).max() <= 2e-3 * np.abs(got).max() + 1e-4
        # in the map: as close to the live map as the basis is (its measured error, with room for half floats)
        code = identity_store.detailed_code(ob)
        err = np.abs(compose(got, code.detail, code.detail_line_weight) - per_frame.current_map(ob)).max()
        best = np.abs(compose(basis.fields(e, ob.semm.age), code.detail, code.detail_line_weight)
                      - per_frame.current_map(ob)).max()
        assert err <= best + 2e-3, frame


def test_all_52_are_each_inputs_own_maps_built_in_a_few_nodes_and_show_the_live_fields():
    ob = animated_face()
    t0 = time.perf_counter()
    shader_rig.use_shader_rig(ob, 52)
    made = time.perf_counter() - t0
    nt = ob.data.materials[0].node_tree
    ours = [n for n in nt.nodes if n.name.startswith(shader_rig.SHADER)]
    # 4 mapped channels and years: a Value, a Combine XYZ and a Multiply Add each, the textures holding them
    assert not [n for n in ours if "mix" in n.name] and len(ours) < 40 and made < 5.0, (len(ours), made)
    assert all(fc.driver.is_simple_expression and fc.driver.is_valid for fc in nt.animation_data.drivers)
    for size in ("256", "1024"):  # Linear at 256, Cubic (the B-spline up()) at a detail size
        ob.semm.detail_size = size
        for frame in FRAMES:
            got, want = shown(ob, frame), per_frame.current_fields(ob)
            assert np.abs(got - want).max() <= 2.0 ** -10 * float(np.abs(want).max()) + 1e-6, (size, frame)
            code = identity_store.detailed_code(ob)
            frame_error = compose(got, code.detail, code.detail_line_weight) - per_frame.current_map(ob)
            assert np.abs(frame_error).max() < 2e-3, (size, frame)


def test_a_shader_rig_carries_the_region_strengths():
    ob = animated_face()
    r = ob.semm.regions
    r.forehead.strength, r.mouth.curve, r.cheek_left.strength, r.cheek_left.curve, r.strength = 0.0, 0.5, 1.8, 1.6, 1.3
    shader_rig.use_shader_rig(ob, 52)
    nt = ob.data.materials[0].node_tree
    assert all(fc.driver.is_simple_expression and fc.driver.is_valid for fc in nt.animation_data.drivers)
    assert shader_regions.built_level(ob) == "CURVES"  # the curves follow the keys through their activations
    for frame in FRAMES:  # exact: each input's own maps
        got, want = shown(ob, frame), per_frame.current_fields(ob)
        assert np.abs(got - want).max() <= 2e-3 * float(np.abs(want).max()) + 1e-5, frame
        e = np.clip(expression_from_keys(rig_settings.mapping(ob), rig_settings.shape_key_values(ob)), 0, 1)
        plain = session.model().fields(identity_store.detailed_code(ob), e, ob.semm.age, ob.semm.features)
        assert np.abs(want - plain).max() > 0.05 * np.abs(plain).max(), frame  # the weights change the fields
    shader_rig.use_shader_rig(ob, 8)
    model, code = session.model(), identity_store.detailed_code(ob)
    basis = FaceBasis.from_code(model, code, components=8, features=ob.semm.features)
    for frame in FRAMES:  # mixed: the basis weighted as engine_export.evaluate weights it
        got = shown(ob, frame)
        e = np.clip(expression_from_keys(rig_settings.mapping(ob), rig_settings.shape_key_values(ob)), 0, 1)
        moving, ageing = rig_settings.region_strengths(ob).gains(e, model.change_model.region_drive)
        want = moving * (basis.fields(e) - basis.mean) + ageing * basis.fields(None, ob.semm.age)
        assert np.abs(got - want).max() <= 2e-3 * float(np.abs(want).max()) + 1e-5, frame
    r.forehead.strength = r.mouth.curve = r.cheek_left.strength = r.cheek_left.curve = r.strength = 1.0
    shader_rig.use_shader_rig(ob, 8)
    assert not [im for im in bpy.data.images if im.name.startswith("SEMM regions")]  # all 1: no masks
    assert shader_regions.ACTIVATION not in ob and not ob.animation_data.drivers


def test_region_curves_over_all_51_channels_fit_in_drivers():
    from semm_model import vocabulary
    ob = make_face(keys=[c.arkit for c in vocabulary.CHANNELS])
    bpy.ops.semm.setup_rig()
    ob.semm.detail_size = "256"
    rng = np.random.default_rng(4)
    for kb, v in zip(ob.data.shape_keys.key_blocks[1:], rng.uniform(0, 1, 51) * (rng.uniform(size=51) < 0.4)):
        kb.value = v
    r = ob.semm.regions
    r.glabella.curve, r.nasolabial_left.curve, r.chin.strength, r.chin.curve = 0.3, 1.9, 0.4, 0.7
    shader_rig.use_shader_rig(ob, 52)
    drivers = ob.data.materials[0].node_tree.animation_data.drivers
    assert all(fc.driver.is_simple_expression and fc.driver.is_valid for fc in drivers)
    assert len(drivers) == 51 + 2 * (len(REGIONS) + 1) + 1  # the x's; per region and overall G and H; years; and
    # each region's activation on the object:
    parts = [fc.driver for fc in ob.animation_data.drivers if fc.data_path.startswith('["semm_region_')]
    assert len(parts) >= 3 * 6 and all(d.is_simple_expression and d.is_valid for d in parts)  # 51 channels in 255s
    got, want = shown(ob, 1), per_frame.current_fields(ob)
    assert np.abs(got - want).max() <= 2e-3 * float(np.abs(want).max()) + 1e-5


def test_drivers_are_simple_the_handler_skips_the_face_and_live_comes_back(tmp_path):
    ob = animated_face()
    bpy.context.scene.frame_set(5)
    live = np.array(ob.semm.image.pixels)
    bpy.ops.semm.use_shader_rig(components=8)
    nt = ob.data.materials[0].node_tree
    drivers = list(nt.animation_data.drivers)
    regions = [fc for fc in drivers if fc.data_path.startswith(f'nodes["{shader_regions.NODE}')]
    assert len(drivers) == len(KEYS) + 1 and not regions  # one per mapped channel and one for years; weights all 1
    assert all(fc.driver.is_simple_expression and fc.driver.is_valid for fc in drivers)
    bpy.context.scene.frame_set(9)
    assert np.array_equal(np.array(ob.semm.image.pixels), live)  # the fields image is untouched
    assert nt.nodes["SEMM Detail channels"].outputs[0].links == ()
    assert bpy.ops.semm.use_live_rig() == {"FINISHED"}
    assert ob.semm.live and not ob.semm.shader_rig
    assert not [n for n in nt.nodes if n.name.startswith(shader_rig.SHADER)] and not nt.animation_data.drivers
    assert not [im for im in bpy.data.images if im.get(shader_rig.IMAGE_TAG)]
    assert np.array_equal(shown_map(ob), per_frame.current_map(ob))  # frame 9, written by use_live_rig
    bpy.context.scene.frame_set(5)
    assert np.array_equal(np.array(ob.semm.image.pixels), live)  # the handler runs again
    bpy.ops.semm.use_shader_rig(components=2)
    ob.semm.channels[30].gain = 0.5  # a gain is in the drivers: Update makes the shader rig again
    assert bpy.ops.semm.update() == {"FINISHED"}
    assert any("0.5*" in fc.driver.expression for fc in nt.animation_data.drivers)
    assert bpy.ops.semm.bake(directory=str(tmp_path), frame_start=1, frame_end=2, layered=True) == {"FINISHED"}
    assert not ob.semm.shader_rig and not [n for n in nt.nodes if n.name.startswith(shader_rig.SHADER)]
    assert nt.nodes["SEMM Detail channels"].outputs[0].links  # the baked fields feed the composition


PLAIN_BLENDER = """
import json, sys, bpy
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
nt = bpy.data.objects["Face"].data.materials[0].node_tree
out = {"semm": hasattr(bpy.types.Object, "semm"), "frames": {}}
for frame in (1, 5, 9):
    bpy.context.scene.frame_set(frame)
    out["frames"][frame] = {n.name: n.outputs[0].default_value for n in nt.nodes if n.type == "VALUE"}
out["valid"] = all(fc.driver.is_valid for fc in nt.animation_data.drivers)
bpy.context.scene.frame_set(9)
bpy.context.scene.render.filepath = sys.argv[2]
bpy.ops.render.render(write_still=True)
print("RESULT" + json.dumps(out))
"""


def cycles_scene(pixels: int, samples: int):
    """The scene with an orthographic camera over the 0.2 m face and a sun, rendering EXRs in Cycles on the CPU."""
    scene = bpy.context.scene
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    cam.data.type, cam.data.ortho_scale, cam.location = "ORTHO", 0.25, (0.0, 0.0, 0.5)
    scene.collection.objects.link(cam)
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.rotation_euler = (0.6, 0.3, 0.0)
    scene.collection.objects.link(sun)
    scene.camera, scene.render.engine = cam, "CYCLES"
    scene.cycles.samples, scene.cycles.device = samples, "CPU"
    scene.render.resolution_x = scene.render.resolution_y = pixels
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "OPEN_EXR"
    return scene


def test_the_exact_shader_rig_renders_the_live_frame_to_half_floats_in_cycles(tmp_path):
    import OpenEXR
    ob = animated_face()
    ob.semm.detail_size = "1024"  # the textures' Cubic filter against the live fields image's
    ob.semm.regions.mouth.curve, ob.semm.regions.forehead.strength = 0.5, 0.3
    scene = cycles_scene(64, 4)

    def render(name, frame=9):
        if frame is not None:
            scene.frame_set(frame)
        scene.render.filepath = str(tmp_path / f"{name}.exr")
        bpy.ops.render.render(write_still=True)
        return np.asarray(OpenEXR.File(scene.render.filepath).channels()["RGBA"].pixels)[..., :3]

    rest, live = render("rest", 1), render("live")
    ob.semm.live = False  # the handler leaves the fields image: the live frame's fields rounded to half floats
    pixels = np.array(ob.semm.image.pixels, np.float32)
    ob.semm.image.pixels.foreach_set(pixels.astype(np.float16).astype(np.float32))
    halved = render("halved", None)
    ob.semm.live = True
    shader_rig.use_shader_rig(ob, 52)
    exact = render("exact")
    rounding = np.abs(halved - live)  # bump shading shows half-float rounding: seen 0.045 max, 7e-4 mean
    assert np.abs(exact - live).max() <= 1.2 * rounding.max() and np.abs(exact - live).mean() <= 1.2 * rounding.mean()
    assert np.abs(rest - live).max() > 4 * rounding.max() and rounding.max() < 0.1  # the wrinkles the frame shows


def test_a_saved_shader_rig_plays_in_a_blender_without_semm(tmp_path):
    ob = animated_face()
    for frame, strength in ((1, 0.5), (9, 1.8)):  # keyed region weights play there too
        ob.semm.regions.strength = ob.semm.regions.forehead.strength = strength
        ob.semm.regions.keyframe_insert("strength", frame=frame)
        ob.semm.regions.forehead.keyframe_insert("strength", frame=frame)
    ob.semm.regions.mouth.curve = 0.5  # its activation's drivers live on the object
    bpy.ops.semm.use_shader_rig(components=8)
    nt = ob.data.materials[0].node_tree
    want = {}
    for frame in FRAMES:
        bpy.context.scene.frame_set(frame)
        want[str(frame)] = {n.name: n.outputs[0].default_value for n in nt.nodes if n.type == "VALUE"}
    assert len({v[shader_regions.NODE + "years"] for v in want.values()}) == 1 and want["5"] != want["9"]  # keys
    assert want["1"][shader_regions.NODE + "expression overall"] == pytest.approx(0.5)  # the copied region keys
    assert want["9"][shader_regions.NODE + "expression overall"] == pytest.approx(1.8)
    scene = cycles_scene(16, 1)
    for frame in (1, 9):
        scene.frame_set(frame)
        scene.render.filepath = str(tmp_path / f"here{frame}.exr")
        bpy.ops.render.render(write_still=True)
    bpy.context.scene.frame_set(3)  # saved at another frame: the values must be the drivers', not the saved ones
    path = tmp_path / "shader_rig.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    run = subprocess.run([sys.executable, "-c", PLAIN_BLENDER, str(path), str(tmp_path / "there.exr")], cwd=tmp_path,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    got = json.loads(run.stdout.split("RESULT", 1)[1])
    assert not got["semm"]  # no SEMM in that process
    for frame, values in want.items():
        for name, value in values.items():
            assert got["frames"][frame][name] == pytest.approx(value, abs=1e-6), (frame, name)
    assert got["valid"]
    import OpenEXR
    rest, here, there = (np.asarray(OpenEXR.File(str(tmp_path / f)).channels()["RGBA"].pixels)
                         for f in ("here1.exr", "here9.exr", "there.exr"))
    assert here.shape == (16, 16, 4) and not np.array_equal(here, rest)  # the wrinkles show in the render
    assert np.array_equal(here, there)  # the same frame, rendered without SEMM


def test_the_engine_export_from_the_command_line_evaluates_to_the_live_map(tmp_path):
    from semm_blender.cli import run
    ob = animated_face()
    path = tmp_path / "face.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    assert run(["export-engine", str(path), "--out", str(tmp_path / "engine"), "--components", "52"]) == 0
    doc = engine_export.read(tmp_path / "engine")
    assert doc["components"] == 52
    assert {c["shape_key"] for c in doc["channels"]} - {None} == set(KEYS)
    ob = bpy.data.objects["Face"]
    for frame in (5, 9):
        bpy.context.scene.frame_set(frame)
        got = engine_export.evaluate(tmp_path / "engine", rig_settings.shape_key_values(ob), ob.semm.age)
        assert np.abs(got - per_frame.current_map(ob)).max() <= 2e-3, frame
    assert run(["export-engine", str(path), "--out", str(tmp_path / "e"), "--object", "Nope"]) == 1
    assert bpy.ops.semm.export_engine(directory=str(tmp_path / "op"), components=4) == {"FINISHED"}
    assert engine_export.read(tmp_path / "op")["components"] == 4


def test_an_exact_engine_export_evaluates_to_the_baked_frames(tmp_path):
    from semm_blender.cli import run
    from semm_model.io.bake_files import frame_path
    from semm_model.io.map_files import read_exr
    animated_face().semm.detail_size = "512"
    path = tmp_path / "face.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    assert run(["export-engine", str(path), "--out", str(tmp_path / "engine"), "--exact"]) == 0
    doc = engine_export.read(tmp_path / "engine")
    assert doc["per_input"] and doc["components"] == 52 and len(doc["textures"]) == 5 and doc["atlas"]["tiles"] == 3
    ob = bpy.data.objects["Face"]
    assert bpy.ops.semm.bake(directory=str(tmp_path / "bake"), frame_start=4, frame_end=9) == {"FINISHED"}
    for frame in (5, 7, 9):
        bpy.context.scene.frame_set(frame)
        got = engine_export.evaluate(tmp_path / "engine", rig_settings.shape_key_values(ob), ob.semm.age)
        baked = read_exr(frame_path(tmp_path / "bake", frame, "OPEN_EXR"), size=None)
        assert baked.shape == (512, 512) and np.abs(got - baked).max() <= 2e-3, frame
    with pytest.raises(SystemExit):  # argparse: not both
        run(["export-engine", str(path), "--out", str(tmp_path / "e"), "--exact", "--components", "4"])


def test_a_shader_rig_ages_with_the_age_keys():
    ob = animated_face()
    for frame, age in ((1, 30.0), (9, 70.0)):
        ob.semm.age = age
        ob.semm.keyframe_insert("age", frame=frame)
    assert bpy.ops.semm.use_shader_rig(components=52) == {"FINISHED"}
    for frame in (1, 5, 9):
        got = shown(ob, frame)
        assert abs(ob[shader_rig.AGE_PROPERTY] - ob.semm.age) < 1e-5, frame  # the copied keys follow the age's
        want = per_frame.current_fields(ob)
        assert np.abs(got - want).max() <= 2e-3 * (float(np.abs(want).max()) + 1e-3) + 1e-4, frame


def basis_images(ob):
    """The images the face's shader-rig texture nodes read."""
    return [n.image for m in ob.data.materials for n in m.node_tree.nodes
            if n.type == "TEX_IMAGE" and n.name.startswith(shader_rig.SHADER)
            and not n.name.startswith(shader_regions.NODE)]


def test_live_rig_on_a_shift_d_copy_leaves_the_original_shader_rig_as_it_was():
    ob = animated_face()
    bpy.ops.semm.use_shader_rig(components=2)
    before = shown(ob, 9)
    bpy.ops.object.duplicate()  # Shift+D: a new mesh, the same material
    copy = bpy.context.active_object
    assert copy != ob and copy.data.materials[0] == ob.data.materials[0]
    assert bpy.ops.semm.use_live_rig() == {"FINISHED"}
    assert copy.semm.live and not copy.semm.shader_rig and ob.semm.shader_rig
    assert copy.data.materials[0] != ob.data.materials[0] and copy.semm.image != ob.semm.image
    assert not basis_images(copy) and len(basis_images(ob)) == 2 and None not in basis_images(ob)
    assert all(fc.driver.is_valid for fc in ob.data.materials[0].node_tree.animation_data.drivers)
    assert np.array_equal(shown(ob, 9), before)  # the original's map still follows its drivers
    assert bpy.ops.semm.use_shader_rig(components=2) == {"FINISHED"}  # the copy's own basis, the original's kept
    assert set(basis_images(copy)).isdisjoint(basis_images(ob)) and np.array_equal(shown(ob, 9), before)


def test_switching_a_linked_duplicate_that_shares_the_mesh_is_refused():
    ob = animated_face()
    bpy.ops.semm.use_shader_rig(components=2)
    before = shown(ob, 9)
    bpy.ops.object.duplicate(linked=True)  # Alt+D: the same mesh, so the same material
    twin = bpy.context.active_object
    assert twin != ob and twin.data == ob.data
    for op in (bpy.ops.semm.use_live_rig, bpy.ops.semm.use_shader_rig, bpy.ops.semm.setup_rig, bpy.ops.semm.update):
        with pytest.raises(RuntimeError, match="shares its mesh with the rig Face .*Make Single User"):
            op()
    assert len(basis_images(ob)) == 2 and np.array_equal(shown(ob, 9), before) and twin.semm.image == ob.semm.image


def test_a_renamed_shader_rig_keeps_its_basis_when_a_new_face_takes_its_name():
    old = animated_face()
    bpy.ops.semm.use_shader_rig(components=2)
    before = shown(old, 9)
    old.name = "Old face"
    new = make_face()
    assert new.name == "Face"
    assert bpy.ops.semm.setup_rig() == {"FINISHED"} and new.semm.image != old.semm.image
    assert bpy.ops.semm.use_shader_rig(components=2) == {"FINISHED"}
    assert bpy.ops.semm.use_live_rig() == {"FINISHED"}
    assert len(basis_images(old)) == 2 and None not in basis_images(old)
    assert np.array_equal(shown(old, 9), before)


def test_live_rig_on_a_linked_shader_rig_is_refused(tmp_path):
    animated_face()
    bpy.ops.semm.use_shader_rig(components=2)
    linked = linked_face(tmp_path)
    nodes, code = len(linked.data.materials[0].node_tree.nodes), linked.semm.identity_code
    for op, kwargs in ((bpy.ops.semm.use_live_rig, {}), (bpy.ops.semm.use_shader_rig, {}),
                       (bpy.ops.semm.update, {"reencode": True}), (bpy.ops.semm.add_expression_keys, {}),
                       (bpy.ops.semm.identity_from_scan, {"filepath": str(tmp_path / "scan.obj")})):
        with pytest.raises(RuntimeError, match="is linked from .*make it local first"):
            op(**kwargs)
    assert len(linked.data.materials[0].node_tree.nodes) == nodes and len(basis_images(linked)) == 2
    assert linked.semm.identity_code == code and len(linked.data.shape_keys.key_blocks) == len(KEYS) + 1


def test_a_deleted_channels_node_is_one_sentence_and_leaves_no_images():
    ob = animated_face()
    nt = ob.data.materials[0].node_tree
    nt.nodes.remove(nt.nodes[shader_rig.CHANNELS])
    images = set(bpy.data.images)
    with pytest.raises(RuntimeError, match="node SEMM Detail channels of .* was deleted; run Setup Wrinkle Rig"):
        bpy.ops.semm.use_shader_rig(components=8)
    assert set(bpy.data.images) == images and not ob.semm.shader_rig
    assert bpy.ops.semm.setup_rig() == {"FINISHED"}  # rebuilds the material
    assert bpy.ops.semm.use_shader_rig(components=8) == {"FINISHED"} and len(basis_images(ob)) == 6


ODD_KEYS = ('jaw"Open', "mouth,SmileLeft", "brow\\InnerUp")


def test_shape_keys_named_with_quotes_commas_and_backslashes_drive_every_path(tmp_path):
    from semm_blender.capture import import_capture
    ob = make_face(keys=ODD_KEYS)
    bpy.ops.semm.setup_rig()
    ob.semm.detail_size = "256"
    mapped = [src.keys for src in rig_settings.mapping(ob) if src.keys]
    assert mapped == [(ODD_KEYS[2],), (ODD_KEYS[0],), (ODD_KEYS[1],)]
    for kb in ob.data.shape_keys.key_blocks[1:]:
        kb.value = 0.8
    assert bpy.ops.semm.use_shader_rig(components=52) == {"FINISHED"}
    drivers = ob.data.materials[0].node_tree.animation_data.drivers
    assert len([fc for fc in drivers if not fc.data_path.startswith(f'nodes["{shader_regions.NODE}')]) == 4
    assert all(fc.driver.is_valid and fc.driver.is_simple_expression for fc in drivers)  # the regions' read them too
    got, want = shown(ob, 1), per_frame.current_fields(ob)
    assert np.abs(got - want).max() <= 2e-3 * float(np.abs(want).max()) + 1e-4
    for kb in ob.data.shape_keys.key_blocks[1:]:
        kb.value = 0.0
    assert np.abs(shown(ob, 1) - got).max() > 1e-3  # the odd keys did drive it
    doc = json.loads(export_engine(ob, str(tmp_path / "engine"), 4).read_text())
    assert {c["shape_key"] for c in doc["channels"]} - {None} == set(ODD_KEYS)
    take = tmp_path / "take.csv"
    take.write_text("Timecode,BlendShapeCount,JawOpen,MouthSmileLeft\n00:00:00:00,2,0.5,0.25\n"
                    "00:00:00:01,2,0.6,0.3\n")
    import_capture(ob, str(take))
    from bpy_extras import anim_utils
    ad = ob.data.shape_keys.animation_data
    paths = {fc.data_path for fc in anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot).fcurves}
    assert paths == {blender_data.key_path(k) + ".value" for k in ODD_KEYS[:2]}
    bpy.context.scene.frame_set(1)
    assert ob.data.shape_keys.key_blocks[ODD_KEYS[1]].value == pytest.approx(0.25)


def test_a_shader_rig_whose_nodes_were_removed_says_so_and_is_not_remade_unlinked():
    ob = animated_face()
    bpy.ops.semm.use_shader_rig(components=2)
    nt = ob.data.materials[0].node_tree
    for node in [n for n in nt.nodes if n.name.startswith(shader_rig.SHADER)]:  # what an older copy's Live Rig did
        nt.nodes.remove(node)
    bpy.context.scene.frame_set(2)
    assert "shader-rig nodes or basis images were removed, so its map is frozen" in ob.semm.last_error
    with pytest.raises(RuntimeError, match=f"node {shader_rig.FIELDS_NODE} of .* was deleted; run Setup Wrinkle"):
        bpy.ops.semm.use_shader_rig(components=2)
    assert bpy.ops.semm.setup_rig() == {"FINISHED"} and bpy.ops.semm.use_shader_rig(components=52) == {"FINISHED"}
    got = shown(ob, 9)
    want = per_frame.current_fields(ob)
    assert ob.semm.last_error == "" and np.abs(got - want).max() <= 2e-3 * float(np.abs(want).max()) + 1e-4


def test_a_mapping_from_before_the_escaping_keeps_a_key_named_with_a_comma():
    from semm_model.face.channel_mapping import join_keys, split_keys
    assert split_keys(join_keys(ODD_KEYS)) == ODD_KEYS and split_keys("a,b,,c") == ("a", "b", "c")
    ob = make_face(keys=("mouth,SmileLeft", "jawOpen"))
    bpy.ops.semm.setup_rig()
    ob.semm.channels[30].shape_keys = "mouth,SmileLeft"  # as an older version stored it
    ob.semm.channels[19].shape_keys = "jawOpen,mouth,SmileLeft"  # a list, as typed: split at its commas
    found = {src.index: src.keys for src in rig_settings.mapping(ob)}
    assert found[30] == ("mouth,SmileLeft",) and found[19] == ("jawOpen", "mouth", "SmileLeft")


def test_a_shader_rig_shapes_its_regions_as_the_live_rig_keys_and_panel_included():
    ob = animated_face()
    r = ob.semm.regions
    for frame, forehead, overall in ((1, 0.0, 1.5), (9, 1.0, 0.8)):
        r.forehead.strength, r.strength = forehead, overall
        r.forehead.keyframe_insert("strength", frame=frame)
        r.keyframe_insert("strength", frame=frame)
    r.mouth.curve, r.cheek_right.strength, r.crow_left.curve = 0.5, 1.7, 2.0
    assert bpy.ops.semm.use_shader_rig(components=52) == {"FINISHED"}
    for frame in (1, 5, 9):
        got = shown(ob, frame)
        want = per_frame.current_fields(ob)
        assert np.abs(got - want).max() <= 2e-3 * (float(np.abs(want).max()) + 1e-3) + 1e-4, frame
    plain = np.abs(want - shown_fields_without_regions(ob)).max()
    assert plain > 1e-2 * np.abs(want).max()  # the regions matter at frame 9
    r.cheek_right.strength = 0.0  # in the panel: the shader rig takes it without being made again
    got, want = shown(ob, 9), per_frame.current_fields(ob)
    assert np.abs(got - want).max() <= 2e-3 * (float(np.abs(want).max()) + 1e-3) + 1e-4
    assert ob[shader_regions.PROPERTY.format("cheek_right_strength")] == 0.0


def shown_fields_without_regions(ob):
    """The shader rig's fields before the region weights (the socket the region nodes weight)."""
    nt = ob.data.materials[0].node_tree
    weighted = nt.nodes[shader_regions.NODE + "weighted fields"]
    probe = nt.nodes.new("ShaderNodeSeparateXYZ")
    try:
        nt.links.new(weighted.inputs[0].links[0].from_socket, probe.inputs[0])
        nt.links.new(weighted.inputs[0].links[0].from_socket, nt.nodes[shader_rig.FIELDS_NODE].inputs[0])
        return shown_fields(ob)
    finally:
        nt.links.new(weighted.outputs[0], nt.nodes[shader_rig.FIELDS_NODE].inputs[0])
        nt.nodes.remove(probe)


def test_a_shader_rig_builds_only_the_region_nodes_its_weights_need_and_says_when_to_remake_it():
    ob = animated_face()
    assert bpy.ops.semm.use_shader_rig(components=8) == {"FINISHED"}
    assert shader_regions.built_level(ob) == "NONE" and shader_regions.ACTIVATION not in ob
    ob.semm.regions.cheek_left.strength = 1.4  # strengths need gain maps the rig was made without
    assert "press Use Shader Rig again" in ob.semm.last_error
    assert bpy.ops.semm.use_shader_rig(components=8) == {"FINISHED"}
    assert shader_regions.built_level(ob) == "STRENGTHS" and not ob.semm.last_error
    basis = FaceBasis.from_code(session.model(), identity_store.detailed_code(ob), components=8,
                                features=ob.semm.features)

    def basis_frame():  # K = 8 is the basis' frame, not the live one; curves 1: one gain map for both parts
        values = rig_settings.shape_key_values(ob)
        e = expression_from_keys(rig_settings.mapping(ob), values)
        gain = rig_settings.region_strengths(ob).gains(e)[1]
        return basis.fields(e, ob.semm.age) * gain

    got = shown(ob, 9)
    assert np.abs(got - basis_frame()).max() <= 2e-3 * (float(np.abs(got).max()) + 1e-3) + 1e-4
    ob.semm.regions.cheek_left.strength = 0.3  # within what it has: taken at once
    assert not ob.semm.last_error
    got = shown(ob, 9)
    assert np.abs(got - basis_frame()).max() <= 2e-3 * (float(np.abs(got).max()) + 1e-3) + 1e-4
    ob.semm.regions.nose.curve = 1.5
    assert "again" in ob.semm.last_error
    assert bpy.ops.semm.use_shader_rig(components=8) == {"FINISHED"}
    assert shader_regions.built_level(ob) == "CURVES" and len(ob[shader_regions.ACTIVATION]) >= len(REGIONS)
    assert bpy.ops.semm.use_live_rig() == {"FINISHED"}
    assert shader_regions.ACTIVATION not in ob and not [fc for fc in ob.animation_data.drivers]
