"""Any face onto the canonical frame in-process (bpy module): the ICT-FaceKit face from its landmark file and
from landmarks assigned by hand in Edit Mode, the template and FaceScape presets, and clear errors."""

import numpy as np
import pytest

from helpers import make_face, shared

bpy = pytest.importorskip("bpy")
import bmesh  # noqa: E402

from semm_blender import landmarks as mesh_landmarks  # noqa: E402  (`landmarks` names the dicts here)
from semm_model.face.canonical_frame import REQUIRED_LANDMARKS, canonical_uv, front_visible, signed_area  # noqa: E402
from semm_model.face.landmark_files import read_landmark_file  # noqa: E402


pytestmark = pytest.mark.usefixtures("blender", "empty_scene")


def mesh_from_obj(path, name):
    """An OBJ through Blender's importer (which keeps the file's vertex order and its UVs as 'UVMap')."""
    bpy.ops.wm.obj_import(filepath=str(path))
    ob = bpy.context.selected_objects[0]
    ob.name = name
    bpy.context.view_layer.objects.active = ob
    return ob


def semm_uv_per_vertex(ob):
    me = ob.data
    loops = np.empty(len(me.loops), np.int32)
    me.loops.foreach_get("vertex_index", loops)
    uv = np.empty(len(me.loops) * 2, np.float32)
    me.uv_layers["SEMM"].uv.foreach_get("vector", uv)
    out = np.zeros((len(me.vertices), 2))
    out[loops] = uv.reshape(-1, 2)
    return out


def ict_face():
    folder = shared("ict_facekit")
    return mesh_from_obj(folder / "face_only.obj", "ICT"), folder / "landmarks68_vertex_ids.txt"


def folded_in_face(ob, uv, landmarks):
    """Face-region triangles whose SEMM orientation differs from the frontal view's."""
    from semm_model.face.canonical_frame import face_frame
    me = ob.data
    tv, _ = mesh_landmarks._triangles(me)
    v = mesh_landmarks._vertices(me)
    rot, origin, unit = face_frame({k: v[i] for k, i in landmarks.items()})
    local = (v - origin) @ rot.T / unit
    region = front_visible(local, tv) & ((uv[tv] >= 0) & (uv[tv] <= 1)).all((1, 2))
    flip = np.sign(signed_area(uv, tv)) != np.sign(signed_area(local[:, :2], tv))
    return int((region & flip).sum()), int(region.sum())


def test_the_ict_face_gets_a_semm_layer_with_its_landmarks_in_place_and_no_folds():
    ob, marks = ict_face()
    assert bpy.ops.semm.import_landmarks(filepath=str(marks)) == {"FINISHED"}
    assert bpy.ops.semm.make_semm_uv() == {"FINISHED"}
    assert ob.data.uv_layers.active.name == "UVMap"  # the mesh's own layout stays active and untouched
    uv = semm_uv_per_vertex(ob)
    landmarks = mesh_landmarks.assigned(ob)
    errors = [np.linalg.norm(uv[i] - canonical_uv(k)) * 256 for k, i in landmarks.items()]
    assert len(errors) >= 50 and max(errors) <= 1.0
    folded, region = folded_in_face(ob, uv, landmarks)
    assert folded == 0 and region > 5000
    bpy.ops.semm.setup_rig()  # and the rig accepts it
    assert ob.semm.is_rig


def test_landmarks_assigned_by_hand_in_edit_mode_are_enough():
    ob, marks = ict_face()
    ids = read_landmark_file(marks)
    bpy.ops.object.mode_set(mode="EDIT")
    bm = bmesh.from_edit_mesh(ob.data)
    bm.verts.ensure_lookup_table()
    for name in REQUIRED_LANDMARKS:
        for v in bm.verts:
            v.select = False
        bm.verts[ids[name]].select = True
        bm.select_history.clear()
        assert bpy.ops.semm.assign_landmark(name=name) == {"FINISHED"}
    assert bpy.ops.semm.make_semm_uv() == {"FINISHED"}
    bpy.ops.object.mode_set(mode="OBJECT")
    uv = semm_uv_per_vertex(ob)
    assert max(np.linalg.norm(uv[ids[k]] - canonical_uv(k)) * 256 for k in REQUIRED_LANDMARKS) <= 1.0
    # the rest of the face lands near its canonical places too: the other ICT landmarks within 12 px
    others = [np.linalg.norm(uv[i] - canonical_uv(k)) * 256 for k, i in ids.items() if k not in REQUIRED_LANDMARKS]
    assert np.median(others) < 12


