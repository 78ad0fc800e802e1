"""The rig on the template face with the bundled default model: keyframing browInnerUp 0 -> 1 should raise
detail energy on the forehead and leave the chin nearly unchanged (not yet: see NOT_YET); an age ramp raises
wrinkle energy."""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
from semm_blender import rig  # noqa: E402
from semm_blender.template_face import TemplateAssetsMissing, require_assets  # noqa: E402

from test_default_model import CHIN, FOREHEAD, NOT_YET, energy  # noqa: E402


@pytest.fixture(scope="module", autouse=True)
def addon(blender):
    try:
        require_assets()
    except TemplateAssetsMissing as exc:
        pytest.skip(str(exc))
    rig._model = None  # the bundled default
    yield


def detail(ob):
    a = np.empty(256 * 256 * 4, np.float32)
    ob.semm.image.pixels.foreach_get(a)
    return a.reshape(256, 256, 4)[::-1, :, 0].copy()


@pytest.fixture
def template():
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.semm.add_template_face()
    bpy.ops.semm.setup_rig()
    return bpy.context.active_object


@NOT_YET
def test_brow_raise_on_the_template_face(template):
    ob = template
    kb = ob.data.shape_keys.key_blocks["browInnerUp"]
    for frame, value in ((1, 0.0), (10, 1.0)):
        kb.value = value
        kb.keyframe_insert("value", frame=frame)
    scene = bpy.context.scene
    scene.frame_set(1)
    rest = detail(ob)
    scene.frame_set(10)
    raised = detail(ob)
    assert energy(raised, FOREHEAD) > 1.15 * energy(rest, FOREHEAD)
    assert abs(np.log(energy(raised, CHIN) / energy(rest, CHIN))) < 0.1


def test_age_ramp_on_the_template_face_raises_wrinkle_energy(template):
    ob = template
    face = np.ones((256, 256), bool)
    ob.semm.age = 20
    ob.keyframe_insert("semm.age", frame=1)
    ob.semm.age = 70
    ob.keyframe_insert("semm.age", frame=30)
    bpy.context.scene.frame_set(1)
    young = energy(detail(ob), face)
    bpy.context.scene.frame_set(30)
    assert energy(detail(ob), face) > 1.05 * young
