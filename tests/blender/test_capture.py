"""Facial capture import: FaceShift streams and Live Link Face CSV, parsed without Blender and keyed in
bulk onto shape keys with Blender; bad lines are named and skipped."""

import time

import numpy as np
import pytest

from semm_model.io.capture import parse_timecode, read_capture
from semm_model import InputError
from semm_model.key_names import channel_index
from semm_model.vocabulary import CHANNELS

from helpers import make_face, shared

ARKIT = [c.arkit for c in CHANNELS]


def live_link_csv(path, rows=6, bad_line=None):
    """A CSV in Live Link Face's layout: time codes at 60 fps, 52 ARKit columns (capitalised), head pose."""
    names = [n[0].upper() + n[1:] for n in ARKIT] + ["TongueOut", "HeadYaw", "HeadPitch", "HeadRoll"]
    lines = ["Timecode,BlendShapeCount," + ",".join(names)]
    for i in range(rows):
        values = np.zeros(len(names))
        values[ARKIT.index("jawOpen")] = i / (rows - 1)
        values[-3:] = 0.1
        lines.append(f"10:20:30:{i * 2:02d}.000,52," + ",".join(f"{v:.4f}" for v in values))
    if bad_line is not None:  # becomes line number `bad_line` of the file
        lines.insert(bad_line - 1, "10:20:31:00.000,52,not,a,number")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_faceshift_clip_parses_all_frames():
    clip = read_capture(shared("capture", "faceshift_clip.txt"))
    assert clip.expressions.shape == (1053, 51) and clip.times is None and not clip.problems
    assert 0 <= clip.expressions.min() and clip.expressions.max() <= 1.5
    assert clip.expressions.std(axis=0).max() > 0.05  # a real performance moves


def test_live_link_csv_timing_and_names(tmp_path):
    cap = read_capture(live_link_csv(tmp_path / "take.csv"), timecode_fps=60)
    assert cap.expressions.shape == (6, 51)
    assert np.allclose(cap.expressions[:, ARKIT.index("jawOpen")], np.linspace(0, 1, 6))
    assert np.allclose(cap.frames(1, scene_fps=30), [1, 2, 3, 4, 5, 6])  # 2 capture frames at 60 fps apart
    assert parse_timecode("00:00:01:30.000", 60) == pytest.approx(1.5)


def test_a_broken_line_is_named_and_the_rest_kept(tmp_path):
    cap = read_capture(live_link_csv(tmp_path / "take.csv", bad_line=3))
    assert len(cap.expressions) == 6 and cap.problems and cap.problems[0].startswith("line 3:")
    fs = tmp_path / "stream.txt"
    good = "FS 5 I 0 1 P 0 0 0 1 0 0 0 C 51 " + " ".join(["0.5"] * 51) + " E 0 0 0 0 M 0"
    fs.write_text("\n".join([good, "FS 5 I 0 1 P 0 0 0 1 0 0 0 C 51 0.1 0.2", good]) + "\n")
    cap = read_capture(fs)
    assert len(cap.expressions) == 2 and cap.problems[0].startswith("line 2:")
    with pytest.raises(InputError, match="not found"):
        read_capture(tmp_path / "none.csv")


def test_faceshift_clip_keys_fast_and_bakes_different_maps(blender, tmp_path):
    bpy = blender
    bpy.ops.wm.read_homefile(use_empty=True)
    ob = make_face(keys=ARKIT)
    bpy.ops.semm.setup_rig()
    t0 = time.perf_counter()
    assert bpy.ops.semm.import_capture(filepath=str(shared("capture", "faceshift_clip.txt"))) == {"FINISHED"}
    assert time.perf_counter() - t0 < 5
    key = ob.data.shape_keys
    fc = key.animation_data.action.fcurve_ensure_for_datablock(key, 'key_blocks["jawOpen"].value')
    assert len(fc.keyframe_points) == 1053 and bpy.context.scene.frame_end >= 1053
    clip = read_capture(shared("capture", "faceshift_clip.txt"))
    distance = np.abs(clip.expressions[:, None] - clip.expressions[None, :200:20]).sum(-1)
    a, b = np.unravel_index(np.argmax(distance), distance.shape)  # two frames with different expressions
    frames = sorted({int(a) + 1, int(b) * 20 + 1})
    from semm_blender.bake import bake_rig
    from semm_model.io.bake_files import frame_path
    from semm_model.io.map_files import read_exr
    for f in frames:
        bake_rig(ob, str(tmp_path), f, f, use_baked=False)
    maps = [read_exr(frame_path(tmp_path, f, "OPEN_EXR"), size=None) for f in frames]
    assert not np.allclose(*maps)


