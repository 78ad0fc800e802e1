"""Baking in-process: one atomic file per frame, resume, normal maps, the baked sequence in the material,
and clear errors."""

import os

import numpy as np
import OpenEXR
import pytest

from bounded import exr_of_zeros
from helpers import make_face, model_loaded, small_model

bpy = pytest.importorskip("bpy")
from semm_blender import blender_data, per_frame, rig_settings, session  # noqa: E402
from semm_blender.bake import bake_rig  # noqa: E402
from semm_model.io.bake_files import frame_path, normal_map  # noqa: E402
from semm_model.maps.detail_maps import downsample  # noqa: E402
from semm_model.io.map_files import read_exr, read_png16, write_exr  # noqa: E402


pytestmark = pytest.mark.usefixtures("blender")


def rigged_face(reshape=None):
    """The test face in an empty scene, rigged, its brow raise keyed from 0 at frame 1 to 1 at frame 6;
    `reshape(co)` moves its vertices (every shape key alike) before the rig is set up."""
    bpy.ops.wm.read_homefile(use_empty=True)
    session.FIELD_CACHE.clear()
    ob = make_face()
    if reshape is not None:
        co = blender_data.read_array(ob.data.vertices, "co", np.float32, 3).copy()
        reshape(co)
        for kb in ob.data.shape_keys.key_blocks:
            kb.data.foreach_set("co", co.ravel())
        ob.data.vertices.foreach_set("co", co.ravel())
    bpy.ops.semm.setup_rig()
    kb = ob.data.shape_keys.key_blocks["browInnerUp"]
    for frame, value in ((1, 0.0), (6, 1.0)):
        kb.value = value
        kb.keyframe_insert("value", frame=frame)
    return ob


@pytest.fixture
def animated_face():
    return rigged_face()


def expected(ob, frame):
    """The frame's map at the face's detail size, as a half-float EXR holds it."""
    bpy.context.scene.frame_set(frame)
    return per_frame.current_map(ob).astype(np.float16).astype(np.float32)


def test_bake_writes_one_exact_map_per_frame(animated_face, tmp_path):
    ob = animated_face
    assert bpy.ops.semm.bake(directory=str(tmp_path), frame_start=1, frame_end=6, use_baked=False) == {"FINISHED"}
    files = sorted(tmp_path.glob("semm_disp_*.exr"))
    assert [f.name for f in files] == [f"semm_disp_{i:04d}.exr" for i in range(1, 7)]
    for frame in (1, 4, 6):
        assert np.array_equal(read_exr(frame_path(tmp_path, frame, "OPEN_EXR"), size=None), expected(ob, frame))
    assert not np.array_equal(read_exr(files[0], size=None), read_exr(files[-1], size=None))
    assert not list(tmp_path.glob(".*"))  # no temporary files left behind


def test_an_interrupted_bake_resumes_without_rewriting_finished_frames(animated_face, tmp_path):
    bpy.ops.semm.bake(directory=str(tmp_path), frame_start=1, frame_end=3, use_baked=False)
    stamps = {p: p.stat().st_mtime_ns for p in tmp_path.glob("semm_disp_*")}
    partial = tmp_path / ".semm_disp_0004.exr.q3x_k9za.exr"  # as `write_exr_channels` names its temporaries
    partial.write_bytes(b"half a file")  # a crash mid-write
    bpy.ops.semm.bake(directory=str(tmp_path), frame_start=1, frame_end=6, use_baked=False)
    assert all(p.stat().st_mtime_ns == t for p, t in stamps.items())
    assert len(list(tmp_path.glob("semm_disp_*.exr"))) == 6
    assert not partial.exists()  # what the killed bake left is cleaned up
    bpy.ops.semm.bake(directory=str(tmp_path), frame_start=1, frame_end=2, use_baked=False, overwrite=True)
    assert frame_path(tmp_path, 1, "OPEN_EXR").stat().st_mtime_ns != stamps[frame_path(tmp_path, 1, "OPEN_EXR")]


