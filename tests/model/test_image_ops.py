"""The numpy image operations and PNG files the runtime uses instead of OpenCV, SciPy and scikit-image:
each against the library call it replaces (which the development install still has)."""

import numpy as np
import pytest

from semm_model.maps import image_ops as ops
from semm_model.io import png
from semm_model.errors import DetailMapError

cv2 = pytest.importorskip("cv2")
ndimage = pytest.importorskip("scipy.ndimage")
skimage_morphology = pytest.importorskip("skimage.morphology")
skimage_filters = pytest.importorskip("skimage.filters")

RNG = np.random.default_rng(7)
NOISE = RNG.normal(size=(256, 256)).astype(np.float32)
BORDERS = {"reflect": cv2.BORDER_REFLECT, "reflect101": cv2.BORDER_REFLECT_101}


@pytest.mark.parametrize("sigma", [0.5, 1.2, 3.0, 10.0])
@pytest.mark.parametrize("border", sorted(BORDERS))
def test_gaussian_blur_is_opencvs(sigma, border):
    expected = cv2.GaussianBlur(NOISE, (0, 0), sigma, borderType=BORDERS[border])
    assert np.abs(ops.gaussian_blur(NOISE, sigma, border) - expected).max() < 1e-6


def test_second_derivatives_are_opencvs_sobel():
    g = cv2.GaussianBlur(NOISE, (0, 0), 2.0)
    for mine, (dx, dy) in zip(ops.second_derivatives(g), ((2, 0), (0, 2), (1, 1))):
        assert np.abs(mine - cv2.Sobel(g, cv2.CV_32F, dx, dy, ksize=3)).max() < 1e-5


def test_bilateral_is_opencvs():
    x = (NOISE * 0.05).astype(np.float32)
    x[100:110, 40:200] -= 0.3  # an edge the filter must keep
    expected = cv2.bilateralFilter(x, 5, 0.05, 2.0)
    assert np.abs(ops.bilateral(x, 5, 0.05, 2.0) - expected).max() < 1e-5


@pytest.mark.parametrize("density", [0.0005, 0.02, 0.3])
def test_distances_are_exact_and_point_at_a_nearest_feature(density):
    features = RNG.random((256, 256)) < density
    dist, nearest = ops.distance_to(features, with_nearest=True)
    assert np.array_equal(dist, ndimage.distance_transform_edt(~features))
    rows, cols = np.divmod(nearest, 256)
    yy, xx = np.mgrid[0:256, 0:256]
    assert features.ravel()[nearest.ravel()].all()
    assert np.allclose(np.hypot(rows - yy, cols - xx), dist)


def test_morphology_components_and_hysteresis_are_scipys_and_skimages():
    mask = RNG.random((256, 256)) < 0.5
    square = np.ones((3, 3), bool)
    assert np.array_equal(ops.dilate(mask), ndimage.binary_dilation(mask, square))
    assert np.array_equal(ops.erode(mask), ndimage.binary_erosion(mask, square))
    assert np.array_equal(ops.open_(mask), ndimage.binary_opening(mask, square))
    v = cv2.GaussianBlur(RNG.random((256, 256)).astype(np.float32), (0, 0), 2)
    assert np.array_equal(ops.hysteresis(v, 0.5, 0.55), skimage_filters.apply_hysteresis_threshold(v, 0.5, 0.55))
    lines = skimage_morphology.skeletonize(v > 0.5)
    labels, count = ops.components(lines)
    expected, n = ndimage.label(lines, square)
    assert count == n and np.array_equal(np.bincount(labels.ravel()), np.bincount(expected.ravel()))


def _snake(h, w):
    """Every other row set, joined at alternate ends: one component that winds through the whole image."""
    m = np.zeros((h, w), bool)
    m[::2] = True
    m[1::4, -1] = True
    m[3::4, 0] = True
    return m


@pytest.mark.parametrize("eight", [True, False])
@pytest.mark.parametrize("shape", [(1, 1), (1, 57), (57, 1), (23, 91), (130, 40), (256, 256)])
def test_components_are_scipys_labels_on_random_masks(shape, eight):
    rng = np.random.default_rng(sum(shape) + eight)
    structure = np.ones((3, 3), bool) if eight else None
    masks = [rng.random(shape) < density for density in (0.05, 0.3, 0.45, 0.55, 0.7, 0.95)]
    masks += [np.zeros(shape, bool), np.ones(shape, bool), _snake(*shape), np.indices(shape).sum(0) % 2 == 0]
    for mask in masks:  # the last: a checkerboard, one piece 8-connected, single pixels 4-connected
        labels, count = ops.components(mask, eight=eight)
        expected, n = ndimage.label(mask, structure)
        assert count == n and labels.dtype.kind == "i" and np.array_equal(labels, expected)


