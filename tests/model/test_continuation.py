"""The forehead above the canonical frame (`semm_model.maps.continuation`): it goes on as the face's own forehead,
with the change's forehead behaviour, and fades over 20 mm or more with staggered ends, never on a line."""

import numpy as np
import pytest

from semm_model import DetailModel
from semm_model.maps import continuation as C
from semm_model.maps.detail_maps import upsample_smooth
from semm_model.identity import IdentityMaps
from semm_model.training import look

BROW_RAISE = {"browInnerUp": 1.0, "browOuterUpLeft": 0.8, "browOuterUpRight": 0.8}
MM_PER_ROW = 0.6  # the template head's forehead above the frame (measured from its SEMM layout)


@pytest.fixture(scope="module")
def face():
    model = DetailModel.load()
    return model, model.encode_identity(IdentityMaps.generated(3, 30.0, features=0.0, size=512))


def _continued(model, code, expression=None, age=None, rows=90, faded=True):
    fields = np.stack([upsample_smooth(f, code.size, "b-spline") for f in model.fields(code, expression, age, 0.0)])
    return C.continued(code.detail, rows, fields, code.detail_line_weight, faded)


def test_below_the_band_the_frame_is_its_own():
    v = 1 - (np.arange(C.BAND[0] + 11.5, 256) / 256)
    ua, va, ub, vb, w = C.copies(np.full_like(v, 0.4), v)
    assert np.allclose(va, v, atol=1e-6) and np.allclose(ua, 0.4) and (w == 1).all()
    assert np.allclose(C.frame_v(v), v, atol=1e-6)


def test_the_copies_and_the_fields_read_the_band_without_jumps():
    v = 1 - (np.linspace(-120, C.BAND[1], 20001) / 256)
    ua, va, ub, vb, w = C.copies(np.full_like(v, 0.5), v)
    rows = lambda x: (1 - x) * 256  # noqa: E731
    for r in (rows(va), rows(vb), rows(C.frame_v(v))):
        assert r.min() >= C.BAND[0] - 1e-3 and r.max() <= C.BAND[1] + 1e-3  # only the band is read above it
    assert np.abs(np.diff(rows(C.frame_v(v)))).max() < 0.05  # the fields' coordinates are continuous
    jumps_a, jumps_b = np.abs(np.diff(rows(va))) > 1, np.abs(np.diff(rows(vb))) > 1
    assert w[1:][jumps_a].max() < 0.01 and (1 - w[1:][jumps_b]).max() < 0.01  # a copy jumps only where unseen


def test_blending_keeps_the_detail():
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((2, 100000))
    for w in (0.0, 0.3, 0.5, 1.0):
        assert C.blend(a, b, np.float64(w)).std() == pytest.approx(1.0, abs=0.02)


def test_the_fade_is_long_and_staggered():
    u = np.linspace(0.2, 0.8, 61)
    start, end = C.fade_rows(u)
    assert ((start - end) * MM_PER_ROW >= 20).all()  # wrinkles fade over 20 mm or more
    assert np.ptp(start) * MM_PER_ROW > 5  # their ends are staggered, not on one row


def test_forehead_lines_go_on_above_the_frame_and_deepen_there(face):
    model, code = face
    rest, raised = _continued(model, code), _continued(model, code, BROW_RAISE)
    n = code.size // 256
    above = slice(60 * n, 86 * n)  # 4-30 rows above the frame's top: 44-70 px above the brows, before the fade
    cols = slice(96 * n, 160 * n)
    assert rest[above, cols].std() > 0.5 * code.detail[16 * n:36 * n, cols].std()  # the skin goes on
    assert np.abs(raised - rest)[above, cols].mean() > 0.3 * np.abs(raised - rest)[90 * n:126 * n, cols].mean()
    assert (rest[:2 * n] == 0).all()  # and ends


def test_the_forehead_ends_in_a_fade_not_a_seam(face):
    model, code = face
    top = (90 + int(C.BAND[0])) * code.size // 256  # the rows above the band
    mm = MM_PER_ROW * 256 / code.size
    for expression, age in ((None, 30.0), (BROW_RAISE, 30.0), (BROW_RAISE, 70.0)):
        whole = _continued(model, code, expression, age, faded=False)[:top]
        distance, energy = look.forehead_energy_profile(_continued(model, code, expression, age)[:top], mm,
                                                        support=whole != 0)
        _, unfaded = look.forehead_energy_profile(whole, mm)  # the face's own lines come and go; the fade
        shown = energy / np.maximum(unfaded, 1e-9)  # is what the continuation adds to that
        assert look.max_rise(distance, shown * np.median(unfaded)) <= 0.3, (expression, age)


def test_wherever_the_map_ends_its_detail_fades_over_20_mm():
    u = np.linspace(0, 0.5, 2001)
    for side in (C.fade(u, np.full_like(u, 0.5)), C.fade(np.full_like(u, 0.5), u)):  # towards a side, the chin
        reach = u[np.argmax(side >= 0.999)] * 256 * 214 / 256  # mm from the edge to the whole detail
        assert reach >= 20 and side[0] == 0
