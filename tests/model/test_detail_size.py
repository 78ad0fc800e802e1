"""Detail at the resolution artists render: identity maps of any size, frames at N composed from the 256
change, crisp valleys at N, pores that survive an expression (issue 21, library side)."""

import numpy as np
import pytest

from bounded import exr_of_zeros, run_capped
from semm_model import DetailModel
from semm_model.change_model import compose
from semm_model.maps.detail_maps import downsample, upsample, upsample_smooth
from semm_model.errors import DetailMapError, InputError
from semm_model.identity import IdentityMaps
from semm_model.maps.image_ops import draw_polyline
from semm_model.maps.line_edit import sketch_depth, smooth_edited
from semm_model.io.map_files import identity_png, read_exr, read_identity_png, read_png16, write_exr, write_png16
from semm_model.maps.regions import MM_PER_PX, wrinkle_valley
from semm_model.vocabulary import KEY_EXPRESSIONS

SMILE = KEY_EXPRESSIONS["2_smile"]


@pytest.fixture(scope="module")
def model():
    return DetailModel.load(backend="onnx")


@pytest.fixture(scope="module")
def face():
    """A generated face's 256 map and lines, and the same map at 1024 with 300 pores of known place."""
    ident = IdentityMaps.generated(3)
    rng = np.random.default_rng(0)
    fine = upsample_smooth(ident.displacement, 1024)
    inside = np.argwhere(upsample(ident.displacement != 0, 1024) == 1)
    pits = inside[rng.choice(len(inside), 300, replace=False)]
    pits = pits[(pits.min(1) > 40) & (pits.max(1) < 984)]
    rows, cols = np.mgrid[-4:5, -4:5]
    pit = -0.03 * np.exp(-0.5 * (rows ** 2 + cols ** 2) / 1.0 ** 2)  # 0.1 mm deep, 0.25 mm wide
    smooth = fine.copy()
    for r, c in pits:
        fine[r - 4:r + 5, c - 4:c + 5] += pit
    return ident, fine, pits, smooth


