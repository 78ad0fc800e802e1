"""Scan to displacement: a test-made head (an ellipsoid with grooves carved at known places in the canonical
frame) becomes a map whose valleys sit where the grooves were carved; bad scans and landmarks say why."""

import subprocess
import sys

import numpy as np
import pytest

from semm_model.face.canonical_frame import REQUIRED_LANDMARKS, LandmarkError, canonical_uv
from semm_model.maps.detail_maps import MM_PER_MODEL_UNIT, downsample
from semm_model.errors import InputError
from semm_model.io.map_files import read_map
from semm_model.face.scan import ScanError, scan_to_displacement

trimesh = pytest.importorskip("trimesh")

SPAN = 0.15  # metres of the head per unit of u and v
RADII = np.array([0.09, 0.12, 0.10])
GROOVES = [np.array([[90, 60], [166, 60]], float),  # forehead line, (x, y) map pixels
           np.array([[70, 150], [70, 200]], float),  # cheek
           np.array([[150, 150], [185, 185]], float)]  # diagonal on the other cheek
DEPTH, SIGMA_PX = 0.0008, 1.2  # 0.8 mm deep


def on_front(u, v):
    """The point of the ellipsoid's front (+Z) that sits at canonical (u, v)."""
    x, y = (np.asarray(u) - 0.5) * SPAN, (np.asarray(v) - 0.5) * SPAN
    z = RADII[2] * np.sqrt(np.clip(1 - (x / RADII[0]) ** 2 - (y / RADII[1]) ** 2, 0, None))
    return np.stack([x, y, z], axis=-1)


def segment_distance(p, a, b):
    t = np.clip(((p - a) @ (b - a)) / ((b - a) @ (b - a)), 0, 1)
    return np.linalg.norm(p - (a + t[:, None] * (b - a)), axis=1)


def make_head(subdivisions: int = 7):
    """(mesh, landmarks): the grooved ellipsoid head in metres, facing +Z, and its landmark points."""
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = mesh.vertices * RADII
    normal = v / RADII ** 2
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    pix = np.stack([(v[:, 0] / SPAN + 0.5) * 256 - 0.5, (1 - (v[:, 1] / SPAN + 0.5)) * 256 - 0.5], axis=1)
    dist = np.min([segment_distance(pix, a, b) for a, b in GROOVES], axis=0)
    carve = np.where(v[:, 2] > 0, DEPTH * np.exp(-dist ** 2 / (2 * SIGMA_PX ** 2)), 0.0)
    mesh = trimesh.Trimesh(v - carve[:, None] * normal, mesh.faces, process=False)
    names = list(REQUIRED_LANDMARKS) + ["21", "22", "27", "33", "51", "57", "3", "13"]
    landmarks = {k: on_front(*canonical_uv(k)) for k in names}
    return mesh, landmarks


@pytest.fixture(scope="module")
def head():
    return make_head()


def test_carved_grooves_become_valleys_where_they_were_carved(head):
    mesh, landmarks = head
    d = scan_to_displacement(mesh, landmarks, mm_per_unit=1000.0)
    assert d.shape == (256, 256) and d.dtype == np.float32 and (d != 0).mean() > 0.6
    flat = np.abs(d[100:130, 100:140]).max()  # between the grooves: smooth skin
    assert flat < 0.02
    for a, b in GROOVES:
        direction = (b - a) / np.linalg.norm(b - a)
        across = np.array([-direction[1], direction[0]])
        for t in np.linspace(0.15, 0.85, 8):
            c = a + t * (b - a)
            offsets = np.arange(-6, 7)
            pts = np.round(c + offsets[:, None] * across).astype(int)
            profile = d[pts[:, 1], pts[:, 0]]
            assert abs(offsets[np.argmin(profile)]) <= 2, (a, b, t, profile.round(3))  # the valley, within 2 px
            assert profile.min() < min(-0.03, -2 * flat)  # 0.8 mm carved: smoothing and high-pass keep a share


