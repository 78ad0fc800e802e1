"""The bake folder as a shared place: nothing outside it is touched through a link, only this tool's own
temporaries are deleted, two bakes never write into one folder at once, and absurd ranges stop before the
first frame. Plain Python (no bpy)."""

import json
import os
import shutil

import numpy as np
import pytest

from bounded import exr_of_zeros, run_capped
from semm_model.io.bake_files import (LOCK, MANIFEST, BakeFolder, BakeFolderError, BakeManifest, check_frame_range,
                                   check_writable, frame_bytes, remove_stale_temporaries, write_fields, write_frame)
from semm_model.errors import InputError
from semm_model.io.map_files import write_exr_channels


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
