"""The bake folder as a shared place: nothing outside it is touched through a link, only this tool's own
temporaries are deleted, two bakes never write into one folder at once, and absurd ranges stop before the
first frame. Plain Python (no bpy)."""

import json
import os
import shutil

import numpy as np
import OpenEXR
import pytest

from bounded import exr_of_zeros, run_capped
from semm_model.io import png
from semm_model.io.bake_files import (LOCK, MANIFEST, BakeFolder, BakeFolderError, BakeManifest, check_frame_range,
                                   check_writable, frame_bytes, normal_map, remove_stale_temporaries, write_fields,
                                   write_frame)
from semm_model.errors import InputError
from semm_model.io.map_files import write_exr_channels
from semm_model.maps.detail_maps import MM_PER_MODEL_UNIT, frame_mm


def test_the_write_probe_never_follows_a_link(tmp_path):
    precious = tmp_path / "precious.txt"
    precious.write_text("a user's work")
    out = tmp_path / "bake"
    out.mkdir()
    (out / ".semm_write_test").symlink_to(precious)  # the probe's old, fixed name
    with BakeFolder(out):
        pass
    check_writable(out)
    assert precious.read_text() == "a user's work"


def test_a_link_in_place_of_the_lock_is_refused_and_its_target_kept(tmp_path):
    precious = tmp_path / "precious.txt"
    precious.write_text("a user's work")
    out = tmp_path / "bake"
    out.mkdir()
    (out / LOCK).symlink_to(precious)
    with pytest.raises(BakeFolderError, match="is a link"):
        with BakeFolder(out):
            pass
    assert precious.read_text() == "a user's work"


def test_only_this_tools_own_temporaries_are_removed(tmp_path):
    mine = [".semm_disp_0004.exr.k2x9_a1b.exr", ".semm_normal_0012.png.abcdefgh", ".semm_bake.json.0a1b2c3d"]
    theirs = [".semm_notes.txt", ".semm_disp_0004.exr", "semm_disp_0004.exr", ".semm_disp_0004.exr.short"]
    for name in mine + theirs:
        (tmp_path / name).write_text("x")
    removed = remove_stale_temporaries(tmp_path)
    assert sorted(p.name for p in removed) == sorted(mine)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(theirs)


def test_a_second_bake_into_a_held_folder_is_refused_until_the_first_ends(tmp_path):
    with BakeFolder(tmp_path):
        with pytest.raises(BakeFolderError, match="another bake is writing into"):
            with BakeFolder(tmp_path):
                pass
        assert (tmp_path / LOCK).read_text().split() == [str(os.getpid()), "bake"]
        with pytest.raises(BakeFolderError, match="another bake is writing into .*engine export into another"):
            with BakeFolder(tmp_path, "engine export"):
                pass
    with BakeFolder(tmp_path):  # released: the next bake goes ahead
        pass


