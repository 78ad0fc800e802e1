"""Grease Pencil sketching in-process (bpy module) on a small seeded model: strokes land at the right pixels
of the line map, erase removes, undo goes back, the 2-D path, saving, and clear errors. What the trained
model makes of a sketch is checked in `test_rig_default_model.py`."""

import numpy as np
import pytest

from helpers import detail_pixels as pixels, make_face

bpy = pytest.importorskip("bpy")
from mathutils import Vector  # noqa: E402
from semm_blender import identity_store, per_frame, sketch  # noqa: E402
from semm_model.maps.line_maps import unpack_lines  # noqa: E402


pytestmark = pytest.mark.usefixtures("blender", "empty_scene")


def grid_point(px, py, z=0.001):
    """World point over the test grid (0.2 m, UV = the whole frame) at map pixel (x, y)."""
    u, v = (px + 0.5) / 256, 1 - (py + 0.5) / 256
    return ((u - 0.5) * 0.2, (v - 0.5) * 0.2, z)


def rigged_face():
    ob = make_face()
    assert bpy.ops.semm.setup_rig() == {"FINISHED"}
    return ob


def test_start_adds_a_parented_sketch_with_draw_and_erase_layers_once():
    face = rigged_face()
    assert bpy.ops.semm.sketch_start() == {"FINISHED"}
    gp_ob = face.semm.sketch_object
    assert gp_ob.type == "GREASEPENCIL" and gp_ob.parent == face
    assert {la.name for la in gp_ob.data.layers} == {"Draw", "Erase"}
    assert {m.name for m in gp_ob.data.materials} == {"SEMM Draw", "SEMM Erase"}
    assert tuple(gp_ob.data.layers["Draw"].tint_color) != tuple(gp_ob.data.layers["Erase"].tint_color)
    assert bpy.context.scene.tool_settings.gpencil_stroke_placement_view3d == "SURFACE"
    bpy.context.view_layer.objects.active = gp_ob  # with the sketch active, the operators find its face
    assert bpy.ops.semm.sketch_start() == {"FINISHED"}
    assert face.semm.sketch_object == gp_ob and len([o for o in bpy.data.objects if o.type == "GREASEPENCIL"]) == 1


def test_a_drawn_stroke_lands_on_its_pixels_and_changes_the_identity_and_undo_restores_it():
    face = rigged_face()
    bpy.ops.semm.sketch_start()
    code0, map0, lines0 = face.semm.identity_code, pixels(face), identity_store.identity_lines(face)
    pts = [grid_point(x, 150 + 0.3 * (x - 60)) for x in np.linspace(60, 120, 25)]
    sketch.add_stroke(face.semm.sketch_object, "Draw", pts)
    assert bpy.ops.semm.sketch_apply() == {"FINISHED"}
    lines1 = unpack_lines(face.semm.identity_lines)
    added = lines1 & ~lines0
    ys, xs = np.nonzero(added)
    assert added.sum() >= 55 and (lines0 & ~lines1).sum() == 0
    assert np.abs(ys - (150 + 0.3 * (xs - 60))).max() <= 1.5 and xs.min() >= 59 and xs.max() <= 121
    assert face.semm.identity_code != code0 and not np.allclose(pixels(face), map0)
    after = bpy.data.images[f"SEMM lines after {face.name}"]
    assert bpy.data.images[f"SEMM lines before {face.name}"].packed_file is not None
    shown = np.empty(256 * 256 * 4, np.float32)
    after.pixels.foreach_get(shown)
    assert (shown.reshape(256, 256, 4)[::-1, :, 0] > 0.5).sum() == lines1.sum()
    assert len(face.semm.sketch_object.data.layers["Draw"].frames[0].drawing.strokes) == 0  # cleared
    assert bpy.ops.semm.sketch_undo() == {"FINISHED"}
    assert face.semm.identity_code == code0 and np.allclose(pixels(face), map0)
    assert bpy.ops.semm.sketch_undo() == {"FINISHED"}  # and again: redo
    assert (identity_store.identity_lines(face) == lines1).all()


