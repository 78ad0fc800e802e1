"""Stroke rasterisation with no Blender: UV -> pixels, seam jumps, drawing, erasing, storage, painted images."""

import numpy as np
import pytest
from scipy import ndimage

from semm_model.errors import DetailMapError

from semm_model.maps.line_maps import (SurfaceStroke, apply_sketch, barycentric, draw_lines, erase_lines,
                                       kept_segments, lines_from_gray, pack_lines, pixels_per_unit,
                                       unpack_lines, uv_to_pixels)


def uv_of(xy):
    """Pixel (x, y) -> UV, the inverse of uv_to_pixels."""
    xy = np.asarray(xy, float)
    return np.stack([(xy[:, 0] + 0.5) / 256, 1 - (xy[:, 1] + 0.5) / 256], axis=1)


def stroke(xy, radius=1.0):
    xy = np.asarray(xy, float)
    return SurfaceStroke(uv_of(xy), radius, np.linalg.norm(np.diff(xy, axis=0), axis=1))


def test_pixel_convention_row_zero_is_the_top_of_the_frame():
    assert np.allclose(uv_to_pixels([[0.5 / 256, 1 - 0.5 / 256]]), [[0, 0]])
    assert np.allclose(uv_to_pixels([[1 - 0.5 / 256, 0.5 / 256]]), [[255, 255]])


def test_a_drawn_stroke_is_a_thin_connected_line_through_its_points():
    pts = np.array([[40, 100], [80, 110], [120, 140]], float)
    lines = draw_lines(np.zeros((256, 256), bool), [stroke(pts)])
    assert ndimage.label(lines, np.ones((3, 3)))[1] == 1  # one 8-connected line
    assert 75 <= lines.sum() <= 125  # about its length (93 px): one pixel wide
    ys, xs = np.nonzero(lines)
    seg = [(pts[0], pts[1]), (pts[1], pts[2])]

    def dist(p):
        return min(np.linalg.norm(p - (a + np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1) * (b - a)))
                   for a, b in seg)
    assert max(dist(np.array([x, y], float)) for x, y in zip(xs, ys)) <= 1.0
    assert lines[100, 40] and lines[140, 120]


def test_a_segment_that_jumps_across_a_seam_is_dropped():
    xy = np.array([[10, 50], [20, 50], [230, 50], [240, 50]], float)
    s = SurfaceStroke(uv_of(xy), 1.0, [10, 2, 10])  # on the surface the middle step is 2 px long
    assert kept_segments(s).tolist() == [True, False, True]
    lines = draw_lines(np.zeros((256, 256), bool), [s])
    assert lines[50, 10:21].all() and lines[50, 230:241].all()
    assert not lines[50, 25:225].any()


def test_erase_clears_line_pixels_within_the_radius_only():
    lines = np.zeros((256, 256), bool)
    lines[100, 20:200] = True
    lines[150, 20:200] = True
    out = erase_lines(lines, [stroke([[60, 100], [100, 100]], radius=4.0)])
    assert not out[100, 57:104].any()
    assert out[100, 20:55].all() and out[100, 106:200].all()
    assert (out[150] == lines[150]).all()  # 50 px away: untouched
    # erasing first, then drawing: a line drawn across an erased one stays
    both = apply_sketch(lines, [stroke([[80, 90], [80, 110]])], [stroke([[60, 100], [100, 100]], radius=4.0)])
    assert both[100, 80] and not both[100, 70]


def test_an_empty_sketch_changes_nothing():
    rng = np.random.default_rng(0)
    lines = rng.random((256, 256)) > 0.95
    assert (apply_sketch(lines, [], []) == lines).all()


def test_barycentric_weights_reproduce_points_and_scale_measures_the_uv_stretch():
    rng = np.random.default_rng(1)
    a, b, c = rng.normal(size=(3, 50, 3))
    w = rng.dirichlet([1, 1, 1], 50)
    p = w[:, :1] * a + w[:, 1:2] * b + w[:, 2:] * c
    assert np.allclose(barycentric(p, a, b, c), w, atol=1e-9)
    xyz = np.array([[[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]]], float)  # 10 cm legs
    uv = np.array([[[0, 0], [0.5, 0], [0, 0.5]]], float)  # half the frame: 128 px
    assert np.allclose(pixels_per_unit(xyz, uv), 1280.0)


def test_line_maps_pack_into_text_and_back():
    lines = np.random.default_rng(2).random((256, 256)) > 0.9
    text = pack_lines(lines)
    assert isinstance(text, str) and len(text) < 12_000
    assert (unpack_lines(text) == lines).all()
    with pytest.raises(DetailMapError, match="256 x 256"):
        pack_lines(np.zeros((64, 64), bool))
    with pytest.raises(DetailMapError, match="bits"):
        unpack_lines(pack_lines(lines)[:100])


def test_a_painted_image_becomes_centrelines_at_any_size_and_in_colour():
    import cv2
    img = np.zeros((512, 512, 4), np.uint8)
    img[..., 3] = 255
    cv2.line(img, (100, 200), (400, 260), (255, 255, 255, 255), 9)  # a thick brush on a 512 canvas
    lines = lines_from_gray(img)
    assert lines.shape == (256, 256)
    assert lines[115, 125] or lines[114:117, 124:127].any()
    assert lines.sum() < 200  # thinned: about the stroke's 153 px length, not its area
    assert not lines_from_gray(np.zeros((256, 256))).any()
    with pytest.raises(DetailMapError, match="2-D"):
        lines_from_gray(np.zeros(10))


