"""PNG files with numpy and zlib alone (no OpenCV): 8- and 16-bit greyscale, RGB and RGBA, and palette images
when reading, for displacement maps (16-bit grey), normal maps (16-bit RGB) and painted line maps."""

from __future__ import annotations

import struct
import zlib

import numpy as np

from ..errors import DetailMapError

SIGNATURE = b"\x89PNG\r\n\x1a\n"
CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}  # colour type -> samples per pixel
DEPTHS = {0: (1, 2, 4, 8, 16), 2: (8, 16), 3: (1, 2, 4, 8), 4: (8, 16), 6: (8, 16)}  # the specification's
MAX_SIDE = 8192  # pixels: an 8K map reads; a 16k x 16k header in a 261 kB file is refused before inflating
MAX_BYTES = 1 << 28  # the decoded rows may take at most 256 MiB
WAVEFRONT_BYTES = 1 << 28  # average and Paeth rows are undone in bands whose padded copies fit in this
WAVEFRONT_STEP = 1 << 14  # a wavefront diagonal's numpy calls cost about as much as this many pixel lanes' work


def encode(image: np.ndarray, level: int = 6, up: bool = False, rle: bool = False) -> bytes:
    """A PNG of `image`: (H, W) grey or (H, W, 3 | 4) RGB(A), uint8 or uint16; zlib `level`; `up`: each row
    stored as its difference from the row above (PNG's Up filter: smaller for smooth maps, and level 1 with it
    writes a 2048 map in 0.4 s instead of 3.5); `rle`: zlib's run-length strategy (matches only with the byte
    before: a 2048 normal map after the Up filter deflates in 0.3 s instead of 0.55, 4 % smaller)."""
    a = np.asarray(image)
    if a.dtype not in (np.uint8, np.uint16) or a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] not in (3, 4)):
        raise DetailMapError(f"cannot write a PNG of {a.dtype} {a.shape}: need uint8/uint16 grey, RGB or RGBA")
    h, w = a.shape[:2]
    colour = 0 if a.ndim == 2 else {3: 2, 4: 6}[a.shape[2]]
    rows = a.astype(">u2" if a.dtype == np.uint16 else np.uint8).reshape(h, -1).view(np.uint8).reshape(h, -1)
    if up:
        rows = np.concatenate([rows[:1], rows[1:] - rows[:-1]])  # uint8 arithmetic wraps, as the filter does
    raw = np.concatenate([np.full((h, 1), 2 if up else 0, np.uint8), rows], axis=1).tobytes()

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    header = struct.pack(">IIBBBBB", w, h, 8 * a.dtype.itemsize, colour, 0, 0, 0)
    deflate = zlib.compressobj(level, zlib.DEFLATED, zlib.MAX_WBITS, 8, zlib.Z_RLE if rle else zlib.Z_DEFAULT_STRATEGY)
    data = deflate.compress(raw) + deflate.flush()
    return SIGNATURE + chunk(b"IHDR", header) + chunk(b"IDAT", data) + chunk(b"IEND", b"")