def test_erase_removes_the_lines_under_the_stroke_and_strokes_can_be_kept():
    face = rigged_face()
    lines0 = identity_store.identity_lines(face)
    ys, xs = np.nonzero(lines0[40:200, 40:200])
    y, x = ys[len(ys) // 2] + 40, xs[len(xs) // 2] + 40  # a line pixel in the middle of the face
    bpy.ops.semm.sketch_start()
    sketch.add_stroke(face.semm.sketch_object, "Erase", [grid_point(x - 6, y), grid_point(x + 6, y)],
               radius=6 * 0.2 / 256)  # 6 px
    assert bpy.ops.semm.sketch_apply(keep_strokes=True) == {"FINISHED"}
    lines1 = identity_store.identity_lines(face)
    yy, xx = np.mgrid[0:256, 0:256]
    near = np.hypot(yy - y, np.clip(np.abs(xx - x) - 6, 0, None)) <= 5  # within 5 px of the 6 px wide stroke
    assert lines0[near].any() and not lines1[near].any()
    assert (lines1[~near & ((np.abs(yy - y) > 8) | (np.abs(xx - x) > 14))] ==
            lines0[~near & ((np.abs(yy - y) > 8) | (np.abs(xx - x) > 14))]).all()
    assert len(face.semm.sketch_object.data.layers["Erase"].frames[0].drawing.strokes) == 1


def test_an_empty_sketch_or_strokes_off_the_face_change_nothing_and_say_why(capsys):
    face = rigged_face()
    bpy.ops.semm.sketch_start()
    code = face.semm.identity_code
    with pytest.raises(RuntimeError, match="sketch is empty"):
        bpy.ops.semm.sketch_apply()
    sketch.add_stroke(face.semm.sketch_object, "Draw", [(0.0, 0.0, 0.5), (0.05, 0.0, 0.5)])  # 0.5 m above the grid
    with pytest.raises(RuntimeError, match="more than .* from Face's surface"):
        bpy.ops.semm.sketch_apply()
    assert face.semm.identity_code == code and not face.semm.identity_lines


def test_a_face_without_the_semm_layer_or_rig_gives_a_clear_error():
    face = rigged_face()
    face.data.uv_layers.remove(face.data.uv_layers["SEMM"])
    with pytest.raises(RuntimeError, match="no 'SEMM' UV layer"):
        bpy.ops.semm.sketch_start()
    plain = make_face("Plain")
    bpy.context.view_layer.objects.active = plain
    with pytest.raises(RuntimeError, match="set up the rig first"):
        bpy.ops.semm.sketch_apply()


def test_export_paint_and_import_a_line_map(tmp_path):
    import cv2
    face = rigged_face()
    path = tmp_path / "lines.png"
    assert bpy.ops.semm.export_line_map(filepath=str(path)) == {"FINISHED"}
    exported = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    assert ((exported > 127) == identity_store.identity_lines(face)).all()
    code = face.semm.identity_code
    assert bpy.ops.semm.import_line_map(filepath=str(path)) == {"FINISHED"}  # unchanged: nothing to do
    assert face.semm.identity_code == code
    painted = exported.copy()
    painted[:, :128] = 0  # the user wiped the lines of the image's left half
    cv2.imwrite(str(path), painted)
    assert bpy.ops.semm.import_line_map(filepath=str(path)) == {"FINISHED"}
    lines = identity_store.identity_lines(face)
    assert not lines[:, :128].any() and (lines[:, 130:] == (exported[:, 130:] > 127)).all()
    assert face.semm.identity_code != code
    # the same through an image datablock, as painted in Blender's Image Editor
    image = sketch.show_lines(face, np.zeros((256, 256), bool), "painted")
    assert bpy.ops.semm.import_line_map(image=image.name) == {"FINISHED"}
    assert not identity_store.identity_lines(face).any()
    with pytest.raises(RuntimeError, match="not found"):
        bpy.ops.semm.import_line_map(filepath=str(tmp_path / "missing.png"))


def test_a_sketch_survives_saving_and_reopening(tmp_path):
    face = rigged_face()
    bpy.ops.semm.sketch_start()
    sketch.add_stroke(face.semm.sketch_object, "Draw", [grid_point(x, 120) for x in range(50, 110, 4)])
    bpy.ops.semm.sketch_apply()
    kb = face.data.shape_keys.key_blocks["mouthSmile_L"]
    kb.value = 0.8
    per_frame.write(face)
    sketched, lines = pixels(face), identity_store.identity_lines(face)
    path = tmp_path / "sketched.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    face = bpy.data.objects["Face"]
    assert (identity_store.identity_lines(face) == lines).all()
    assert np.allclose(pixels(face), sketched, atol=1e-6)  # load_post redrew it from the stored code
    assert bpy.data.images[f"SEMM lines after {face.name}"].packed_file is not None


def test_a_sketch_on_a_deformed_expression_lands_on_the_skin_it_was_drawn_on_and_keeps_animating():
    face = rigged_face()
    kb = face.data.shape_keys.key_blocks["jawOpen"]
    co = np.empty(len(kb.data) * 3, np.float32)
    kb.data.foreach_get("co", co)
    co = co.reshape(-1, 3)
    co[:, 1] -= 0.03  # the key slides the whole grid 3 cm (38 px of the frame) down
    kb.data.foreach_set("co", co.ravel())
    kb.value = 1.0
    per_frame.write(face)
    bpy.ops.semm.sketch_start()
    lines0 = identity_store.identity_lines(face)
    pts = [np.add(grid_point(x, 100), (0, -0.03, 0)) for x in range(60, 140, 4)]  # drawn where the skin is now
    sketch.add_stroke(face.semm.sketch_object, "Draw", pts)
    assert bpy.ops.semm.sketch_apply() == {"FINISHED"}
    added = identity_store.identity_lines(face) & ~lines0
    ys, xs = np.nonzero(added)
    assert len(ys) >= 60 and np.abs(ys - 100).max() <= 1 and xs.min() >= 59  # at row 100, not 38 px lower
    sketched_open = pixels(face)
    kb.value = 0.0  # another expression: the sketched identity keeps animating
    per_frame.write(face)
    sketched_closed = pixels(face)
    bpy.ops.semm.sketch_undo()
    per_frame.write(face)
    plain_closed = pixels(face)
    assert not np.allclose(sketched_closed, sketched_open) and not np.allclose(sketched_closed, plain_closed)


def test_strokes_on_a_moved_rotated_and_scaled_face_land_on_the_same_pixels():
    from mathutils import Matrix
    face = rigged_face()
    lines0 = identity_store.identity_lines(face)
    bpy.ops.semm.sketch_start()  # made before the move: the sketch follows its parent
    face.matrix_world = Matrix.Translation((1.0, -2.0, 0.5)) @ Matrix.Rotation(0.7, 4, "Z") @ Matrix.Scale(3.0, 4)
    bpy.context.view_layer.update()
    pts = [face.matrix_world @ Vector(grid_point(x, 80, z=0.0003)) for x in range(70, 130, 3)]
    sketch.add_stroke(face.semm.sketch_object, "Draw", [tuple(p) for p in pts], radius=0.003)
    assert bpy.ops.semm.sketch_apply() == {"FINISHED"}
    ys, xs = np.nonzero(identity_store.identity_lines(face) & ~lines0)
    assert len(xs) >= 50 and np.abs(ys - 80).max() <= 1 and xs.min() >= 69 and xs.max() <= 128


def test_scripted_strokes_find_the_surface_point_of_a_map_pixel():
    face = rigged_face()
    dg = bpy.context.evaluated_depsgraph_get()
    pts = sketch.points_on_face(face, dg, [(10, 20), (128, 128), (250, 3)], offset=0.0)
    assert np.allclose(pts, [grid_point(10, 20, 0), grid_point(128, 128, 0), grid_point(250, 3, 0)], atol=1e-6)
    face.data.uv_layers["SEMM"].uv.foreach_set("vector", np.full(len(face.data.loops) * 2, 0.1, np.float32))
    with pytest.raises(sketch.SketchError, match="no part of Face maps to pixel"):
        sketch.points_on_face(face, dg, [(200, 200)])


def test_scripted_strokes_on_the_template_face_land_on_their_pixels(template_assets):
    from scipy import ndimage

    bpy.ops.semm.add_template_face()
    face = bpy.context.active_object
    bpy.ops.semm.setup_rig()
    lines0 = identity_store.identity_lines(face)
    bpy.ops.semm.sketch_start()
    dg = bpy.context.evaluated_depsgraph_get()
    wanted = np.zeros((256, 256), bool)
    for a, b in (((178, 128), (189, 170)), ((66, 80), (48, 81)), ((100, 200), (156, 200)), ((90, 40), (166, 40))):
        xy = np.linspace(a, b, 30)  # a cheek, beside an eye, under the lips, across the forehead
        sketch.add_stroke(face.semm.sketch_object, "Draw", sketch.points_on_face(face, dg, xy))
        wanted[np.round(xy[:, 1]).astype(int), np.round(xy[:, 0]).astype(int)] = True
    bpy.ops.semm.sketch_apply()
    added = identity_store.identity_lines(face) & ~lines0
    assert added.sum() > 150
    assert ndimage.distance_transform_edt(~wanted)[added].max() <= 1.5  # nothing lands anywhere else


def test_exporting_a_line_map_writes_only_the_file_named(tmp_path, monkeypatch):
    rigged_face()
    folder = tmp_path / "maps"
    folder.mkdir()
    beside = tmp_path / "maps.png"
    beside.write_bytes(b"a user's own picture")
    notes_png = tmp_path / "notes.png"
    notes_png.write_bytes(b"another picture")
    with pytest.raises(RuntimeError, match="is a folder"):
        bpy.ops.semm.export_line_map(filepath=str(folder))
    with pytest.raises(RuntimeError, match="name the file notes.png, not notes.txt"):
        bpy.ops.semm.export_line_map(filepath=str(tmp_path / "notes.txt"))
    monkeypatch.chdir(tmp_path)  # a file never saved: `//` must not mean the working folder
    for op, what in ((bpy.ops.semm.export_line_map, "lines.png"), (bpy.ops.semm.import_line_map, "lines.png")):
        with pytest.raises(RuntimeError, match="not saved yet"):
            op(filepath="//" + what)
    assert beside.read_bytes() == b"a user's own picture" and notes_png.read_bytes() == b"another picture"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["maps", "maps.png", "notes.png"]
