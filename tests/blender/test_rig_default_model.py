"""The rig on the template face with the bundled default model: keyframing browInnerUp 0 -> 1 raises detail
energy on the forehead and leaves the chin nearly unchanged; an age ramp raises wrinkle energy at every step;
erasing a forehead line flattens it, and a sketched cheek line becomes a valley that deepens with a smile."""

import numpy as np
import pytest

from helpers import detail_pixels as detail
from semm_model.maps.detail_maps import downsample

bpy = pytest.importorskip("bpy")
from semm_blender import identity_store, per_frame  # noqa: E402
from semm_model.landmarks import LANDMARKS_RC as L  # noqa: E402
from test_default_model import CHIN, FOREHEAD, energy  # noqa: E402

pytestmark = pytest.mark.usefixtures("template_assets", "blender", "default_model")


@pytest.fixture
def template():
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.semm.add_template_face()
    bpy.ops.semm.setup_rig()
    return bpy.context.active_object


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
    change = np.abs(raised - rest)
    assert change[FOREHEAD].mean() >= 3 * change[CHIN].mean()


def test_age_ramp_on_the_template_face_raises_wrinkle_energy(template):
    ob = template
    face = np.ones((256, 256), bool)
    ob.semm.age = 20
    ob.keyframe_insert("semm.age", frame=1)
    ob.semm.age = 70
    ob.keyframe_insert("semm.age", frame=51)  # linear enough: 20, 30, ... 70 every 10 frames
    energies = []
    for frame in range(1, 52, 10):
        bpy.context.scene.frame_set(frame)
        energies.append(energy(detail(ob), face))
    assert all(b > a for a, b in zip(energies, energies[1:])) and energies[-1] >= 1.2 * energies[0], energies


def draw(ob, layer, xy):
    """A stroke through canonical map pixels `xy`, placed on the face's surface as Blender's drawing does."""
    from semm_blender.sketch import add_stroke, points_on_face
    add_stroke(ob.semm.sketch_object, layer, points_on_face(ob, bpy.context.evaluated_depsgraph_get(), xy),
               radius=0.003)


def cheek_stroke():
    """About 43 px across the subject's right cheek, below the eye and out towards the jaw."""
    r0, c0 = L[31, 0], L[48, 1] - 12  # clear of the generated face's own lines by more than 5 px
    return list(zip(np.linspace(c0 - 35, c0, 30), r0 + np.linspace(0, 25, 30)))


def test_a_sketched_cheek_line_becomes_a_valley_that_animates(template):
    from scipy import ndimage

    from semm_model.maps.wrinkle_lines import extract_lines, line_scores
    ob = template
    before, lines0 = downsample(per_frame.current_map(ob)).copy(), identity_store.identity_lines(ob)
    bpy.ops.semm.sketch_start()
    draw(ob, "Draw", cheek_stroke())
    assert bpy.ops.semm.sketch_apply() == {"FINISHED"}
    stroke = identity_store.identity_lines(ob) & ~lines0
    # a new place (a generated face's line map also holds the lines it will show by 70: 4 px away here)
    assert stroke.sum() >= 35 and ndimage.distance_transform_edt(~lines0)[stroke].min() > 3
    after = downsample(per_frame.current_map(ob))
    band = ndimage.binary_dilation(stroke, iterations=8)
    assert after[stroke].mean() < before[stroke].mean() - 0.5 * before[band].std()  # clearly deeper
    for k in ("mouthSmileLeft", "mouthSmileRight"):  # another expression: the valley stays
        ob.data.shape_keys.key_blocks[k].value = 1.0
    smiling = downsample(per_frame.current_map(ob)).copy()
    assert smiling[stroke].mean() < after[stroke].mean()  # and deepens with the smile that drives the cheek
    age = ob.semm.age
    ob.semm.age = 60.0  # young, a sketched line is a shadow at rest (published depths); folded and older it
    folded = downsample(per_frame.current_map(ob))  # is a wrinkle the line extractor finds where it was drawn
    assert line_scores(extract_lines(folded, roi=folded != 0) & band, stroke, 3)["f1"] >= 0.6
    ob.semm.age = age
    bpy.ops.semm.sketch_undo()
    plain_smile = downsample(per_frame.current_map(ob))
    assert smiling[stroke].mean() < plain_smile[stroke].mean() - 0.5 * before[band].std()


def test_erasing_a_forehead_line_flattens_it(template):
    from scipy import ndimage
    ob = template
    lines0 = identity_store.identity_lines(ob)
    before = downsample(per_frame.current_map(ob)).copy()
    labels, n = ndimage.label(lines0 & FOREHEAD, np.ones((3, 3)))
    sizes = np.bincount(labels.ravel())[1:]
    depths = ndimage.mean(before, labels, np.arange(1, n + 1))
    # the deepest line of some length that shows at rest (the line map also holds lines still to come)
    biggest = labels == 1 + int(np.argmin(np.where(sizes >= 15, depths, np.inf)))
    ys, xs = np.nonzero(biggest)
    order = np.argsort(xs)
    bpy.ops.semm.sketch_start()
    draw(ob, "Erase", list(zip(xs[order][::3], ys[order][::3])))
    assert bpy.ops.semm.sketch_apply() == {"FINISHED"}
    assert not (identity_store.identity_lines(ob) & biggest).any()
    after = downsample(per_frame.current_map(ob))
    assert after[biggest].mean() > before[biggest].mean() + 0.5 * abs(before[biggest].mean())


def test_feature_outlines_are_off_on_the_template_face_and_a_slider_brings_them_back(template):
    from semm_model.maps import regions
    ob = template
    assert ob.semm.features == 0.0  # not FaceScape's topology: its lids, lips and nostrils are modelled
    keys = ob.data.shape_keys.key_blocks
    for name in ("mouthSmileLeft", "mouthSmileRight"):
        keys[name].value = 1.0
    per_frame.write(ob)
    off = detail(ob).copy()
    ob.semm.features = 1.0  # the slider: the residue layer at full strength, at rest and in the smile
    on = detail(ob).copy()
    lips, far = regions.feature_band(4.0), regions.skin_ring(14.0, 40.0)
    assert np.abs(on - off)[lips].mean() > 3 * np.abs(on - off)[far].mean()
    ob.semm.features = 0.0
    np.testing.assert_allclose(detail(ob), off, atol=1e-6)  # and back, exactly
