"""Hostile glTF files (issue 30): buffer URIs that reach /etc/passwd, /proc or a device, an output path that is a
symlink, node cycles, /dev/zero, meshopt views that claim gigabytes, malformed JSON, textures with no image.
Each is refused in one sentence (or handled) by `semm_model.io.gltf_mesh`, its command line and the scan, within
a capped address space where a blow-up is the failure."""

import json
import os
import re
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from semm_model.face.canonical_frame import LandmarkError
from semm_model.face.landmark_files import read_landmark_file
from semm_model.io.gltf_mesh import GltfError, decompress, triangles

REPO = Path(__file__).resolve().parents[2]
CLAIMS = "more than meshopt can hold|count must be between"
CAP = 1 << 30  # the address space a capped child gets: the blow-ups took 6 to 8 GB
TETRAHEDRON = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)
FACES = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], np.uint16)


def glb_bytes(doc: dict, binary: bytes = b"") -> bytes:
    """A glTF binary from its JSON and its binary chunk."""
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    binary += b"\0" * (-len(binary) % 4)
    return (b"glTF" + struct.pack("<II", 2, 28 + len(text) + len(binary)) + struct.pack("<I", len(text)) + b"JSON"
            + text + struct.pack("<I", len(binary)) + b"BIN\0" + binary)


def tetrahedron(buffer: dict | None = None) -> tuple[dict, bytes]:
    """A four-triangle mesh: positions then indices in buffer 0 (the .glb's chunk unless `buffer` says)."""
    binary = TETRAHEDRON.tobytes() + FACES.tobytes()
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3"},
                         {"bufferView": 1, "componentType": 5123, "count": 12, "type": "SCALAR"}],
           "bufferViews": [{"buffer": 0, "byteLength": 48}, {"buffer": 0, "byteOffset": 48, "byteLength": 24}],
           "buffers": [buffer or {"byteLength": len(binary)}]}
    return doc, binary


def write(path: Path, doc: dict, binary: bytes = b"") -> Path:
    path.write_bytes(glb_bytes(doc, binary))
    return path


def command(*args, stdin: bytes = b"") -> subprocess.CompletedProcess:
    """`python -m semm_model.io.gltf_mesh ARGS` in a child whose address space is capped; `stdin` is fed to it."""
    prelude = f"import resource; resource.setrlimit(resource.RLIMIT_AS, ({CAP}, {CAP}))\n"
    code = prelude + "import sys; from semm_model.io.gltf_mesh import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], input=stdin, capture_output=True,
                          timeout=120, cwd=REPO, env={**os.environ, "OMP_NUM_THREADS": "1"})


def capped(code: str) -> subprocess.CompletedProcess:
    """Python `code` in a child capped to CAP bytes of address space (a blow-up fails there, not on the host)."""
    prelude = f"import resource; resource.setrlimit(resource.RLIMIT_AS, ({CAP}, {CAP}))\n"
    return subprocess.run([sys.executable, "-c", prelude + code], capture_output=True, text=True, timeout=120,
                          cwd=REPO, env={**os.environ, "OMP_NUM_THREADS": "1"})


def one_sentence(result) -> str:
    """The child's stderr, checked to be one line and no traceback."""
    err = result.stderr if isinstance(result.stderr, str) else result.stderr.decode(errors="replace")
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    return err


def test_a_plain_glb_and_a_gltf_with_its_buffer_beside_it_read_and_convert(tmp_path):
    doc, binary = tetrahedron()
    v, f = triangles(write(tmp_path / "t.glb", doc, binary))
    assert np.array_equal(v, TETRAHEDRON) and np.array_equal(f, FACES)
    (tmp_path / "t.bin").write_bytes(binary)
    doc, _ = tetrahedron({"uri": "t.bin", "byteLength": len(binary)})
    (tmp_path / "t.gltf").write_text(json.dumps(doc))
    assert np.array_equal(triangles(tmp_path / "t.gltf")[1], FACES)
    out, dropped = decompress(tmp_path / "t.gltf", tmp_path / "plain.glb")
    assert dropped == [] and np.array_equal(triangles(out)[0], TETRAHEDRON)
    import base64  # a data: URI decodes no more than its byteLength
    doc, _ = tetrahedron({"uri": "data:application/octet-stream;base64,"
                          + base64.b64encode(binary + b"\xff" * 3000).decode(), "byteLength": len(binary)})
    (tmp_path / "d.gltf").write_text(json.dumps(doc))
    assert np.array_equal(triangles(tmp_path / "d.gltf")[1], FACES)
    from semm_model.face.scan import load_scan
    assert len(load_scan(tmp_path / "t.glb").faces) == 4 and len(load_scan(tmp_path / "t.gltf").faces) == 4


