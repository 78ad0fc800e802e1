"""png.py, the runtime's own PNG reader and writer, against Pillow (a test dependency only):

- files this test builds, with a chosen row filter on each row (a small pure-Python filter after the PNG
  specification), at every colour type and depth the reader takes, odd widths (so sub-byte rows end in
  padding bits, here set to junk), palettes with and without tRNS; each read by Pillow and png.decode;
- files Pillow writes. Pillow's encoder picks each row's filter itself: with Pillow 13 its files hold None,
  Sub, Up and Paeth rows (Paeth on nearly every row of a smooth picture, a mix on noise), and Average rows only
  when saved with optimize=True; `test_which_filters_pillows_files_hold` records that;
- png.encode's files (every zlib level, with and without the Up filter and run-length matching) read back
  by Pillow;
- the refusals a hostile file meets that tests/model/test_image_ops.py (the 16384 x 16384 header, the inflate bomb,
  truncation; skipped without OpenCV) and tests/model/test_fuzz_parsers.py (random mutations) do not pin down.
"""

import io
import struct
import zlib

import numpy as np
import pytest

from semm_model.io import png
from semm_model.errors import DetailMapError

Image = pytest.importorskip("PIL.Image")

COLOURS = {"grey": (0, 1), "grey+alpha": (4, 2), "RGB": (2, 3), "RGBA": (6, 4)}  # colour type, samples
FILTERS = {"none": [0], "sub": [1], "up": [2], "average": [3], "paeth": [4], "mixed": [0, 1, 2, 3, 4],
           "mixed reversed": [4, 3, 2, 1, 0, 4, 4, 3, 3, 1]}


def _chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def _png(width, height, depth, colour, idat: bytes, *chunks: tuple[bytes, bytes], interlace=0) -> bytes:
    header = struct.pack(">IIBBBBB", width, height, depth, colour, 0, 0, interlace)
    return (png.SIGNATURE + _chunk(b"IHDR", header) + b"".join(_chunk(k, b) for k, b in chunks)
            + _chunk(b"IDAT", idat) + _chunk(b"IEND", b""))


def _paeth(a: int, b: int, c: int) -> int:
    p = a + b - c
    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
    return a if pa <= pb and pa <= pc else b if pb <= pc else c


