"""Wrinkles on the skin, not FaceScape's base-mesh residue (issue 19): what an animator sees on a head that
is not FaceScape's, the contrast measure, and the skin-first fit against the real sample."""

import numpy as np
import pytest

from helpers import shared
from semm_model import DetailModel, InputError
from semm_model.maps import regions
from semm_model.landmarks import LANDMARKS_RC
from semm_model.teacher import procedural as P
from semm_model.teacher.sampling import sample_identity
from semm_model.teacher.skin import face_mask
from semm_model.training import calibrate_teacher
from semm_model.training.evaluate import look_figures
from semm_model.training.metrics import contrast_correlation
from semm_model.identity import IdentityMaps
from semm_model.maps.image_ops import gaussian_blur
from semm_model.maps.detail_maps import MM_PER_MODEL_UNIT
from semm_model.maps.line_edit import edited_map, sketch_depth
from semm_model.vocabulary import KEY_EXPRESSIONS
from semm_model.maps.wrinkle_lines import extract_lines

# The template face's default identity (seed 0, age 30) with the bundled model before this issue, measured
# by `look_figures` (this repo's history): residue at the features, an edge line, gravel.
BEFORE = {"band_detail": 1.68, "lip_change": 1.60, "edge": 0.31, "roughness": 0.0250, "change_roughness": 0.00349}
# Leave-one-out contrast correlation of the teacher's mean change before this issue (the same measure).
BEFORE_HELD_OUT_OVERALL = 0.2239


@pytest.fixture(scope="module")
def bundled():
    return DetailModel.load()


@pytest.fixture(scope="module")
def template_code(bundled):
    """The template face's default identity as the rig makes it: not FaceScape's topology, no residue."""
    return bundled.encode_identity(IdentityMaps.generated(0, 30.0, features=0.0))


def test_the_feature_band_is_the_eye_lip_and_nose_polygons():
    band = regions.feature_band()
    assert 0.05 < band.mean() < 0.09  # about 7 % of the map
    square = regions.polygon_mask(np.array([[10, 10], [10, 20], [20, 20], [20, 10]]))
    assert square.sum() == 100 and square[15, 15] and not square[9, 15]
    r, c = np.round(LANDMARKS_RC[[37, 51, 31]]).astype(int).T
    assert band[r, c].all()  # an upper lid, the upper lip, a nostril
    assert not band[40, 128] and not band[150, 60]  # forehead, cheek


def test_contrast_cancels_the_neutral_scans_noise():
    rng = np.random.default_rng(0)
    n = rng.normal(0, 0.05, (256, 256)).astype(np.float32)
    real = np.stack([n + rng.normal(0, 0.05, n.shape) for _ in range(6)]).astype(np.float32)
    for k in range(6):
        real[k, 100:110, 40 + 30 * k:60 + 30 * k] -= 0.2  # each expression's own wrinkle
    erase = np.stack([n - (n - gaussian_blur(n, 4.0))] * 6)  # "the neutral's fine detail disappears"
    assert max(abs(r) for r in contrast_correlation(erase, real)["overall"]) < 1e-6
    right = np.zeros_like(real)
    for k in range(6):
        right[k, 100:110, 40 + 30 * k:60 + 30 * k] = -0.2
    scores = contrast_correlation(right, real)
    assert min(scores["overall"]) > 0.7 and min(scores["skin"]) > 0.7
    assert min(contrast_correlation(np.roll(right, 50, 1), real)["skin"]) < 0.2


def test_on_the_template_face_the_features_are_not_engraved(bundled, template_code):
    look = look_figures(bundled, template_code)
    assert look["band_detail"] <= 1.1, look  # no stronger at the lids, lips and nostrils than the skin around
    assert look["lip_change"] <= 1.0, look  # a smile moves the skin around the mouth at least as much


def test_on_facescape_topology_the_residue_layer_is_at_full_strength(bundled):
    residue = bundled.encode_identity(IdentityMaps.generated(0, 30.0, features=1.0))
    assert look_figures(bundled, residue, features=1.0)["band_detail"] > 1.3
    smile = KEY_EXPRESSIONS["2_smile"]
    lips = regions.feature_band(4.0, ("lips",))
    full, off = bundled.change(residue, smile), bundled.change(residue, smile, features=0.0)
    assert np.abs(full[lips]).mean() > 1.5 * np.abs(off[lips]).mean()
    np.testing.assert_array_equal(bundled.frame(residue, smile), bundled.frame(residue, smile, features=1.0))
    for bad in (float("nan"), 1.5):
        with pytest.raises(InputError, match="features must be"):
            bundled.frame(residue, smile, features=bad)