@pytest.mark.parametrize("seed", range(6))
def test_hysteresis_is_skimages_on_random_fields(seed):
    rng = np.random.default_rng(seed)
    shape = [(256, 256), (64, 200), (1, 300), (300, 1), (17, 5), (128, 128)][seed]
    v = ndimage.gaussian_filter(rng.random(shape), (1 + seed % 3) if min(shape) > 1 else 0)
    for q_low, q_high in [(0.3, 0.9), (0.6, 0.7), (0.8, 0.8), (0.9, 0.5), (0.0, 1.0)]:
        low, high = np.quantile(v, [q_low, q_high])  # (0.9, 0.5): low above high, which counts as high
        assert np.array_equal(ops.hysteresis(v, low, high), skimage_filters.apply_hysteresis_threshold(v, low, high))


def test_thinning_gives_1_px_centrelines_where_skimages_are():
    blobs = ndimage.binary_dilation(RNG.random((256, 256)) < 0.004, iterations=3)
    mine, theirs = ops.thin(blobs), skimage_morphology.skeletonize(blobs)
    assert (mine <= blobs).all() and mine.sum() > 0.5 * theirs.sum()
    assert not (ops.erode(mine) & mine).any()  # nowhere 3 px thick
    to_theirs, to_mine = ndimage.distance_transform_edt(~theirs)[mine], ndimage.distance_transform_edt(~mine)[theirs]
    assert to_theirs.max() <= 1.5 and to_mine.max() <= 3  # the ends of a branch may stop a pixel or two apart
    assert (to_mine <= 1.5).mean() > 0.97
    line = np.zeros((40, 40), bool)
    line[20, 5:35] = True
    assert np.array_equal(ops.thin(line), line)  # a centreline stays as it is


def test_lines_are_opencvs_with_sub_pixel_points():
    for _ in range(200):
        p, q = np.round(RNG.uniform(-20, 270, (2, 2)) * 16).astype(int)
        mine, theirs = np.zeros((256, 256), np.uint8), np.zeros((256, 256), np.uint8)
        ops.draw_line(mine, p, q)
        cv2.line(theirs, tuple(map(int, p)), tuple(map(int, q)), 1, 1, cv2.LINE_8, shift=4)
        inside = ((p >= 0) & (p < 256 * 16)).all() and ((q >= 0) & (q < 256 * 16)).all()
        if inside:  # OpenCV clips a line leaving the image first, which can move its pixels inside
            assert np.array_equal(mine, theirs)


def test_lines_reaching_far_off_the_canvas_draw_their_visible_part_exactly():
    """Steps off the canvas are not walked (a stroke at u = 16000 once walked 4 million pixels a segment), and
    what is drawn is the same walk: the crop of the whole line drawn on a canvas wide enough to hold it."""
    for _ in range(50):
        p = np.round([RNG.uniform(-3000, -1), RNG.uniform(-40, 300)] * np.array(16)).astype(int)
        q = np.round(RNG.uniform(-20, 270, 2) * 16).astype(int)
        mine, whole = np.zeros((256, 256), np.uint8), np.zeros((700, 3400), np.uint8)
        ops.draw_line(mine, p, q)
        ops.draw_line(whole, p + [3100 * 16, 200 * 16], q + [3100 * 16, 200 * 16])
        assert np.array_equal(mine, whole[200:456, 3100:3356])
    far = np.zeros((256, 256), np.uint8)
    ops.draw_line(far, (-(2 ** 27), 100 * 16), (2 ** 27, 101 * 16))  # 16 million px long: 256 of them walked
    assert far[100:102].sum() == 256


def test_resizing_is_opencvs():
    small = RNG.random((64, 64)).astype(np.float32)
    assert np.abs(ops.resize_linear(small, 256) - cv2.resize(small, (256, 256),
                                                             interpolation=cv2.INTER_LINEAR)).max() < 1e-6
    big = RNG.random((700, 513))
    assert np.abs(ops.resize_area(big, 256) - cv2.resize(big, (256, 256), interpolation=cv2.INTER_AREA)).max() < 1e-6


@pytest.mark.parametrize("image", [
    RNG.integers(0, 65536, (256, 256), dtype=np.uint16),
    RNG.integers(0, 65536, (31, 17, 3), dtype=np.uint16),
    RNG.integers(0, 256, (40, 33, 4), dtype=np.uint8),
    RNG.integers(0, 256, (9, 64), dtype=np.uint8),
])
def test_png_files_round_trip_with_opencv_both_ways(image):
    rgb_to_bgr = (lambda a: a) if image.ndim == 2 else (lambda a: a[..., [2, 1, 0, 3][:a.shape[2]]])
    ok, theirs = cv2.imencode(".png", rgb_to_bgr(image))  # OpenCV writes filter 1 (sub) on every row
    assert np.array_equal(png.decode(theirs.tobytes()), image)
    assert np.array_equal(rgb_to_bgr(cv2.imdecode(np.frombuffer(png.encode(image), np.uint8), cv2.IMREAD_UNCHANGED)),
                          image)


def test_broken_pngs_are_one_sentence():
    data = png.encode(np.zeros((8, 8), np.uint16))
    for bad in (b"GIF89a", data[:40], data[:-20]):
        with pytest.raises(DetailMapError):
            png.decode(bad, "map.png")


