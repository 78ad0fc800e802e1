"""The triangles of a glTF binary (.glb) as one mesh, compressed or quantised files included: what the scan
reads when trimesh cannot (EXT_meshopt_compression, through the `meshopt` package; KHR_mesh_quantization's
integer positions). Only geometry is read: materials and textures (a KTX2/Basis texture, say) are ignored.

Plain Python (numpy; `meshopt` for compressed files). The node hierarchy's transforms are applied, so a
quantised file's positions come out in its own units.
"""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path

import numpy as np

from .errors import SEMMError

MESHOPT = ("EXT_meshopt_compression", "KHR_meshopt_compression")
COMPONENTS = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}
NORMALISED = {np.int8: 127.0, np.uint8: 255.0, np.int16: 32767.0, np.uint16: 65535.0}


class GltfError(SEMMError):
    """A .glb file this reader cannot take apart; the message says what to do."""


def extensions(path: str | Path) -> set[str]:
    """The extensions a .glb or .gltf file declares (used or required); empty for a file whose JSON does not
    read, so the reader that loads it can say what is wrong."""
    try:
        doc = read_glb(path)[0] if Path(path).suffix.lower() == ".glb" else json.loads(Path(path).read_bytes())
        return set(doc.get("extensionsUsed", [])) | set(doc.get("extensionsRequired", []))
    except (GltfError, ValueError, AttributeError, TypeError):
        return set()


def needs_this_reader(used: set[str]) -> bool:
    """Whether a file declaring `used` needs this reader (trimesh cannot read it): meshopt or quantisation."""
    return bool(used & {*MESHOPT, "KHR_mesh_quantization"})


def read_glb(path: str | Path) -> tuple[dict, bytes]:
    """A .glb file's JSON and its binary chunk (b"" when it has none)."""
    data = Path(path).read_bytes()
    if data[:4] != b"glTF" or len(data) < 20:
        raise GltfError(f"{path}: not a glTF binary (.glb) file")
    try:
        length, kind = struct.unpack("<I4s", data[12:20])
        if kind != b"JSON":
            raise ValueError("its first chunk is not JSON")
        doc = json.loads(data[20:20 + length])
        binary = b""
        at = 20 + length
        if len(data) >= at + 8:
            size, kind = struct.unpack("<I4s", data[at:at + 8])
            if kind == b"BIN\x00":
                binary = data[at + 8:at + 8 + size]
    except (ValueError, struct.error) as exc:
        raise GltfError(f"{path}: a corrupt .glb file ({exc})") from None
    return doc, binary