def test_png16_and_normal_maps(animated_face, tmp_path):
    ob = animated_face
    bpy.ops.semm.bake(directory=str(tmp_path), frame_start=5, frame_end=6, file_format="PNG16", normals=True,
                      use_baked=False)
    d = read_png16(frame_path(tmp_path, 6, "PNG16"), size=None)
    bpy.context.scene.frame_set(6)
    assert np.abs(d - per_frame.current_map(ob)).max() < 1 / 32768 + 1e-6
    import cv2
    n = cv2.imread(str(frame_path(tmp_path, 6, "PNG16", normal=True)), cv2.IMREAD_UNCHANGED)
    assert n.dtype == np.uint16 and n.shape == (1024, 1024, 3)  # at the generated face's detail size
    v = n[..., ::-1].astype(np.float64) / 65535 * 2 - 1
    assert np.allclose(np.linalg.norm(v, axis=-1), 1, atol=1e-3) and (v[..., 2] > 0).all()
    depth = rig_settings.setting(ob, "depth_mm")
    assert np.array_equal(n[..., ::-1], normal_map(per_frame.current_map(ob), depth, np.uint16))


def test_exr_normal_maps_are_each_frames_normals_in_half_floats_and_resume(animated_face, tmp_path):
    ob = animated_face
    counts = bake_rig(ob, str(tmp_path), 1, 4, "OPEN_EXR", normals=True, use_baked=False)
    assert counts["written"] == 4
    depth = rig_settings.setting(ob, "depth_mm")
    for frame in (1, 4):  # written beside the displacement, by the second writer thread
        bpy.context.scene.frame_set(frame)
        with OpenEXR.File(str(frame_path(tmp_path, frame, "OPEN_EXR", normal=True))) as f:
            stored = np.array(f.channels()["RGB"].pixels)
        assert np.array_equal(stored, normal_map(per_frame.current_map(ob), depth, np.float16))
    assert not list(tmp_path.glob(".*"))
    assert bake_rig(ob, str(tmp_path), 1, 4, "OPEN_EXR", normals=True, use_baked=False)["skipped"] == 4


def test_the_baked_sequence_renders_without_the_model(animated_face, tmp_path):
    ob = animated_face
    bpy.ops.semm.bake(directory=str(tmp_path), frame_start=1, frame_end=6)
    nodes = ob.data.materials[0].node_tree.nodes
    tex = nodes["SEMM Baked"]
    assert tex.image.source == "SEQUENCE" and tex.image.colorspace_settings.name == "Non-Color"
    assert nodes["SEMM Frame"].inputs["Factor"].default_value == 1.0  # the baked frames, not the composed ones
    assert tex.image_user.frame_duration == 6 and not ob.semm.live
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.samples = 1
    scene.render.resolution_x = scene.render.resolution_y = 16
    scene.render.filepath = str(tmp_path / "render_")
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    camera.location = (0, 0, 0.5)  # looks down -Z at the face grid
    scene.collection.objects.link(camera)
    scene.camera = camera
    session.set_model(None)  # no model from here on: only the files
    misses = session.FIELD_CACHE.misses
    try:
        scene.frame_start, scene.frame_end = 2, 3
        bpy.ops.render.render(animation=True)
        assert not model_loaded()
    finally:
        session.set_model(small_model())
    assert session.FIELD_CACHE.misses == misses
    assert (tmp_path / "render_0002.png").is_file() and (tmp_path / "render_0003.png").is_file()


def test_bake_errors(animated_face, tmp_path):
    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    with pytest.raises(RuntimeError, match="cannot write to the bake folder"):
        bpy.ops.semm.bake(directory=str(blocked / "sub"), frame_start=1, frame_end=2)
    with pytest.raises(RuntimeError, match="before the start frame"):
        bpy.ops.semm.bake(directory=str(tmp_path), frame_start=5, frame_end=2)


