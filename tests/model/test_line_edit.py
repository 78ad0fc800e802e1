"""Line edits: the displacement is smoothed only around the lines that changed, and nowhere else."""

import numpy as np

from semm_model.maps.line_edit import EDIT_RADIUS, edit_region, smooth_edited


def grooved():
    yy, xx = np.mgrid[0:256, 0:256]
    rng = np.random.default_rng(0)
    d = 0.01 * rng.normal(size=(256, 256)).astype(np.float32)
    d -= 0.2 * np.exp(-((yy - 100) ** 2) / 2.0)  # a valley along row 100
    lines = np.zeros((256, 256), bool)
    lines[100, 40:200] = True
    return d.astype(np.float32), lines


def test_the_region_is_the_neighbourhood_of_changed_lines_only():
    _, lines = grooved()
    erased = lines.copy()
    erased[100, 100:150] = False
    w = edit_region(lines, erased)
    assert w[100, 125] == 1 and w[100 + int(EDIT_RADIUS), 125] == 1
    assert w[100 + int(2 * EDIT_RADIUS) + 1, 125] == 0 and w[100, 60] == 0  # the kept part of the line
    assert not edit_region(lines, lines).any()


def test_erasing_smooths_the_valley_there_and_leaves_the_rest_exact():
    d, lines = grooved()
    erased = lines.copy()
    erased[100, 100:150] = False
    out = smooth_edited(d, lines, erased)
    assert out[100, 125] > 0.5 * d[100, 125]  # the valley under the erased part is mostly gone
    far = edit_region(lines, erased) == 0
    assert np.array_equal(out[far], d[far])
    assert np.array_equal(smooth_edited(d, lines, lines), d)  # no edit, no change


def test_encode_line_edit_without_a_change_is_plain_encoding():
    from helpers import small_model
    model = small_model()
    d, lines = grooved()
    a, b = model.encode(d, lines=lines), model.encode_line_edit(d, lines, lines)
    assert np.array_equal(a.structure, b.structure) and np.array_equal(a.texture, b.texture)
