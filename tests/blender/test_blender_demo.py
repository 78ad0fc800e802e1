"""The main job, `python -m semm_blender demo`: template face, 48 baked frames, Cycles renders, a contact
sheet and a .blend that reopens and plays from the baked frames (small renders and a small model here)."""

import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
from semm_blender import demo  # noqa: E402


pytestmark = pytest.mark.usefixtures("template_assets", "blender")


def test_demo_bakes_renders_and_saves_a_file_that_plays(tmp_path):
    report = demo.run(tmp_path, size=48, samples=1, detail_size="1024")
    assert report["bake"]["written"] == demo.FRAMES
    assert len(list((tmp_path / "maps").glob("semm_disp_*.exr"))) == 48
    heads = 2 if demo.ict_folder() else 1  # the ICT head too, where the team's data is beside the checkout
    assert len(report["renders"]) == 2 * len(demo.RENDER_FRAMES) + heads * len(demo.CLOSEUP_REGIONS) * len(demo.CLOSEUP_FRAMES)
    assert (tmp_path / "closeup.png").stat().st_size > 2_000
    assert all(os.path.getsize(p) > 0 for p in report["renders"])
    assert (tmp_path / "contact_sheet.png").stat().st_size > 5_000
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "demo.blend"))
    ob = bpy.data.objects["SEMM Template Face"]
    assert ob.semm.identity_lines and ob.semm.identity_code_previous  # the sketch was applied
    tex = ob.data.materials[0].node_tree.nodes["SEMM Baked"]
    assert tex.image.source == "SEQUENCE" and tex.image_user.frame_duration == 48
    ages = []
    for frame in (1, 24, 48):
        bpy.context.scene.frame_set(frame)
        ages.append(ob.semm.age)
    assert np.allclose([ages[0], ages[2]], [25, 70], atol=0.01) and 25 < ages[1] < 70  # the age ramp plays
    smile = ob.data.shape_keys.key_blocks["mouthSmileLeft"]
    bpy.context.scene.frame_set(6)
    assert smile.value > 0.5