@pytest.mark.parametrize("corrupt", ["not base64 at all!", "U0VNTUNPREUB", "AAAA" * 40])
def test_a_corrupt_stored_code_gives_one_sentence(animated_face, tmp_path, corrupt):
    ob = animated_face
    ob.semm.identity_code = corrupt
    session.FIELD_CACHE.clear()
    with pytest.raises(RuntimeError, match="stored identity code is corrupt.*run Setup Rig"):
        bpy.ops.semm.bake(directory=str(tmp_path), frame_start=1, frame_end=2)


def test_command_line_bake_of_a_saved_file(animated_face, tmp_path):
    from semm_blender.cli import run
    path = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    assert run(["bake", str(path), "--start", "2", "--end", "4", "--out", str(tmp_path / "maps"),
                "--format", "png16", "--normals"]) == 0
    assert len(list((tmp_path / "maps").glob("semm_disp_*.png"))) == 3
    assert len(list((tmp_path / "maps").glob("semm_normal_*.png"))) == 3
    assert run(["bake", str(path), "--out", str(tmp_path / "x"), "--object", "Nobody"]) == 1


def test_command_line_failure_is_one_line_and_nonzero(tmp_path):
    import subprocess
    import sys
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    r = subprocess.run([sys.executable, "-m", "semm_blender", "bake", str(tmp_path / "missing.blend"),
                        "--out", str(tmp_path / "o")], capture_output=True, text=True, env=env,
                       cwd=os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), timeout=120)
    assert r.returncode == 1
    errors = [line for line in r.stderr.splitlines() if line.startswith("semm")]
    assert errors == [f"semm bake: error: no such .blend file: {tmp_path / 'missing.blend'}"]
    assert "Traceback" not in r.stderr


def add_transposed_uv(ob, name="Own"):
    """A second UV map, the SEMM layout mirrored across its diagonal, standing in for the mesh's own UVs."""
    me = ob.data
    uv = np.empty(len(me.loops) * 2, np.float32)
    me.uv_layers["SEMM"].uv.foreach_get("vector", uv)
    me.uv_layers.new(name=name).uv.foreach_set("vector", uv.reshape(-1, 2)[:, ::-1].ravel())
    me.uv_layers.active = me.uv_layers["SEMM"]


def test_bake_to_the_meshs_own_uv_layout(animated_face, tmp_path):
    from semm_blender.bake_uv import uv_bake_path
    ob = animated_face
    add_transposed_uv(ob)
    nt = ob.data.materials[0].node_tree
    out = next(n for n in nt.nodes if n.type == "OUTPUT_MATERIAL")
    surface = out.inputs["Surface"].links[0].from_node.name
    assert bpy.ops.semm.bake_to_uv(uv_map="Own", directory=str(tmp_path), size=256, margin=2,
                                   frame_start=1, frame_end=6) == {"FINISHED"}
    for frame in (1, 6):
        import OpenEXR
        with OpenEXR.File(str(uv_bake_path(tmp_path, ob.name, "Own", frame))) as f:
            baked = f.channels()["Y"].pixels
        want = downsample(expected(ob, frame))[::-1, ::-1].T  # the transposed layout: (u, v) -> (v, u)
        inner = (slice(8, -8), slice(8, -8))
        corr = np.corrcoef(baked[inner].ravel(), want[inner].ravel())[0, 1]
        assert corr > 0.9  # not 1: the detail node's cubic filter smooths the small model's pixel noise
        assert np.corrcoef(baked[inner].ravel(), want.T[inner].ravel())[0, 1] < 0.5  # and not the SEMM layout
        assert np.abs(baked[inner] - want[inner]).mean() < 0.5 * np.abs(want[inner]).mean()
    assert out.inputs["Surface"].links[0].from_node.name == surface  # the material is as it was
    assert ob.data.uv_layers.active.name == "SEMM" and not any("UV bake" in n.name for n in nt.nodes)
    with pytest.raises(RuntimeError, match="no UV map 'Missing'"):
        bpy.ops.semm.bake_to_uv(uv_map="Missing", directory=str(tmp_path))
    from semm_blender.bake_uv import bake_to_uv
    from semm_model.errors import InputError
    with pytest.raises(InputError, match="UV bake size must be between 16 and 4096, not 8192"):
        bake_to_uv(ob, "Own", str(tmp_path), [1], size=8192)  # 8192 crashed Blender's bake


