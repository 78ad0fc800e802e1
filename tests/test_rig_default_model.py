"""The rig on the template face with the bundled default model: keyframing browInnerUp 0 -> 1 raises
detail energy on the forehead and leaves the chin nearly unchanged; an age ramp raises wrinkle energy."""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
from semm_blender import rig  # noqa: E402
from semm_blender.template_face import TemplateAssetsMissing, require_assets  # noqa: E402

from test_default_model import CHIN, FOREHEAD, energy  # noqa: E402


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


def test_brow_raise_and_age_on_the_template_face():
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.semm.add_template_face()
    ob = bpy.context.active_object
    bpy.ops.semm.setup_rig()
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
    kb.value = 0.0
    ob.semm.age = 20
    rig.update(ob)
    young = detail(ob)
    ob.semm.age = 70
    rig.update(ob)
    face = np.ones((256, 256), bool)
    assert energy(detail(ob), face) > 1.05 * energy(young, face)
