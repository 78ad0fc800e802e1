"""`semm.add_template_face` in-process (bpy module): the object, its UV layers and ARKit shape keys, rigging it
with `semm.setup_rig`, and the error when the assets are missing. Uses a small seeded model."""

import time

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
from semm_blender import template
from semm_model.face import template_face  # noqa: E402


pytestmark = pytest.mark.usefixtures("blender", "empty_scene")


@pytest.fixture
def face(template_assets):
    return template_face.template(template_assets)


def read(collection, attr, width):
    a = np.empty(len(collection) * width, np.float32)
    collection.foreach_get(attr, a)
    return a.reshape(-1, width)


def evaluated_co(ob):
    ob_e = ob.evaluated_get(bpy.context.evaluated_depsgraph_get())
    me = ob_e.to_mesh()
    co = read(me.vertices, "co", 3)
    ob_e.to_mesh_clear()
    return co


def test_adds_the_template_with_arkit_keys_and_both_uv_layers(face):
    t = time.perf_counter()
    assert bpy.ops.semm.add_template_face() == {"FINISHED"}
    assert time.perf_counter() - t < 5.0
    ob = bpy.context.active_object
    me = ob.data
    assert ob.name == template.OBJECT_NAME and ob.select_get()
    assert len(me.vertices) == len(face.vertices) and len(me.polygons) == len(face.faces)
    keys = me.shape_keys.key_blocks
    assert [k.name for k in keys] == ["Basis", *template_face.ARKIT_NAMES] and len(keys) == 53
    assert all(k.value == 0.0 for k in keys[1:])
    assert [uv.name for uv in me.uv_layers] == ["UVMap", "SEMM"] and me.uv_layers.active.name == "UVMap"
    np.testing.assert_array_equal(read(me.uv_layers["SEMM"].uv, "vector", 2),
                                  face.semm_uv[face.faces].reshape(-1, 2).astype(np.float32))
    np.testing.assert_array_equal(read(me.uv_layers["UVMap"].uv, "vector", 2),
                                  face.uv.reshape(-1, 2).astype(np.float32))
    assert all(p.use_smooth for p in me.polygons)
    assert "CC0" in ob["semm_credits"] and "MakeHuman" in ob["semm_credits"] and "Face Units" in ob["semm_credits"]
    co = read(me.vertices, "co", 3)
    assert 0.2 < co[:, 2].max() - co[face.landmarks["8"], 2] < 0.26  # chin to crown, metres, +Z up
    nose = face.landmarks["30"]
    assert co[nose, 1] == pytest.approx(co[:, 1].min(), abs=0.005)  # faces -Y (Blender's front view)
    assert read(me.vertices, "normal", 3)[nose, 1] < -0.9  # normals point out
    np.testing.assert_allclose(evaluated_co(ob), co)  # all keys at 0: the rest pose


def test_jaw_open_moves_the_chin_down(face):
    bpy.ops.semm.add_template_face()
    ob = bpy.context.active_object
    rest = evaluated_co(ob)
    ob.data.shape_keys.key_blocks["jawOpen"].value = 1.0
    moved = evaluated_co(ob)
    chin = face.landmarks["8"]
    assert rest[chin, 2] - moved[chin, 2] > 0.01
    assert (np.linalg.norm(moved - rest, axis=1) > 1e-4).sum() > 500


def test_setup_rig_maps_the_arkit_keys(face):
    bpy.ops.semm.add_template_face()
    ob = bpy.context.active_object
    assert bpy.ops.semm.setup_rig() == {"FINISHED"}
    mapped = {c.name: c.shape_keys for c in ob.semm.channels if c.shape_keys}
    assert len(mapped) >= 50
    assert mapped["jawOpen"] == "jawOpen" and mapped["mouthSmileLeft"] == "mouthSmileLeft"
    # its size is measured where its layout puts the eye corners (its landmark vertices), not on the back of
    # the head or in the eye sockets that a frontal layout also covers there
    from semm_model.maps.detail_maps import EYE_CORNERS_MM
    co = read(ob.data.vertices, "co", 3)
    eyes = np.linalg.norm(co[face.landmarks["45"]] - co[face.landmarks["36"]])
    assert ob.semm.units_per_mm * EYE_CORNERS_MM == pytest.approx(eyes, rel=1e-3)


def test_missing_assets_raise_and_name_the_fetch_command(tmp_path, monkeypatch):
    monkeypatch.setenv(template_face.ASSETS_ENV, str(tmp_path))
    with pytest.raises(RuntimeError, match="scripts/build/fetch_assets.py"):
        bpy.ops.semm.add_template_face()
    assert template.OBJECT_NAME not in bpy.data.objects