def test_bake_to_uv_reads_a_baked_sequence_frame_by_frame(animated_face, tmp_path):
    import OpenEXR

    from semm_blender.bake_uv import uv_bake_path
    ob = animated_face
    add_transposed_uv(ob)
    bpy.ops.semm.bake(directory=str(tmp_path / "seq"), frame_start=1, frame_end=6)
    assert not ob.semm.live  # the material now reads the sequence, with no model
    model = session.model()
    session.set_model(None)
    try:
        bpy.ops.semm.bake_to_uv(uv_map="Own", directory=str(tmp_path / "uv"), size=128, frame_start=1, frame_end=6)
        assert not model_loaded()  # no model was needed (nor loaded)
    finally:
        session.set_model(model)
    maps = []
    for frame in (1, 6):
        with OpenEXR.File(str(uv_bake_path(tmp_path / "uv", ob.name, "Own", frame))) as f:
            maps.append(f.channels()["Y"].pixels)
        want = downsample(read_exr(frame_path(tmp_path / "seq", frame, "OPEN_EXR"), size=None), 128)[::-1, ::-1].T
        assert np.corrcoef(maps[-1][4:-4, 4:-4].ravel(), want[4:-4, 4:-4].ravel())[0, 1] > 0.8
    assert not np.allclose(maps[0], maps[1])


def corrugated_face():
    """The animated face rippled across x (slopes up to 75 degrees), so an unwrap needs several islands; it has
    no UV map of its own, only the rig's SEMM layer."""
    def ripple(co):
        co[:, 2] = 0.04 * np.sin(3 * np.pi * co[:, 0] / 0.1)
    return rigged_face(ripple)


def loop_triangle_uvs(me, uv_map):
    """(triangles, 3, 2) float64: each loop triangle's corners in `uv_map`."""
    me.calc_loop_triangles()
    loops = blender_data.read_array(me.loop_triangles, "loops", np.int32, 3)
    return blender_data.read_array(me.uv_layers[uv_map].uv, "vector", np.float32, 2)[loops].astype(np.float64)


def rasterise(tris, res):
    """Pixel centres of a res x res layout (row 0 at v = 0) inside each UV triangle: how many triangles cover
    each, the last one that does and its barycentric weights; a centre on a shared edge counts for neither."""
    count, owner, weights = np.zeros((res, res), int), np.full((res, res), -1), np.zeros((res, res, 3))
    for t, (a, b, c) in enumerate(tris * res - 0.5):
        lo = np.clip(np.floor(np.min([a, b, c], 0)), 0, res - 1).astype(int)
        hi = np.clip(np.ceil(np.max([a, b, c], 0)), 0, res - 1).astype(int)
        x, y = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1))
        den = (b[1] - c[1]) * (a[0] - c[0]) + (c[0] - b[0]) * (a[1] - c[1])
        if abs(den) < 1e-12:
            continue
        w0 = ((b[1] - c[1]) * (x - c[0]) + (c[0] - b[0]) * (y - c[1])) / den
        w1 = ((c[1] - a[1]) * (x - c[0]) + (a[0] - c[0]) * (y - c[1])) / den
        w = np.stack([w0, w1, 1 - w0 - w1], -1)
        inside = (w > 1e-6).all(-1)
        count[y[inside], x[inside]] += 1
        owner[y[inside], x[inside]] = t
        weights[y[inside], x[inside]] = w[inside]
    return count, owner, weights