def test_live_link_csv_keys_at_the_right_frames(blender, tmp_path):
    bpy = blender
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.context.scene.render.fps = 30
    ob = make_face(keys=("jawOpen", "eyeBlinkLeft"))
    bpy.ops.semm.import_capture(filepath=str(live_link_csv(tmp_path / "take.csv", bad_line=4)), frame_start=10,
                                fps=60)
    key = ob.data.shape_keys
    fc = key.animation_data.action.fcurve_ensure_for_datablock(key, 'key_blocks["jawOpen"].value')
    co = np.empty(2 * len(fc.keyframe_points), np.float32)
    fc.keyframe_points.foreach_get("co", co)
    assert np.allclose(co[0::2], [10, 11, 12, 13, 14, 15]) and np.allclose(co[1::2], np.linspace(0, 1, 6))
    bpy.context.scene.frame_set(12)
    assert key.key_blocks["jawOpen"].value == pytest.approx(0.4, abs=1e-4)


def test_import_capture_command_line(blender, tmp_path):
    bpy = blender
    from semm_blender.cli import run
    bpy.ops.wm.read_homefile(use_empty=True)
    make_face(keys=("jawOpen", "mouthSmileLeft"))
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "face.blend"))
    csv = live_link_csv(tmp_path / "take.csv")
    assert run(["import-capture", str(tmp_path / "face.blend"), str(csv), "--out", str(tmp_path / "keyed.blend"),
                "--fps", "60", "--channel-gain", "JawOpen=0.5"]) == 0
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "keyed.blend"))
    bpy.context.scene.frame_set(6)
    assert bpy.data.objects["Face"].data.shape_keys.key_blocks["jawOpen"].value == pytest.approx(0.5)
    assert run(["import-capture", str(tmp_path / "face.blend"), str(tmp_path / "none.csv"),
                "--out", str(tmp_path / "x.blend")]) == 1


def small_live_link_csv(path, columns=("JawOpen", "EyeBlinkLeft"), codes=None, encoding="utf-8"):
    """A Live Link CSV with only `columns`, a ramp in the first, and the given time codes."""
    codes = codes or [f"10:20:30:{i * 2:02d}.000" for i in range(4)]
    lines = ["Timecode,BlendShapeCount," + ",".join(columns)]
    lines += [f"{c},{len(columns)}," + ",".join([f"{i / (len(codes) - 1):.3f}"] + ["0"] * (len(columns) - 1))
              for i, c in enumerate(codes)]
    path.write_bytes(("\n".join(lines) + "\n").encode(encoding))
    return path


def test_only_channels_in_the_file_are_keyed(blender, tmp_path):
    bpy = blender
    bpy.ops.wm.read_homefile(use_empty=True)
    ob = make_face(keys=("jawOpen", "eyeBlinkLeft", "mouthSmileLeft"))
    smile = ob.data.shape_keys.key_blocks["mouthSmileLeft"]
    for frame, value in ((1, 0.0), (20, 1.0)):  # the animator's own ramp
        smile.value = value
        smile.keyframe_insert("value", frame=frame)
    bpy.context.scene.render.fps = 60
    bpy.ops.semm.import_capture(filepath=str(small_live_link_csv(tmp_path / "take.csv")), fps=60)
    bpy.context.scene.frame_set(20)
    assert smile.value == pytest.approx(1.0)  # kept, not replaced by zeros
    bpy.context.scene.frame_set(7)  # the 4th sample: 3 x 2 capture frames at 60 fps after frame 1
    assert ob.data.shape_keys.key_blocks["jawOpen"].value == pytest.approx(1.0, abs=1e-3)  # the file's channel


@pytest.mark.parametrize("encoding", ["utf-8-sig", "utf-16"])
def test_byte_order_marks_are_read(tmp_path, encoding):
    cap = read_capture(small_live_link_csv(tmp_path / "take.csv", encoding=encoding), timecode_fps=60)
    assert len(cap.expressions) == 4 and not cap.problems
    jaw, blink = channel_index("jawOpen"), channel_index("eyeBlinkLeft")
    assert cap.channels.sum() == 2 and cap.channels[jaw] and cap.channels[blink]
    assert cap.expressions[:, jaw].max() == pytest.approx(1.0) and cap.expressions[:, blink].max() == 0


