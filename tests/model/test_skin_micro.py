"""skin_micro.micro_detail: pores and fine lines at 512-4096 px, measured on the maps it returns: pore density
by region against the cited follicle counts, pit depths, age, determinism, nothing at 256 px, the mask."""

import numpy as np
import pytest

from semm_model.maps import skin_micro
from semm_model.teacher.skin import face_mask
from semm_model.maps.detail_maps import MM_PER_MODEL_UNIT, downsample
from semm_model.errors import InputError
from semm_model.maps.image_ops import dilate
from semm_model.maps.regions import MM_PER_PX, SIZE

N = 2048


@pytest.fixture(scope="module")
def young() -> np.ndarray:
    """A 25-year-old's micro detail at 2048, in mm."""
    return skin_micro.micro_detail(7, N, 25.0) * MM_PER_MODEL_UNIT


@pytest.fixture(scope="module")
def old() -> np.ndarray:
    """The same person at 70, in mm."""
    return skin_micro.micro_detail(7, N, 70.0) * MM_PER_MODEL_UNIT


def core(region: str, size: int, side: str | None = None) -> np.ndarray:
    """Bool (size, size): where `region` has weight > 0.9, off the eyelids and lips (image-left half only
    with side='left')."""
    w = skin_micro.region_weights()
    inside = (w[region] > 0.9) & (w["lids"] < 0.01) & (w["lips"] < 0.01) if region not in ("lids", "lips") \
        else w[region] > 0.9
    if side == "left":
        inside[:, SIZE // 2:] = False
    f = size // SIZE
    return np.repeat(np.repeat(inside, f, 0), f, 1)


def pits(m: np.ndarray) -> np.ndarray:
    """Bool: strict local minima (lower than all 8 neighbours) below the mean surface (m < 0)."""
    c = m[1:-1, 1:-1]
    lower = np.ones_like(c, bool)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di or dj:
                lower &= c < m[1 + di:m.shape[0] - 1 + di, 1 + dj:m.shape[1] - 1 + dj]
    out = np.zeros(m.shape, bool)
    out[1:-1, 1:-1] = lower & (c < 0)
    return out


def per_cm2(found: np.ndarray, where: np.ndarray) -> float:
    px_mm = MM_PER_PX * SIZE / where.shape[0]
    return (found & where).sum() / (where.sum() * px_mm ** 2 / 100)


def pit_depths(m: np.ndarray, where: np.ndarray, half: int = 3) -> np.ndarray:
    """mm: each pit's depth below the median of the (2 half + 1)^2 window round it."""
    r, c = np.nonzero(pits(m) & where)
    keep = (r >= half) & (c >= half) & (r < m.shape[0] - half) & (c < m.shape[1] - half)
    r, c = r[keep], c[keep]
    o = np.arange(-half, half + 1)
    windows = m[(r[:, None, None] + o[None, :, None]), (c[:, None, None] + o[None, None, :])]
    return np.median(windows.reshape(len(r), -1), 1) - m[r, c]


@pytest.mark.parametrize("region", ["forehead", "cheeks", "chin"])
def test_pores_per_cm2_match_the_follicle_counts_at_2048(young, region):
    """Pits counted on the 2048 map lie within 25 % of the region's cited follicle density."""
    found = per_cm2(pits(young), core(region, N))
    target = skin_micro.PORES_PER_CM2[region]
    assert abs(found / target - 1) < 0.25, (region, found, target)


def test_nose_pores_per_cm2_at_4096():
    """The nose's 1220 follicles/cm2 lie 0.29 mm apart, under 3 px at 2048, past what a 3 x 3 minimum
    resolves; at 4096 (rendered inside a nose mask, the same follicles) the count is within 30 %."""
    nose = skin_micro.region_weights()["nose"] > 0.9
    m = skin_micro.micro_detail(7, 4096, 25.0, dilate(nose, 2))
    found = per_cm2(pits(m), core("nose", 4096))
    assert abs(found / skin_micro.PORES_PER_CM2["nose"] - 1) < 0.3, found
    assert per_cm2(pits(m), core("cheeks", 4096)) == 0  # outside the mask: nothing


def test_pit_depths_in_the_cited_range(young):
    """Pits are tens of um deep (primary lines 20-200 um, pores funnel-shaped); the deepest 5 % (the visible,
    > 250 um pores) are 50-250 um deep, not the 1 mm of a wrinkle nor sub-micron noise."""
    depth = pit_depths(young, core("cheeks", N))
    assert len(depth) > 1000
    assert 0.015 < depth.mean() < 0.08, depth.mean()
    assert 0.05 < np.quantile(depth, 0.95) < 0.25, np.quantile(depth, 0.95)


def test_age_deepens_and_orients_the_lines_and_enlarges_the_pores(young, old):
    """At 70 the cheek's relief is deeper, its pits deeper, and its gradients line up across the cheek's
    principal direction (60 degrees on the image-left cheek: gradients at 30 degrees, rows down)."""
    where = core("cheeks", N, "left")
    assert old[where].std() > 1.25 * young[where].std()
    assert pit_depths(old, where).mean() > 1.2 * pit_depths(young, where).mean()

    def coherence_and_angle(m):
        gy, gx = np.gradient(m)
        xx, yy, xy = (gx * gx)[where].sum(), (gy * gy)[where].sum(), (gx * gy)[where].sum()
        return np.hypot(xx - yy, 2 * xy) / (xx + yy), np.rad2deg(0.5 * np.arctan2(2 * xy, xx - yy))

    (c_young, _), (c_old, angle) = coherence_and_angle(young), coherence_and_angle(old)
    assert c_old > c_young + 0.1, (c_young, c_old)
    assert abs(angle - 30) < 15, angle


def test_same_seed_same_skin_other_seed_other_skin():
    """Deterministic per seed; another seed is another person (uncorrelated)."""
    a, b = skin_micro.micro_detail(3, 512, 40.0), skin_micro.micro_detail(3, 512, 40.0)
    assert a.dtype == np.float32 and a.shape == (512, 512) and np.isfinite(a).all()
    np.testing.assert_array_equal(a, b)
    c = skin_micro.micro_detail(4, 512, 40.0)
    assert abs(np.corrcoef(a.ravel(), c.ravel())[0, 1]) < 0.1


def test_the_same_skin_at_every_size(young):
    """A seed is one person: the 1024 map is the 2048 map seen coarser (same follicles and furrows)."""
    coarse = skin_micro.micro_detail(7, 1024, 25.0)
    assert np.corrcoef(downsample(young, 1024).ravel(), coarse.ravel())[0, 1] > 0.6


def test_nothing_at_256(young):
    """The 256 version is (numerically) 0: the teacher's 256 maps keep their statistics."""
    assert downsample(young, 256).std() <= 1e-4 * young.std()  # the brief's bound is 10 %; it is exact
    masked = skin_micro.micro_detail(5, 1024, 30.0, face_mask())
    assert downsample(masked, 256).std() <= 0.1 * masked.std()


def test_zero_outside_the_mask_little_on_lids_and_lips(young):
    """0 outside the (nearest-upsampled) mask; the eyelids and lips keep under 20 % of the cheek's relief."""
    mask = face_mask()
    m = skin_micro.micro_detail(5, 1024, 30.0, mask)
    outside = ~np.repeat(np.repeat(mask, 4, 0), 4, 1)
    assert (m[outside] == 0).all() and m[~outside].std() > 0
    assert not skin_micro.micro_detail(5, 512, 30.0, np.zeros((256, 256), bool)).any()
    cheek = young[core("cheeks", N)].std()
    for region in ("lids", "lips"):
        assert young[core(region, N)].std() < 0.2 * cheek, region


@pytest.mark.parametrize("kwargs", [dict(size=256), dict(size=300), dict(size=2048.0), dict(size=True),
                                    dict(age=float("nan")), dict(age=-1), dict(age=200), dict(seed=-1),
                                    dict(seed=1.5), dict(seed="a"), dict(mask=np.ones((256, 256))),
                                    dict(mask=np.ones((128, 128), bool))])
def test_bad_arguments_are_input_errors(kwargs):
    """What a caller can get wrong is one InputError sentence."""
    args = dict(seed=1, size=512, age=30.0, mask=None) | kwargs
    with pytest.raises(InputError):
        skin_micro.micro_detail(**args)


def test_the_skin_tile_is_seamless_and_measured():
    from semm_model.maps.detail_maps import MM_PER_MODEL_UNIT
    from semm_model.maps.skin_micro import FURROW_DEPTH_MM, MICRO_STRENGTH, skin_tile
    young, old = skin_tile(30.0), skin_tile(75.0)
    mm = young * MM_PER_MODEL_UNIT / MICRO_STRENGTH  # its relief as measured (the tile is drawn at half)
    across = lambda t: np.abs(np.diff(t, axis=0)).mean()  # noqa: E731  (the step between neighbouring rows)
    wrapped = np.abs(young[0] - young[-1]).mean()
    assert wrapped < 2 * across(young)  # its last row meets its first as any two rows meet: no seam
    assert np.abs(young[:, 0] - young[:, -1]).mean() < 2 * np.abs(np.diff(young, axis=1)).mean()
    assert 0.5 * FURROW_DEPTH_MM < np.percentile(-mm, 99) - np.median(-mm) < 5 * FURROW_DEPTH_MM  # tens of um
    assert old.std() > 1.2 * young.std()  # furrows deepen after 40 (Corcuff 1983)
