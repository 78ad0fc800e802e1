"""Procedural training data: determinism, face support, expression and age responses, lines, line edits."""

import numpy as np
import pytest

from semm_model.teacher import procedural as P
from semm_model.teacher.expressions import random_expression
from semm_model.teacher.sampling import sample_identity
from semm_model.teacher.skin import face_mask
from semm_model.landmarks import LANDMARKS_RC
from semm_model.key_names import channel_index
from semm_model.vocabulary import N_CHANNELS, key_expression
from semm_model.maps.wrinkle_lines import extract_lines, line_scores

NEUTRAL = np.zeros(N_CHANNELS, np.float32)


def _box(r0, r1, c0, c1):
    m = np.zeros((256, 256), bool)
    m[r0:r1, c0:c1] = True
    return m


FOREHEAD = _box(4, 36, 70, 186)
CHIN = _box(200, 240, 100, 156)
NASOLABIAL = _box(135, 195, 70, 112) | _box(135, 195, 144, 186)


@pytest.fixture(scope="module")
def people():
    rng = np.random.default_rng(1234)
    return [sample_identity(rng) for _ in range(6)]


def _energy(d, region):
    return float(np.mean(d[region] ** 2))


def test_landmarks_table():
    assert LANDMARKS_RC.shape == (68, 2) and np.isnan(LANDMARKS_RC[[0, 1, 14, 15, 16]]).all()
    assert np.allclose(LANDMARKS_RC[8], [(1 - 0.05985) * 256, 0.49895 * 256])


def test_deterministic(people):
    e = key_expression("smile")
    d1, l1 = P.render(people[0], e, 40)
    d2, l2 = P.render(people[0], e, 40)
    again = sample_identity(np.random.default_rng(1234))
    d3, l3 = P.render(again, e, 40)
    assert d1.dtype == np.float32 and d1.shape == (256, 256) and l1.dtype == bool
    assert np.array_equal(d1, d2) and np.array_equal(l1, l2)
    assert np.array_equal(d1, d3) and np.array_equal(l1, l3)


def test_range_and_outside_zero(people):
    for ident in people:
        d, lines = P.render(ident, random_expression(np.random.default_rng(ident.seed % 1000)), 45)
        mask = face_mask(ident.edge_jitter)
        assert np.all(d[~mask] == 0) and not lines[~mask].any()
        face = d[mask]
        assert 0.5 < mask.mean() < 0.95
        assert abs(face.mean()) < 0.01 and 0.02 < face.std() < 0.2
        assert face.min() > -1 and face.max() < 1


def test_brow_raise_hits_forehead_not_chin(people):
    up = NEUTRAL.copy()
    up[channel_index("browInnerUp")] = 1.0
    for ident in people:
        d0, _ = P.render(ident, NEUTRAL, 30)
        d1, _ = P.render(ident, up, 30)
        assert _energy(d1, FOREHEAD) > 1.3 * _energy(d0, FOREHEAD)
        assert np.abs(d1 - d0)[CHIN].mean() < 0.1 * np.abs(d1 - d0)[FOREHEAD].mean()


def test_smile_deepens_nasolabial(people):
    for ident in people:  # the fold is skin: measured without the lips' base-mesh residue beside it
        d0, _ = P.render(ident, NEUTRAL, 30, features=0.0)
        d1, _ = P.render(ident, key_expression("smile"), 30, features=0.0)
        assert (d1 - d0)[NASOLABIAL].min() < -0.05  # a fold deepens
        assert _energy(d1, NASOLABIAL) > 1.2 * _energy(d0, NASOLABIAL)


def test_sided_channels_drive_their_side(people):
    e = NEUTRAL.copy()
    e[channel_index("mouthSmileLeft")] = 1.0  # subject's left = image right (col > 128)
    d0, _ = P.render(people[0], NEUTRAL, 30)
    d1, _ = P.render(people[0], e, 30)
    diff = np.abs(d1 - d0)
    assert diff[:, 140:].mean() > 4 * diff[:, :116].mean()


def test_age_raises_wrinkle_energy_monotonically(people):
    for ident in people:
        face = face_mask(ident.edge_jitter)
        energies = [_energy(P.render(ident, NEUTRAL, age)[0], face) for age in range(20, 71, 10)]
        assert all(b > a for a, b in zip(energies, energies[1:])), energies
        assert energies[-1] > 1.3 * energies[0]


def test_lines_lie_on_valleys_and_are_recoverable(people):
    f1s = []
    for ident in people:
        d, lines = P.render(ident, key_expression("smile"), 50)
        face = d != 0
        assert lines.sum() > 200
        assert d[lines].mean() < d[face].mean() - 1.0 * d[face].std()
        f1s.append(line_scores(extract_lines(d), lines, tolerance=2)["f1"])
    assert np.mean(f1s) >= 0.5, f1s


def test_expression_lines_appear_progressively(people):
    counts = []
    for w in (0.0, 0.25, 0.5, 0.75, 1.0):
        e = NEUTRAL.copy()
        e[channel_index("browInnerUp")] = e[channel_index("browOuterUpLeft")] = e[channel_index("browOuterUpRight")] = w
        counts.append(int(P.render(people[1], e, 25)[1][FOREHEAD].sum()))
    assert all(b >= a for a, b in zip(counts, counts[1:])) and counts[-1] > counts[0], counts


def test_line_edit_is_local(people):
    rng = np.random.default_rng(7)
    for ident in people:
        for _ in range(3):
            edited = P.with_line_edit(ident, rng, age=50)
            assert edited.seed == ident.seed
            d0, l0 = P.render(ident, NEUTRAL, 50)
            d1, l1 = P.render(edited, NEUTRAL, 50)
            changed = l0 ^ l1
            assert changed.sum() >= 5
            rows, cols = np.nonzero(changed)
            diff = np.abs(d1 - d0) > 0.005
            far = np.ones((256, 256), bool)
            far[max(rows.min() - 20, 0):rows.max() + 20, max(cols.min() - 20, 0):cols.max() + 20] = False
            assert not (l0 ^ l1)[far].any()
            assert np.abs(d1 - d0)[far].max() < 0.01  # only the high-pass's faint spread reaches far away
            assert diff.sum() < 0.1 * diff.size


def test_random_expression():
    rng = np.random.default_rng(3)
    es = np.stack([random_expression(rng) for _ in range(200)])
    assert es.shape == (200, N_CHANNELS) and es.min() >= 0 and es.max() <= 1
    assert (es.sum(1) > 0).mean() > 0.95 and es.std(0).max() > 0.1


def test_age_multiplies_lines_without_blotching_the_skin(people):
    import dataclasses

    import cv2

    def blotches(d):  # energy at the 2-6 px scale, where the old generator's age blotches sat
        face = d != 0
        return float(((cv2.GaussianBlur(d, (0, 0), 2) - cv2.GaussianBlur(d, (0, 0), 6))[face] ** 2).mean())

    for ident in people:
        counts = [int(P.render(ident, NEUTRAL, age)[1].sum()) for age in (20, 45, 70)]
        assert counts[0] < counts[1] < counts[2] and counts[2] > 1.5 * counts[0], counts
        skin = dataclasses.replace(ident, elements=(), _cache={})  # texture and anatomy only
        assert blotches(P.render(skin, NEUTRAL, 70)[0]) < 1.4 * blotches(P.render(skin, NEUTRAL, 20)[0])