def test_missing_wrong_or_collinear_landmarks_give_clear_errors(tmp_path):
    ob, marks = ict_face()
    ids = read_landmark_file(marks)
    with pytest.raises(RuntimeError, match="matches no preset topology; assign at least"):
        bpy.ops.semm.make_semm_uv()
    ob[mesh_landmarks.PROPERTY] = {k: ids[k] for k in ("36", "39", "42", "45", "30")}
    with pytest.raises(RuntimeError, match=r"missing landmarks: 48 \(mouth, right corner\)"):
        bpy.ops.semm.make_semm_uv()
    swapped = {k: ids[k] for k in REQUIRED_LANDMARKS}
    swapped["8"], swapped["19"] = swapped["19"], swapped["8"]  # chin and brow mixed up
    ob[mesh_landmarks.PROPERTY] = swapped
    with pytest.raises(RuntimeError, match="look wrong: .*brow middles are not above"):
        bpy.ops.semm.make_semm_uv()
    grid = make_face("Flat", keys=())  # a flat grid: put the landmarks on one row of vertices
    grid[mesh_landmarks.PROPERTY] = {k: 33 * 16 + i for i, k in enumerate(REQUIRED_LANDMARKS)}
    bpy.context.view_layer.objects.active = grid
    with pytest.raises(RuntimeError, match="collinear"):
        bpy.ops.semm.make_semm_uv()
    bad = tmp_path / "bad.txt"
    bad.write_text("30 12\n48 x\n")
    with pytest.raises(RuntimeError, match="bad.txt"):
        bpy.ops.semm.import_landmarks(filepath=str(bad))
    bad.write_text("30 999999\n")
    with pytest.raises(RuntimeError, match="does not have"):
        bpy.ops.semm.import_landmarks(filepath=str(bad))
    empty = bpy.data.objects.new("Empty mesh", bpy.data.meshes.new("Empty mesh"))
    bpy.context.collection.objects.link(empty)
    bpy.context.view_layer.objects.active = empty
    with pytest.raises(RuntimeError, match="no faces"):
        bpy.ops.semm.make_semm_uv()


def test_the_template_face_is_a_preset(template_assets):
    bpy.ops.semm.add_template_face()
    ob = bpy.context.active_object
    ob.data.uv_layers.remove(ob.data.uv_layers["SEMM"])
    assert mesh_landmarks.preset(ob)[0] == "template"
    assert bpy.ops.semm.make_semm_uv() == {"FINISHED"}
    uv = semm_uv_per_vertex(ob)
    landmarks = mesh_landmarks.preset(ob)[1]
    assert max(np.linalg.norm(uv[i] - canonical_uv(k)) * 256 for k, i in landmarks.items()) <= 1.0
    assert folded_in_face(ob, uv, landmarks)[0] == 0


def test_the_facescape_topology_keeps_its_own_canonical_uvs():
    ob = mesh_from_obj(shared("facescape_topology", "convert_vt.obj"), "FaceScape")
    assert mesh_landmarks.preset(ob)[0] == "facescape"
    assert bpy.ops.semm.make_semm_uv() == {"FINISHED"}
    own, semm = (np.empty(len(ob.data.loops) * 2, np.float32) for _ in range(2))
    ob.data.uv_layers["UVMap"].uv.foreach_get("vector", own)
    ob.data.uv_layers["SEMM"].uv.foreach_get("vector", semm)
    assert np.array_equal(own, semm)
    assert bpy.ops.semm.setup_rig() == {"FINISHED"}
    assert ob.semm.features == 1.0  # FaceScape's own topology shows its base-mesh residue, as its scans do