def _filter(rows: list[bytes], bpp: int, kinds: list[int]) -> bytes:
    """The PNG specification's filters, byte by byte: row r filtered with kinds[r], each row after its filter
    byte; `bpp`: bytes per complete pixel, at least 1."""
    out, prev = bytearray(), bytes(len(rows[0]))
    for row, kind in zip(rows, kinds):
        out.append(kind)
        for i, x in enumerate(row):
            a, b, c = (row[i - bpp], prev[i], prev[i - bpp]) if i >= bpp else (0, prev[i], 0)
            out.append((x - (0, a, b, (a + b) // 2, _paeth(a, b, c))[kind]) % 256)
        prev = row
    return bytes(out)


def _kinds(filters: str, height: int) -> list[int]:
    cycle = FILTERS[filters]
    return [cycle[r % len(cycle)] for r in range(height)]


def _byte_rows(image: np.ndarray) -> list[bytes]:
    big_endian = image.astype(image.dtype.newbyteorder(">"))
    return [row.tobytes() for row in big_endian.reshape(image.shape[0], -1)]


def _packed_rows(values: np.ndarray, depth: int, rng) -> list[bytes]:
    """Sub-byte samples packed high bits first; the padding bits that end an odd row are random junk."""
    h, w = values.shape
    bits = ((values[..., None] >> np.arange(depth - 1, -1, -1)) & 1).reshape(h, w * depth).astype(np.uint8)
    pad = -(w * depth) % 8
    bits = np.concatenate([bits, rng.integers(0, 2, (h, pad), dtype=np.uint8)], axis=1)
    return [row.tobytes() for row in np.packbits(bits, axis=1)]


def _filter_bytes(data: bytes) -> np.ndarray:
    """The filter byte of each row of a (non-interlaced) PNG file."""
    pos, idat, header = 8, [], None
    while pos < len(data):
        (length,), kind = struct.unpack(">I", data[pos:pos + 4]), data[pos + 4:pos + 8]
        body, pos = data[pos + 8:pos + 8 + length], pos + 12 + length
        header = struct.unpack(">IIBBBBB", body) if kind == b"IHDR" else header
        idat += [body] if kind == b"IDAT" else []
    w, h, depth, colour = header[:4]
    stride = (w * depth * png.CHANNELS[colour] + 7) // 8
    return np.frombuffer(zlib.decompress(b"".join(idat)), np.uint8).reshape(h, stride + 1)[:, 0]


def _pillow(data: bytes, mode: str | None = None) -> np.ndarray:
    picture = Image.open(io.BytesIO(data))
    return np.asarray(picture.convert(mode) if mode else picture)


@pytest.mark.parametrize("filters", sorted(FILTERS))
@pytest.mark.parametrize("depth", [8, 16])
@pytest.mark.parametrize("colour", sorted(COLOURS))
def test_every_row_filter_at_every_depth_and_colour_type(colour, depth, filters):
    colour_type, samples = COLOURS[colour]
    rng = np.random.default_rng(depth * 10 + samples)
    h, w = 11, 13
    image = rng.integers(0, 1 << depth, (h, w, samples)).astype(np.uint8 if depth == 8 else np.uint16)
    if filters != "none":  # smooth halves too, so the predictors pick each neighbour, not just noise
        image[: h // 2] = (np.add.outer(np.arange(h // 2), np.arange(w))[..., None] * (3 << (depth - 8))
                           + np.arange(samples) * 40)
    image = image.squeeze(-1) if samples == 1 else image
    kinds = _kinds(filters, h)
    data = _png(w, h, depth, colour_type, zlib.compress(_filter(_byte_rows(image), samples * depth // 8, kinds)))
    assert list(_filter_bytes(data)) == kinds
    assert np.array_equal(png.decode(data), image) and png.decode(data).dtype == image.dtype
    theirs = _pillow(data)  # Pillow reads 16-bit grey exactly; 16-bit grey+alpha (as RGBA), RGB and RGBA as 8 bits
    theirs = theirs[..., [0, 3]] if samples == 2 and depth == 16 else theirs
    assert np.array_equal(theirs, image if depth == 8 or samples == 1 else (image >> 8).astype(np.uint8))


@pytest.mark.parametrize("filters", ["none", "sub", "up", "average", "paeth", "mixed"])
@pytest.mark.parametrize("depth", [1, 2, 4])
@pytest.mark.parametrize("width", [1, 13, 16])
def test_sub_byte_grey_with_junk_padding_bits(depth, width, filters):
    rng = np.random.default_rng(depth * 100 + width)
    values = rng.integers(0, 1 << depth, (9, width), dtype=np.uint8)
    kinds = _kinds(filters, 9)
    data = _png(width, 9, depth, 0, zlib.compress(_filter(_packed_rows(values, depth, rng), 1, kinds)))
    mine = png.decode(data)
    assert mine.dtype == np.uint8 and np.array_equal(mine, values * (255 // ((1 << depth) - 1)))
    assert np.array_equal(mine, _pillow(data, "L"))


@pytest.mark.parametrize("transparency", [None, "short", "full"])
@pytest.mark.parametrize("filters", ["none", "up", "paeth", "mixed"])
@pytest.mark.parametrize("depth", [1, 2, 4, 8])
def test_palettes_with_and_without_transparency(depth, filters, transparency):
    rng = np.random.default_rng(depth)
    h, w, colours = 10, 11, 1 << depth
    index = rng.integers(0, colours, (h, w), dtype=np.uint8)
    palette = rng.integers(0, 256, (colours, 3), dtype=np.uint8)
    alpha = {None: None, "short": rng.integers(0, 256, max(1, colours // 2), dtype=np.uint8),
             "full": rng.integers(0, 256, colours, dtype=np.uint8)}[transparency]
    rows = _packed_rows(index, depth, rng) if depth < 8 else _byte_rows(index)
    chunks = [(b"PLTE", palette.tobytes())] + ([(b"tRNS", alpha.tobytes())] if alpha is not None else [])
    data = _png(w, h, depth, 3, zlib.compress(_filter(rows, 1, _kinds(filters, h))), *chunks)
    expected = palette[index]
    if alpha is not None:  # entries past tRNS's end are opaque
        expected = np.concatenate([expected, np.r_[alpha, np.full(colours - len(alpha), 255, np.uint8)][index, None]],
                                  axis=-1)
    mine = png.decode(data)
    assert np.array_equal(mine, expected)
    assert np.array_equal(mine, _pillow(data, "RGB" if alpha is None else "RGBA"))


def _pictures():
    """Pillow images of every mode png.decode reads, each smooth (Paeth's picture) and as noise (a mix)."""
    rng = np.random.default_rng(11)
    y, x = np.mgrid[0:40, 0:37]
    smooth = (np.sin(x / 6.0) + np.cos(y / 4.0)) * 0.25 + 0.5
    for kind in ("smooth", "noise"):
        unit = smooth[..., None] * np.linspace(0.6, 1, 4) if kind == "smooth" else rng.random((40, 37, 4))
        byte = (unit * 255).astype(np.uint8)
        yield kind, "L", Image.fromarray(byte[..., 0], "L"), {}
        yield kind, "LA", Image.fromarray(byte[..., :2], "LA"), {}
        yield kind, "RGB", Image.fromarray(byte[..., :3], "RGB"), {}
        yield kind, "RGBA", Image.fromarray(byte, "RGBA"), {}
        yield kind, "I;16", Image.fromarray((unit[..., 0] * 65535).astype(np.uint16)), {}
        yield kind, "1", Image.fromarray(byte[..., 0] > 127), {}
        for bits in (1, 2, 4, 8):
            picture = Image.fromarray((byte[..., 0] >> (8 - bits)).astype(np.uint8), "P")
            picture.putpalette(rng.integers(0, 256, 3 << bits, dtype=np.uint8).tolist())
            yield kind, f"P{bits}", picture, {"bits": bits}
            yield kind, f"P{bits}+tRNS", picture, {"bits": bits, "transparency": bytes(range(0, 256, 37))[:1 << bits]}


PICTURES = [(kind, mode, picture, options, optimize) for kind, mode, picture, options in _pictures()
            for optimize in (False, True)]


@pytest.mark.parametrize("kind, mode, picture, options, optimize", PICTURES,
                         ids=[f"{p[1]}-{p[0]}{'-optimize' if p[4] else ''}" for p in PICTURES])
def test_files_pillow_writes_decode_as_pillow_reads_them(kind, mode, picture, options, optimize):
    stream = io.BytesIO()
    picture.save(stream, "PNG", optimize=optimize, **options)
    data = stream.getvalue()
    as_mode = {"1": "L", "I;16": None}.get(mode, "RGBA" if "tRNS" in mode else "RGB" if mode[0] == "P" else mode)
    assert np.array_equal(png.decode(data), _pillow(data, as_mode))


def test_which_filters_pillows_files_hold():
    """What the Pillow files above exercise (Pillow 13: none, sub, up and Paeth; average with optimize=True);
    the files built with chosen filters cover every filter whatever Pillow picks."""
    used = {False: set(), True: set()}
    for _, _, picture, options, optimize in PICTURES:
        stream = io.BytesIO()
        picture.save(stream, "PNG", optimize=optimize, **options)
        used[optimize] |= set(_filter_bytes(stream.getvalue()).tolist())
    assert {1, 2, 4} <= used[False] and used[True] <= {0, 1, 2, 3, 4}, used


@pytest.mark.parametrize("rle", [False, True])
@pytest.mark.parametrize("up", [False, True])
@pytest.mark.parametrize("level", [0, 1, 6, 9])
@pytest.mark.parametrize("shape, dtype", [((23, 17), np.uint8), ((23, 17, 3), np.uint8), ((23, 17, 4), np.uint8),
                                          ((23, 17), np.uint16), ((9, 31, 3), np.uint16), ((1, 5, 4), np.uint16),
                                          ((6, 1), np.uint8)])
def test_encode_round_trips_through_pillow(shape, dtype, level, up, rle):
    rng = np.random.default_rng(level)
    image = rng.integers(0, np.iinfo(dtype).max, shape, endpoint=True).astype(dtype)
    data = png.encode(image, level=level, up=up, rle=rle)
    assert set(_filter_bytes(data).tolist()) == {2 if up else 0}
    assert np.array_equal(png.decode(data), image)
    theirs = _pillow(data)
    assert np.array_equal(theirs, image if dtype == np.uint8 or len(shape) == 2 else (image >> 8).astype(np.uint8))


def test_encode_levels_and_up_filter_make_smooth_maps_smaller():
    y, x = np.mgrid[0:128, 0:128]
    smooth = (x * 300 + y * 200).astype(np.uint16)
    sizes = {(level, up): len(png.encode(smooth, level, up)) for level in (0, 9) for up in (False, True)}
    assert sizes[9, False] < sizes[0, False] and sizes[9, True] < sizes[9, False]


@pytest.mark.parametrize("image", [np.zeros((4, 4), np.float32), np.zeros((4, 4, 2), np.uint8),
                                   np.zeros(4, np.uint8), np.zeros((4, 4), np.int16)])
def test_encode_refuses_what_a_png_does_not_hold(image):
    with pytest.raises(DetailMapError, match="cannot write a PNG"):
        png.encode(image)


def test_bands_and_row_runs_decode_alike(monkeypatch):
    """Average and Paeth rows in bands (each starting from the row above it) and runs of none, sub and up rows
    undone row-wise between them, however the rows are split."""
    rng = np.random.default_rng(4)
    image = rng.integers(0, 65536, (70, 9, 3), dtype=np.uint16)
    kinds = [4] * 5 + [1] * 12 + [3, 0, 2, 4] + [2] * 20 + [0, 0, 4] + [1, 2] * 10 + [3] * 7 + [0]
    data = _png(9, 70, 16, 2, zlib.compress(_filter(_byte_rows(image), 6, kinds)))
    for band_bytes, step in [(1 << 28, 1 << 14), (1, 1 << 14), (1 << 28, 1), (1, 1), (9 * 8 * 2 * 20, 40)]:
        monkeypatch.setattr(png, "WAVEFRONT_BYTES", band_bytes)  # 1: bands of 16 rows
        monkeypatch.setattr(png, "WAVEFRONT_STEP", step)  # 1: every run of 2 or more rows undone row-wise
        assert np.array_equal(png.decode(data), image), (band_bytes, step)


def test_chunks_it_does_not_need_are_skipped_and_idat_may_be_split():
    image = np.arange(12 * 10, dtype=np.uint8).reshape(12, 10)
    stream = zlib.compress(_filter(_byte_rows(image), 1, _kinds("mixed", 12)))
    parts = [stream[i:i + 7] for i in range(0, len(stream), 7)]
    header = _chunk(b"IHDR", struct.pack(">IIBBBBB", 10, 12, 8, 0, 0, 0, 0))
    data = (png.SIGNATURE + header + _chunk(b"tEXt", b"Comment\0hello") + _chunk(b"gAMA", b"\0\0\xb1\x8f")
            + b"".join(_chunk(b"IDAT", p) for p in parts) + _chunk(b"IEND", b"") + b"trailing bytes")
    assert np.array_equal(png.decode(data), image) and np.array_equal(_pillow(data), image)


def _grey(width=4, height=3, kinds=None, bad_filter=None):
    """Filtered rows of a small grey image; `bad_filter`: row 1's filter byte replaced by it."""
    raw = bytearray(_filter([bytes(range(r, r + width)) for r in range(height)], 1, kinds or [0] * height))
    if bad_filter is not None:
        raw[width + 1] = bad_filter
    return bytes(raw)


@pytest.mark.parametrize("bad, match", [
    (_png(4, 3, 8, 0, zlib.compress(_grey(bad_filter=5))), "unknown row filter 5"),
    (_png(4, 3, 8, 0, zlib.compress(_grey(kinds=[4, 3, 4], bad_filter=255))), "unknown row filter 255"),
    (_png(4, 3, 8, 0, zlib.compress(_grey()[:-3])), "truncated"),  # a whole zlib stream, too few rows
    (_png(4, 3, 8, 0, zlib.compress(_grey())[:-6]), "truncated"),  # the stream cut short
    (_png(4, 3, 8, 0, b"not zlib data at all"), "corrupt"),
    (_png(4, 3, 8, 0, zlib.compress(_grey()))[:50], "truncated"),  # a chunk cut short
    (_png(4, 3, 8, 0, zlib.compress(_grey()))[:33], "no image data"),
    (png.SIGNATURE + _chunk(b"IHDR", b"\0\0\0\4\0\0"), "corrupt"),  # a header too short to unpack
    (_png(4, 3, 8, 3, zlib.compress(_grey())), "without a valid palette"),
    (_png(4, 3, 8, 3, zlib.compress(_grey()), (b"PLTE", b"")), "without a valid palette"),  # an empty PLTE
    (_png(4, 3, 8, 3, zlib.compress(_grey()), (b"PLTE", bytes(3 * 257))), "without a valid palette"),
    (_png(4, 3, 8, 0, zlib.compress(_grey()), interlace=1), "interlaced"),
    (_png(4, 3, 8, 1, zlib.compress(_grey())), "colour type 1"),
    (_png(4, 3, 12, 0, zlib.compress(_grey())), "12-bit"),
    (_png(4, 3, 16, 3, zlib.compress(_grey())), "16-bit"),
    (_png(0, 3, 8, 0, zlib.compress(b"\0\0\0")), "0 x 3 pixels"),
    (_png(8193, 1, 8, 0, zlib.compress(b"\0" * 8194)), "8193 x 1 pixels"),
    (_png(8192, 8192, 64 // 4, 6, zlib.compress(b"")), "256 MiB"),  # within the sides, past the bytes
    (b"\x89PNG\r\n", "not a PNG"),
])
def test_hostile_files_are_refused_in_one_sentence(bad, match):
    with pytest.raises(DetailMapError, match=match):
        png.decode(bad, "map.png")


def test_palette_indices_past_the_palette_read_as_its_last_colour():
    palette = np.array([[10, 20, 30], [40, 50, 60]], np.uint8)
    data = _png(3, 1, 8, 3, zlib.compress(b"\0\x00\x01\x07"), (b"PLTE", palette.tobytes()))
    assert np.array_equal(png.decode(data), palette[[[0, 1, 1]]])


def test_transparent_palette_indices_past_the_palette_read_as_its_last_colour():
    palette = np.array([[10, 20, 30], [40, 50, 60]], np.uint8)
    data = _png(3, 1, 8, 3, zlib.compress(b"\0\x00\x01\x07"), (b"PLTE", palette.tobytes()), (b"tRNS", b"\x05"))
    assert np.array_equal(png.decode(data), [[[10, 20, 30, 5], [40, 50, 60, 255], [40, 50, 60, 255]]])