def test_the_command_line_writes_the_map(head, tmp_path):
    mesh, landmarks = head
    scan, marks, out = tmp_path / "head.ply", tmp_path / "landmarks.txt", tmp_path / "head.exr"
    mesh.export(scan)
    marks.write_text("".join(f"{k} {x:.6f} {y:.6f} {z:.6f}\n" for k, (x, y, z) in landmarks.items()))
    r = subprocess.run([sys.executable, "-m", "semm_model.face.scan", str(scan), "--landmarks", str(marks),
                        "--out", str(out), "--mm-per-unit", "1000"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    d = read_map(out)
    a, b = GROOVES[0]
    assert d[59:62, 100:150].min(axis=0).mean() < -0.03
    marks.write_text("30 0 0 0.1\n")
    r = subprocess.run([sys.executable, "-m", "semm_model.face.scan", str(scan), "--landmarks", str(marks),
                        "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 1 and "missing landmarks" in r.stderr and "Traceback" not in r.stderr
    assert "landmark file" in r.stderr and "Edit Mode" not in r.stderr  # a file's user has no Edit Mode


def test_bad_scans_and_landmarks_give_clear_errors(head, tmp_path):
    mesh, landmarks = head
    cloud = tmp_path / "cloud.ply"
    trimesh.PointCloud(mesh.vertices[:1000]).export(cloud)
    with pytest.raises(ScanError, match="no faces"):
        scan_to_displacement(cloud, landmarks)
    with pytest.raises(ScanError, match="not found"):
        scan_to_displacement(tmp_path / "missing.obj", landmarks)
    with pytest.raises(LandmarkError, match="missing landmarks: .*chin"):
        scan_to_displacement(mesh, {k: p for k, p in landmarks.items() if k != "8"})
    line = {k: np.array([0.001 * i, 0.0, RADII[2]]) for i, k in enumerate(REQUIRED_LANDMARKS)}  # on the skin
    with pytest.raises(LandmarkError, match="collinear|coincide|land on the same vertex"):
        scan_to_displacement(mesh, line)
    back = {k: p * [1, 1, -1] for k, p in landmarks.items()}  # the landmarks on the back of the head
    with pytest.raises((LandmarkError, ScanError), match="look wrong|nose tip|covers only"):
        scan_to_displacement(mesh, back)


SWAPS = {"36": "45", "39": "42", "48": "54", "19": "24", "45": "36", "42": "39", "54": "48", "24": "19"}


def test_landmark_mistakes_are_named(head):
    mesh, landmarks = head
    swapped = {SWAPS.get(k, k): p for k, p in landmarks.items()}  # the subject's right and left exchanged
    with pytest.raises(LandmarkError, match="right and left landmarks are probably swapped"):
        scan_to_displacement(mesh, swapped)
    millimetres = {k: p * 1000 for k, p in landmarks.items()}  # a scan in metres, landmarks in millimetres
    with pytest.raises(LandmarkError, match="in the scan's own units"):
        scan_to_displacement(mesh, millimetres)


def write_glb(path, doc: dict, binary: bytes) -> None:
    """A glTF binary from its JSON and its one binary chunk."""
    import json
    import struct
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    binary += b"\0" * (-len(binary) % 4)
    path.write_bytes(b"glTF" + struct.pack("<II", 2, 28 + len(text) + len(binary))
                     + struct.pack("<I", len(text)) + b"JSON" + text + struct.pack("<I", len(binary)) + b"BIN\0"
                     + binary)


def test_a_meshopt_compressed_quantised_glb_reads_as_the_mesh_it_holds(head, tmp_path):
    """As gltfpack writes a head: positions as normalised int16 with the scale and offset in the node,
    vertex and index data meshopt-compressed, a fallback buffer with no data, a texture no one can read."""
    meshopt = pytest.importorskip("meshopt")
    mesh, landmarks = head
    lo, hi = mesh.vertices.min(0), mesh.vertices.max(0)
    scale = (hi - lo).max() / 2
    centre = (hi + lo) / 2
    q = np.zeros((len(mesh.vertices), 4), np.int16)  # xyz and a pad: meshopt rows are multiples of 4 bytes
    q[:, :3] = np.round((mesh.vertices - centre) / scale * 32767)
    faces = mesh.faces.astype(np.uint32)
    vertices_data = meshopt.encode_gltf_buffer(q, "ATTRIBUTES")
    index_data = meshopt.encode_gltf_buffer(faces.ravel(), "TRIANGLES")
    binary = vertices_data + b"\0" * (-len(vertices_data) % 4) + index_data
    ext = "EXT_meshopt_compression"
    doc = {
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "scale": [scale] * 3, "translation": centre.tolist()}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "material": 0}]}],
        "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}],
        "textures": [{"extensions": {"KHR_texture_basisu": {"source": 0}}}], "images": [{"uri": "missing.ktx2"}],
        "accessors": [{"bufferView": 0, "componentType": 5122, "normalized": True, "count": len(q), "type": "VEC3"},
                      {"bufferView": 1, "componentType": 5125, "count": faces.size, "type": "SCALAR"}],
        "bufferViews": [
            {"buffer": 1, "byteLength": q.nbytes, "byteStride": 8, "extensions": {ext: {
                "buffer": 0, "byteOffset": 0, "byteLength": len(vertices_data), "byteStride": 8,
                "count": len(q), "mode": "ATTRIBUTES"}}},
            {"buffer": 1, "byteLength": faces.nbytes, "extensions": {ext: {
                "buffer": 0, "byteOffset": len(vertices_data) + (-len(vertices_data) % 4),
                "byteLength": len(index_data), "byteStride": 4, "count": faces.size, "mode": "TRIANGLES"}}}],
        "buffers": [{"byteLength": len(binary) + (-len(binary) % 4)},
                    {"byteLength": q.nbytes + faces.nbytes, "extensions": {ext: {"fallback": True}}}],
        "extensionsUsed": [ext, "KHR_mesh_quantization", "KHR_texture_basisu"],
        "extensionsRequired": [ext, "KHR_mesh_quantization", "KHR_texture_basisu"]}
    glb = tmp_path / "head.glb"
    write_glb(glb, doc, binary)
    from semm_model.face.scan import load_scan
    read = load_scan(glb)
    def rotated(f):  # the index codec may start a triangle at another corner (its winding kept)
        first = np.argmin(f, axis=1)[:, None]
        return np.take_along_axis(f, (first + np.arange(3)) % 3, axis=1)
    assert np.array_equal(rotated(read.faces), rotated(mesh.faces))
    assert np.abs(read.vertices - mesh.vertices).max() < 2 * scale / 32767  # one quantisation step
    ids = {k: int(np.argmin(np.linalg.norm(mesh.vertices - p, axis=1))) for k, p in landmarks.items()}
    assert np.corrcoef(scan_to_displacement(glb, ids, mm_per_unit=1000.0).ravel(),
                       scan_to_displacement(mesh, ids, mm_per_unit=1000.0).ravel())[0, 1] > 0.99
    from semm_model.io.gltf_mesh import main as decompress
    assert decompress([str(glb), str(tmp_path / "plain.glb")]) == 0  # the README's command for the face import
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(tmp_path / "plain.glb"))
    imported = [ob for ob in bpy.context.scene.objects if ob.type == "MESH"]
    assert len(imported) == 1 and len(imported[0].data.polygons) == len(mesh.faces)
    doc["extensionsUsed"] = doc["extensionsRequired"] = ["KHR_draco_mesh_compression"]
    write_glb(tmp_path / "draco.glb", doc, binary)
    with pytest.raises(ScanError, match="uses Draco mesh compression.*import it in Blender"):
        scan_to_displacement(tmp_path / "draco.glb", {})


