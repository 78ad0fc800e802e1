"""PNG files with numpy and zlib alone (no OpenCV): 8- and 16-bit greyscale, RGB and RGBA, and palette images
when reading, for displacement maps (16-bit grey), normal maps (16-bit RGB) and painted line maps."""

from __future__ import annotations

import struct
import zlib

import numpy as np

from .errors import DetailMapError

SIGNATURE = b"\x89PNG\r\n\x1a\n"
CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}  # colour type -> samples per pixel


def encode(image: np.ndarray) -> bytes:
    """A PNG of `image`: (H, W) grey or (H, W, 3 | 4) RGB(A), uint8 or uint16."""
    a = np.asarray(image)
    if a.dtype not in (np.uint8, np.uint16) or a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] not in (3, 4)):
        raise DetailMapError(f"cannot write a PNG of {a.dtype} {a.shape}: need uint8/uint16 grey, RGB or RGBA")
    h, w = a.shape[:2]
    colour = 0 if a.ndim == 2 else {3: 2, 4: 6}[a.shape[2]]
    rows = a.astype(">u2" if a.dtype == np.uint16 else np.uint8).reshape(h, -1).view(np.uint8).reshape(h, -1)
    raw = np.concatenate([np.zeros((h, 1), np.uint8), rows], axis=1).tobytes()  # filter 0 on every row

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    header = struct.pack(">IIBBBBB", w, h, 8 * a.dtype.itemsize, colour, 0, 0, 0)
    return SIGNATURE + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b"")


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
        if colour not in CHANNELS or depth not in (1, 2, 4, 8, 16) or interlace:
            raise DetailMapError(f"{name}: this PNG kind (colour type {colour}, {depth}-bit"
                                 f"{', interlaced' if interlace else ''}) is not supported; save it as a plain "
                                 "8- or 16-bit PNG")
        raw = np.frombuffer(zlib.decompress(b"".join(idat)), np.uint8)
    except (struct.error, zlib.error, ValueError) as exc:
        raise DetailMapError(f"{name}: the PNG data is corrupt ({exc})") from None
    channels = CHANNELS[colour]
    bits = depth * channels
    stride, step = (w * bits + 7) // 8, max(1, bits // 8)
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
        if palette is None:
            raise DetailMapError(f"{name}: a palette PNG without its palette")
        index = pixels[..., 0]
        rgb = palette[np.minimum(index, len(palette) - 1)]
        if alpha is not None:
            a = np.full(len(palette), 255, np.uint8)
            a[:len(alpha)] = alpha[:len(palette)]
            return np.concatenate([rgb, a[index][..., None]], axis=-1)
        return rgb
    return pixels[..., 0] if channels == 1 else pixels


def _unfilter(rows: np.ndarray, step: int, name: str) -> np.ndarray:
    """Undo the per-row PNG filters (none, sub, up, average, Paeth); `step` = bytes per pixel."""
    h, n = rows.shape[0], rows.shape[1] - 1
    out = np.zeros((h, n), np.uint8)
    prev = np.zeros(n, np.int64)
    for r in range(h):
        kind, line = rows[r, 0], rows[r, 1:].astype(np.int64)
        if kind == 0:
            cur = line
        elif kind == 1:  # sub: a running sum along each byte lane
            pad = (-n) % step
            lanes = np.concatenate([line, np.zeros(pad, np.int64)]).reshape(-1, step)
            cur = (np.cumsum(lanes, axis=0) & 255).ravel()[:n]
        elif kind == 2:
            cur = (line + prev) & 255
        elif kind in (3, 4):  # average and Paeth depend on the byte to the left: one pass in plain Python
            cur_list, up_list, vals = [0] * n, prev.tolist(), line.tolist()
            for i in range(n):
                left = cur_list[i - step] if i >= step else 0
                up = up_list[i]
                if kind == 3:
                    pred = (left + up) >> 1
                else:
                    corner = up_list[i - step] if i >= step else 0
                    p = left + up - corner
                    pa, pb, pc = abs(p - left), abs(p - up), abs(p - corner)
                    pred = left if pa <= pb and pa <= pc else up if pb <= pc else corner
                cur_list[i] = (vals[i] + pred) & 255
            cur = np.array(cur_list, np.int64)
        else:
            raise DetailMapError(f"{name}: the PNG data is corrupt (unknown row filter {kind})")
        out[r] = cur
        prev = cur
    return out