@pytest.mark.parametrize("uri", ["../../../../../../etc/passwd", "/etc/passwd", "/proc/self/fd/0",
                                 "file:///etc/passwd", "%2e%2e/%2e%2e/%2e%2e/%2e%2e/%2e%2e/etc/passwd", "link.bin"])
def test_a_buffer_uri_resolves_only_inside_the_files_own_folder(tmp_path, uri):
    """Finding 1: the file (or stdin) a URI names outside the folder is never read into OUT."""
    folder = tmp_path / "deep" / "er" / "still"
    folder.mkdir(parents=True)
    (folder / "link.bin").symlink_to("/etc/passwd")  # a link inside the folder that leads out of it
    doc, binary = tetrahedron()
    doc["buffers"].append({"uri": uri, "byteLength": 64})
    doc["bufferViews"].append({"buffer": 1, "byteLength": 64})
    src = write(folder / "evil.glb", doc, binary)
    result = command(src, tmp_path / "out.glb", stdin=b"root:x:0:0 a secret from stdin" + b"!" * 64)
    assert result.returncode == 1 and b"outside the file's own folder" in result.stderr
    one_sentence(result)
    assert not (tmp_path / "out.glb").exists()
    with pytest.raises(GltfError, match="outside the file's own folder"):  # a .gltf's buffer too
        (folder / "evil.gltf").write_text(json.dumps({**doc, "buffers": [doc["buffers"][1]] * 2}))
        triangles(folder / "evil.gltf")


def test_an_output_path_that_is_a_symlink_is_replaced_never_written_through(tmp_path):
    """Finding 2: OUT -> a file elsewhere leaves that file as it was; OUT becomes the .glb."""
    doc, binary = tetrahedron()
    src = write(tmp_path / "t.glb", doc, binary)
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    (tmp_path / "out.glb").symlink_to(victim)
    result = command(src, tmp_path / "out.glb")
    assert result.returncode == 0, result.stderr
    assert victim.read_text() == "keep me"
    assert not (tmp_path / "out.glb").is_symlink() and np.array_equal(triangles(tmp_path / "out.glb")[1], FACES)


@pytest.mark.parametrize("nodes, scenes", [([{"mesh": 0, "children": [0]}], [{"nodes": [0]}]),
                                           ([{"mesh": 0, "children": [1]}, {"children": [0]}], [{"nodes": [0]}]),
                                           ([{"mesh": 0, "children": [1]}, {"children": [1]}], None),
                                           ([{"mesh": 0, "children": [1, 1]}, {"mesh": 0}], [{"nodes": [0]}])])
def test_a_node_that_is_its_own_child_is_refused_by_the_scan(tmp_path, nodes, scenes):
    """Finding 3: a cycle (or a node reached twice) grew semm_model.face.scan to 7.5 GB; now one sentence."""
    doc, binary = tetrahedron()
    doc["nodes"] = nodes
    if scenes is None:
        del doc["scenes"], doc["scene"]
    src = write(tmp_path / "cycle.glb", doc, binary)
    result = capped(f"from semm_model.face.scan import load_scan, ScanError\ntry:\n    load_scan({str(src)!r})\n"
                    "except ScanError as exc:\n    print(exc)")
    assert result.returncode == 0 and "reached twice" in result.stdout, result.stderr[-2000:]