def test_time_codes_going_backwards_are_refused_and_midnight_is_not(tmp_path):
    back = ["10:20:30:00.000", "10:20:30:02.000", "10:20:29:00.000", "10:20:30:04.000"]
    with pytest.raises(InputError, match="line 4: time code 10:20:29:00.000 goes back"):
        read_capture(small_live_link_csv(tmp_path / "back.csv", codes=back), timecode_fps=60)
    midnight = ["23:59:59:58.000", "23:59:59:59.000", "00:00:00:00.000", "00:00:00:01.000"]
    cap = read_capture(small_live_link_csv(tmp_path / "night.csv", codes=midnight), timecode_fps=60)
    assert np.allclose(cap.frames(1, scene_fps=60), [1, 2, 3, 4])


@pytest.mark.parametrize("fps", [0.0, -30.0, float("nan")])
def test_a_capture_rate_that_is_not_positive_is_refused(tmp_path, fps):
    path = small_live_link_csv(tmp_path / "take.csv")
    with pytest.raises(InputError, match="positive number"):
        read_capture(path, timecode_fps=fps)


@pytest.mark.parametrize("code, why", [("99999999:00:00:00.000", "not a time of day"),
                                       ("10:20:30:inf", "no frame number"), ("10:20:30:nan", "no frame number"),
                                       ("10:20:30:75", "frames below 60"), ("-1:20:30:00", "not HH:MM:SS:FF")])
def test_time_codes_that_are_no_time_of_day_are_named_and_skipped(tmp_path, code, why):
    codes = ["10:20:30:00.000", "10:20:30:02.000", code, "10:20:30:04.000"]
    cap = read_capture(small_live_link_csv(tmp_path / "take.csv", codes=codes), timecode_fps=60)
    assert len(cap.expressions) == 3 and len(cap.problems) == 1
    assert cap.problems[0].startswith("line 4:") and why in cap.problems[0]
    assert np.allclose(cap.frames(1, scene_fps=60), [1, 3, 5])


def test_duplicate_csv_columns_are_refused(tmp_path):
    path = small_live_link_csv(tmp_path / "take.csv", columns=("JawOpen", "EyeBlinkLeft", "jawOpen"))
    with pytest.raises(InputError, match="names one channel twice"):
        read_capture(path, timecode_fps=60)


def keyed(fc):
    return [tuple(round(v, 4) for v in k.co) for k in fc.keyframe_points]


@pytest.mark.parametrize("case", ["past the last frame", "nan gain", "nan channel gain", "huge gain"])
def test_a_failing_import_leaves_the_curves_as_they_were(blender, tmp_path, case):
    bpy = blender
    from semm_blender.capture import import_capture
    bpy.ops.wm.read_homefile(use_empty=True)
    ob = make_face(keys=("jawOpen", "browInnerUp"))
    kb = ob.data.shape_keys.key_blocks["browInnerUp"]
    for frame, value in ((1, 0.0), (6, 1.0), (12, 0.0)):
        kb.value = value
        kb.keyframe_insert("value", frame=frame)
    fc = next(c for c in iter_fcurves(ob) if "browInnerUp" in c.data_path)
    before = keyed(fc)
    codes = ["00:00:00:00.000", "23:00:00:00.000"]  # valid time codes, 23 hours apart: 5 million frames
    path = small_live_link_csv(tmp_path / "take.csv", columns=("JawOpen", "BrowInnerUp"),
                               codes=codes if case == "past the last frame" else None)
    gain, gains = {"nan gain": (float("nan"), None), "nan channel gain": (1.0, {"jawOpen": float("nan")}),
                   "huge gain": (1e30, None)}.get(case, (1.0, None))
    with pytest.raises(InputError, match="Blender's last frame|finite number|between 0 and 10"):
        import_capture(ob, str(path), gain=gain, channel_gains=gains, fps=60)
    assert keyed(fc) == before
    assert bpy.context.scene.frame_end == 250


def iter_fcurves(ob):
    """The shape keys' F-curves (Blender 5 keeps them in the action's layered channelbags)."""
    action = ob.data.shape_keys.animation_data.action
    for layer in action.layers:
        for strip in layer.strips:
            for bag in strip.channelbags:
                yield from bag.fcurves