def test_only_the_face_region_is_kept_and_edge_on_surfaces_leave_no_streaks(head):
    from semm_model.face.canonical_frame import face_region
    mesh, landmarks = head
    plain = scan_to_displacement(mesh, landmarks, mm_per_unit=1000.0)
    assert plain.any() and not plain[~face_region()].any()  # the neck and the frame's corners stay empty
    # an "ear": a rippled plate standing 3 cm out of the cheek, seen nearly edge-on from the front (cos 0.1)
    s, t = np.meshgrid(np.linspace(0, 1, 24), np.linspace(0, 1, 24))
    root = on_front(0.85, 0.5)
    plate = np.stack([root[0] + 0.003 * s, -0.02 + 0.04 * t, root[2] + 0.03 * s], axis=-1).reshape(-1, 3)
    plate[:, 0] += 0.0015 * np.sin(2 * np.pi * plate[:, 1] / 0.006) * s.ravel()
    quads = np.array([[i * 24 + j, i * 24 + j + 1, (i + 1) * 24 + j + 1, (i + 1) * 24 + j]
                      for i in range(23) for j in range(23)])
    faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    n = np.cross(plate[faces[:, 1]] - plate[faces[:, 0]], plate[faces[:, 2]] - plate[faces[:, 0]])
    faces = np.where((n[:, 2] > 0)[:, None], faces, faces[:, ::-1])  # its side that faces the viewer
    eared = trimesh.Trimesh(np.concatenate([mesh.vertices, plate]),
                            np.concatenate([mesh.faces, faces + len(mesh.vertices)]), process=False)
    d = scan_to_displacement(eared, landmarks, mm_per_unit=1000.0)
    diff = np.abs(d - plain).max()
    assert diff < 0.02, diff  # the skin behind the ear shows, not a smear of the ear


