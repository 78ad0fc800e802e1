"""Strain in the canonical frame and the channels inferred from it (`semm_model.face.strain`): stretch and
compression land in the right cell and direction, free of rigid motion and scale; the bounded solve is exact;
the shipped map is the template's keys; the key expressions of either face come back from their own strain."""

import numpy as np
import pytest

from helpers import shared
from semm_model.errors import SEMMError
from semm_model.face import strain as S
from semm_model.vocabulary import CHANNELS, KEY_EXPRESSIONS, N_CHANNELS


def grid(n=40):
    """A flat square over the frame: vertex (x, y, 0) at UV (x, y), two triangles per quad."""
    y, x = np.mgrid[0:n + 1, 0:n + 1] / n
    rest = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], 1) * 0.98 + 0.01
    i = np.arange(n * n).reshape(n, n) + np.arange(n)[:, None]
    quads = np.stack([i, i + 1, i + n + 2, i + n + 1], -1).reshape(-1, 4)
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    return rest, tris, rest[tris][..., :2]


def cells(f):
    """Features as (GRID, GRID, 4): row 0 at the top of the frame."""
    return f.reshape(S.GRID, S.GRID, 4)


def test_rigid_motion_and_scale_strain_nothing():
    rest, tris, uv = grid()
    top = S.StrainTopology.prepare(rest, tris, uv)
    a = 0.7
    rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]) @ \
        np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    assert np.abs(top.features(rest @ rot.T + [3.0, -2.0, 5.0])).max() < 1e-5
    big = S.StrainTopology.prepare(rest * 100, tris, uv)  # the same face in centimetres: the same strain
    stretched = rest * [1.2, 1.0, 1.0]
    np.testing.assert_allclose(big.features(stretched * 100), top.features(stretched), atol=1e-5)


