"""Per-region strength on the live rig: `object.semm.regions` keyed over a shot shapes the change the frame
handler writes and a bake writes, never the face at rest; defaults change nothing."""

import numpy as np
import pytest

from helpers import detail_pixels as pixels, make_face
from semm_model.maps.detail_maps import downsample
from semm_model.maps.regions import region_masks
from semm_model.region_strengths import REGIONS, RegionStrengths

bpy = pytest.importorskip("bpy")
from semm_blender import per_frame, rig_settings, session  # noqa: E402

pytestmark = pytest.mark.usefixtures("blender", "empty_scene")
FOREHEAD = region_masks()[REGIONS.index("forehead")] > 0.999
CHIN = region_masks()[REGIONS.index("chin")] > 0.999


def test_a_keyed_forehead_strength_takes_the_change_off_the_forehead_only():
    ob = make_face()
    assert bpy.ops.semm.setup_rig() == {"FINISHED"}
    s, scene = ob.semm, bpy.context.scene
    assert len(REGIONS) == 14 and all(getattr(s.regions, n).strength == 1.0 for n in REGIONS)
    ob.data.shape_keys.key_blocks["browInnerUp"].value = 1.0
    scene.frame_set(1)
    full = per_frame.current_fields(ob).copy()
    assert np.array_equal(full, session.model().fields(per_frame.stored_code(ob), per_frame.frame_inputs(ob)[1],
                                                       age=s.age, features=s.features))  # defaults: bit for bit
    s.regions.forehead.strength = 1.0
    s.regions.forehead.keyframe_insert("strength", frame=1)
    s.regions.forehead.strength = 0.0
    s.regions.forehead.keyframe_insert("strength", frame=10)
    scene.frame_set(10)
    off = per_frame.current_fields(ob)
    assert np.abs(off[:, FOREHEAD]).max() <= 2e-3 * np.abs(full[:, FOREHEAD]).max()
    np.testing.assert_allclose(off[:, CHIN], full[:, CHIN], atol=1e-6)
    assert rig_settings.region_strengths(ob) == RegionStrengths(strengths={"forehead": 0.0})
    written = pixels(ob)  # what the handler wrote is what a bake composes
    np.testing.assert_allclose(written, downsample(per_frame.current_map(ob)), atol=1e-6)


def test_the_overall_strength_scales_the_change_of_expression_and_age():
    ob = make_face()
    bpy.ops.semm.setup_rig()
    ob.data.shape_keys.key_blocks["browInnerUp"].value = 1.0
    ob.semm.age = 60.0
    ob.semm.regions.strength = 2.0  # written at once by the slider's update
    double = per_frame.current_fields(ob).copy()
    assert not ob.semm.last_error
    ob.semm.regions.strength = 1.0
    np.testing.assert_allclose(double, 2 * per_frame.current_fields(ob), atol=1e-6)


def test_a_nan_region_weight_is_refused_in_one_sentence():
    ob = make_face()
    bpy.ops.semm.setup_rig()
    ob.semm.regions.chin.curve = float("nan")
    with pytest.raises(Exception, match="chin curve is nan"):
        rig_settings.region_strengths(ob)


def test_a_bake_carries_keyed_region_strengths(tmp_path):
    from semm_model.io.bake_files import frame_path
    from semm_model.io.map_files import read_exr
    ob = make_face()
    bpy.ops.semm.setup_rig()
    kb = ob.data.shape_keys.key_blocks["browInnerUp"]
    kb.value = 1.0
    scene = bpy.context.scene
    for frame, value in ((1, 1.0), (3, 0.0)):
        ob.semm.regions.forehead.strength = value
        ob.semm.regions.forehead.keyframe_insert("strength", frame=frame)
    assert bpy.ops.semm.bake(directory=str(tmp_path), frame_start=1, frame_end=3, use_baked=False) == {"FINISHED"}
    maps = {}
    for frame in (1, 3):
        scene.frame_set(frame)
        maps[frame] = read_exr(frame_path(tmp_path, frame, "OPEN_EXR"), size=None)
        np.testing.assert_array_equal(maps[frame], per_frame.current_map(ob).astype(np.float16).astype(np.float32))
    assert not np.array_equal(maps[1], maps[3])
