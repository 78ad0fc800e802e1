"""Channels from the deforming mesh (`object.semm.source = 'DEFORMATION'`), on the template face with the bundled
default model: with every shape key renamed (K1, K2, ...) so no name matches, a smile, a brow raise and a frown
give frames whose change correlates >= 0.8 with the same animation through the named keys; so does an Alembic
export of it played on a copy with no shape keys (a Mesh Sequence Cache); a brow bone alone raises the
forehead's wrinkles; a bake follows; what cannot be measured is said in one sentence."""

import numpy as np
import pytest

from semm_model.maps.detail_maps import downsample

bpy = pytest.importorskip("bpy")
from semm_blender import bake, deformation, panel, per_frame  # noqa: E402
from semm_model.io.bake_files import frame_path  # noqa: E402
from semm_model.io.map_files import read_exr  # noqa: E402
from semm_model.vocabulary import CHANNELS  # noqa: E402
from helpers import make_face, shared  # noqa: E402
from test_default_model import CHIN, FOREHEAD, energy  # noqa: E402

pytestmark = pytest.mark.usefixtures("template_assets", "blender", "default_model")

CHANNELS_BY_NAME = {c.arkit: c.index for c in CHANNELS}

SMILE = ("mouthSmileLeft", "mouthSmileRight")
BROW_RAISE = ("browInnerUp", "browOuterUpLeft", "browOuterUpRight")
FROWN = ("browDownLeft", "browDownRight")
BROWS_UP = BROW_RAISE + ("eyeLookUpLeft", "eyeLookUpRight")  # FaceScape's brow raiser: EyeUp 0.8, the brows 0.4
SHOT = ((SMILE, 1, 4, 7), (BROW_RAISE, 6, 9, 12), (FROWN, 11, 14, 17))  # keys: 0 at a, 1 at b, 0 at c
FRAMES = range(1, 18)
ALONE = {SMILE: range(2, 6), BROW_RAISE: range(8, 11), FROWN: range(13, 17)}  # SHOT's frames where only they move


def template(renamed: bool = False, source: str = "SHAPE_KEYS"):
    """The template face set up as a rig; `renamed`: its keys named K1, K2, ... first (no name matches)."""
    bpy.ops.semm.add_template_face()
    ob = bpy.context.active_object
    names = {}
    for i, kb in enumerate(ob.data.shape_keys.key_blocks[1:], 1):
        names[kb.name] = f"K{i}" if renamed else kb.name
        kb.name = names[kb.name]
    ob.semm.source = source
    assert bpy.ops.semm.setup_rig() == {"FINISHED"}
    return ob, names


def animate(ob, names, keys_of=None) -> None:
    """Key the shot (`SHOT`) onto the face's keys: each channel's key by its template name in `names`, or the
    keys `keys_of(channel)` names."""
    blocks = ob.data.shape_keys.key_blocks
    for channels, *frames in SHOT:
        for channel in channels:
            for key in (keys_of(channel) if keys_of else [names[channel]]):
                for frame, value in zip(frames, (0.0, 1.0, 0.0)):
                    blocks[key].value = value
                    blocks[key].keyframe_insert("value", frame=frame)


def changes(obs) -> dict:
    """Each face's map change (256 x 256) per frame of the shot: the frame minus the rest frame (1)."""
    scene = bpy.context.scene
    maps = {ob: {} for ob in obs}
    for frame in FRAMES:
        scene.frame_set(frame)
        for ob in obs:
            assert not ob.semm.last_error, ob.semm.last_error
            maps[ob][frame] = downsample(per_frame.current_map(ob)).astype(np.float64)
    return {ob: {f: m[f] - m[FRAMES[0]] for f in FRAMES[1:]} for ob, m in maps.items()}


def correlations(got: dict, want: dict) -> dict:
    """Pearson r of each frame's change against the reference's, where the reference changes."""
    peak = max(np.abs(w).max() for w in want.values())
    return {f: float(np.corrcoef(got[f].ravel(), w.ravel())[0, 1]) for f, w in want.items()
            if np.abs(w).max() > 0.1 * peak}