def test_devices_and_pipes_are_refused_as_files_buffers_and_landmarks(tmp_path):
    """Finding 4: /dev/zero as a .glb, as a buffer URI (through a link or a FIFO beside the file) or as the
    landmark file took 7.7 GB; each is now refused before a byte is read."""
    (tmp_path / "zero.glb").symlink_to("/dev/zero")
    os.mkfifo(tmp_path / "pipe.bin")
    (tmp_path / "zero.bin").symlink_to("/dev/zero")
    for name in ("pipe.bin", "zero.bin"):
        doc, binary = tetrahedron()
        doc["buffers"].append({"uri": name, "byteLength": 64})
        doc["bufferViews"].append({"buffer": 1, "byteLength": 64})
        write(tmp_path / f"{name}.glb", doc, binary)
    result = capped(f"""
from pathlib import Path
from semm_model.io.gltf_mesh import decompress, GltfError
from semm_model.face.canonical_frame import LandmarkError
from semm_model.face.landmark_files import read_landmark_file
from semm_model.face.scan import load_scan, ScanError
folder = Path({str(tmp_path)!r})
for call in (lambda: decompress(folder / "zero.glb", folder / "out.glb"), lambda: load_scan(folder / "zero.glb"),
             lambda: decompress(folder / "pipe.bin.glb", folder / "out.glb"),
             lambda: decompress(folder / "zero.bin.glb", folder / "out.glb"),
             lambda: read_landmark_file("/dev/zero"), lambda: load_scan("/dev/zero")):
    try:
        call()
    except (GltfError, LandmarkError, ScanError) as exc:
        print(type(exc).__name__, exc)
""")
    lines = result.stdout.splitlines()
    assert result.returncode == 0 and len(lines) == 6, result.stderr[-2000:]
    assert all("not a regular file" in line or "outside the file's own folder" in line for line in lines), lines
    scan = subprocess.run([sys.executable, "-m", "semm_model.face.scan", str(tmp_path / "t.obj"), "--landmarks",
                           "/dev/zero", "--out", str(tmp_path / "m.exr")], capture_output=True, text=True,
                          timeout=120, cwd=REPO, preexec_fn=lambda: __import__("resource").setrlimit(
                              __import__("resource").RLIMIT_AS, (CAP, CAP)))
    assert scan.returncode == 1 and "/dev/zero is not a regular file" in scan.stderr
    one_sentence(scan)
    big = tmp_path / "big.txt"  # a regular file past any landmark file's size
    big.write_bytes(b"30 1\n" * 300_000)
    with pytest.raises(LandmarkError, match="more than a landmark file may"):
        read_landmark_file(big)


@pytest.mark.parametrize("count", [400_000_000, 2 ** 31 - 1, 2 ** 40])
def test_a_meshopt_view_claiming_gigabytes_from_a_few_kilobytes_is_refused(tmp_path, count):
    """Finding 5: 400M elements in a few kB took 6.3 GB before its error, 2^31-1 std::bad_alloc."""
    meshopt = pytest.importorskip("meshopt")
    doc, binary = tetrahedron()
    encoded = meshopt.encode_gltf_buffer(np.zeros((4096, 3), np.uint32), "ATTRIBUTES")
    ext = "EXT_meshopt_compression"
    doc["bufferViews"][0] = {"buffer": 1, "byteLength": 48, "extensions": {ext: {
        "buffer": 0, "byteOffset": 72, "byteLength": len(encoded), "byteStride": 12, "count": count,
        "mode": "ATTRIBUTES"}}}
    doc["buffers"] = [{"byteLength": 72 + len(encoded)}, {"byteLength": 48, "extensions": {ext: {"fallback": True}}}]
    doc["extensionsUsed"] = doc["extensionsRequired"] = [ext]
    src = write(tmp_path / "claims.glb", doc, binary + encoded)
    result = command(src, tmp_path / "out.glb")
    assert result.returncode == 1 and re.search(CLAIMS, one_sentence(result)), result.stderr[-2000:]
    result = capped(f"from semm_model.face.scan import load_scan, ScanError\ntry:\n    load_scan({str(src)!r})\n"
                    "except ScanError as exc:\n    print(exc)")
    assert result.returncode == 0 and re.search(CLAIMS, result.stdout), result.stderr[-2000:]


def _malformed():
    doc, binary = tetrahedron()
    yield "deep", b"glTF" + struct.pack("<III", 2, 20 + 200_000, 200_000) + b"JSON" + b"[" * 100_000 + b"]" * 100_000
    yield "list", glb_bytes([doc], binary)
    yield "extensions list", glb_bytes({**doc, "bufferViews": [{**doc["bufferViews"][0], "extensions": []},
                                                               doc["bufferViews"][1]]}, binary)
    yield "uri number", glb_bytes({**doc, "buffers": [{"uri": 7, "byteLength": 72}]}, binary)
    yield "node index (the scan's)", glb_bytes({**doc, "scenes": [{"nodes": [True]}]}, binary)
    huge = {**doc["accessors"][0], "count": 1e300}
    yield "count (the scan's)", glb_bytes({**doc, "accessors": [huge, doc["accessors"][1]]}, binary)
    yield "version 1", b"glTF" + struct.pack("<III", 1, 40, 20) + b"JSON" + b" " * 20