@pytest.mark.parametrize("mm_per_unit, smoothing, message", [
    (0.0, 100, "millimetres per scan unit must be between"), (-3.0, 100, "between"), (1e30, 100, "between"),
    (float("nan"), 100, "finite number"), (1000.0, -5, "smoothing iterations must be between 0 and 1000")])
def test_absurd_scan_settings_are_refused(head, mm_per_unit, smoothing, message):
    mesh, landmarks = head
    with pytest.raises(InputError, match=message):
        scan_to_displacement(mesh, landmarks, mm_per_unit=mm_per_unit, smoothing=smoothing)


def test_a_scan_with_nan_vertices_says_so(head):
    mesh, landmarks = head
    broken = mesh.copy()
    broken.vertices[5] = np.nan
    with pytest.raises(ScanError, match="1 of the scan's .* vertices are not numbers"):
        scan_to_displacement(broken, landmarks, mm_per_unit=1000.0)


def test_occlusion_is_exact_and_its_memory_stays_bounded():
    import tracemalloc
    from semm_model.face.canonical_frame import occluded
    sphere = trimesh.creation.icosphere(subdivisions=6)  # 41k vertices, a closed head-sized shell
    v = sphere.vertices * RADII
    centres = v[sphere.faces].mean(1)
    tracemalloc.start()
    try:
        hidden = occluded(centres, v, sphere.faces)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    clear = np.abs(centres[:, 2]) > 0.005  # away from the silhouette: the back is hidden, the front is not
    assert np.array_equal(hidden[clear], centres[clear, 2] < 0)
    assert peak < 400 * 2**20, f"{peak / 2**20:.0f} MiB"  # it took 880 MiB here, and 10 GB on a 160k head