@pytest.fixture(scope="module")
def shot(tmp_path_factory):
    """The named template (Shape keys), its renamed twin (Deformation) and an Alembic copy (Deformation)."""
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = FRAMES[0], FRAMES[-1]
    named, names = template()
    animate(named, names)
    renamed, new_names = template(renamed=True, source="DEFORMATION")
    animate(renamed, new_names)
    abc = str(tmp_path_factory.mktemp("alembic") / "shot.abc")
    for ob in scene.objects:
        ob.select_set(ob == named)
    scene.frame_set(FRAMES[0])
    assert bpy.ops.wm.alembic_export(filepath=abc, start=FRAMES[0], end=FRAMES[-1], selected=True) == {"FINISHED"}
    before = set(scene.objects)
    assert bpy.ops.wm.alembic_import(filepath=abc) == {"FINISHED"}  # at the rest frame: its mesh is the rest
    cached = next(ob for ob in scene.objects if ob not in before)
    bpy.context.view_layer.objects.active = cached
    assert cached.data.shape_keys is None and [m.type for m in cached.modifiers] == ["MESH_SEQUENCE_CACHE"]
    cached.semm.source = "DEFORMATION"
    assert bpy.ops.semm.setup_rig() == {"FINISHED"}
    return named, renamed, cached, changes([named, renamed, cached])


def test_renamed_keys_give_the_named_keys_wrinkles(shot):
    named, renamed, _, change = shot
    assert not any(c.shape_keys for c in renamed.semm.channels)  # no name matched
    r = correlations(change[renamed], change[named])
    assert len(r) >= 9 and min(r.values()) >= 0.8, r
    bpy.context.scene.frame_set(4)  # the smile's peak: the panel's channels are the smile's
    per_frame.write(renamed)
    assert {n for n, _ in deformation.shown_channels(renamed)[:2]} == set(SMILE)
    assert "Inferred: mouthSmile" in panel.inferred_text(renamed)
    assert deformation.PREPARED[renamed.session_uid].own_keys == 0  # the template's key strains


def test_an_alembic_copy_with_no_shape_keys_gives_the_same_wrinkles(shot):
    named, _, cached, change = shot
    r = correlations(change[cached], change[named])
    assert len(r) >= 9 and min(r.values()) >= 0.8, r


def test_an_engine_export_of_a_deformation_rig_evaluates_to_its_frame(shot, tmp_path):
    from semm_blender.engine_export import export_engine
    from semm_model import engine_export
    _, renamed, _, _ = shot
    export_engine(renamed, str(tmp_path / "engine"))
    assert {c["shape_key"] for c in engine_export.read(tmp_path / "engine")["channels"]} == {c.arkit for c in CHANNELS}
    for frame in (4, 9):
        bpy.context.scene.frame_set(frame)
        weights = dict(zip([c.arkit for c in CHANNELS], deformation.channel_weights(renamed).tolist()))
        got = engine_export.evaluate(tmp_path / "engine", weights, renamed.semm.age)
        assert np.abs(got - per_frame.current_map(renamed)).max() <= 2e-3, frame


def test_a_capture_keys_the_shape_keys_and_the_strain_follows(tmp_path):
    from semm_blender.capture import import_capture
    from test_capture import live_link_csv
    bpy.ops.wm.read_homefile(use_empty=True)
    ob, _ = template(source="DEFORMATION")
    assert deformation.PREPARED[ob.session_uid].own_keys == 51  # matched keys: the face's own key strains
    info = import_capture(ob, str(live_link_csv(tmp_path / "take.csv")), fps=60)  # a jawOpen ramp
    bpy.context.scene.frame_set(info["first"])
    assert per_frame.frame_inputs(ob)[1].max() < 1e-3
    bpy.context.scene.frame_set(info["last"])
    assert per_frame.frame_inputs(ob)[1][CHANNELS_BY_NAME["jawOpen"]] > 0.9
    assert deformation.shown_channels(ob)[0][0] == "jawOpen"