def test_malformed_json_is_one_sentence_never_a_traceback(tmp_path):
    """Finding 6: JSON nested 100,000 deep, a list at the top, an `extensions` list, a URI that is a number."""
    from semm_model.face.scan import ScanError, load_scan
    for name, data in _malformed():
        src = tmp_path / f"{name}.glb"
        src.write_bytes(data)
        with pytest.raises(GltfError):
            triangles(src)
        with pytest.raises(ScanError):
            load_scan(src)
        if "the scan's" not in name:  # the command line reads no nodes or accessors
            result = command(src, tmp_path / "out.glb")
            assert result.returncode == 1, (name, result.stderr)
            one_sentence(result)
        (tmp_path / f"{name}.gltf").write_bytes(data[20:] if name == "deep" else b"[]")
        with pytest.raises(GltfError, match="JSON"):
            triangles(tmp_path / f"{name}.gltf")


def test_a_texture_with_no_image_is_dropped_with_what_uses_it_and_said(tmp_path):
    """Finding 7: `textures: [{}]` kept the skin's base colour pointing at nothing (magenta in Blender). Now it
    goes, with its material slot, and stderr says so; an image beside the file is embedded (the .glb written
    elsewhere could not find it), one outside the file's folder is no image."""
    from semm_model.io import png
    doc, binary = tetrahedron()
    doc["meshes"][0]["primitives"][0]["material"] = 0
    doc["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}, "metallicFactor": 0.0},
                         "normalTexture": {"index": 1}, "emissiveTexture": {"index": 2}}]
    doc["textures"] = [{}, {"source": 0}, {"source": 2}]
    doc["images"] = [{"uri": "normal.png"}, {"uri": "unused.png"}, {"uri": "../../../../../../etc/passwd"}]
    (tmp_path / "in").mkdir()
    normal = png.encode(np.full((4, 4, 3), 128, np.uint8))
    (tmp_path / "in" / "normal.png").write_bytes(normal)
    src = write(tmp_path / "in" / "skin.glb", doc, binary)
    result = command(src, tmp_path / "out.glb")
    assert result.returncode == 0, result.stderr
    err = one_sentence(result)
    assert "dropped 2 texture(s) with no image" in err and "material 0 baseColorTexture" in err
    out = (tmp_path / "out.glb").read_bytes()
    written = json.loads(out[20:20 + struct.unpack("<I", out[12:16])[0]])
    material = written["materials"][0]
    assert "baseColorTexture" not in material["pbrMetallicRoughness"] and "emissiveTexture" not in material
    assert material["pbrMetallicRoughness"]["metallicFactor"] == 0.0
    assert written["textures"] == [{"source": 0}] and material["normalTexture"] == {"index": 0}
    image = written["images"][0]
    assert len(written["images"]) == 1 and image["mimeType"] == "image/png" and "uri" not in image
    view = written["bufferViews"][image["bufferView"]]
    start = 20 + struct.unpack("<I", out[12:16])[0] + 8 + view["byteOffset"]
    assert out[start:start + view["byteLength"]] == normal and b"root:" not in out
    bpy = pytest.importorskip("bpy")  # Blender imports it with every image it names, none missing (magenta)
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(tmp_path / "out.glb"))
    assert [im.size[:] for im in bpy.data.images] == [(4, 4)]
    nodes = bpy.data.materials[0].node_tree.nodes
    assert [n.image.name for n in nodes if n.type == "TEX_IMAGE"] == [bpy.data.images[0].name]


def test_meshopt_views_sharing_one_compressed_range_are_bounded_together(tmp_path):
    """Finding 5, summed: 600 views each claiming 8 MB from the same 4 kB (each within meshopt's ratio) would
    decode to 4.8 GB; their claims are added up and refused before the first decodes."""
    meshopt = pytest.importorskip("meshopt")
    doc, binary = tetrahedron()
    encoded = meshopt.encode_gltf_buffer(np.zeros((1 << 16, 32), np.uint32), "ATTRIBUTES", version=1)
    ext = "EXT_meshopt_compression"
    count = 2048 * len(encoded) // 128
    view = {"buffer": 1, "byteLength": count * 128, "extensions": {ext: {
        "buffer": 0, "byteOffset": 72, "byteLength": len(encoded), "byteStride": 128, "count": count,
        "mode": "ATTRIBUTES"}}}
    doc["bufferViews"] += [view] * 600
    doc["buffers"] = [{"byteLength": 72 + len(encoded)}, {"byteLength": count * 128}]
    doc["extensionsUsed"] = [ext]
    src = write(tmp_path / "shared.glb", doc, binary + encoded)
    result = command(src, tmp_path / "out.glb")
    assert result.returncode == 1 and "views claim" in one_sentence(result), result.stderr[-2000:]
