"""The template face without Blender: head cut, face units, SEMM UVs (landmarks, folds) and the landmark
preset against the geometric finder. Skips when the assets are not fetched (scripts/build/fetch_assets.py)."""

import numpy as np
import pytest

from semm_model.face import template_face as tf
import template_checks as checks

MIRRORED = [("36", "45"), ("39", "42"), ("48", "54"), ("19", "24"), ("21", "22"),
            ("upper_lid_r", "upper_lid_l"), ("lower_lid_r", "lower_lid_l")]
MIDLINE = ["8", "27", "28", "29", "30", "33", "51", "57", "stomion"]


@pytest.fixture(scope="module")
def face(template_assets):
    return tf.build(template_assets)


@pytest.fixture(scope="module")
def mesh(template_assets):
    return tf.load_obj(template_assets / tf.OBJ_PATH)


def test_missing_assets_name_the_fetch_command(tmp_path, monkeypatch):
    with pytest.raises(tf.TemplateAssetsMissing, match="scripts/build/fetch_assets.py"):
        tf.require_assets(tmp_path)
    monkeypatch.setenv(tf.ASSETS_ENV, str(tmp_path))
    assert tf.assets_root() == tmp_path / "anny"
    with pytest.raises(tf.TemplateAssetsMissing, match=str(tmp_path)):
        tf.template()


def test_base_mesh_units_and_axes(mesh):
    v = mesh.vertices
    assert v.shape == (19158, 3) and mesh.faces.shape[1] == 4
    assert 16 < np.ptp(v[mesh.group_vertices("body"), 1]) < 18  # a 1.7 m body in decimetres, +Y up
    eye = v[mesh.group_vertices("helper-l-eye")].mean(0)
    head = v[mesh.group_vertices("joint-head")].mean(0)
    assert eye[0] > 0 and eye[2] > head[2] + 0.5  # the left eye at +X, the face forward (+Z)


def test_head_cut_keeps_the_head_only(face, mesh):
    n = len(face.vertices)
    assert n == tf.VERTEX_COUNT
    assert set(face.base_ids) <= set(mesh.group_vertices("body"))  # no eyes, teeth, tongue, joints, lashes
    co = face.blender_coords()
    chin_to_top = co[:, 2].max() - co[face.landmarks["8"], 2]
    assert 0.2 < chin_to_top < 0.26, chin_to_top  # metres
    assert co[face.landmarks["30"], 1] == pytest.approx(co[:, 1].min(), abs=0.005)  # nose tip is frontmost (-Y)
    assert np.ptp(face.uv.reshape(-1, 2), axis=0).max() <= 1.0 + 1e-9


def test_all_52_face_units_load_on_the_head(face):
    assert tuple(face.targets) == tf.ARKIT_NAMES and len(tf.ARKIT_NAMES) == 52
    n = len(face.vertices)
    for name, d in face.targets.items():
        assert d.shape == (n, 3)
        if name == "tongueOut":
            assert not d.any()  # it moves only the tongue helper, which the head leaves out
        else:
            assert np.abs(d).max() > 1e-3, name
    jaw = face.targets["jawOpen"][face.landmarks["8"]]
    assert -0.5 < jaw[1] < -0.1  # the chin drops 1-5 cm (decimetres, same axes as base.obj)
    smile = np.linalg.norm(face.targets["mouthSmileLeft"], axis=1)
    assert smile[face.landmarks["54"]] > 5 * smile[face.landmarks["48"]]  # "Left" is the subject's left, +X


def test_landmarks_are_anatomically_ordered(face):
    v, lm = face.vertices, face.landmarks
    for a, b in MIRRORED:
        assert np.allclose(v[lm[a]] * [-1, 1, 1], v[lm[b]], atol=1e-6), (a, b)
    for k in MIDLINE:
        assert v[lm[k], 0] == 0.0, k
    y = {k: v[i, 1] for k, i in lm.items()}
    order = ["19", "upper_lid_l", "42", "lower_lid_l", "29", "30", "33", "51", "stomion", "57", "8"]
    assert all(y[a] > y[b] for a, b in zip(order, order[1:])), [(k, round(y[k], 3)) for k in order]
    assert v[lm["45"], 0] > v[lm["54"], 0] > v[lm["42"], 0] > 0


def test_semm_uv_puts_landmarks_on_their_canonical_positions(face):
    err = checks.landmark_errors_px(face)
    assert len(err) == len(checks.LANDMARK_TARGETS) >= 20
    assert max(err.values()) < 1.0, err


def test_semm_uv_covers_the_frame_inside_the_landmarks(face):
    from scipy.spatial import Delaunay

    tris = face.triangles()
    region = checks.face_region(face)
    ids = list(face.landmarks.values())
    inside = Delaunay(face.projected[ids]).find_simplex(face.projected) >= 0
    seen = np.zeros(len(face.vertices), bool)
    seen[tris[tf._front_visible(face.vertices, tris, face.eyeballs)]] = True
    uv = face.semm_uv[inside & seen]
    assert len(uv) > 1000 and uv.min() >= 0 and uv.max() <= 1  # the visible face within the landmarks
    area = np.abs(checks.signed_area(face.semm_uv, tris[region])).sum()
    assert area > 0.75  # fold-free, so the share of the frame the visible face covers (the rest: the corners
    # below the jaw outline, hidden from the front, the eye openings and triangles crossing the frame's edge)


def test_no_folded_triangles_on_the_face(face, template_assets):
    assert len(checks.folded_triangles(face)) == 0
    raw = tf.build(template_assets, fix_folds=False)
    assert len(checks.folded_triangles(raw)) < 20  # a few slivers along the lid and lip edges
    assert np.abs(raw.semm_uv - face.semm_uv).max() * 256 < 0.5  # ... unfolded by sub-pixel moves


def test_preset_matches_the_geometric_finder(mesh, template_assets):
    root = template_assets
    targets = {n: tf.load_target(root / tf.TARGETS_DIR / f"{n}.target", len(mesh.vertices)) for n in tf.ARKIT_NAMES}
    assert checks.find_landmarks(mesh, targets) == tf.LANDMARK_PRESET