def test_a_faces_own_keys_are_what_its_strain_is_read_with():
    bpy.ops.wm.read_homefile(use_empty=True)
    ob = make_face(keys=("browInnerUp", "mouthSmileLeft"))
    co = np.array([v.co[:] for v in ob.data.vertices])
    v = (co[:, 1] + 0.1) / 0.2  # the grid's UV v
    top, right = v > 0.75, (v < 0.4) & (co[:, 0] > 0)
    brow, smile = co.copy(), co.copy()
    brow[top, 1] = -0.1 + 0.2 * (0.75 + 0.6 * (v[top] - 0.75))  # the top rows squeezed together
    smile[right, 0] *= 1.3  # the lower right stretched sideways
    for name, shape in (("browInnerUp", brow), ("mouthSmileLeft", smile)):
        ob.data.shape_keys.key_blocks[name].data.foreach_set("co", shape.astype(np.float32).ravel())
    ob.semm.source = "DEFORMATION"
    assert bpy.ops.semm.setup_rig() == {"FINISHED"}
    assert deformation.PREPARED[ob.session_uid].own_keys == 2
    ob.data.shape_keys.key_blocks["browInnerUp"].value = 0.7
    w = deformation.channel_weights(ob)
    brow = CHANNELS_BY_NAME["browInnerUp"]
    assert abs(w[brow] - 0.7) < 0.05 and np.delete(w, brow).max() < 0.05


def ict_head(renamed: bool, source: str):
    """ICT-FaceKit's head with its SEMM layer from its landmarks and its 53 expression keys (renamed K0, K1, ...
    when asked), set up as a rig with the shot keyed through the keys each channel matches by name."""
    from semm_model.face.channel_mapping import auto_mapping
    from test_blender_landmarks import ict_face
    ob, marks = ict_face()
    assert bpy.ops.semm.import_landmarks(filepath=str(marks)) == {"FINISHED"}
    assert bpy.ops.semm.make_semm_uv() == {"FINISHED"}
    with np.load(shared("ict_facekit", "expression_deltas.npz")) as data:
        names, deltas = [str(n) for n in data["names"]], data["deltas"]
    ob.shape_key_add(name="Basis")
    rest = np.array([v.co[:] for v in ob.data.vertices], np.float32)
    for i, name in enumerate(names):
        kb = ob.shape_key_add(name=f"K{i}" if renamed else name)
        kb.data.foreach_set("co", (rest + deltas[i]).astype(np.float32).ravel())
        kb.value = 0.0
    ob.semm.source = source
    assert bpy.ops.semm.setup_rig() == {"FINISHED"}
    matched = {CHANNELS[src.index].arkit: src.keys for src in auto_mapping(names)}
    animate(ob, {ch: None for keys, *_ in SHOT for ch in keys}, lambda ch: [
        f"K{names.index(k)}" if renamed else k for k in matched[ch]])
    return ob


@pytest.fixture(scope="module")
def ict_shot():
    """ICT-FaceKit's head, named keys (Shape keys) and renamed (Deformation, read with the shipped map, the
    template's: held out), and r per frame of the renamed one's change against the named one's."""
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = FRAMES[0], FRAMES[-1]
    named, renamed = ict_head(False, "SHAPE_KEYS"), ict_head(True, "DEFORMATION")
    assert deformation.PREPARED[renamed.session_uid].own_keys == 0  # no name matched: the shipped map only
    change = changes([named, renamed])
    return renamed, correlations(change[renamed], change[named])


def test_on_icts_head_renamed_keys_give_the_named_keys_brow_raise_and_frown(ict_shot):
    renamed, r = ict_shot
    frames = [f for f in (*ALONE[BROW_RAISE], *ALONE[FROWN]) if f in r]
    assert len(frames) >= 6 and min(r[f] for f in frames) >= 0.8, r  # measured 0.93 to 0.97


@pytest.mark.xfail(raises=AssertionError, strict=True, reason="held out, the template's keys read ICT-FaceKit's "
                   "smile as dimples and upper-lip raises (r 0.35): one artist's keys explain another's roughly")
def test_on_icts_head_renamed_keys_give_the_named_keys_smile(ict_shot):
    renamed, r = ict_shot
    frames = [f for f in ALONE[SMILE] if f in r]
    assert len(frames) >= 3 and min(r[f] for f in frames) >= 0.8, r