def test_a_mesh_without_uvs_is_baked_into_a_fresh_atlas(tmp_path):
    import OpenEXR

    from semm_blender.bake_uv import uv_bake_path
    ob = corrugated_face()
    me = ob.data
    semm = blender_data.read_array(me.uv_layers["SEMM"].uv, "vector", np.float32, 2).copy()
    selected = blender_data.read_array(me.polygons, "select", bool, 1).copy()
    attributes = {a.name for a in me.attributes}
    assert [layer.name for layer in me.uv_layers] == ["SEMM"]
    assert bpy.ops.semm.bake_to_uv(directory=str(tmp_path), size=256, margin=2, frame_start=1,
                                   frame_end=6) == {"FINISHED"}  # Unwrap is on: the mesh has no UV map of its own
    assert [layer.name for layer in me.uv_layers] == ["SEMM", "UVMap"] and me.uv_layers.active.name == "SEMM"
    assert np.array_equal(blender_data.read_array(me.uv_layers["SEMM"].uv, "vector", np.float32, 2), semm)
    assert np.array_equal(blender_data.read_array(me.polygons, "select", bool, 1), selected)
    assert ob.mode == "OBJECT" and bpy.context.view_layer.objects.active == ob
    assert {a.name for a in me.attributes} == attributes | {"UVMap"}
    atlas = loop_triangle_uvs(me, "UVMap")
    assert atlas.min() >= 0 and atlas.max() <= 1
    corners = blender_data.read_array(me.uv_layers["UVMap"].uv, "vector", np.float32, 2)
    assert len(np.unique(corners.round(5), axis=0)) > len(me.vertices)  # seams: more than one island
    count, _, _ = rasterise(atlas, 1024)
    assert count.max() == 1 and (count > 0).mean() > 0.3  # no two triangles share a texel; a usable share covered
    count, owner, weights = rasterise(atlas, 256)
    inner = count > 0
    for axis in (0, 1):  # away from the islands' borders, where the bake's margin and filtering blend
        inner &= np.roll(inner, 1, axis) & np.roll(inner, -1, axis)
    semm_tris = loop_triangle_uvs(me, "SEMM")
    for frame in (1, 6):
        with OpenEXR.File(str(uv_bake_path(tmp_path, ob.name, "UVMap", frame))) as f:
            baked = f.channels()["Y"].pixels[::-1]  # row 0 at v = 0, as `rasterise`
        detail = downsample(expected(ob, frame))  # row 0 at the top of the canonical frame
        u, v = np.einsum("ijk,ijkl->ijl", weights, semm_tris[owner]).transpose(2, 0, 1)
        want = detail[np.clip(((1 - v) * 256).astype(int), 0, 255), np.clip((u * 256).astype(int), 0, 255)]
        assert np.corrcoef(baked[inner], want[inner])[0, 1] > 0.9
        assert np.abs(baked[inner] - want[inner]).mean() < 0.5 * np.abs(want[inner]).mean()
    assert np.abs(baked[inner]).max() > 0  # the wrinkles are there
    before = blender_data.read_array(me.uv_layers["UVMap"].uv, "vector", np.float32, 2).copy()
    bpy.ops.semm.bake_to_uv(directory=str(tmp_path), size=128)  # an existing map is baked into, never unwrapped
    assert np.array_equal(blender_data.read_array(me.uv_layers["UVMap"].uv, "vector", np.float32, 2), before)


