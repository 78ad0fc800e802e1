"""The rig at its detail size (issue 21, Blender side): one static identity image per face, packed once, the
256 change per frame, files that reopen without recomputing, and bakes at N (full or layered for a farm)."""

import numpy as np
import pytest

from helpers import make_face, shown_map

bpy = pytest.importorskip("bpy")
from semm_blender import identity_store, per_frame, session  # noqa: E402
from semm_model.io.bake_files import IDENTITY_FILE, frame_path  # noqa: E402
from semm_model.change_model import compose  # noqa: E402
from semm_model.io.map_files import read_exr, read_identity_png, write_exr  # noqa: E402

pytestmark = pytest.mark.usefixtures("blender", "default_model", "empty_scene")


def smiling_face():
    ob = make_face(keys=("mouthSmile_L", "mouthSmile_R", "browInnerUp"))
    bpy.ops.semm.setup_rig()
    for name in ("mouthSmile_L", "mouthSmile_R"):
        kb = ob.data.shape_keys.key_blocks[name]
        for frame, value in ((1, 0.0), (4, 1.0)):
            kb.value = value
            kb.keyframe_insert("value", frame=frame)
    return ob


def test_a_generated_face_gets_a_1024_identity_image_and_the_change_stays_256():
    ob = smiling_face()
    s = ob.semm
    assert s.detail_size == "1024"
    assert tuple(s.identity_image.size) == (1024, 1024) and s.identity_image.packed_file is not None
    assert tuple(s.image.size) == (256, 256)  # the one image a frame change writes
    nodes = ob.data.materials[0].node_tree.nodes
    assert nodes["SEMM Identity"].image == s.identity_image and nodes["SEMM Detail"].image == s.image
    bpy.context.scene.frame_set(1)
    code = identity_store.detailed_code(ob)
    assert np.array_equal(shown_map(ob), code.detail)  # at rest: the identity at 1024, exactly
    bpy.context.scene.frame_set(4)
    smile = shown_map(ob)
    assert smile.shape == (1024, 1024) and np.abs(smile - code.detail).max() > 0.02
    assert np.array_equal(smile, per_frame.current_map(ob))  # what the material composes is what a bake writes
    s.detail_size = "2048"
    assert tuple(s.identity_image.size) == (2048, 2048)
    assert len([im for im in bpy.data.images if tuple(im.size) in ((1024, 1024), (2048, 2048))]) == 1
    assert shown_map(ob).shape == (2048, 2048)


def test_the_blend_grows_by_one_16_bit_image_and_reopens_without_recomputing(tmp_path):
    ob = smiling_face()
    ob.semm.detail_size = "256"
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "small.blend"))
    ob = bpy.data.objects[ob.name]
    ob.semm.detail_size = "2048"
    bpy.context.scene.frame_set(4)
    shown, tag = shown_map(ob), ob.semm.identity_image["semm_code"]
    packed = ob.semm.identity_image.packed_file.size
    assert packed <= 2048 * 2048 * 3 * 2  # one 16-bit RGB image at most
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "big.blend"))
    growth = (tmp_path / "big.blend").stat().st_size - (tmp_path / "small.blend").stat().st_size
    assert growth <= packed + 64 * 1024
    name = ob.name
    session.set_model(session.model())  # a new session: nothing decoded or cached
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "big.blend"))
    ob = bpy.data.objects[name]
    assert ob.semm.identity_image["semm_code"] == tag
    bpy.context.scene.frame_set(4)
    assert np.array_equal(shown_map(ob), shown)
    assert ob.semm.identity_image["semm_code"] == tag and ob.semm.identity_image.packed_file.size == packed


def test_a_map_file_gives_its_own_detail_size(tmp_path):
    rng = np.random.default_rng(3)
    d = np.zeros((2048, 2048), np.float32)
    d[200:1900, 200:1900] = rng.normal(0, 0.02, (1700, 1700))
    write_exr(tmp_path / "scan.exr", d)
    ob = make_face()
    ob.semm.identity_source, ob.semm.identity_file = "FILE", str(tmp_path / "scan.exr")
    bpy.ops.semm.setup_rig()
    assert ob.semm.detail_size == "2048"
    assert np.abs(shown_map(ob) - d).max() <= 0.5 / 32768 + 1e-7  # its own pixels, in 16 bits


def test_a_layered_bake_writes_the_identity_once_and_256_fields_that_compose_each_frame(tmp_path):
    ob = smiling_face()
    assert bpy.ops.semm.bake(directory=str(tmp_path), frame_start=1, frame_end=4, layered=True) == {"FINISHED"}
    assert (tmp_path / IDENTITY_FILE).is_file() and not list(tmp_path.glob("semm_disp_*"))
    fields = sorted(tmp_path.glob("semm_fields_*.exr"))
    assert [f.name for f in fields] == [f"semm_fields_{i:04d}.exr" for i in range(1, 5)]
    nodes = ob.data.materials[0].node_tree.nodes
    assert nodes["SEMM Identity"].image.filepath.endswith(IDENTITY_FILE)
    assert nodes["SEMM Detail"].image.source == "SEQUENCE" and nodes["SEMM Frame"].inputs["Factor"].default_value == 0
    import OpenEXR
    detail, weight = read_identity_png(tmp_path / IDENTITY_FILE)
    assert detail.shape == (1024, 1024)
    for frame in (1, 4):
        with OpenEXR.File(str(frame_path(tmp_path, frame, "OPEN_EXR", fields=True))) as f:
            rgb = np.asarray(f.channels()["RGB"].pixels, np.float32).transpose(2, 0, 1)
        assert rgb.shape == (3, 256, 256)
        bpy.context.scene.frame_set(frame)
        want = per_frame.current_map(ob)  # the frame the live rig would show
        assert np.abs(compose(rgb, detail, weight) - want).max() < 2e-3  # half floats
    full = tmp_path / "full"
    bpy.ops.semm.bake(directory=str(full), frame_start=4, frame_end=4, use_baked=False)
    assert read_exr(frame_path(full, 4, "OPEN_EXR"), size=None).shape == (1024, 1024)
    assert fields[-1].stat().st_size < 0.25 * frame_path(full, 4, "OPEN_EXR").stat().st_size
    with pytest.raises(RuntimeError, match="a layered bake writes no normal maps"):
        bpy.ops.semm.bake(directory=str(tmp_path / "n"), frame_start=1, frame_end=2, layered=True, normals=True)