def test_stretch_and_compression_land_in_their_cell_and_direction():
    rest, tris, uv = grid()
    top = S.StrainTopology.prepare(rest, tris, uv)
    x = rest.copy()
    x[:, 0] *= 1.1  # stretched along u everywhere
    f = cells(top.features(x))
    inner = f[2:-2, 2:-2]
    np.testing.assert_allclose(inner[..., 0], 0.1, rtol=1e-4)  # stretch u
    assert np.abs(inner[..., 1:]).max() < 1e-6  # no compression u, nothing along v
    squeezed = rest.copy()
    top_rows = rest[:, 1] > 0.75  # compressed along v near the top of the frame (the forehead's rows)
    squeezed[top_rows, 1] = 0.75 + 0.8 * (rest[top_rows, 1] - 0.75)
    f = cells(top.features(squeezed))
    np.testing.assert_allclose(f[1, 5:-5, 3], 0.2, rtol=1e-3)  # compression v, row 1 from the top
    assert np.abs(f[S.GRID // 2:]).max() < 1e-6  # the lower half unstrained


def test_a_fine_mesh_measures_what_a_coarse_one_does_at_a_capped_cost():
    coarse, fine = grid(40), grid(160)
    tops = [S.StrainTopology.prepare(*g) for g in (coarse, fine)]
    assert len(tops[1].cell) <= S.PER_CELL * S.GRID ** 2 < len(fine[1])
    bend = lambda r: r + np.stack([np.zeros(len(r)), 0.05 * np.sin(3 * r[:, 0]), 0.1 * r[:, 1] ** 2], 1)  # noqa
    a, b = (t.features(bend(g[0])) for t, g in zip(tops, (coarse, fine)))
    assert np.abs(a - b).max() < 0.05 * np.abs(a).max()


def test_wrong_inputs_are_refused_in_one_sentence():
    rest, tris, uv = grid(8)
    top = S.StrainTopology.prepare(rest, tris, uv)
    with pytest.raises(S.StrainError, match="vertex count"):
        top.features(rest[:-1])
    with pytest.raises(SEMMError, match="not finite"):
        top.features(np.where(rest > 0.5, np.nan, rest))
    with pytest.raises(SEMMError, match="vertex ids below"):
        S.StrainTopology.prepare(rest, tris + len(rest), uv)
    with pytest.raises(SEMMError, match="SEMM UV layer"):
        S.StrainTopology.prepare(rest, tris, uv + 2.0)  # all outside the frame
    with pytest.raises(SEMMError, match="fit it again"):
        S.StrainMap(np.zeros((10, N_CHANNELS)))


def test_the_bounded_solve_meets_its_optimality_conditions():
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = rng.normal(size=(80, N_CHANNELS))
        gram, b = a.T @ a + 0.1 * np.eye(N_CHANNELS), a.T @ rng.normal(size=80) * 3
        w = S.bounded_least_squares(gram, b)
        g = gram @ w - b
        assert w.min() >= 0 and w.max() <= 1
        tol = 1e-8 * np.abs(b).max()
        inside = (w > 1e-9) & (w < 1 - 1e-9)
        assert np.abs(g[inside]).max(initial=0) < tol  # KKT: no pull inside the box, outward at the bounds
        assert (g[w <= 1e-9] >= -tol).all() and (g[w >= 1 - 1e-9] <= tol).all()


@pytest.fixture(scope="module")
def template(template_assets):
    from semm_model.face.template_face import template
    face = template(template_assets)
    tris = face.triangles()
    return face, S.StrainTopology.prepare(face.vertices, tris, face.semm_uv[tris])


def test_the_shipped_map_is_the_templates_keys(template_assets):
    shipped, fitted = S.StrainMap.load(), S.template_map(template_assets)
    assert np.array_equal(shipped.channels, fitted.channels) and len(shipped.channels) == N_CHANNELS
    np.testing.assert_allclose(shipped.keys, fitted.keys, atol=1e-6)  # else run scripts/build/fit_strain_map.py
    assert S.MAP_FILE.stat().st_size < 300_000


def test_the_templates_key_expressions_come_back_from_their_strain(template):
    face, top = template
    offsets = np.stack([face.targets[c.arkit] for c in CHANNELS])
    m = S.default_map()
    assert m.infer(top.features(face.vertices)).max() < 1e-4  # at rest: no channel (float32 rounding aside)
    for name, e in KEY_EXPRESSIONS.items():
        w = m.infer(top.features(face.vertices + np.tensordot(e, offsets, 1)))
        if e.any():
            assert np.corrcoef(w, e)[0, 1] >= 0.95, name
            assert np.abs(w - e)[e > 0].max() <= 0.45, name


def test_icts_key_expressions_come_back_from_icts_own_strain_and_roughly_from_the_templates():
    """ICT-FaceKit's keys (another artist's, never shipped: the team's data is for evaluation) read back with
    their own map, and held out with the shipped one, the template's: about 0.5 (measured 0.52), which is why a
    face's own keys replace the shipped ones where their names match."""
    from semm_model.training.strain_fit import ict_face, ict_map
    vertices, tris, uv, offsets = ict_face(shared("ict_facekit"))
    assert len(offsets) == N_CHANNELS  # all 51 channels matched from ICT's 53 names
    top = S.StrainTopology.prepare(vertices, tris, uv[tris])
    stacked = np.stack([offsets[c.arkit] for c in CHANNELS])
    r = {label: [np.corrcoef(m.infer(top.features(vertices + np.tensordot(e, stacked, 1))), e)[0, 1]
                 for e in KEY_EXPRESSIONS.values() if e.any()]
         for label, m in (("own", ict_map(shared("ict_facekit"))), ("shipped", S.default_map()))}
    assert min(r["own"]) >= 0.9 and np.mean(r["own"]) >= 0.98, r
    assert 0.45 <= np.mean(r["shipped"]) < 0.8, r  # held out: one artist's keys read another's roughly


def test_the_bounded_solve_ends_where_it_ends_from_any_start():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(200, 102))
    gram, b = a.T @ a + 0.1 * np.eye(102), a.T @ rng.normal(size=200) * 3
    w = S.bounded_least_squares(gram, b)
    for start in (np.zeros(102, bool), np.ones(102, bool), rng.random(102) < 0.5, w > 0):
        np.testing.assert_allclose(S.bounded_least_squares(gram, b, start), w, atol=1e-9)


def test_a_faces_own_key_replaces_every_shipped_key_of_its_channel():
    m = S.default_map()
    own = np.zeros(S.N_FEATURES)
    own[:4] = [0.3, 0.0, 0.0, 0.2]  # one cell stretched along u and compressed along v
    replaced = m.replaced({16: own})
    assert (replaced.channels == 16).sum() == 1 and (m.channels == 16).sum() == 1
    np.testing.assert_allclose(replaced.infer(0.5 * own)[16], 0.5, atol=0.02)
    assert len(replaced.channels) == len(m.channels)