def decode(data: bytes, name: str = "PNG") -> np.ndarray:
    """The pixels of a PNG file's bytes: (H, W) or (H, W, C) in the file's order (RGB, not BGR), uint8 or
    uint16; palette images come out as RGB(A). Raises DetailMapError for what is not a readable PNG."""
    if not data.startswith(SIGNATURE):
        raise DetailMapError(f"{name}: not a PNG file")
    pos, header, idat, palette, alpha = 8, None, [], None, None
    try:
        while pos < len(data):
            (length,), kind = struct.unpack(">I", data[pos:pos + 4]), data[pos + 4:pos + 8]
            body = data[pos + 8:pos + 8 + length]
            if len(body) != length:
                raise DetailMapError(f"{name}: the file is truncated")
            pos += 12 + length
            if kind == b"IHDR":
                header = struct.unpack(">IIBBBBB", body)
            elif kind == b"IDAT":
                idat.append(body)
            elif kind == b"PLTE":
                palette = np.frombuffer(body, np.uint8).reshape(-1, 3)
            elif kind == b"tRNS":
                alpha = np.frombuffer(body, np.uint8)
            elif kind == b"IEND":
                break
        if header is None or not idat:
            raise DetailMapError(f"{name}: the file has no image data (truncated?)")
        w, h, depth, colour, _, _, interlace = header
        if depth not in DEPTHS.get(colour, ()) or interlace:
            raise DetailMapError(f"{name}: this PNG kind (colour type {colour}, {depth}-bit"
                                 f"{', interlaced' if interlace else ''}) is not supported; save it as a plain "
                                 "8- or 16-bit PNG")
        channels = CHANNELS[colour]
        bits = depth * channels
        stride, step = (w * bits + 7) // 8, max(1, bits // 8)
        if not (0 < w <= MAX_SIDE and 0 < h <= MAX_SIDE) or h * (stride + 1) > MAX_BYTES:
            raise DetailMapError(f"{name}: the image is {w} x {h} pixels; at most {MAX_SIDE} x {MAX_SIDE} "
                                 "(and 256 MiB of pixels) is read")
        inflate = zlib.decompressobj()  # bounded: data that inflates past the image's size is not read
        raw = np.frombuffer(inflate.decompress(b"".join(idat), h * (stride + 1)), np.uint8)
    except (struct.error, zlib.error, ValueError) as exc:
        raise DetailMapError(f"{name}: the PNG data is corrupt ({exc})") from None
    if raw.size < h * (stride + 1):
        raise DetailMapError(f"{name}: the PNG data is truncated")
    rows = _unfilter(raw[:h * (stride + 1)].reshape(h, stride + 1), step, name)
    if depth == 16:
        pixels = rows.view(">u2").astype(np.uint16).reshape(h, w, channels)
    elif depth == 8:
        pixels = rows.reshape(h, w, channels)
    else:  # 1, 2 or 4 bits per sample (grey or palette)
        values = np.unpackbits(rows, axis=1).reshape(h, -1, depth)
        values = (values * (1 << np.arange(depth - 1, -1, -1))).sum(-1).astype(np.uint8)[:, :w]
        pixels = values[..., None] if colour == 3 else (values * (255 // ((1 << depth) - 1)))[..., None]
    if colour == 3:
        if palette is None or not 1 <= len(palette) <= 256:
            raise DetailMapError(f"{name}: a palette PNG without a valid palette (PLTE chunk); save it as an "
                                 "RGB or greyscale PNG")
        index = np.minimum(pixels[..., 0], len(palette) - 1)
        rgb = palette[index]
        if alpha is not None:
            a = np.full(len(palette), 255, np.uint8)
            a[:len(alpha)] = alpha[:len(palette)]
            return np.concatenate([rgb, a[index][..., None]], axis=-1)
        return rgb
    return pixels[..., 0] if channels == 1 else pixels


def _unfilter(rows: np.ndarray, step: int, name: str) -> np.ndarray:
    """Undo the per-row PNG filters (none, sub, up, average, Paeth); `step` = bytes per pixel. Rows of none, sub
    and up are undone a run of equal filters at a time (a copy, a running sum along each byte lane, a sum with the
    row above); stretches of average and Paeth rows, which need the pixel to their left first, by a wavefront over
    the stretch (`_unfilter_wavefront`), in bands of rows whose copies fit WAVEFRONT_BYTES."""
    kinds = rows[:, 0]
    if kinds.max(initial=0) > 4:
        raise DetailMapError(f"{name}: the PNG data is corrupt (unknown row filter {kinds.max()})")
    h, n = rows.shape[0], rows.shape[1] - 1
    data, out = rows[:, 1:], np.empty((h, n), np.uint8)
    m, lanes = n // step, 1 << (step - 1).bit_length()  # pixels a row (n is whole pixels: step is 1 below 8 bits)
    # a run of none / sub / up rows between average or Paeth rows rides in the wavefront unless it is longer
    # than the work one more band's diagonals cost (each costs as much as WAVEFRONT_STEP pixel lanes' work)
    gap = max(1, m * WAVEFRONT_STEP // (m * lanes + WAVEFRONT_STEP))
    band = max(16, WAVEFRONT_BYTES // (2 * m * lanes))
    slow = np.flatnonzero(kinds >= 3)
    cuts = np.flatnonzero(np.diff(slow) > gap) + 1
    done = 0
    for first, last in zip(slow[np.r_[0, cuts]], slow[np.r_[cuts - 1, len(slow) - 1]]) if len(slow) else ():
        _unfilter_runs(data[done:first], kinds[done:first], step, out[done - 1] if done else None, out[done:first])
        for r in range(first, last + 1, band):
            e = min(r + band, last + 1)
            _unfilter_wavefront(data[r:e], kinds[r:e], step, out[r - 1] if r else None, out[r:e])
        done = last + 1
    _unfilter_runs(data[done:], kinds[done:], step, out[done - 1] if done else None, out[done:])
    return out


def _unfilter_runs(data: np.ndarray, kinds: np.ndarray, step: int, above: np.ndarray | None,
                   out: np.ndarray) -> None:
    """Undo rows of filters none, sub and up into `out`, a run of equal filters at a time (uint8 sums wrap as
    the filters do); `above`: the unfiltered row above the first (None: zeros)."""
    h = len(kinds)
    edges = np.r_[0, np.flatnonzero(kinds[1:] != kinds[:-1]) + 1, h] if h else []
    for i, j in zip(edges[:-1], edges[1:]):
        if kinds[i] == 0:
            out[i:j] = data[i:j]
        elif kinds[i] == 1:  # sub: a running sum along each byte lane of each row
            np.cumsum(data[i:j].reshape(j - i, -1, step), axis=1, dtype=np.uint8,
                      out=out[i:j].reshape(j - i, -1, step))
        else:  # up: the row above plus this one
            for r in range(i, j):
                if r or above is not None:
                    np.add(out[r - 1] if r else above, data[r], out=out[r])
                else:
                    out[r] = data[r]


def _diagonals(a: np.ndarray, count: int) -> np.ndarray:
    """A view of `a` (H, M) as (count, H): [d, r] is a[r, d - r], its anti-diagonals as rows. Only [d, r] with
    0 <= d - r < M are elements of `a` (the others alias other elements)."""
    s0, s1 = a.strides
    return np.lib.stride_tricks.as_strided(a, (count, a.shape[0]), (s1, s0 - s1), writeable=a.flags.writeable)


def _unfilter_wavefront(data: np.ndarray, kinds: np.ndarray, step: int, above: np.ndarray | None,
                        out: np.ndarray) -> None:
    """Undo rows of any filters into `out`, one anti-diagonal of pixels at a time: a pixel needs only its left,
    upper and upper-left neighbours, which lie on the two diagonals before it. A pixel's bytes, padded to 1, 2, 4
    or 8, are one machine word, so a diagonal is read and written as one strided 1-d slice; the last two are kept
    as int16, and the filters are branch-free integer operations on them (masks of -1 and 0): h + w numpy steps
    of about 25 operations each on a diagonal's pixels, instead of h * w Python ones. `above`: the unfiltered
    row above (None: zeros)."""
    h, n = data.shape
    m, lanes = n // step, 1 << (step - 1).bit_length()
    word, count = np.dtype(f"u{lanes}"), h + m - 1
    src = np.zeros((h, m, lanes), np.uint8)
    src[..., :step] = data.reshape(h, m, step)
    res = out.reshape(h, m, step) if lanes == step else np.empty((h, m, lanes), np.uint8)
    src_d, res_d = _diagonals(src.view(word)[..., 0], count), _diagonals(res.view(word)[..., 0], count)
    # diag[d % 3, r + 1] holds pixel (r, d - r) of diagonal d; diag[d % 3, 0] the row above's pixel (-1, d + 1)
    diag = np.zeros((3, h + 1, lanes), np.int16)
    top = np.zeros((count + 1, lanes), np.int16)
    if above is not None:
        top[:m, :step] = above.reshape(m, step)
        diag[2, 0] = top[0]
    t1, t2, t3, t4, t5, t6, pred = np.empty((7, h, lanes), np.int16)
    words = np.empty(h, word)
    got = words.view(np.uint8).reshape(h, lanes)
    present = [k for k in range(5) if (kinds == k).any()]
    masks = {k: np.repeat(-(kinds == k).astype(np.int16)[:, None], lanes, 1) for k in present}
    for d in range(count):
        r0, r1 = max(0, d - m + 1), min(h - 1, d) + 1
        rows, n_rows = slice(r0, r1), r1 - r0
        cur, prev, prev2 = diag[d % 3], diag[(d - 1) % 3], diag[(d - 2) % 3]
        left, up, corner = prev[r0 + 1:r1 + 1], prev[r0:r1], prev2[r0:r1]
        p, x = pred[rows], t5[rows]
        np.copyto(words[:n_rows], src_d[d, rows])
        np.copyto(x, got[:n_rows])
        if present == [4]:
            _paeth(left, up, corner, t1[rows], t2[rows], t3[rows], t4[rows], p)
        elif present == [3]:
            np.right_shift(np.add(left, up, out=p), 1, out=p)
        else:  # a mix: each predictor where its rows' mask is -1
            p[...] = 0
            q = t6[rows]
            for k in present:
                if k == 4:
                    _paeth(left, up, corner, t1[rows], t2[rows], t3[rows], t4[rows], q)
                elif k == 3:
                    np.right_shift(np.add(left, up, out=q), 1, out=q)
                if k:
                    np.bitwise_or(p, np.bitwise_and(q if k > 2 else up if k == 2 else left, masks[k][rows], out=q),
                                  out=p)
        np.add(x, p, out=x)
        new = np.bitwise_and(x, 255, out=cur[r0 + 1:r1 + 1])
        np.copyto(got[:n_rows], new, casting="unsafe")
        res_d[d, rows] = words[:n_rows]
        if above is not None:
            cur[0] = top[d + 1]
    if lanes != step:
        out.reshape(h, m, step)[...] = res[..., :step]


def _paeth(left, up, corner, t1, t2, t3, t4, out):
    """Paeth's predictor: of left, up and corner, the nearest to left + up - corner (ties: left, then up), in
    int16 without branches. t1 to t4: scratch of the same shape."""
    np.subtract(up, corner, out=t1)  # |t1| is the distance from left
    np.subtract(left, corner, out=t2)  # |t2| from up
    np.add(t1, t2, out=t3)  # |t3| from corner
    np.abs(t3, out=t3)
    np.abs(t2, out=t4)
    np.invert(t3, out=out)
    np.add(t4, out, out=out)
    np.right_shift(out, 15, out=out)  # -1 where up is as near as corner
    np.minimum(t4, t3, out=t4)
    np.abs(t1, out=t3)
    np.invert(t4, out=t4)
    np.add(t3, t4, out=t4)
    np.right_shift(t4, 15, out=t4)  # -1 where left is as near as both
    np.bitwise_and(t1, out, out=t1)  # up - corner where up is chosen over corner, else 0
    np.bitwise_xor(t1, t2, out=t2)
    np.bitwise_and(t2, t4, out=t2)
    np.bitwise_xor(t1, t2, out=t2)  # left - corner where left is chosen
    return np.add(corner, t2, out=out)
