"""The triangles of a glTF file (.glb, or .gltf with its buffers beside it) as one mesh, compressed or quantised
files included: what the scan reads (EXT_meshopt_compression, through the `meshopt` package;
KHR_mesh_quantization's integer positions). Only geometry is read: materials and textures (a KTX2/Basis
texture, say) are ignored. `python -m semm_model.io.gltf_mesh IN OUT` writes a plain .glb Blender imports.

A file is hostile until checked: it is read only when regular (never /dev/zero or a pipe) and within its own
lengths; a buffer URI resolves only inside the file's folder (never /etc/passwd, /proc or a device); every
count is bounded by the bytes behind it before memory is taken; a node hierarchy with a cycle is refused.
Anything malformed is one `GltfError` sentence. Plain Python (numpy; `meshopt` for compressed files). The node
hierarchy's transforms are applied, so a quantised file's positions come out in its own units.
"""

from __future__ import annotations

import base64
import json
import struct
from contextlib import contextmanager
from pathlib import Path
from urllib.parse import unquote

import numpy as np

from ..errors import InputError, SEMMError
from .files import inside, read_regular
from .map_files import atomic_write
from ..input_checks import checked

MESHOPT = ("EXT_meshopt_compression", "KHR_meshopt_compression")
COMPONENTS = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}
NORMALISED = {np.int8: 127.0, np.uint8: 255.0, np.int16: 32767.0, np.uint16: 65535.0}
MAX_FILE_BYTES = (1 << 32) - 1  # a .glb's header gives its length as 32 bits; a .gltf's JSON is smaller still
MAX_VIEW_BYTES = 1 << 30  # one decoded meshopt view: a 10M-vertex head's positions take 80 MB
MAX_DECODED_BYTES = 1 << 32  # all decoded meshopt views of a file (52 ARKit shape keys of a 1M-vertex head: 0.6 GB)
MESHOPT_RATIO = 2048  # meshopt's codecs shrink constant data about 1000 times at most (format 1), never more
MAX_IMAGE_BYTES = 1 << 28  # one texture image file beside a .gltf (an 8K PNG is about 100 MB)
MAX_VERTICES = 1 << 25  # all instances of all meshes together: three 10M-vertex scans (800 MB as float64)


class GltfError(SEMMError):
    """A .glb file this reader cannot take apart; the message says what to do."""


def extensions(path: str | Path) -> set[str]:
    """The extensions a .glb or .gltf file declares (used or required); empty for a file that does not read,
    so the reader that loads it can say what is wrong."""
    try:
        doc = read_document(path)[0]
        return {e for key in ("extensionsUsed", "extensionsRequired") for e in _list(doc, key, path)
                if isinstance(e, str)}
    except GltfError:
        return set()


def read_document(path: str | Path) -> tuple[dict, bytes]:
    """A .glb's JSON and binary chunk (`read_glb`), or a .gltf's JSON and b"" (its buffers are files or data)."""
    if Path(path).suffix.lower() == ".glb":
        return read_glb(path)
    return _json(read_regular(path, MAX_FILE_BYTES, GltfError, "glTF file"), path), b""


def read_glb(path: str | Path) -> tuple[dict, bytes]:
    """A .glb file's JSON and its binary chunk (b"" when it has none), every length checked against the file."""
    data = memoryview(read_regular(path, MAX_FILE_BYTES, GltfError, "glTF binary (.glb)"))
    if data[:4] != b"glTF" or len(data) < 20:
        raise GltfError(f"{path}: not a glTF binary (.glb) file")
    version, total, length, kind = struct.unpack("<III4s", data[4:20])
    if version != 2:
        raise GltfError(f"{path}: a glTF {version} binary; this reader reads glTF 2.0, so re-export it as 2.0")
    if kind != b"JSON" or total > len(data) or length > total - 20:
        raise GltfError(f"{path}: a truncated or corrupt .glb file (its chunk lengths pass its "
                        f"{len(data)} bytes, or its first chunk is not JSON)")
    doc, binary, at = _json(data[20:20 + length], path), b"", 20 + length
    if total >= at + 8:
        size, kind = struct.unpack("<I4s", data[at:at + 8])
        if kind == b"BIN\x00":
            if size > total - at - 8:
                raise GltfError(f"{path}: a truncated .glb file (its binary chunk passes its end)")
            binary = data[at + 8:at + 8 + size]
    return doc, binary