def test_the_detail_fades_out_at_the_edge_of_its_region(bundled, template_code):
    assert look_figures(bundled, template_code)["edge"] <= 0.1
    change = bundled.change(template_code, KEY_EXPRESSIONS["19_brow_raiser"])
    assert np.abs(change[0:2, 60:200]).max() < 0.1 * np.abs(change[20:40, 60:200]).max()  # the forehead's top row


def test_no_gravel_on_cheeks_and_chin(bundled, template_code):
    look = look_figures(bundled, template_code)
    assert look["roughness"] <= 0.4 * BEFORE["roughness"], look
    assert look["change_roughness"] <= 0.4 * BEFORE["change_roughness"], look


def test_a_fold_is_a_valley_with_the_cheek_raised_beside_it(bundled, template_code):
    change = bundled.change(template_code, KEY_EXPRESSIONS["2_smile"])
    row = int(LANDMARKS_RC[33, 0]) + 8  # between the nostrils and the mouth corners
    profile = change[row, 20:110]  # the subject's right cheek to the upper lip, across the fold
    valley = int(np.argmin(profile))
    assert profile[valley] < -0.03
    cheek = profile[max(valley - 12, 0):valley - 2]  # the cheek side of the fold
    assert cheek.max() > 0.01, profile.round(3)


def test_a_sketched_line_has_its_regions_width_and_raised_shoulders():
    d = np.where(face_mask(), 0.0, 0.0).astype(np.float32) + face_mask() * 1e-3
    lines = np.zeros((256, 256), bool)
    crow = (int(LANDMARKS_RC[36, 0]), int(LANDMARKS_RC[36, 1]) - 12)
    fold = (int(LANDMARKS_RC[31, 0]) + 18, int(LANDMARKS_RC[[31, 48], 1].mean()) - 10)  # the smile line
    for r, c in (crow, fold):
        lines[r, c - 6:c + 7] = True  # short horizontal strokes: measure across them, down the column
    after = edited_map(d, np.zeros_like(lines), lines)
    widths = []
    for r, c in (crow, fold):
        column = after[r - 8:r + 9, c] - 1e-3
        depth = sketch_depth()[r, c]  # its region's published depth at rest, at 30
        assert column[8] == pytest.approx(-depth, rel=0.1)  # the sketch's depth on the line
        assert 0.03 * depth < column.max() < 0.3 * depth  # the tissue beside it is raised, low: no bright rim
        widths.append(-column[column < 0].sum() / depth)  # the valley's width, px (its area over its depth)
    assert sketch_depth()[crow] * MM_PER_MODEL_UNIT < 0.25  # a young crow's foot is a shadow, not a cut
    assert sketch_depth(70.0)[crow] > 2 * sketch_depth(30.0)[crow]  # it deepens with age
    assert widths[0] < 0.85 * widths[1]  # crow's feet are finer than a nasolabial fold
    assert regions.wrinkle_sigma_px()[crow] * regions.MM_PER_PX == pytest.approx(1.1, abs=0.25)


def test_age_adds_lines_and_deepens_folds(bundled, template_code):
    young, old = bundled.frame(template_code, age=30.0), bundled.frame(template_code, age=70.0)
    change, face = old - young, young != 0
    shown = P.render(sample_identity(np.random.default_rng(0)), np.zeros(51, np.float32), 30.0, features=0.0)[1]
    to_come = template_code.lines & ~shown  # lines this face will have, not yet visible at 30
    assert change[shown].mean() < -0.05  # its lines and folds deepen
    assert change[to_come].mean() < -0.04  # and new ones appear where it will have them
    assert abs(change[face & (template_code.line_weight < 0.1)].mean()) < 0.01  # not roughness everywhere
    valleys = lambda d: int(((d - gaussian_blur(d, 2.0)) < -0.04).sum())  # noqa: E731
    assert valleys(old) > 3 * valleys(young)


def test_the_rig_identity_shows_no_crease_down_the_nose_bridge():
    d = IdentityMaps.generated(0, 30.0, features=0.0).displacement
    bridge_side = d[int(LANDMARKS_RC[27, 0]) + 4:int(LANDMARKS_RC[30, 0]) - 6,
                    int(LANDMARKS_RC[27, 1]) - 10:int(LANDMARKS_RC[27, 1]) - 4]
    columns = bridge_side.mean(0)  # a crease along the bridge is a column darker all the way down
    assert columns.min() > -0.02, columns.round(3)


def test_skin_first_fit_beats_the_real_mean_on_people_it_never_saw():
    held = calibrate_teacher.held_out_contrast(calibrate_teacher.load_real(shared("facescape_sample")))
    teacher, reference = held["held_out_contrast"], held["reference_contrast"]
    assert teacher["skin"] >= reference["skin"], held
    assert teacher["overall"] >= BEFORE_HELD_OUT_OVERALL, held