def test_frame_ranges_blender_cannot_play_or_the_disk_cannot_hold_stop_first(tmp_path):
    per_frame = frame_bytes("OPEN_EXR", normals=True)
    assert check_frame_range(1, 250, per_frame, tmp_path) == 250
    with pytest.raises(InputError, match="outside Blender's frames"):
        check_frame_range(1, 2_000_000_000, per_frame, tmp_path)
    with pytest.raises(InputError, match="before the start frame"):
        check_frame_range(5, 2, per_frame, tmp_path)
    with pytest.raises(InputError, match="1000000 frames is more than one bake takes"):
        check_frame_range(1, 1_000_000, per_frame, tmp_path)
    too_many = shutil.disk_usage(tmp_path).free // per_frame + 10
    if too_many < 100_000:
        with pytest.raises(InputError, match="GiB free"):
            check_frame_range(-too_many // 2, too_many // 2, per_frame, tmp_path)
    assert not list(tmp_path.iterdir())


def test_the_manifest_is_saved_in_batches_and_at_the_end(tmp_path):
    manifest = BakeManifest(tmp_path)
    for frame in (1, 2):
        write_frame(tmp_path, frame, np.zeros((256, 256), np.float32), "PNG16")
    for frame in range(1, 2001):
        manifest.record(frame, f"digest{frame}")
    manifest.save()
    saved = json.loads((tmp_path / MANIFEST).read_text())["frames"]
    assert len(saved) == 2000 and saved["2000"] == "digest2000"
    again = BakeManifest(tmp_path)
    assert again.is_current(2, "digest2", "PNG16", normals=False)
    assert not again.is_current(3, "digest3", "PNG16", normals=False)  # recorded, but no file: redone


def test_a_resumed_bake_redoes_frames_of_another_size_from_their_headers(tmp_path):
    manifest = BakeManifest(tmp_path)
    write_frame(tmp_path, 1, np.zeros((1024, 1024), np.float32), "OPEN_EXR")
    write_frame(tmp_path, 2, np.zeros((256, 256), np.float32), "OPEN_EXR")  # left by a 256 bake
    write_fields(tmp_path, 3, np.zeros((3, 256, 256), np.float32))
    write_exr_channels(tmp_path / "semm_fields_0004.exr", {"RGB": np.zeros((512, 512, 3))}, half=True)
    for frame in (1, 2, 3, 4, 5):
        manifest.record(frame, "d")
    assert manifest.is_current(1, "d", "OPEN_EXR", normals=False, size=1024)
    assert not manifest.is_current(2, "d", "OPEN_EXR", normals=False, size=1024)
    assert manifest.is_current(3, "d", "OPEN_EXR", normals=False, layered=True, size=1024)  # fields are 256
    assert not manifest.is_current(4, "d", "OPEN_EXR", normals=False, layered=True, size=1024)
    exr_of_zeros(tmp_path / "semm_fields_0005.exr", 16384, 16384, "BGR")  # 2 MB on disk, 3 GiB decoded
    code = (f"from semm_model.io.bake_files import BakeManifest\nm = BakeManifest({str(tmp_path)!r})\n"
            "print(m.is_current(5, 'd', 'OPEN_EXR', normals=False, layered=True))")
    result = run_capped(code, 1 << 30)
    assert result.returncode == 0 and result.stdout.strip() == "False", result.stderr[-400:]


def reference_normals(displacement, depth_mm):
    """The tangent-space normals by definition: np.gradient's central differences in millimetres, normalised
    by np.linalg.norm, mapped to [0, 1] (float32 throughout)."""
    height = displacement.astype(np.float32) * np.float32(depth_mm)
    dy, dx = np.gradient(height, np.float32(frame_mm() / height.shape[0]))
    n = np.stack([-dx, dy, np.ones_like(height)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return (n * 0.5 + 0.5).astype(np.float32)


def wrinkled_map(size, seed=0):
    """A map with a frame's features: a smooth bulge, sharp furrows and fine noise, in model units."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:size, 0:size] / size
    furrows = -0.2 * np.exp(-((v - 0.3 - 0.05 * np.sin(12 * u)) * 80) ** 2)
    return (0.1 * np.exp(-((u - 0.5) ** 2 + (v - 0.6) ** 2) * 8) + furrows
            + 0.002 * rng.standard_normal((size, size))).astype(np.float32)


@pytest.mark.parametrize("size", [256, 1024])
def test_normal_maps_are_the_heights_gradient_normals_stored_exactly(tmp_path, size):
    d = wrinkled_map(size)
    for depth in (MM_PER_MODEL_UNIT, 0.6):
        ref = reference_normals(d, depth)
        assert normal_map(d, depth).tobytes() == ref.tobytes()  # bit for bit, computed in blocks of rows
        assert normal_map(d, depth, np.float16).tobytes() == ref.astype(np.float16).tobytes()
        assert normal_map(d, depth, np.uint16).tobytes() == np.rint(ref * 65535).astype(np.uint16).tobytes()
    ref = reference_normals(d, MM_PER_MODEL_UNIT)
    write_frame(tmp_path, 1, d, "OPEN_EXR", normals=True)
    with OpenEXR.File(str(tmp_path / "semm_normal_0001.exr")) as f:  # what a renderer reads: the half floats
        stored = np.array(f.channels()["RGB"].pixels)
    assert stored.dtype == np.float16 and np.array_equal(stored, ref.astype(np.float16))
    write_frame(tmp_path, 1, d, "PNG16", normals=True)
    stored = png.decode((tmp_path / "semm_normal_0001.png").read_bytes())
    assert np.array_equal(stored, np.rint(ref * 65535).astype(np.uint16))  # 16-bit: within 1 / 131070
    assert not list(tmp_path.glob(".*"))


def test_a_normal_map_of_a_map_too_small_or_an_unknown_type_is_refused():
    with pytest.raises(InputError, match="at least 2 x 2"):
        normal_map(np.zeros((1, 1), np.float32))
    with pytest.raises(InputError, match="float32, float16 or uint16"):
        normal_map(np.zeros((4, 4), np.float32), dtype=np.uint8)