def triangles(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Every triangle primitive of the default scene, in world space: vertices (V, 3) float64, faces (F, 3)."""
    doc, binary = read_glb(path)
    try:
        return _triangles(doc, _Reader(doc, binary, Path(path)), path)
    except (KeyError, IndexError, TypeError, ValueError, OSError) as exc:
        raise GltfError(f"{path}: a corrupt or unusual glTF file ({type(exc).__name__}: {exc}); export the mesh "
                        "as OBJ or PLY") from None


def _triangles(doc: dict, reader: "_Reader", path) -> tuple[np.ndarray, np.ndarray]:
    vertices, faces, offset = [], [], 0
    for matrix, mesh in reader.instances():
        for primitive in doc["meshes"][mesh].get("primitives", []):
            if primitive.get("mode", 4) != 4 or "POSITION" not in primitive.get("attributes", {}):
                continue  # points and lines carry no surface
            v = reader.accessor(primitive["attributes"]["POSITION"])[:, :3].astype(np.float64)
            v = v @ matrix[:3, :3].T + matrix[:3, 3]
            f = (reader.accessor(primitive["indices"]).reshape(-1, 3) if "indices" in primitive
                 else np.arange(len(v)).reshape(-1, 3)).astype(np.int64)
            if f.size and (f.min() < 0 or f.max() >= len(v)):
                raise GltfError(f"{path}: a primitive's indices point past its vertices (a corrupt file)")
            vertices.append(v)
            faces.append(f + offset)
            offset += len(v)
    if not faces:
        raise GltfError(f"{path} holds no triangle mesh")
    return np.concatenate(vertices), np.concatenate(faces)


class _Reader:
    """Buffer views and accessors of one file, decompressed as they are first read."""

    def __init__(self, doc: dict, binary: bytes, path: Path):
        self.doc, self.binary, self.path = doc, binary, path
        self._buffers: dict[int, bytes] = {}
        self._views: dict[int, bytes] = {}

    def instances(self):
        """(world matrix, mesh index) of every node with a mesh in the default scene."""
        nodes = self.doc.get("nodes", [])
        scenes = self.doc.get("scenes", [])
        roots = (scenes[self.doc.get("scene", 0)].get("nodes", []) if scenes else range(len(nodes)))
        stack = [(n, np.eye(4)) for n in roots]
        while stack:
            index, parent = stack.pop()
            node = nodes[index]
            world = parent @ _local(node)
            if "mesh" in node:
                yield world, node["mesh"]
            stack.extend((child, world) for child in node.get("children", []))

    def buffer(self, index: int) -> bytes:
        if index not in self._buffers:
            spec = self.doc["buffers"][index]
            uri = spec.get("uri")
            if uri is None:
                data = self.binary if index == 0 else b""
            elif uri.startswith("data:"):
                data = base64.b64decode(uri.split(",", 1)[1])
            else:
                data = (self.path.parent / uri).read_bytes()
            self._buffers[index] = data
        return self._buffers[index]

    def view(self, index: int) -> bytes:
        if index not in self._views:
            spec = self.doc["bufferViews"][index]
            compressed = _meshopt(spec)
            if compressed is None:
                data = self.buffer(spec["buffer"])
                start = spec.get("byteOffset", 0)
                self._views[index] = data[start:start + spec["byteLength"]]
            else:
                self._views[index] = self._decompress(compressed)
        return self._views[index]

    def _decompress(self, spec: dict) -> bytes:
        try:
            import meshopt
        except ImportError:
            raise GltfError(f"{self.path.name} uses meshopt compression; install the decoder with "
                            "`pip install meshopt`") from None
        data = self.buffer(spec["buffer"])
        start = spec.get("byteOffset", 0)
        source = data[start:start + spec["byteLength"]]
        filter_ = spec.get("filter", "NONE")
        try:
            rows = meshopt.decode_gltf_buffer(source, spec["count"], spec["byteStride"], spec["mode"],
                                              None if filter_ == "NONE" else filter_)
        except (ValueError, RuntimeError) as exc:
            raise GltfError(f"{self.path.name}: its meshopt data does not decode ({exc})") from None
        return np.ascontiguousarray(rows).tobytes()

    def accessor(self, index: int) -> np.ndarray:
        """An accessor as an (count, width) array; normalised integers as floats (KHR_mesh_quantization)."""
        spec = self.doc["accessors"][index]
        if "sparse" in spec:
            raise GltfError(f"{self.path.name} uses sparse accessors, which the scan reader does not read; "
                            "export the mesh as OBJ or PLY")
        dtype = np.dtype(COMPONENTS[spec["componentType"]]).newbyteorder("<")
        width, count = WIDTH[spec["type"]], spec["count"]
        view = self.doc["bufferViews"][spec["bufferView"]]
        data = self.view(spec["bufferView"])
        stride = view.get("byteStride") or (_meshopt(view) or {}).get("byteStride") or dtype.itemsize * width
        start = spec.get("byteOffset", 0)
        if start + stride * (count - 1) + dtype.itemsize * width > len(data):
            raise GltfError(f"{self.path.name}: accessor {index} reaches past its data (a corrupt file)")
        rows = np.ndarray((count, width), dtype, data, start, (stride, dtype.itemsize))
        if spec.get("normalized"):
            scale = NORMALISED[dtype.type]
            return np.maximum(rows.astype(np.float64) / scale, -1.0)
        return rows.astype(np.float64 if dtype.kind == "f" else np.int64)


def _meshopt(view: dict) -> dict | None:
    """A buffer view's meshopt compression (either extension's name), or None."""
    return next((view["extensions"][e] for e in MESHOPT if e in view.get("extensions", {})), None)


def _local(node: dict) -> np.ndarray:
    """A node's matrix, or its translation, rotation (x, y, z, w) and scale."""
    if "matrix" in node:
        return np.asarray(node["matrix"], np.float64).reshape(4, 4).T  # glTF stores columns
    x, y, z, w = node.get("rotation", (0.0, 0.0, 0.0, 1.0))
    rotation = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                         [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                         [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    m = np.eye(4)
    m[:3, :3] = rotation * np.asarray(node.get("scale", (1.0, 1.0, 1.0)))
    m[:3, 3] = node.get("translation", (0.0, 0.0, 0.0))
    return m


def decompress(source: str | Path, target: str | Path) -> Path:
    """`source` as a .glb that tools reading neither meshopt nor KTX2/Basis textures take (Blender's glTF
    importer): every buffer view decoded into one plain buffer, Basis textures dropped (their images too);
    everything else (morph targets, skins, quantised attributes, which Blender reads) kept as it is."""
    doc, binary = read_glb(source)
    reader = _Reader(doc, binary, Path(source))
    blob = bytearray()
    try:
        for i, spec in enumerate(doc.get("bufferViews", [])):
            data = reader.view(i)
            blob += b"\0" * (-len(blob) % 4)
            extensions = {k: v for k, v in spec.get("extensions", {}).items() if k not in MESHOPT}
            spec.update(buffer=0, byteOffset=len(blob), byteLength=len(data))
            spec.pop("extensions", None)
            if extensions:
                spec["extensions"] = extensions
            blob += data
        _drop_basis_textures(doc)
    except (KeyError, IndexError, TypeError, ValueError, OSError) as exc:
        raise GltfError(f"{source}: a corrupt or unusual glTF file ({type(exc).__name__}: {exc})") from None
    doc["buffers"] = [{"byteLength": len(blob)}]
    for key in ("extensionsUsed", "extensionsRequired"):
        kept = [e for e in doc.get(key, []) if e not in (*MESHOPT, "KHR_texture_basisu")]
        doc.pop(key, None)
        if kept:
            doc[key] = kept
    text = json.dumps(doc, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    blob += b"\0" * (-len(blob) % 4)
    target = Path(target)
    target.write_bytes(b"glTF" + struct.pack("<II", 2, 28 + len(text) + len(blob)) + struct.pack("<I", len(text))
                       + b"JSON" + text + struct.pack("<I", len(blob)) + b"BIN\0" + bytes(blob))
    return target


def _drop_basis_textures(doc: dict) -> None:
    """Textures lose their KHR_texture_basisu source (one with a PNG or JPEG fallback keeps that), and images
    no texture uses any more go."""
    for texture in doc.get("textures", []):
        texture.get("extensions", {}).pop("KHR_texture_basisu", None)
        if not texture.get("extensions"):
            texture.pop("extensions", None)
    used = sorted({t["source"] for t in doc.get("textures", []) if "source" in t})
    renumber = {old: new for new, old in enumerate(used)}
    if "images" in doc:
        doc["images"] = [doc["images"][i] for i in used]
    for texture in doc.get("textures", []):
        if "source" in texture:
            texture["source"] = renumber[texture["source"]]


def main(argv=None) -> int:
    import argparse
    import sys
    p = argparse.ArgumentParser(prog="python -m semm_model.gltf_mesh", description=decompress.__doc__)
    p.add_argument("source", help="a .glb, e.g. meshopt-compressed with KTX2 textures (gltfpack's output)")
    p.add_argument("target", help="the plain .glb to write (Blender's File > Import > glTF reads it)")
    args = p.parse_args(argv)
    try:
        path = decompress(args.source, args.target)
    except (SEMMError, OSError) as exc:
        print(f"gltf_mesh: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