def test_identity_from_a_scan(tmp_path, capfd):
    from semm_blender import identity_store
    from test_scan import GROOVES, make_head
    mesh, landmarks = make_head(subdivisions=6)
    scan, marks = tmp_path / "head.ply", tmp_path / "head_landmarks.txt"
    mesh.export(scan)
    marks.write_text("".join(f"{k} {x} {y} {z}\n" for k, (x, y, z) in landmarks.items()))
    ob = make_face("Face", keys=())
    bpy.ops.semm.setup_rig()
    code = ob.semm.identity_code
    assert bpy.ops.semm.identity_from_scan(filepath=str(scan), landmarks=str(marks), mm_per_unit=1000) == {"FINISHED"}
    assert ob.semm.identity_source == "FILE" and ob.semm.identity_file == str(tmp_path / "head_detail.exr")
    assert ob.semm.identity_code != code
    assert identity_store.identity_source(ob).detail.shape == (1024, 1024)  # scanned at the rig's detail size
    assert "the scan's edges are" in capfd.readouterr().out  # the report says how fine a detail the scan carries
    source = identity_store.identity_source(ob).displacement
    (x0, y0), (x1, _) = GROOVES[0]
    assert source[int(y0) - 2:int(y0) + 3, int(x0) + 10:int(x1) - 10].min(axis=0).mean() < -0.02
    with pytest.raises(RuntimeError, match="missing landmarks"):
        marks.write_text("30 0 0 0.1\n")
        bpy.ops.semm.identity_from_scan(filepath=str(scan), landmarks=str(marks))


def test_a_points_file_the_scan_snaps_is_snapped_the_same_in_blender(tmp_path):
    """Issue 30: `semm.import_landmarks` refused the `NAME X Y Z` file `semm_model.face.scan` accepts. The points
    are in the OBJ's own axes (Y up, as the scan reads it); Blender's importer turned the mesh Z up, so the
    operator snaps them after (x, y, z) -> (x, -z, y) with y_up, and says so when y_up is left off."""
    from semm_model.face.landmark_files import GLTF_TO_BLENDER
    from semm_model.face.scan import landmark_vertices, load_scan
    ob, marks = ict_face()
    scan = load_scan(shared("ict_facekit", "face_only.obj"))
    rng = np.random.default_rng(0)
    file_points = {k: scan.vertices[i] + rng.normal(0, 0.002, 3) for k, i in read_landmark_file(marks).items()}
    points = tmp_path / "points.txt"
    points.write_text("".join(f"{k} {x} {y} {z}\n" for k, (x, y, z) in file_points.items()))
    from_scan = landmark_vertices(scan, read_landmark_file(points))
    with pytest.raises(RuntimeError, match=r"fit in a glTF file's axes \(Y up\).*y_up"):
        bpy.ops.semm.import_landmarks(filepath=str(points))
    ob.location = (0.5, 0, 0)  # compared in world space, as the importer places a file's nodes: x stays x
    points.write_text("".join(f"{k} {x + 0.5} {y} {z}\n" for k, (x, y, z) in file_points.items()))
    assert bpy.ops.semm.import_landmarks(filepath=str(points), y_up=True) == {"FINISHED"}
    ids = mesh_landmarks.assigned(ob)
    assert ids.keys() == from_scan.keys()
    matrix = np.array(ob.matrix_world)  # Blender's OBJ importer turns the object, not its vertices
    world = mesh_landmarks._vertices(ob.data) @ matrix[:3, :3].T + matrix[:3, 3]
    for k, i in from_scan.items():  # the same vertices (OBJ ids can differ: a file's UV seams split them)
        assert np.allclose(world[ids[k]], GLTF_TO_BLENDER @ scan.vertices[i] + (0.5, 0, 0), atol=1e-5)
    points.write_text("30 0 0 0\n36 1e6 0 0\n")
    with pytest.raises(RuntimeError, match="units from the nearest point of the mesh ICT"):
        bpy.ops.semm.import_landmarks(filepath=str(points), y_up=True)