def _json(text, path) -> dict:
    """A glTF file's JSON object; one sentence for text that is not JSON, nests without end, or is no object."""
    try:
        doc = json.loads(bytes(text))
    except (ValueError, RecursionError) as exc:  # UnicodeDecodeError is a ValueError
        raise GltfError(f"{path}: its JSON does not read ({type(exc).__name__}), so it is a corrupt glTF "
                        "file") from None
    if not isinstance(doc, dict):
        raise GltfError(f"{path}: its JSON is a {type(doc).__name__}, not the object a glTF file holds")
    return doc


@contextmanager
def _guard(path, advice: str = "export the mesh as OBJ or PLY"):
    """Whatever a malformed file trips inside (a list where a dict belongs, a number out of range) as GltfError."""
    try:
        yield
    except GltfError:
        raise
    except InputError as exc:
        raise GltfError(f"{path}: a corrupt glTF file ({exc}); {advice}") from None
    except (KeyError, IndexError, TypeError, ValueError, AttributeError, RecursionError, OverflowError) as exc:
        raise GltfError(f"{path}: a corrupt or unusual glTF file ({type(exc).__name__}: {exc}); {advice}") from None


def _list(spec: dict, key: str, path, kind=list):
    """`spec[key]` (empty when absent), refused unless a `kind` (list, or dict for `extensions`)."""
    value = spec.get(key, kind())
    if not isinstance(value, kind):
        raise GltfError(f"{path}: its `{key}` is a {type(value).__name__}, not a {kind.__name__} (a corrupt file)")
    return value


def _int(spec: dict, key: str, what: str, default=None, lo: int = 0, hi: int = MAX_FILE_BYTES) -> int:
    """A whole number of the file in [lo, hi] (`input_checks.checked`: its InputError becomes GltfError)."""
    return checked(spec.get(key, default), f"{what}'s {key}", lo, hi, integer=True)