def test_an_unwrap_whose_islands_overlap_is_redone(template_assets, monkeypatch):
    from semm_blender import bake_uv
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.semm.add_template_face()
    ob = bpy.context.active_object
    me = ob.data
    me.uv_layers.remove(me.uv_layers["UVMap"])
    semm = blender_data.read_array(me.uv_layers["SEMM"].uv, "vector", np.float32, 2).copy()
    made = bake_uv.unwrap_atlas(ob, "Atlas", gap=4 / 1024)
    assert made == "Smart UV Project at 45 degrees"  # at 66, projection folds parts of the head over themselves
    assert rasterise(loop_triangle_uvs(me, "Atlas"), 1024)[0].max() == 1
    monkeypatch.setattr(bake_uv, "ATLAS_ANGLES", (66.0,))
    assert bake_uv.unwrap_atlas(ob, "Packed", gap=4 / 1024) == "Lightmap Pack"  # the last resort
    assert rasterise(loop_triangle_uvs(me, "Packed"), 1024)[0].max() == 1
    me.uv_layers.active = me.uv_layers["Packed"]
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.uv.smart_project(angle_limit=np.radians(66), margin_method="FRACTION", island_margin=4 / 1024)
    bpy.ops.object.mode_set(mode="OBJECT")
    assert rasterise(loop_triangle_uvs(me, "Packed"), 1024)[0].max() > 1  # what the check caught
    assert np.array_equal(blender_data.read_array(me.uv_layers["SEMM"].uv, "vector", np.float32, 2), semm)


def test_a_mesh_without_uvs_and_unwrap_off_is_one_sentence(animated_face, tmp_path):
    from semm_blender.bake_uv import bake_to_uv
    ob = animated_face
    msg = "Face has no UV map of its own to bake into; turn on Unwrap (unwrap=True) to make 'UVMap' with Smart UV"
    with pytest.raises(RuntimeError, match=msg.replace("(", r"\(").replace(")", r"\)")):
        bpy.ops.semm.bake_to_uv(directory=str(tmp_path), unwrap=False)
    with pytest.raises(blender_data.RigError, match="no UV map of its own"):
        bake_to_uv(ob, "UVMap", str(tmp_path), [1])  # the library's default is off
    with pytest.raises(blender_data.RigError, match="'SEMM' is the rig's own layer"):
        bake_to_uv(ob, "SEMM", str(tmp_path), [1], unwrap=True)
    assert [layer.name for layer in ob.data.uv_layers] == ["SEMM"] and not list(tmp_path.iterdir())


def _stamps(directory):
    return {p.name: p.stat().st_mtime_ns for p in directory.glob("semm_disp_*")}


def test_a_changed_animation_rebakes_only_the_frames_it_changed(animated_face, tmp_path):
    ob = animated_face
    bpy.ops.semm.bake(directory=str(tmp_path), frame_start=1, frame_end=12, use_baked=False)
    before = _stamps(tmp_path)
    kb = ob.data.shape_keys.key_blocks["browInnerUp"]
    kb.value = 0.0
    kb.keyframe_insert("value", frame=12)  # frames 7..12 now relax back to 0; 1..6 are unchanged
    result = rig_bake(ob, tmp_path)
    after = _stamps(tmp_path)
    changed = {n for n in after if after[n] != before[n]}
    assert changed == {f"semm_disp_{f:04d}.exr" for f in range(7, 13)}, sorted(changed)
    assert result["written"] == 6 and result["skipped"] == 6
    for frame in (6, 9, 12):
        assert np.array_equal(read_exr(frame_path(tmp_path, frame, "OPEN_EXR"), size=None), expected(ob, frame))