def test_loose_vertices_landmarks_in_other_units_and_duplicate_names(head, tmp_path):
    from semm_model.face.landmark_files import read_landmark_file
    mesh, landmarks = head
    loose = trimesh.Trimesh(np.vstack([mesh.vertices, [[5.0, 5.0, 5.0]]]), mesh.faces, process=False)
    assert np.array_equal(scan_to_displacement(loose, landmarks, mm_per_unit=1000.0),
                          scan_to_displacement(mesh, landmarks, mm_per_unit=1000.0))  # the loose point is ignored
    tiny = {k: p / 1000 + mesh.vertices[0] for k, p in landmarks.items()}  # millimetres read as metres
    with pytest.raises(LandmarkError, match="in the scan's own units"):
        scan_to_displacement(mesh, tiny, mm_per_unit=1000.0)
    (tmp_path / "twice.txt").write_text("36 1 2 3\n45 1 2 4\n36 1 2 5\n")
    with pytest.raises(LandmarkError, match=r"\['36'\] are given more than once"):
        read_landmark_file(tmp_path / "twice.txt")
    (tmp_path / "nan.txt").write_text("36 1 2 3\n45 nan 2 4\n")
    with pytest.raises(LandmarkError, match=r"\['45'\] are not numbers"):
        read_landmark_file(tmp_path / "nan.txt")


def test_ears_and_neck_stay_out_of_the_identity_map():
    """A head narrower than the frame, as an adult's is, with ears at its sides and a neck below its chin: in
    a front view each lands beside the face as a patch of its own, and none of it may reach the map."""
    span, radii = 0.214, np.array([0.075, 0.09, 0.095])  # the frame is 214 mm across an adult face

    def front(u, v):
        x, y = (np.asarray(u) - 0.5) * span, (np.asarray(v) - 0.5) * span
        return np.stack([x, y, radii[2] * np.sqrt(np.clip(1 - (x / radii[0]) ** 2 - (y / radii[1]) ** 2, 0, None))],
                        -1)

    head = trimesh.creation.icosphere(subdivisions=6)
    head.vertices *= radii
    ears = []
    for side in (-1, 1):
        ear = trimesh.creation.icosphere(subdivisions=4)
        ear.vertices = ear.vertices * [0.012, 0.03, 0.02] + [side * 0.08, 0.01, -0.005]
        ears.append(ear)
    neck = trimesh.creation.cylinder(radius=0.05, height=0.14, sections=128).subdivide().subdivide()
    neck.vertices += [0, -0.14, 0.0]
    marks = {k: front(*canonical_uv(k)) for k in list(REQUIRED_LANDMARKS) + ["21", "22", "27", "33", "51", "57"]}
    alone = scan_to_displacement(head, marks, mm_per_unit=1000.0) != 0
    full = scan_to_displacement(trimesh.util.concatenate([head, *ears, neck]), marks, mm_per_unit=1000.0) != 0
    extra = full & ~alone
    assert extra[:, :128].mean() <= 0.005 and extra[:, 128:].mean() <= 0.005  # the ears, left and right
    assert extra[200:].mean() <= 0.005  # the neck, below the chin
    assert (full & alone).sum() >= 0.95 * alone.sum()  # the face itself is all there


FACE_MM = 214.0  # the canonical frame across an adult face (eye corners 90 mm apart): 0.1 mm a pixel at 2048
PORE_SIGMA, PORE_DEPTH = 0.085, 0.08  # mm: Gaussian pits 0.2 mm across at half depth
PATCH = np.array([[0.25, 0.35], [0.40, 0.50]])  # canonical (u, v) ranges of a 21 x 21 mm patch on a cheek