def triangles(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Every triangle primitive of the default scene, in world space: vertices (V, 3) float64, faces (F, 3)."""
    doc, binary = read_document(path)
    with _guard(path):
        return _triangles(doc, _Reader(doc, binary, Path(path)), path)


def _triangles(doc: dict, reader: "_Reader", path) -> tuple[np.ndarray, np.ndarray]:
    vertices, faces, offset, corners = [], [], 0, 0
    for matrix, mesh in reader.instances():
        for primitive in _list(reader.item("meshes", mesh), "primitives", path):
            attributes = _list(primitive, "attributes", path, dict)
            if primitive.get("mode", 4) != 4 or "POSITION" not in attributes:
                continue  # points and lines carry no surface
            v = reader.accessor(attributes["POSITION"])[:, :3].astype(np.float64)
            f = reader.accessor(primitive["indices"]) if "indices" in primitive else np.arange(len(v))
            offset, corners = offset + len(v), corners + f.size
            if max(offset, corners // 3) > MAX_VERTICES:
                raise GltfError(f"{path}: its scene holds more than {MAX_VERTICES} vertices or triangles (a node "
                                "hierarchy instancing one mesh over and over?); export the head alone as OBJ or PLY")
            f = f.reshape(-1, 3).astype(np.int64)
            if f.size and (f.min() < 0 or f.max() >= len(v)):
                raise GltfError(f"{path}: a primitive's indices point past its vertices (a corrupt file)")
            vertices.append(v @ matrix[:3, :3].T + matrix[:3, 3])
            faces.append(f + offset - len(v))
    if not faces:
        raise GltfError(f"{path} holds no triangle mesh")
    return np.concatenate(vertices), np.concatenate(faces)


class _Reader:
    """Buffer views and accessors of one file, decompressed as they are first read; every index, length and
    reference checked before it is followed."""

    def __init__(self, doc: dict, binary: bytes, path: Path):
        self.doc, self.binary, self.path = doc, binary, path
        self._buffers: dict[int, bytes] = {}
        self._views: dict[int, bytes] = {}
        self._claimed: int | None = None

    def index(self, key: str, index) -> int:
        """`index` as a whole number that names one of `doc[key]` (a bool, -1 or 1.5 names none)."""
        items = _list(self.doc, key, self.path)
        if not items:
            raise GltfError(f"{self.path}: it refers to {key} {index!r} but has none (a corrupt file)")
        return checked(index, f"a {key} index", 0, len(items) - 1, integer=True)

    def item(self, key: str, index) -> dict:
        """`doc[key][index]`, an object, with the index checked."""
        spec = self.doc[key][self.index(key, index)]
        if not isinstance(spec, dict):
            raise GltfError(f"{self.path}: {key} {index} is a {type(spec).__name__}, not an object (a corrupt file)")
        return spec

    def instances(self):
        """(world matrix, mesh index) of every node with a mesh in the default scene; a node met twice (its
        own child, a cycle) is refused, as the glTF spec's disjoint trees forbid it, before it is queued, so
        the queue never outgrows the node list."""
        nodes = _list(self.doc, "nodes", self.path)
        if _list(self.doc, "scenes", self.path):
            roots = _list(self.item("scenes", self.doc.get("scene", 0)), "nodes", self.path)
        else:  # no scene: every node that is no other node's child
            children = {c for i in range(len(nodes)) for c in _list(self.item("nodes", i), "children", self.path)
                        if isinstance(c, int)}
            roots = [i for i in range(len(nodes)) if i not in children]
        stack, seen = [], set()

        def queue(index, parent):
            index = self.index("nodes", index)
            if index in seen:
                raise GltfError(f"{self.path}: node {index} is reached twice (a node that is its own child, or a "
                                "cycle in `children`), so it is a corrupt file; re-export it")
            seen.add(index)
            stack.append((self.item("nodes", index), parent))

        for root in roots:
            queue(root, np.eye(4))
        while stack:
            node, parent = stack.pop()
            world = parent @ _local(node)
            if "mesh" in node:
                yield world, node["mesh"]
            for child in _list(node, "children", self.path):
                queue(child, world)

    def buffer(self, index) -> bytes:
        """A buffer's bytes: the .glb's own chunk, a `data:` URI or a file beside the glTF file, never more
        than its byteLength; a URI reaching outside the file's folder (or to /proc, /dev) is refused."""
        if index not in self._buffers:
            spec = self.item("buffers", index)
            uri = spec.get("uri")
            if uri is None:
                default = len(self.binary) if index == 0 else 0
                data = (self.binary if index == 0 else b"")[:_int(spec, "byteLength", f"buffer {index}", default)]
            elif not isinstance(uri, str):
                raise GltfError(f"{self.path}: buffer {index}'s uri is {uri!r}, not a string (a corrupt file)")
            elif uri.startswith("data:"):
                length = _int(spec, "byteLength", f"buffer {index}")
                data = base64.b64decode(uri.partition(",")[2][:-(-length // 3) * 4])[:length]  # its length at most
            else:
                length = _int(spec, "byteLength", f"buffer {index}")
                target = inside(self.path.parent, unquote(uri))
                if target is None:
                    raise GltfError(f"{self.path}: buffer {index}'s uri {uri!r} points outside the file's own "
                                    "folder; keep its buffers beside it (or inside the .glb)")
                data = read_regular(target, length, GltfError, "glTF buffer", whole=False)
            self._buffers[index] = data
        return self._buffers[index]

    def _slice(self, spec: dict, what: str) -> bytes:
        """The bytes a buffer view (or its meshopt extension) names, refused when they pass the buffer's end."""
        data = self.buffer(spec.get("buffer"))
        start, length = _int(spec, "byteOffset", what, 0), _int(spec, "byteLength", what)
        if start + length > len(data):
            raise GltfError(f"{self.path}: {what} reaches past the end of its buffer (a corrupt or truncated file)")
        return data[start:start + length]

    def view(self, index) -> bytes:
        if index not in self._views:
            spec = self.item("bufferViews", index)
            compressed = _meshopt(spec, self.path)
            if compressed is None:
                self._views[index] = self._slice(spec, f"buffer view {index}")
            else:
                self._views[index] = self._decompress(compressed, index)
        return self._views[index]

    def _decompress(self, spec: dict, index: int) -> bytes:
        """A meshopt view decoded, its claimed size (count x byteStride) bounded by its compressed size and
        MAX_VIEW_BYTES before any memory is taken: a few kB may not claim gigabytes."""
        try:
            import meshopt
        except ImportError:
            raise GltfError(f"{self.path.name} uses meshopt compression; install the decoder with "
                            "`pip install meshopt`") from None
        what = f"buffer view {index}'s meshopt data"
        source = self._slice(spec, what)
        count, stride = _int(spec, "count", what), _int(spec, "byteStride", what, lo=1, hi=256)
        filter_, mode = spec.get("filter", "NONE"), spec.get("mode")
        if count * stride > min(MAX_VIEW_BYTES, MESHOPT_RATIO * len(source) + 1024):
            raise GltfError(f"{self.path}: {what} claims {count} x {stride} bytes from {len(source)}, more than "
                            "meshopt can hold (a corrupt file)")
        if self._claimed is None:  # views may share one compressed range: all their claims, before any decodes
            views = [_meshopt(v, self.path) for v in _list(self.doc, "bufferViews", self.path) if isinstance(v, dict)]
            self._claimed = sum(_int(v, "count", what) * _int(v, "byteStride", what, 1) for v in views if v)
        if self._claimed > MAX_DECODED_BYTES:
            raise GltfError(f"{self.path}: its meshopt views claim {self._claimed} bytes together, more than "
                            f"{MAX_DECODED_BYTES >> 30} GB (a corrupt file, or far more than a head); export the "
                            "head alone")
        if mode not in ("ATTRIBUTES", "TRIANGLES", "INDICES") or not isinstance(filter_, str):
            raise GltfError(f"{self.path}: {what} has the mode {mode!r} and filter {filter_!r}, which meshopt "
                            "does not define (a corrupt file)")
        try:
            rows = meshopt.decode_gltf_buffer(bytes(source), count, stride, mode,
                                              None if filter_ == "NONE" else filter_)
        except (ValueError, RuntimeError, MemoryError) as exc:
            raise GltfError(f"{self.path.name}: its meshopt data does not decode ({exc})") from None
        return np.ascontiguousarray(rows).tobytes()

    def accessor(self, index) -> np.ndarray:
        """An accessor as an (count, width) array; normalised integers as floats (KHR_mesh_quantization)."""
        spec = self.item("accessors", index)
        if "sparse" in spec:
            raise GltfError(f"{self.path.name} uses sparse accessors, which the scan reader does not read; "
                            "export the mesh as OBJ or PLY")
        if spec.get("componentType") not in COMPONENTS or spec.get("type") not in WIDTH:
            raise GltfError(f"{self.path}: accessor {index} has the component type {spec.get('componentType')!r} "
                            f"and type {spec.get('type')!r}, which glTF does not define (a corrupt file)")
        dtype = np.dtype(COMPONENTS[spec["componentType"]]).newbyteorder("<")
        width, count = WIDTH[spec["type"]], _int(spec, "count", f"accessor {index}", hi=2 ** 53)
        if count * width > 3 * MAX_VERTICES:  # before reading: a 1-byte stride makes 32 bytes of each byte
            raise GltfError(f"{self.path}: accessor {index} holds {count} x {width} values, more than "
                            f"{MAX_VERTICES} vertices' worth; export the head alone as OBJ or PLY")
        view = self.item("bufferViews", spec.get("bufferView"))
        data = self.view(spec["bufferView"])
        compressed = _meshopt(view, self.path) or {}
        stride = _int(view, "byteStride", f"buffer view {spec['bufferView']}", compressed.get("byteStride"), lo=1,
                      hi=256) if "byteStride" in view or compressed else dtype.itemsize * width
        start = _int(spec, "byteOffset", f"accessor {index}", 0)
        if count and start + stride * (count - 1) + dtype.itemsize * width > len(data):
            raise GltfError(f"{self.path.name}: accessor {index} reaches past its data (a corrupt file)")
        rows = np.ndarray((count, width), dtype, data, start if count else 0, (stride, dtype.itemsize))
        if spec.get("normalized"):
            scale = NORMALISED[dtype.type]
            return np.maximum(rows.astype(np.float64) / scale, -1.0)
        return rows.astype(np.float64 if dtype.kind == "f" else np.int64)


def _meshopt(view: dict, path) -> dict | None:
    """A buffer view's meshopt compression (either extension's name), or None."""
    found = next((e for name, e in _list(view, "extensions", path, dict).items() if name in MESHOPT), None)
    if found is not None and not isinstance(found, dict):
        raise GltfError(f"{path}: a buffer view's meshopt extension is a {type(found).__name__}, not an object")
    return found


def _local(node: dict) -> np.ndarray:
    """A node's matrix, or its translation, rotation (x, y, z, w) and scale."""
    if "matrix" in node:
        return np.asarray(node["matrix"], np.float64).reshape(4, 4).T  # glTF stores columns
    x, y, z, w = np.asarray(node.get("rotation", (0.0, 0.0, 0.0, 1.0)), np.float64).reshape(4)
    rotation = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                         [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                         [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    m = np.eye(4)
    m[:3, :3] = rotation * np.asarray(node.get("scale", (1.0, 1.0, 1.0)), np.float64).reshape(3)
    m[:3, 3] = np.asarray(node.get("translation", (0.0, 0.0, 0.0)), np.float64).reshape(3)
    return m


def decompress(source: str | Path, target: str | Path) -> tuple[Path, list[str]]:
    """`source` as a .glb that tools reading neither meshopt nor KTX2/Basis textures take (Blender's glTF
    importer): every buffer view decoded into one plain buffer, Basis textures dropped (their images too, and
    any texture left with no image, with the material slots using it: else the skin renders magenta), image
    files beside the source embedded (the .glb written elsewhere could not find them; one outside its folder
    is no image); everything else (morph targets, skins, quantised attributes, which Blender reads) kept as it
    is. Returns the file written (atomically; a symlink there is replaced, never written through) and what was
    dropped."""
    doc, binary = read_document(source)
    blob = bytearray()
    with _guard(source, "re-export it"):
        reader = _Reader(doc, binary, Path(source))
        for i, spec in enumerate(_list(doc, "bufferViews", source)):
            data = reader.view(i)
            blob += b"\0" * (-len(blob) % 4)
            extensions = {k: v for k, v in _list(spec, "extensions", source, dict).items() if k not in MESHOPT}
            spec.update(buffer=0, byteOffset=len(blob), byteLength=len(data))
            spec.pop("extensions", None)
            if extensions:
                spec["extensions"] = extensions
            blob += data
        embedded: dict[int, tuple[bytes, str | None]] = {}

        def fetch(image: dict) -> bool:  # an image's URI: a data: URI, or a file beside the source to embed
            uri = image.get("uri")
            if not isinstance(uri, str) or uri.startswith("data:"):
                return isinstance(uri, str)
            if id(image) not in embedded:
                found, data = inside(Path(source).parent, unquote(uri)), b""
                try:
                    data = read_regular(found, MAX_IMAGE_BYTES, GltfError, "texture image") if found else b""
                except GltfError:  # missing, a device, or past any texture's size: no image
                    pass
                embedded[id(image)] = data, _mime(data)
            return embedded[id(image)][1] is not None

        dropped = _drop_textures(doc, source, fetch)
        views = doc.setdefault("bufferViews", [])
        for image in _list(doc, "images", source):
            if id(image) in embedded:
                data, mime = embedded[id(image)]
                blob += b"\0" * (-len(blob) % 4)
                image.pop("uri")
                image.update(bufferView=len(views), mimeType=mime)
                views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(data)})
                blob += data
        if not views:
            doc.pop("bufferViews")
        doc["buffers"] = [{"byteLength": len(blob)}]
        for key in ("extensionsUsed", "extensionsRequired"):
            kept = [e for e in _list(doc, key, source) if e not in (*MESHOPT, "KHR_texture_basisu")]
            doc.pop(key, None)
            if kept:
                doc[key] = kept
        text = json.dumps(doc, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    blob += b"\0" * (-len(blob) % 4)
    target = Path(target)
    atomic_write(target, b"glTF" + struct.pack("<II", 2, 28 + len(text) + len(blob)) + struct.pack("<I", len(text))
                 + b"JSON" + text + struct.pack("<I", len(blob)) + b"BIN\0" + bytes(blob))
    return target, dropped


def _mime(data: bytes) -> str | None:
    """An image file's MIME type from its first bytes, for the formats Blender's glTF importer reads, or None."""
    if data.startswith(b"\x89PNG\r\n\x1a\n"):
        return "image/png"
    if data.startswith(b"\xff\xd8\xff"):
        return "image/jpeg"
    return "image/webp" if data[:4] == b"RIFF" and data[8:12] == b"WEBP" else None


def _drop_textures(doc: dict, path, fetch) -> list[str]:
    """Textures lose their KHR_texture_basisu source (one with a PNG or JPEG fallback keeps that); a texture
    left with no image (none named, or one with no data in the file, nor a URI that `fetch(image)` reads)
    goes, and so do the material slots naming it and images no texture uses any more. Returns what went, as
    phrases."""
    textures, images = _list(doc, "textures", path), _list(doc, "images", path)
    views = len(_list(doc, "bufferViews", path))

    def index(value, n: int) -> bool:
        return isinstance(value, int) and not isinstance(value, bool) and 0 <= value < n

    def sources(texture):  # the objects holding a texture's image indices: itself, its extensions (webp, ...)
        return [s for s in (texture, *_list(texture, "extensions", path, dict).values())
                if isinstance(s, dict) and "source" in s]

    def readable(image):
        return index(image, len(images)) and isinstance(images[image], dict) and (
            index(images[image].get("bufferView"), views) if "bufferView" in images[image] else fetch(images[image]))

    for texture in textures:
        if not isinstance(texture, dict):
            raise GltfError(f"{path}: a texture is a {type(texture).__name__}, not an object (a corrupt file)")
        _list(texture, "extensions", path, dict).pop("KHR_texture_basisu", None)
        if not texture.get("extensions", True):
            texture.pop("extensions")
    kept = [i for i, t in enumerate(textures) if sources(t) and all(readable(s["source"]) for s in sources(t))]
    renumber = {old: new for new, old in enumerate(kept)}
    slots = []

    def retarget(value, where):  # every `...Texture` slot of a material (extensions' ones too)
        for key, slot in list(value.items()) if isinstance(value, dict) else enumerate(value):
            if isinstance(key, str) and key.endswith("Texture") and isinstance(slot, dict) and "index" in slot:
                if slot["index"] in renumber and not isinstance(slot["index"], bool):
                    slot["index"] = renumber[slot["index"]]
                else:
                    del value[key]
                    slots.append(f"{where} {key}")
            elif isinstance(slot, (dict, list)):
                retarget(slot, where)

    for m, material in enumerate(_list(doc, "materials", path)):
        retarget(material, f"material {m}")
    gone = [i for i in range(len(textures)) if i not in renumber]
    textures[:] = [textures[i] for i in kept]
    used = sorted({s["source"] for t in textures for s in sources(t)})
    image_renumber = {old: new for new, old in enumerate(used)}
    unused = len(images) - len(used)
    if "images" in doc:
        doc["images"] = [images[i] for i in used]
    for texture in textures:
        for s in sources(texture):
            s["source"] = image_renumber[s["source"]]
    if not textures:
        doc.pop("textures", None)
    return ([f"{len(gone)} texture(s) with no image Blender reads ({', '.join(map(str, gone))})"] if gone else []) \
        + ([f"their use in {', '.join(slots)}"] if slots else []) + ([f"{unused} image(s) no texture uses"] if unused
                                                                      else [])


def main(argv=None) -> int:
    import argparse
    import sys
    p = argparse.ArgumentParser(prog="python -m semm_model.io.gltf_mesh", description=decompress.__doc__)
    p.add_argument("source", help="a .glb, e.g. meshopt-compressed with KTX2 textures (gltfpack's output)")
    p.add_argument("target", help="the plain .glb to write (Blender's File > Import > glTF reads it)")
    args = p.parse_args(argv)
    try:
        path, dropped = decompress(args.source, args.target)
    except (SEMMError, OSError) as exc:
        print(f"gltf_mesh: {exc}", file=sys.stderr)
        return 1
    if dropped:  # one line: a texture left with no image would render magenta in Blender
        print(f"gltf_mesh: dropped {'; '.join(dropped)}", file=sys.stderr)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