def _png(width, height, depth, colour, raw):
    import struct
    import zlib

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    header = struct.pack(">IIBBBBB", width, height, depth, colour, 0, 0, 0)
    return png.SIGNATURE + chunk(b"IHDR", header) + chunk(b"IDAT", raw) + chunk(b"IEND", b"")


def _filtered(rows, step, kinds):
    """PNG-filter byte rows with the given filter per row (the specification's predictors)."""
    h, n = rows.shape
    out, prev = np.zeros((h, n + 1), np.uint8), np.zeros(n, np.int64)
    for r in range(h):
        cur = rows[r].astype(np.int64)
        left = np.concatenate([np.zeros(step, np.int64), cur[:-step]])
        corner = np.concatenate([np.zeros(step, np.int64), prev[:-step]])
        p = left + prev - corner
        pa, pb, pc = np.abs(p - left), np.abs(p - prev), np.abs(p - corner)
        paeth = np.where((pa <= pb) & (pa <= pc), left, np.where(pb <= pc, prev, corner))
        pred = [np.zeros(n, np.int64), left, prev, (left + prev) >> 1, paeth][kinds[r]]
        out[r, 0], out[r, 1:] = kinds[r], (cur - pred) & 255
        prev = cur
    return out


@pytest.mark.parametrize("shape", [(40, 33), (21, 17, 3), (9, 70, 4)])
def test_every_png_row_filter_decodes_exactly(shape):
    import zlib
    rng = np.random.default_rng(7)
    image = rng.integers(0, 65535, shape, dtype=np.uint16)
    rows = image.astype(">u2").reshape(shape[0], -1).view(np.uint8)
    step = 2 * (shape[2] if len(shape) == 3 else 1)
    kinds = np.arange(shape[0]) % 5  # none, sub, up, average, Paeth, in turn
    colour = {1: 0, 3: 2, 4: 6}[shape[2] if len(shape) == 3 else 1]
    data = _png(shape[1], shape[0], 16, colour, zlib.compress(_filtered(rows, step, kinds).tobytes()))
    assert np.array_equal(png.decode(data), image)


def test_png_bombs_are_refused_or_read_no_further_than_the_image():
    import tracemalloc
    import zlib
    with pytest.raises(png.DetailMapError, match="16384 x 16384 pixels; at most 8192"):
        png.decode(_png(16384, 16384, 8, 0, zlib.compress(b"\0" * 1000)))
    squeeze = zlib.compressobj(9)  # 256 x 256 grey declared, 256 MiB of zeros inside
    block = b"\0" * (1 << 20)
    bomb = b"".join(squeeze.compress(block) for _ in range(256)) + squeeze.flush()
    tracemalloc.start()
    try:
        image = png.decode(_png(256, 256, 8, 0, bomb))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert image.shape == (256, 256) and not image.any() and peak < 8 * 2**20 + len(bomb)


def test_average_and_paeth_rows_decode_the_same_in_bands(monkeypatch):
    import zlib
    rng = np.random.default_rng(3)
    image = rng.integers(0, 65535, (150, 120), dtype=np.uint16)
    rows = image.astype(">u2").reshape(150, -1).view(np.uint8)
    data = _png(120, 150, 16, 0, zlib.compress(_filtered(rows, 2, rng.integers(0, 5, 150)).tobytes()))
    monkeypatch.setattr(png, "WAVEFRONT_BYTES", 1 << 15)  # 16-row bands: each starts from the row above it
    assert np.array_equal(png.decode(data), image)


def _pillow_picture(mode: str, bits: int):
    """A small random picture as a Pillow image of `mode` (palettes of `bits` bits with a random palette)."""
    from PIL import Image
    rng = np.random.default_rng(5)
    if mode == "I;16":
        return Image.fromarray(rng.integers(0, 65535, (37, 29), dtype=np.uint16))
    if mode == "1":
        return Image.fromarray(rng.integers(0, 2, (37, 29), dtype=np.uint8) * 255, "L").convert("1")
    if mode == "P":
        picture = Image.fromarray(rng.integers(0, 1 << bits, (37, 29), dtype=np.uint8), "P")
        picture.putpalette(rng.integers(0, 256, 3 * (1 << bits), dtype=np.uint8).tolist())
        return picture
    channels = {"L": 1, "LA": 2, "RGB": 3, "RGBA": 4}[mode]
    return Image.fromarray(rng.integers(0, 256, (37, 29, channels), dtype=np.uint8).squeeze(), mode)


@pytest.mark.parametrize("mode, bits", [("P", 8), ("P", 4), ("P", 2), ("P", 1), ("1", 1), ("L", 8), ("LA", 8),
                                        ("RGB", 8), ("RGBA", 8), ("I;16", 16)])
def test_png_files_pillow_writes_decode_as_pillow_reads_them(tmp_path, mode, bits):
    """Palettes and sub-byte depths included, against the files and the pixels of another reader."""
    Image = pytest.importorskip("PIL.Image")
    path = tmp_path / "p.png"
    _pillow_picture(mode, bits).save(path, bits=bits)
    theirs = np.asarray(Image.open(path).convert({"P": "RGB", "1": "L"}.get(mode, mode)))
    assert np.array_equal(png.decode(path.read_bytes()), theirs)