def pored_face(step: float = 0.05):
    """(mesh in mm, landmark vertex ids, pores' canonical (u, v)): a domed face at 1.5 mm spacing with a cheek
    patch at `step` mm carrying 144 pores (a 12 x 12 grid jittered by up to half a 2048 px pixel), all one
    surface: a Delaunay triangulation of the landmarks, the coarse points and the dense ones over (u, v)."""
    from scipy.spatial import Delaunay, cKDTree
    names = list(REQUIRED_LANDMARKS) + ["21", "22", "27", "33", "51", "57", "3", "13"]
    grid = np.linspace(0, 1, int(FACE_MM / 1.5) + 1)
    coarse = np.stack(np.meshgrid(grid, grid), -1).reshape(-1, 2)
    coarse = coarse[~((coarse > PATCH[:, 0] - 1 / FACE_MM) & (coarse < PATCH[:, 1] + 1 / FACE_MM)).all(1)]
    fine = [np.arange(lo, hi + step / FACE_MM / 2, step / FACE_MM) for lo, hi in PATCH]
    uv = np.concatenate([[canonical_uv(k) for k in names], coarse, np.stack(np.meshgrid(*fine), -1).reshape(-1, 2)])
    tris = Delaunay(uv).simplices
    a, b, c = uv[tris[:, 0]], uv[tris[:, 1]], uv[tris[:, 2]]
    ccw = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0] > 0
    tris = np.where(ccw[:, None], tris, tris[:, ::-1])  # every face towards the viewer (+Z)
    radii = np.array([150.0, 180.0, 120.0])
    x, y = (uv.T - 0.5) * FACE_MM
    v = np.stack([x, y, radii[2] * np.sqrt(1 - (x / radii[0]) ** 2 - (y / radii[1]) ** 2)], 1)
    normal = v / radii ** 2
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    t = np.linspace(0.1, 0.9, 12)
    pores = np.stack(np.meshgrid(*(lo + t * (hi - lo) for lo, hi in PATCH)), -1).reshape(-1, 2)
    pores += np.random.default_rng(0).uniform(-0.5, 0.5, pores.shape) / 2048
    distance = cKDTree(pores * FACE_MM).query(uv * FACE_MM)[0]
    carve = PORE_DEPTH * np.exp(-distance ** 2 / (2 * PORE_SIGMA ** 2))
    return trimesh.Trimesh(v - carve[:, None] * normal, tris, process=False), dict(zip(names, range(len(names)))), pores


def test_a_dense_scans_pores_are_found_where_they_are_at_2048():
    """A 0.05 mm cheek patch's 0.2 mm pores, scanned at 2048: each a minimum of the map within 1 px of where
    it was made, and nothing else in the map looks like one."""
    minimum_filter = pytest.importorskip("scipy.ndimage").minimum_filter
    mesh, marks, pores = pored_face()
    notes = []
    d = scan_to_displacement(mesh, marks, mm_per_unit=1.0, size=2048, notes=notes)
    assert d.shape == (2048, 2048) and d.dtype == np.float32
    assert notes == ["the scan's edges are 0.052 mm and the map's pixels 0.1 mm: the map keeps its detail down to "
                     "0.1 mm"]
    pits = (d == minimum_filter(d, 3)) & (d < -0.3 * PORE_DEPTH / MM_PER_MODEL_UNIT)
    ys, xs = np.nonzero(pits)
    px = np.round(np.stack([pores[:, 0] * 2048 - 0.5, (1 - pores[:, 1]) * 2048 - 0.5], 1))
    near = np.maximum(np.abs(xs[:, None] - px[:, 0]), np.abs(ys[:, None] - px[:, 1])) <= 1  # (found, pore)
    assert near.any(0).mean() >= 0.9, near.any(0).mean()
    assert (~near.any(1)).sum() <= 0.1 * len(pores)  # few minima that deep where no pore was made