def test_a_new_semm_layout_prepares_the_strain_again(ict_shot):
    renamed, _ = ict_shot
    bpy.context.view_layer.objects.active = renamed
    assert bpy.ops.semm.make_semm_uv() == {"FINISHED"}  # a new layout: its strain setup is made again
    assert renamed.session_uid not in deformation.PREPARED


def armature_face():
    """The template with no shape keys, a head bone and a brow bone that lifts the brows (its vertex group
    weighted by distance to them, the head's the rest)."""
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.semm.add_template_face()
    face = bpy.context.active_object
    face.shape_key_clear()
    from semm_blender.template import template_head
    head = template_head()
    co = head.blender_coords()
    brows = co[[head.landmarks[k] for k in ("19", "21", "22", "24")]]
    distance = np.linalg.norm(co[:, None] - brows[None], axis=2).min(1)
    weight = np.exp(-0.5 * (distance / 0.012) ** 2)
    groups = {name: face.vertex_groups.new(name=name) for name in ("brow", "head")}
    for i in range(len(co)):  # the armature normalises the weights: the head holds what the brow bone does not
        groups["brow"].add([i], float(weight[i]), "REPLACE")
        groups["head"].add([i], float(1.0 - weight[i]), "REPLACE")
    arm = bpy.data.armatures.new("Rig")
    rig = bpy.data.objects.new("Rig", arm)
    bpy.context.collection.objects.link(rig)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    for name, at in (("head", co.mean(0)), ("brow", brows.mean(0))):
        bone = arm.edit_bones.new(name)
        bone.head, bone.tail = at, at + [0, 0, 0.02]  # up the face: its local y is up
    bpy.ops.object.mode_set(mode="OBJECT")
    face.modifiers.new("Armature", "ARMATURE").object = rig
    bpy.context.view_layer.objects.active = face
    face.semm.source = "DEFORMATION"
    assert bpy.ops.semm.setup_rig() == {"FINISHED"}
    return face, rig.pose.bones["brow"]


def test_a_brow_bone_alone_raises_the_foreheads_wrinkles(tmp_path):
    face, bone = armature_face()
    scene = bpy.context.scene
    bone.location = (0, 0, 0)
    bone.keyframe_insert("location", frame=1)
    bone.location = (0, 0.005, 0)  # the brows 5 mm up (the template's browInnerUp: 5 mm)
    bone.keyframe_insert("location", frame=3)
    scene.frame_set(1)
    rest = downsample(per_frame.current_map(face)).astype(np.float64)
    assert deformation.shown_channels(face) == [] and not per_frame.frame_inputs(face)[1].any()  # rest: exact
    scene.frame_set(3)
    assert not face.semm.last_error, face.semm.last_error
    raised = downsample(per_frame.current_map(face)).astype(np.float64)
    shown = dict(deformation.shown_channels(face))
    assert set(shown) & set(BROW_RAISE) and max(shown, key=shown.get) in BROWS_UP, shown
    d = raised - rest
    assert energy(d, FOREHEAD) > 3 * energy(d, CHIN) > 0, (energy(d, FOREHEAD), energy(d, CHIN))
    scene.frame_start, scene.frame_end = 1, 3
    assert bake.bake_rig(face, str(tmp_path), 1, 3, use_baked=False)["written"] == 3  # the bake follows the bone
    for frame, want in ((1, rest), (3, raised)):
        got = downsample(read_exr(frame_path(tmp_path, frame, "OPEN_EXR"), size=None)).astype(np.float64)
        assert np.abs(got - want).max() < 2e-3, frame  # half floats