def test_lines_painted_in_the_alpha_channel_count_and_tiny_or_odd_images_are_refused():
    from semm_model.errors import DetailMapError
    rgba = np.zeros((512, 512, 4), np.uint8)
    rgba[200:204, 100:400, 3] = 255  # black paint on a transparent image: only the alpha shows the stroke
    lines = lines_from_gray(rgba)
    assert lines[100:102, 60:190].any(axis=0).mean() > 0.9 and lines.sum() < 600
    rgba[..., :3] = 255  # white paint, the stroke in the alpha alone
    assert np.array_equal(lines_from_gray(rgba), lines)
    for shape in [(1, 1), (16, 16), (256, 128)]:
        with pytest.raises(DetailMapError, match="paint the lines on a square image"):
            lines_from_gray(np.zeros(shape))


def test_one_library_call_turns_strokes_into_the_new_code_and_its_line_maps():
    """`DetailModel.edit_lines`: what the Blender sketch calls once, with the face's identity and lines."""
    from helpers import small_model
    from semm_model.identity import IdentityMaps

    model, identity = small_model(), IdentityMaps.generated(4, 35.0, size=512)
    before = identity.lines
    edit = model.edit_lines(identity, before, draw=[stroke([[70, 150], [110, 150]])])
    assert edit.changed and (edit.before == before).all() and (edit.after & ~before).sum() >= 30
    assert (edit.code.lines == edit.after).all() and edit.code.size == 512  # the code carries the new lines
    added = edit.after & ~before
    ys, xs = np.nonzero(added)
    assert ys.min() >= 145 and ys.max() <= 155 and xs.min() >= 65 and xs.max() <= 115  # where it was drawn
    again = model.edit_lines(identity, edit.after, after=edit.after)  # an imported map equal to the current
    assert not again.changed and again.code is None
    rubbed = model.edit_lines(identity, np.zeros((256, 256), bool), erase=[stroke([[70, 150], [110, 150]], 4.0)])
    assert not rubbed.changed  # erasing where there is no line changes nothing


@pytest.mark.parametrize("call, match", [
    (lambda m, i: m.edit_lines(i, draw=[(np.full((2, 2), 0.5), 1.0, [1.0])]), "must hold line_maps.SurfaceStroke"),
    (lambda m, i: m.edit_lines(i, draw=5), "draw must be a list of line_maps.SurfaceStroke"),
    (lambda m, i: m.edit_lines(None, draw=[stroke([[70, 150], [110, 150]])]), "needs the face's identity"),
    (lambda m, i: SurfaceStroke(np.full((3, 2), 0.5), [1.0, 2.0], [1.0, 1.0]), "radius_px must be one number or 3"),
    (lambda m, i: SurfaceStroke([["a", "b"]], 1.0, []), "uv must be numbers"),
    (lambda m, i: SurfaceStroke("0.5, 0.5", 1.0, []), "uv must be numbers"),
    (lambda m, i: SurfaceStroke(np.full((2, 2), np.nan), 1.0, [1.0]), "uv must be finite"),
    (lambda m, i: SurfaceStroke(np.zeros((0, 2)), 1.0, []), "N >= 1"),
    (lambda m, i: SurfaceStroke(np.full((2, 2), 0.5), -1.0, [1.0]), "none negative"),
])
def test_the_sketch_api_says_in_one_sentence_what_a_malformed_call_got_wrong(call, match):
    from helpers import small_model
    from semm_model.errors import InputError
    from semm_model.identity import IdentityMaps
    with pytest.raises(InputError, match=match):
        call(small_model(), IdentityMaps.generated(4, 35.0))


def test_no_strokes_given_as_none_change_nothing():
    lines = np.zeros((256, 256), bool)
    lines[100, 50:90] = True
    assert (apply_sketch(lines, None, None) == lines).all()


def test_strokes_far_off_the_map_cost_only_their_visible_part():
    """200 strokes at u = +-16000 took 44 s, a 1001-point zigzag across the map over 120 s: every pixel of a
    segment was walked. Only what lies on the map is drawn, and it is the same line."""
    far = [SurfaceStroke([[-16000.0, 0.4], [16000.0, 0.41]], 1.0, [8.2e6]) for _ in range(200)]
    lines = draw_lines(np.zeros((256, 256), bool), far)
    assert lines.any(axis=1).sum() <= 4 and lines.any(axis=0).all()  # one near-level line across the map
    zigzag = np.array([[-16000.0 if i % 2 else 16000.0, 0.2 + 0.6 * i / 1000] for i in range(1001)])
    steps = np.linalg.norm(np.diff(uv_to_pixels(zigzag), axis=0), axis=1)
    drawn = draw_lines(np.zeros((256, 256), bool), [SurfaceStroke(zigzag, 1.0, steps)])
    assert drawn.any(axis=0).all() and 150 <= drawn.any(axis=1).sum() <= 160  # 1000 segments over rows 51-205