def test_a_scan_at_any_size_agrees_with_the_256_one_and_other_sizes_are_refused(tmp_path):
    mesh, landmarks = make_head(6)
    small = scan_to_displacement(mesh, landmarks, mm_per_unit=1000.0)
    large = scan_to_displacement(mesh, landmarks, mm_per_unit=1000.0, size=1024)
    assert large.shape == (1024, 1024)
    r = np.corrcoef(downsample(large, 256).ravel(), small.ravel())[0, 1]
    assert r > 0.95, r  # 0.995 (0.966 on the 1 mm head: above 256 the smoothing reaches a millimetre, not an edge)
    with pytest.raises(InputError, match="the map size must be one of 256, 512, 1024, 2048, 4096 pixels, not 300"):
        scan_to_displacement(mesh, landmarks, size=300)
    scan, points, out = tmp_path / "head.ply", tmp_path / "landmarks.txt", tmp_path / "head.png"
    mesh.export(scan)
    points.write_text("".join(f"{k} {x:.6f} {y:.6f} {z:.6f}\n" for k, (x, y, z) in landmarks.items()))
    command = [sys.executable, "-m", "semm_model.face.scan", str(scan), "--landmarks", str(points), "--out", str(out)]
    r = subprocess.run(command + ["--size", "512"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "512 x 512 displacement map written" in r.stdout, r.stderr
    assert "scan: the scan's edges are 2.8 mm (7 px of this 512 map): detail finer than that is left out" in r.stdout
    assert read_map(out, size=None).shape == (512, 512)
    r = subprocess.run(command + ["--size", "300"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "invalid choice: 300 (choose from 256, 512, 1024, 2048, 4096)" in r.stderr


def test_a_coarse_scan_gives_its_smooth_surface_not_its_facets_and_says_its_edge_length():
    """A 10k-vertex head (3.4 mm edges, as a coarse public scan's) whose every vertex is pushed in or out at
    random: at 1024 its edges span 23 px, and linear interpolation drew each facet flat with a crease along
    its edges (the issue's flat triangles and thin outlines). The map's curvature along the mesh's edges must
    be about what it is inside its triangles, and the call says how fine a detail the scan carries."""
    from scipy import ndimage
    from semm_model.face.canonical_frame import fit_canonical_uv
    from semm_model.face.scan import landmark_vertices
    sphere = trimesh.creation.icosphere(subdivisions=5)
    v = sphere.vertices * RADII
    normal = v / RADII ** 2
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    mesh = trimesh.Trimesh(v + np.random.default_rng(1).normal(0, 0.0003, (len(v), 1)) * normal, sphere.faces,
                           process=False)
    marks = {k: on_front(*canonical_uv(k)) for k in list(REQUIRED_LANDMARKS) + ["21", "22", "27", "33", "51", "57"]}
    size, notes = 1024, []
    d = scan_to_displacement(mesh, marks, mm_per_unit=1000.0, size=size, notes=notes)
    assert len(notes) == 1 and notes[0].startswith("the scan's edges are 4.0 mm") and "left out" in notes[0]
    ids = landmark_vertices(mesh, marks)
    xy = fit_canonical_uv(mesh.vertices, mesh.faces, ids, fix_folds=False).uv * [size, -size] + [-0.5, size - 0.5]
    t = np.linspace(0, 1, 64)[:, None, None]
    points = np.round(xy[mesh.edges_unique[:, 0]] * (1 - t) + xy[mesh.edges_unique[:, 1]] * t).reshape(-1, 2)
    points = points[((points >= 0) & (points < size)).all(1)].astype(int)
    lines = np.zeros((size, size), bool)
    lines[points[:, 1], points[:, 0]] = True
    far = ndimage.distance_transform_edt(~lines)
    inside = ndimage.binary_erosion(d != 0, iterations=12)
    curvature = np.abs(ndimage.laplace(d.astype(np.float64)))
    ratio = curvature[inside & (far <= 1)].mean() / curvature[inside & (far >= 4)].mean()
    assert ratio < 1.3, ratio  # 1.13; 330 when each facet was drawn flat (no curvature inside a flat triangle)
    d256 = scan_to_displacement(mesh, marks, mm_per_unit=1000.0, notes=notes)
    assert d256.shape == (256, 256) and "(7 px of this 256 map)" in notes[1]


def test_a_neck_joined_to_the_face_stays_out_of_the_identity_map():
    """A head-and-neck surface in one piece (its front as a height field: the head, and a neck cylinder
    rising into it), as a head-and-shoulders scan is: the neck joins the face below the chin and under the
    jaw, so no patch test can cut it off; the canonical jaw line, where the landmarks put the scan's, does."""
    span, radii, neck = 214.0, np.array([92.0, 96.0, 95.0]), 60.0  # mm; the frame is 214 mm across the face,
    # and the head's outline below its eyes runs just outside the canonical jaw line, as a face's does
    x, y = np.meshgrid(np.arange(-120, 120.1, 1.5), np.arange(-140, 110.1, 1.5))
    head = radii[2] * np.sqrt(np.clip(1 - (x / radii[0]) ** 2 - (y / radii[1]) ** 2, 0, None))
    head = np.where((x / radii[0]) ** 2 + (y / radii[1]) ** 2 < 1, head, np.nan)
    column = np.where((np.abs(x) < neck) & (y < 0), np.sqrt(np.clip(neck ** 2 - x ** 2, 0, None)) - 30, np.nan)

    def surface(z):
        """The grid's triangles (towards +Z) where all three corners are on the surface `z`."""
        rows, cols = z.shape
        i = np.arange(rows * cols).reshape(rows, cols)[:-1, :-1].ravel()
        quads = np.stack([i, i + 1, i + cols + 1, i + cols], 1)
        faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
        faces = faces[np.isfinite(z.ravel()[faces]).all(1)]
        return trimesh.Trimesh(np.stack([x.ravel(), y.ravel(), np.nan_to_num(z).ravel()], 1), faces, process=False)

    both = np.fmax(head, column)
    full, alone = surface(both), surface(np.where(head >= np.nan_to_num(column), head, np.nan))

    names = list(REQUIRED_LANDMARKS) + ["21", "22", "27", "33", "51", "57"]
    marks = {k: int(np.argmin(np.linalg.norm(full.vertices[:, :2] - (canonical_uv(k) - 0.5) * span, axis=1)))
             for k in names}  # vertex ids: the chin is on the neck, which the head alone lacks
    with_neck = scan_to_displacement(full, marks, mm_per_unit=1.0) != 0
    face = scan_to_displacement(alone, marks, mm_per_unit=1.0) != 0
    extra = with_neck & ~face
    assert extra.mean() < 0.005, extra.mean()  # 0.37 %: the fade across the jaw line; 4.7 % before it
    assert (with_neck & face).sum() >= 0.95 * face.sum()  # the face itself is all there


def test_vertex_id_landmarks_name_the_obj_files_own_vertices_across_uv_seams(head, tmp_path):
    """An OBJ whose every corner has its own UV (seams everywhere, as an unwrapped scan or ICT-FaceKit's face)
    keeps the file's vertex order, so `NAME VERTEX_ID` landmarks name the vertices they were written for."""
    from semm_model.face.scan import load_scan
    mesh, landmarks = head
    ids = {k: int(np.argmin(np.linalg.norm(mesh.vertices - p, axis=1))) for k, p in landmarks.items()}
    corners = mesh.faces.reshape(-1)
    lines = [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in mesh.vertices]
    lines += [f"vt {(i * 0.618) % 1:.6f} {(i * 0.377) % 1:.6f}" for i in range(len(corners))]
    lines += [f"f {a + 1}/{3 * n + 1} {b + 1}/{3 * n + 2} {c + 1}/{3 * n + 3}" for n, (a, b, c) in enumerate(mesh.faces)]
    (tmp_path / "head.obj").write_text("\n".join(lines) + "\n")
    scan = load_scan(tmp_path / "head.obj")
    assert np.allclose(scan.vertices, mesh.vertices, atol=1e-8)
    from_file = scan_to_displacement(tmp_path / "head.obj", ids, mm_per_unit=1000.0)
    assert np.abs(from_file - scan_to_displacement(mesh, ids, mm_per_unit=1000.0)).max() < 1e-3 * from_file.std()