def test_a_saved_deformation_rig_reopens_and_follows_its_bone(tmp_path):
    face, bone = armature_face()
    bone.location = (0, 0.005, 0)
    bone.keyframe_insert("location", frame=5)
    bone.location = (0, 0, 0)
    bone.keyframe_insert("location", frame=1)
    name = face.name
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "rig.blend"))
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "rig.blend"))
    face = bpy.data.objects[name]
    assert face.semm.source == "DEFORMATION" and not face.semm.last_error
    assert face.session_uid in deformation.PREPARED  # made as the file loads, not inside a frame
    bpy.context.scene.frame_set(5)
    assert not face.semm.last_error and "browInnerUp" in dict(deformation.shown_channels(face))
    assert bpy.ops.semm.update() == {"FINISHED"}  # Update makes the strain setup again
    from semm_blender.cli import run
    out = tmp_path / "baked"
    assert run(["bake", str(tmp_path / "rig.blend"), "--out", str(out), "--start", "1", "--end", "5"]) == 0
    first, last = (read_exr(frame_path(out, f, "OPEN_EXR"), size=None) for f in (1, 5))
    assert np.abs(downsample(last) - downsample(first))[FOREHEAD].max() > 1e-3  # the command line follows the bone


def test_an_animation_render_follows_the_bone_frame_by_frame(tmp_path):
    face, bone = armature_face()
    scene = bpy.context.scene
    sub = face.modifiers.new("Subdivision", "SUBSURF")  # subdivided in the render only: its own topology
    sub.levels, sub.render_levels = 0, 1
    for frame, up in ((1, 0.0), (3, 0.005)):
        bone.location = (0, 0, 0) if not up else (0, up, 0)
        bone.keyframe_insert("location", frame=frame)
    scene.frame_set(1)
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(camera)
    scene.camera, camera.location, camera.rotation_euler = camera, (0, -0.6, 0.05), (np.pi / 2, 0, 0)
    scene.render.engine, scene.cycles.samples = "CYCLES", 1
    scene.render.resolution_x = scene.render.resolution_y = 16
    scene.render.filepath, scene.frame_start, scene.frame_end = str(tmp_path / "f"), 1, 3
    seen = {}

    def after_the_rig(scene, depsgraph=None):  # runs after the rig's handler: what it inferred for the frame
        if depsgraph.mode == "RENDER":  # (the frame restored after the render is the viewport's)
            seen[scene.frame_current] = (face.semm.last_error, dict(deformation.shown_channels(face)))
    bpy.app.handlers.frame_change_post.append(after_the_rig)
    try:
        bpy.ops.render.render(animation=True)
    finally:
        bpy.app.handlers.frame_change_post.remove(after_the_rig)
    brow = [seen[f][1].get("browInnerUp", 0.0) for f in (1, 2, 3)]
    assert not any(seen[f][0] for f in (1, 2, 3)) and brow[0] == 0.0 < brow[1] < brow[2], seen


def test_under_subdivision_surface_the_coarse_vertices_strain_as_without_it(tmp_path):
    face, bone = armature_face()
    scene = bpy.context.scene
    bone.location = (0, 0.005, 0)
    scene.frame_set(2)
    plain = deformation.channel_weights(face).copy()
    sub = face.modifiers.new("Subdivision", "SUBSURF")
    sub.levels, sub.render_levels = 1, 2
    scene.frame_set(3)  # the setup is made again for the subdivision, at both levels
    assert not face.semm.last_error, face.semm.last_error
    assert sorted(deformation.PREPARED[face.session_uid].topologies) == [4286, 17095, 68285]
    assert np.abs(deformation.channel_weights(face) - plain).max() < 0.1
    bone.location = (0, 0, 0)
    scene.frame_set(4)
    assert deformation.channel_weights(face).max() < 0.02  # at rest under the subdivision: nothing
    assert not [o for o in bpy.data.objects if o.name.startswith("SEMM rest")]


def test_what_the_strain_cannot_read_is_said_in_one_sentence():
    face, bone = armature_face()
    face.modifiers.new("Decimate", "DECIMATE").ratio = 0.5
    bpy.context.scene.frame_set(2)
    assert "change its vertex count in the viewport" in face.semm.last_error
    from semm_blender import shader_rig
    with pytest.raises(Exception, match="only the live rig measures"):
        shader_rig.use_shader_rig(face)
    face.modifiers.remove(face.modifiers["Decimate"])
    face.semm.source = "SHAPE_KEYS"
    shader_rig.use_shader_rig(face, 1)
    face.semm.source = "DEFORMATION"  # a shader rig's drivers read shape keys: it says so
    assert "is a shader rig, whose drivers read shape keys" in face.semm.last_error