def test_identity_maps_of_every_size_read_back(tmp_path):
    rng = np.random.default_rng(1)
    for n in (512, 2048):
        d = rng.normal(0, 0.05, (n, n)).astype(np.float32)
        write_png16(tmp_path / f"m{n}.png", d)
        write_exr(tmp_path / f"m{n}.exr", d)
        assert np.abs(read_png16(tmp_path / f"m{n}.png", size=None) - d).max() <= 0.5 / 32768 + 1e-7
        assert np.array_equal(read_exr(tmp_path / f"m{n}.exr", size=None), d)
        ident = IdentityMaps.from_file(tmp_path / f"m{n}.exr")
        assert ident.size == n and ident.displacement.shape == (256, 256)
        assert np.allclose(ident.displacement, d.reshape(256, n // 256, 256, n // 256).mean((1, 3)), atol=1e-6)
    d = np.zeros((4096, 4096), np.float32)
    d[100, 100] = 0.5
    write_exr(tmp_path / "m4096.exr", d)
    assert IdentityMaps.from_file(tmp_path / "m4096.exr").detail[100, 100] == 0.5
    with pytest.raises(DetailMapError, match="square map of 256, 512, 1024, 2048, 4096 pixels"):
        write_png16(tmp_path / "odd.png", np.zeros((300, 300), np.float32))
    with pytest.raises(InputError, match="detail size must be one of"):
        IdentityMaps.generated(0, size=3000)


def test_a_frame_at_rest_is_the_identity_exactly_and_the_code_sees_its_256_version(model, face):
    ident, fine, *_ = face
    code = model.encode(fine, lines=ident.lines, age=30.0)
    assert code.size == 1024 and code.displacement.shape == (256, 256)
    assert np.array_equal(code.displacement, downsample(fine))
    assert np.array_equal(model.frame(code), fine)
    assert np.array_equal(model.frame(code, np.zeros(51), age=30.0), fine)  # no change: the map itself
    again = type(code).from_bytes(code.to_bytes())  # the bytes keep the 256 version; the detail comes back
    assert again.detail is None and np.array_equal(model.frame(again.with_detail(fine)), fine)


def test_on_a_smile_the_identitys_pores_are_still_there(model, face):
    ident, fine, pits, smooth = face
    smile = model.frame(model.encode(fine, lines=ident.lines, age=30.0), SMILE, age=30.0)
    assert np.abs(smile - fine).max() > 0.05  # the smile changes the face
    pores = smile - model.frame(model.encode(smooth, lines=ident.lines, age=30.0), SMILE, age=30.0)
    kept = np.array([pores[r, c] for r, c in pits]) / -0.03  # each pore's depth in the smile, as at rest
    assert kept.min() > 0.9 and np.median(kept) > 0.97
    assert (pores[fine == smooth] == 0).all()  # and nothing else differs


def test_frames_at_n_agree_with_the_256_frame(model, face):
    ident, fine, *_ = face
    code = model.encode(fine, lines=ident.lines, age=30.0)
    at_n, at_256 = model.frame(code, SMILE, age=50.0), model.frame(code.with_detail(None), SMILE, age=50.0)
    assert at_n.shape == (1024, 1024) and at_256.shape == (256, 256)
    change_n, change_256 = downsample(at_n - fine), at_256 - code.displacement
    assert np.corrcoef(change_n.ravel(), change_256.ravel())[0, 1] > 0.95
    assert 0.85 < change_n.std() / change_256.std() < 1.15
    fields = model.fields(code, SMILE, age=50.0)
    assert fields.shape == (3, 256, 256)
    assert np.array_equal(compose(fields, fine, code.detail_line_weight), at_n)


def _profile_fwhm_mm(profile: np.ndarray, mm_per_px: float) -> float:
    half = profile > profile.max() / 2
    return half.sum() * mm_per_px


def test_the_lines_a_change_deepens_are_valleys_drawn_at_n_with_a_width_in_mm(model, face):
    ident, fine, *_ = face
    line = np.zeros((256, 256), np.uint8)
    draw_polyline(line, np.array([[151, 156], [161, 162]]) * 16)  # (x, y) 1/16 px: beside the mouth, where
    # a smile deepens lines and this face has none within 8 px
    lines = ident.lines | (line > 0)
    with_line = model.encode(fine, lines=lines, age=30.0)
    without = model.encode(fine, lines=ident.lines, age=30.0)
    deepened = -(model.frame(with_line, SMILE) - model.frame(without, SMILE))  # the person part on that line
    coarse = -upsample(model.frame(with_line.with_detail(None), SMILE) - model.frame(without.with_detail(None), SMILE),
                       1024)
    slope = 6 / 10
    col = 156 * 4 + 2  # across the line (row 156 + slope (col - 151)), at its middle
    across = np.cos(np.arctan(slope)) * MM_PER_PX / 4  # mm across the line per pixel down the column
    fwhm_n = _profile_fwhm_mm(deepened[152 * 4:167 * 4, col], across)
    fwhm_up = _profile_fwhm_mm(coarse[152 * 4:167 * 4, col], across)
    assert deepened.max() > 0.01  # the smile deepens it
    assert 2.0 < fwhm_n < 3.6  # a cheek wrinkle's valley: sigma 1-1.7 mm here, a round floor (no crease)
    assert fwhm_n <= fwhm_up + 0.1  # no wider than an upsampled 256 valley: its width is its region's
    # along the line its valley keeps its depth: no beads at the 256 pixels' steps
    valley = with_line.detail_line_weight - without.detail_line_weight
    cols = np.arange(153 * 4, 160 * 4)
    rows = np.round((156.5 + slope * (cols / 4 - 151.5)) * 4).astype(int)
    floor = np.array([valley[r - 12:r + 12, c].max() for r, c in zip(rows, cols)])
    assert floor.min() > 0.6 * floor.max()  # tapering only towards the ends of this short line,
    steps = np.diff(floor)
    assert (np.diff(np.sign(steps[np.abs(steps) > 5e-3])) != 0).sum() <= 1  # smoothly: one rise, one fall


def test_a_valley_at_n_looks_like_the_256_valley_from_afar():
    lines = IdentityMaps.generated(3).lines
    near, far = wrinkle_valley(lines), downsample(wrinkle_valley(lines, 1024))
    assert np.corrcoef(near.ravel(), far.ravel())[0, 1] > 0.8
    assert 0.85 < far[lines].mean() < 1.1  # about 1 on the lines, as at 256


def test_a_sketch_on_a_fine_map_is_drawn_at_its_size(model, face):
    ident, fine, *_ = face
    line = np.zeros((256, 256), np.uint8)
    draw_polyline(line, np.array([[60, 200], [110, 205]]) * 16)
    after = ident.lines | (line > 0)
    code = model.encode_line_edit(fine, ident.lines, after)
    assert code.size == 1024 and np.array_equal(code.lines, after)
    valley = smooth_edited(fine, ident.lines, after) - code.detail  # the drawn wrinkle, apart from the smoothing
    depth = sketch_depth()[202, 85]  # its region's published depth at rest (model units)
    assert 0.4 * depth < valley[202 * 4 + 2, 85 * 4 + 2] < 1.1 * depth  # (less where it joins the face's own line)
    assert np.abs(code.detail - fine)[:150 * 4].max() < 1e-6  # nothing changes far from the edit
    coarse = model.encode_line_edit(ident.displacement, ident.lines, after)
    assert np.corrcoef(downsample(code.detail).ravel(), coarse.displacement.ravel())[0, 1] > 0.98


def test_an_identity_image_holds_the_map_and_line_weight(tmp_path, face):
    ident, fine, *_ = face
    weight = wrinkle_valley(ident.lines, 1024)
    (tmp_path / "id.png").write_bytes(identity_png(fine, weight))
    d, w = read_identity_png(tmp_path / "id.png")
    assert np.abs(d - fine).max() <= 0.5 / 32768 + 1e-7 and np.abs(w - weight).max() <= 1 / 32768 + 1e-7


def test_a_generated_face_at_n_keeps_its_256_version():
    small, big = IdentityMaps.generated(5), IdentityMaps.generated(5, size=1024)
    assert big.size == 1024 and np.array_equal(big.displacement, small.displacement)
    assert np.array_equal(big.lines, small.lines)
    difference = downsample(big.detail) - small.displacement
    assert difference.std() < 0.2 * small.displacement[small.displacement != 0].std()  # its lines drawn crisper
    assert (big.detail[upsample(small.displacement != 0, 1024) == 0] == 0).all()  # nothing outside the face
    fine = big.detail - upsample_smooth(small.displacement, 1024)
    assert fine.std() > 0.002  # micro detail a 256 map cannot hold


def test_identity_files_are_sized_from_their_headers_and_never_clipped_silently(tmp_path):
    exr_of_zeros(tmp_path / "huge.exr", 16384, 16384)  # 1 MB on disk, 1 GiB as float32
    result = run_capped("from semm_model.identity import IdentityMaps\n"
                        f"try:\n    IdentityMaps.from_file({str(tmp_path / 'huge.exr')!r})\n"
                        "except Exception as exc:\n    print(type(exc).__name__, exc)", 1 << 30)
    said = result.stdout + result.stderr
    assert said.startswith("DetailMapError") and "16384 x 16384 pixels would take 1024 MiB" in said, said[-600:]
    exr_of_zeros(tmp_path / "wide.exr", 300, 256)
    with pytest.raises(DetailMapError, match="square map of 256"):
        IdentityMaps.from_file(tmp_path / "wide.exr")
    d = np.zeros((512, 512), np.float32)
    d[7, 9] = 1e30
    write_exr(tmp_path / "loud.exr", d)
    with pytest.raises(DetailMapError, match="1 pixels lie outside -1..1"):
        IdentityMaps.from_file(tmp_path / "loud.exr")