def test_a_truncated_or_empty_frame_is_redone(animated_face, tmp_path):
    ob = animated_face
    rig_bake(ob, tmp_path, 1, 4)
    frame_path(tmp_path, 2, "OPEN_EXR").write_bytes(b"")
    data = frame_path(tmp_path, 3, "OPEN_EXR").read_bytes()
    frame_path(tmp_path, 3, "OPEN_EXR").write_bytes(data[: len(data) // 2])
    result = rig_bake(ob, tmp_path, 1, 4)
    assert (result["written"], result["skipped"]) == (2, 2)
    for frame in (2, 3):
        assert np.array_equal(read_exr(frame_path(tmp_path, frame, "OPEN_EXR"), size=None), expected(ob, frame))


def test_a_frame_of_another_size_is_redone_checked_from_its_header(animated_face, tmp_path):
    ob = animated_face
    rig_bake(ob, tmp_path, 1, 4)  # at the face's 1024
    write_exr(frame_path(tmp_path, 2, "OPEN_EXR"), np.zeros((256, 256), np.float32))  # a 256 bake's frame
    exr_of_zeros(frame_path(tmp_path, 3, "OPEN_EXR"), 16384, 16384)  # 1 MB on disk, 1 GiB decoded
    result = rig_bake(ob, tmp_path, 1, 4)
    assert (result["written"], result["skipped"]) == (2, 2)
    for frame in (2, 3):
        assert np.array_equal(read_exr(frame_path(tmp_path, frame, "OPEN_EXR"), size=None), expected(ob, frame))


def rig_bake(ob, directory, start=1, end=12):
    from semm_blender.bake import bake_rig
    return bake_rig(ob, str(directory), start, end, "OPEN_EXR", use_baked=False)


def test_a_saved_file_finds_its_frames_after_the_project_moves(animated_face, tmp_path):
    import shutil

    project = tmp_path / "project"
    project.mkdir()
    bpy.ops.wm.save_as_mainfile(filepath=str(project / "shot.blend"))
    assert bpy.ops.semm.bake(directory="//maps", frame_start=1, frame_end=2) == {"FINISHED"}
    assert (project / "maps" / "semm_disp_0001.exr").is_file()
    image = next(im for im in bpy.data.images if im.source == "SEQUENCE")
    assert image.filepath.startswith("//"), image.filepath  # stored relative to the .blend
    bpy.ops.wm.save_mainfile()
    moved = tmp_path / "elsewhere"
    shutil.move(str(project), str(moved))
    bpy.ops.wm.open_mainfile(filepath=str(moved / "shot.blend"))
    image = next(im for im in bpy.data.images if im.source == "SEQUENCE")
    assert (moved / "maps" / "semm_disp_0001.exr").samefile(bpy.path.abspath(image.filepath))


def test_no_bake_lands_in_the_working_directory_by_accident(animated_face, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(RuntimeError, match="choose a folder"):
        bpy.ops.semm.bake(directory="", frame_start=1, frame_end=2)
    with pytest.raises(RuntimeError, match="not saved yet"):
        bpy.ops.semm.bake(directory="//maps", frame_start=1, frame_end=2)
    assert not list(tmp_path.iterdir())


def test_a_second_bake_into_a_busy_folder_is_refused(animated_face, tmp_path):
    from semm_model.io.bake_files import BakeFolder
    with BakeFolder(tmp_path):  # another bake, in this process or another, holds the folder
        with pytest.raises(RuntimeError, match="another bake is writing into"):
            bpy.ops.semm.bake(directory=str(tmp_path), frame_start=1, frame_end=2)
    assert not list(tmp_path.glob("semm_disp_*"))
    assert bpy.ops.semm.bake(directory=str(tmp_path), frame_start=1, frame_end=2) == {"FINISHED"}
    assert len(list(tmp_path.glob("semm_disp_*"))) == 2


def test_command_line_bake_refuses_an_empty_out_and_absurd_ranges(animated_face, tmp_path, monkeypatch, capsys):
    from semm_blender.cli import run
    path = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    work = tmp_path / "shell"
    work.mkdir()
    monkeypatch.chdir(work)
    assert run(["bake", str(path), "--out", ""]) == 1
    assert "--out is empty" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:  # argparse's usage error, before the file is even opened
        run(["bake", str(path), "--out", str(tmp_path / "o"), "--end", "2000000000"])
    assert stop.value.code == 2
    assert "--end: frame must be between -1048574 and 1048574, not 2000000000" in capsys.readouterr().err
    for argv, message in ((["demo", "--size", "0"], "--size must be between 16 and 4096, not 0"),
                          (["import-capture", "f.blend", "t.csv", "--out", "o.blend", "--gain", "nan"],
                           "--gain must be a finite number, not nan")):
        with pytest.raises(SystemExit):
            run(argv)
        assert message in capsys.readouterr().err
    assert not list(work.iterdir()) and not (tmp_path / "o").exists()
