"""A detailed head scan -> a displacement map in the canonical frame, ready to encode as an identity.

`python -m semm_model.face.scan SCAN --landmarks FILE --out MAP.exr|.png [--mm-per-unit X] [--smoothing N] [--size N]`

Steps: load (OBJ/PLY/GLB through trimesh) -> Taubin smoothing gives the face's broad shape -> each vertex's
offset from it along the smoothed normal is the detail -> every vertex gets its canonical (u, v) from the
scan's landmarks (`canonical_frame.fit_canonical_uv`) -> the offsets are rasterised straight into the
256 x 256 frame, or N x N with `--size` (up to 4096, where a dense scan's pores survive) (front-most surface
wins; surfaces seen edge-on, such as the ears, are left out, and so is everything outside the face region
real maps cover, and the neck below the canonical jaw line) -> low-passed at each pixel by half the scan's
edge length there, so a coarse scan gives the surface it carries rather than its flat facets (the command
says the edge length) -> the official high-pass (`high_pass`) inside it, its lengths scaled by N / 256.
Rasterising in the canonical frame directly needs no intermediate atlas (and so no xatlas) and resamples
the scan once. Landmarks are `NAME X Y Z` points (snapped to the nearest vertex) or `NAME VERTEX_ID` lines.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from .canonical_frame import (REQUIRED_LANDMARKS, LandmarkError, face_region, fit_canonical_uv,
                              require_landmarks)
from ..maps.detail_maps import EYE_CORNERS_MM, MAP_SIZE, MAP_SIZES, MM_PER_MODEL_UNIT, check_size
from ..io import gltf_mesh
from ..errors import SEMMError
from ..input_checks import argument, checked
from ..maps.high_pass import GAUSSIAN_SIGMA, high_pass
from ..maps.image_ops import gaussian_kernel
from .landmark_files import (SNAP_HELP as LANDMARK_FILE_HELP, landmark_vertices as canonical_landmark_vertices,
                             read_landmark_file)
from ..landmarks import LANDMARKS_UV
from ..io.map_files import write_map
from ..optional import fft, ndimage, sparse, spatial, trimesh

SMOOTHING_ITERATIONS = 100  # more keeps wider details in the offsets (the high-pass removes the rest)
SMOOTHING_CELL_MM = 1.0  # above 256 px the scan is smoothed clustered to cells this size, so pores stay detail
MAX_SMOOTHING = 1000
MM_PER_UNIT_LIMITS = (1e-6, 1e7)  # nanometre to 10-kilometre units: anything else is a typo
FACET_SIGMA = 0.5  # the surface a mesh carries: its offsets low-passed by a Gaussian this many edges wide (sigma)
PIXEL_SIGMA = 0.5  # px: a map's own sampling blurs about this much, so facets under about 1.5 px stay as they are
JAW_FADE_PX = 6.0  # px of the 256 frame (5 mm): the map fades out across the canonical jaw line, the neck cut off
GRAZING = 0.25  # surfaces seen more edge-on than this cosine (ears, the sides of the neck) smear into streaks
RASTER_PAIRS = 1 << 21  # (triangle, pixel) candidates rasterised at a time: about 350 MB of temporaries
DRACO = "KHR_draco_mesh_compression"  # the one glTF mesh compression no reader here decodes


class ScanError(SEMMError):
    """A scan that cannot become a displacement map; the message says why."""


def load_scan(path) -> "trimesh.Trimesh":  # noqa: F821
    """The scan as one triangle mesh (a scene's meshes are joined); raises ScanError when it has no faces.
    glTF goes through `gltf_mesh`, whose every length, index and buffer URI is checked (trimesh's reader
    follows a URI to /etc/passwd or /dev/zero and a node that is its own child for ever)."""
    path = Path(path)
    if not path.is_file():
        raise ScanError(f"{path} is not a regular file (a device, pipe or folder); give a scan on disk" if
                        path.exists() else f"scan not found: {path}")
    if path.suffix.lower() in (".glb", ".gltf"):
        if DRACO in gltf_mesh.extensions(path):
            raise ScanError(f"{path.name} uses Draco mesh compression, which the scan reader cannot decode; "
                            "import it in Blender (its glTF importer decodes Draco) and export the head as OBJ or PLY")
        try:
            return trimesh.Trimesh(*gltf_mesh.triangles(path), process=False)
        except gltf_mesh.GltfError as exc:
            raise ScanError(str(exc)) from None
    try:
        # maintain_order: an OBJ's UV seams would otherwise split its vertices, so `NAME VERTEX_ID` landmarks
        # (ICT-FaceKit's, a DCC's vertex ids) would name other vertices
        mesh = trimesh.load(path, force="mesh", process=False, maintain_order=True)
    except SEMMError:
        raise
    except Exception as exc:  # trimesh raises many kinds for unreadable files
        raise ScanError(f"cannot read {path} as a mesh ({type(exc).__name__}: {exc}); use OBJ, PLY or GLB") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ScanError(f"{path} has no faces (a point cloud?); the scan must be a triangle mesh")
    return mesh


def landmark_vertices(mesh, landmarks: dict) -> dict[str, int]:
    """Landmarks as vertex ids of the scan (`landmark_files.landmark_vertices`, shared with Blender's
    `semm.import_landmarks`): ids checked, points snapped, a point far off the scan refused."""
    require_landmarks(landmarks, LANDMARK_FILE_HELP)
    return canonical_landmark_vertices(mesh.vertices, mesh.faces, landmarks, "scan")


def detail_offsets(mesh, iterations: int = SMOOTHING_ITERATIONS, cell: float | None = None) -> np.ndarray:
    """Per-vertex signed offset (scan units) from the Taubin-smoothed surface along its normal: + outwards;
    0 for vertices no face uses (a scan may carry loose points; vertex ids stay the file's). With `cell`
    (scan units) the smoothing runs on the scan clustered to cells that size, see `clustered_offsets`."""
    used, faces = np.unique(mesh.faces, return_inverse=True)
    offsets = np.zeros(len(mesh.vertices))
    if cell is not None:
        offsets[used] = clustered_offsets(mesh.vertices[used], faces.reshape(-1, 3), iterations, cell)
        return offsets
    smooth = trimesh.Trimesh(mesh.vertices[used], faces.reshape(-1, 3), process=False)
    trimesh.smoothing.filter_taubin(smooth, lamb=0.5, nu=0.53, iterations=iterations)
    offsets[used] = ((mesh.vertices[used] - smooth.vertices) * smooth.vertex_normals).sum(axis=1)
    return offsets


def clustered_offsets(v: np.ndarray, faces: np.ndarray, iterations: int, cell: float) -> np.ndarray:
    """Offsets from a smooth surface whose reach is in scan units, not in edges: Taubin smoothing keeps in the
    smooth surface what spans more than about 6 edges, so on a 0.05 mm scan it took 75 % of a 0.2 mm pore's
    depth (92 % at 0.035 mm). Here it smooths the vertices clustered to `cell` cubes (their means, joined as
    the scan's faces join them), and each vertex's offset is the inverse-square-distance mean of its height
    above the 8 nearest smoothed cells, along their normals."""
    _, cid, count = np.unique(np.floor(v / cell).astype(np.int64), axis=0, return_inverse=True, return_counts=True)
    cid = cid.ravel()
    centres = np.zeros((len(count), 3))
    np.add.at(centres, cid, v)
    centres /= count[:, None]
    tris = cid[faces]
    tris = tris[(tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 2] != tris[:, 0])]
    if not len(tris):
        raise ScanError(f"the scan fits in a {cell:.3g}-unit cube; check --mm-per-unit (millimetres per scan unit)")
    proxy = trimesh.Trimesh(centres, tris[np.sort(np.unique(np.sort(tris, 1), axis=0, return_index=True)[1])],
                            process=False)
    # trimesh's Laplacian (a bool matrix) counts a directed edge two faces share once, so where windings
    # disagree, as clustered cells' often do, its rows sum below 1 and pull vertices towards the origin:
    # this one averages each cell's distinct neighbours
    edges = np.unique(np.sort(proxy.edges, 1), axis=0)
    edges = np.concatenate([edges, edges[:, ::-1]])
    adjacency = sparse.csr_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(len(centres),) * 2)
    degree = np.asarray(adjacency.sum(1)).ravel()
    trimesh.smoothing.filter_taubin(proxy, lamb=0.5, nu=0.53, iterations=iterations,
                                    laplacian_operator=sparse.diags(1.0 / np.maximum(degree, 1)) @ adjacency)
    joined = np.flatnonzero(degree > 0)  # a cell whose faces all collapsed has no surface to stand on
    smooth, normal = proxy.vertices[joined], proxy.vertex_normals[joined]
    distance, nearest = spatial.cKDTree(smooth).query(v, k=min(8, len(smooth)))
    distance, nearest = distance.reshape(len(v), -1), nearest.reshape(len(v), -1)
    weight = 1.0 / np.maximum(distance, 1e-6 * cell) ** 2
    height = ((v[:, None] - smooth[nearest]) * normal[nearest]).sum(2)
    return (weight * height).sum(1) / weight.sum(1)


def rasterise(uv: np.ndarray, values: np.ndarray, depth: np.ndarray, tris: np.ndarray,
              size: int = MAP_SIZE) -> tuple[np.ndarray, np.ndarray]:
    """Interpolate per-vertex `values` (n,) or (n, k) over `tris` laid out by `uv` into a (size, size[, k]) float32
    map, the largest `depth` (nearest the viewer) winning where triangles overlap; returns (map, covered mask).
    Triangles go in batches of about RASTER_PAIRS (triangle, pixel) candidates, so a 4K map needs about 0.6 GB."""
    xy = np.stack([uv[:, 0] * size - 0.5, (1.0 - uv[:, 1]) * size - 0.5], axis=1)
    p = xy[tris]  # (T, 3, 2)
    lo = np.clip(np.ceil(p.min(1)), 0, size - 1).astype(np.int64)
    hi = np.clip(np.floor(p.max(1)), 0, size - 1).astype(np.int64)
    keep = (hi >= lo).all(1) & (p.max(1) >= 0).all(1) & (p.min(1) <= size - 1).all(1)
    tris, p, lo, hi = tris[keep], p[keep], lo[keep], hi[keep]
    span = hi - lo + 1
    count = span[:, 0] * span[:, 1]
    out, nearest = np.zeros((size * size,) + np.shape(values)[1:], np.float32), np.full(size * size, -np.inf)
    batch = np.searchsorted(np.cumsum(count), np.arange(1, count.sum() // RASTER_PAIRS + 1) * RASTER_PAIRS)
    for sel in np.split(np.arange(len(tris)), np.unique(batch)):  # in triangle order: ties go to the first
        pixel, value, z = _fragments(tris[sel], p[sel], lo[sel], span[sel], values, depth, size)
        order = np.lexsort((-z, pixel))  # per pixel, the nearest first
        pixel, value, z = pixel[order], value[order], z[order]
        first = np.ones(len(pixel), bool)
        first[1:] = pixel[1:] != pixel[:-1]
        pixel, value, z = pixel[first], value[first], z[first]
        win = z > nearest[pixel]
        out[pixel[win]], nearest[pixel[win]] = value[win], z[win]
    return out.reshape((size, size) + np.shape(values)[1:]), np.isfinite(nearest).reshape(size, size)


def _fragments(tris, p, lo, span, values, depth, size):
    """(pixel index, value, depth) of every pixel centre inside each triangle (corners `p` in pixels)."""
    count = span[:, 0] * span[:, 1]
    t = np.repeat(np.arange(len(tris)), count)  # one row per (triangle, candidate pixel)
    k = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    px, py = lo[t, 0] + k % span[t, 0], lo[t, 1] + k // span[t, 0]
    a, b, c = p[t, 0], p[t, 1], p[t, 2]
    den = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    ok = np.abs(den) > 1e-12
    den = np.where(ok, den, 1.0)
    w1 = ((px - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (py - a[:, 1])) / den
    w2 = ((b[:, 0] - a[:, 0]) * (py - a[:, 1]) - (px - a[:, 0]) * (b[:, 1] - a[:, 1])) / den
    w = np.stack([1 - w1 - w2, w1, w2], axis=1)
    inside = ok & (w >= -1e-9).all(1)
    t, px, py, w = t[inside], px[inside], py[inside], w[inside]
    corner = tris[t]
    return py * size + px, np.einsum("ij,ij...->i...", w, values[corner]), (w * depth[corner]).sum(1)


def vertex_spacing(v: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Per-vertex mean length of the edges meeting there (0 where none do): the finest detail the mesh can carry."""
    e = np.unique(np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), 1), axis=0)
    length = np.repeat(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1), 2)
    return np.bincount(e.ravel(), length, len(v)) / np.maximum(np.bincount(e.ravel(), minlength=len(v)), 1)


def smooth_limit(value: np.ndarray, sigma: np.ndarray, covered: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The map the mesh's surface carries rather than its flat facets: `value` low-passed inside `covered` by a
    Gaussian of each pixel's own `sigma` (px; the hat-weighted mix of normalised blurs at 1, 2, 4, ... px),
    which also closes gaps narrower than about the blur (edge-on slivers at nostrils and jaw left thin holes);
    returns (value, covered), unchanged where sigma <= 0.5 px."""
    level = np.clip(np.log2(np.maximum(sigma, 1e-6)) + 1, 0, None)  # k: a blur of 2^(k-1) px; 0: none
    top = int(np.ceil(level[covered].max())) if covered.any() else 0
    if top == 0:
        return value, covered
    m = covered.astype(np.float32)
    widest = 2.0 ** (top - 1)  # pixels off the scan take the spacing of the scan around them
    level = np.clip(np.where(covered, level, wide_gaussian(level * m, widest) / np.maximum(wide_gaussian(m, widest),
                                                                                           1e-6)), 0, top)
    total, weight = np.zeros_like(m), np.zeros_like(m)
    for k in range(top + 1):
        share = np.clip(1 - np.abs(level - k), 0, 1)
        total += share * (wide_gaussian(value * m, 2.0 ** (k - 1)) if k else value * m)
        weight += share * (wide_gaussian(m, 2.0 ** (k - 1)) if k else m)
    covered = weight > 0.5
    return np.where(covered, total / np.maximum(weight, 1e-6), 0.0), covered


def wide_gaussian(x: np.ndarray, sigma: float) -> np.ndarray:
    """`fft_gaussian` to under 1 % of the input's range: a wide one (4 px or more) works on the map averaged over
    f x f blocks (f about sigma / 2, a power of 2) and comes back up linearly, 0.3 s at 4096 where it took 1.2 s."""
    n = x.shape[0]
    f = min(1 << max(int(np.log2(sigma / 2)), 0), max(n // 64, 1))
    if f == 1:
        return fft_gaussian(x, sigma)
    small = np.asarray(x, np.float32).reshape(n // f, f, -1, f).mean((1, 3))
    small = fft_gaussian(small, np.sqrt(sigma ** 2 - (f * f - 1) / 12 - f * f / 6) / f)  # less the box's and lerp's
    return upsample_linear(small, f)


def upsample_linear(x: np.ndarray, f: int) -> np.ndarray:
    """(n, n) -> (f n, f n) float32, linear between pixel centres (each pixel an f x f block of the result)."""
    for axis in (0, 1):
        c = np.clip((np.arange(x.shape[axis] * f) + 0.5) / f - 0.5, 0, x.shape[axis] - 1)
        i = np.minimum(c.astype(np.int64), x.shape[axis] - 2)
        w = (c - i).astype(np.float32)
        w = np.expand_dims(w, 1 - axis)
        x = np.take(x, i, axis) * (1 - w) + np.take(x, i + 1, axis) * w
    return x.astype(np.float32)


def jaw_fade(size: int = MAP_SIZE) -> np.ndarray:
    """(size, size) float32: 1 above the canonical jaw line (iBUG 2-13, level beyond its ends), a smoothstep to 0
    over JAW_FADE_PX across it: a head-and-shoulders scan's neck joins its face below the jaw and under the
    ears, so only the frame's jaw line, where the landmarks put the scan's, can cut it off, and softly.
    Above 512 px it is drawn at 512 and brought up linearly (9 s at 4096 otherwise; the fade spans 12 px there)."""
    if size > 512:
        return upsample_linear(jaw_fade(512), size // 512)
    jaw = np.array([(u, 1 - v) for u, v in LANDMARKS_UV[2:14]]) * MAP_SIZE  # (x, y) px of the 256 frame
    jaw = np.concatenate([[[-MAP_SIZE, jaw[0, 1]]], jaw, [[2 * MAP_SIZE, jaw[-1, 1]]]])
    y, x = (np.mgrid[0:size, 0:size].astype(np.float32) + 0.5) * (MAP_SIZE / size)
    distance = np.full((size, size), np.inf, np.float32)
    for (ax, ay), (bx, by) in zip(jaw[:-1], jaw[1:]):
        t = np.clip(((x - ax) * (bx - ax) + (y - ay) * (by - ay)) / ((bx - ax) ** 2 + (by - ay) ** 2), 0, 1)
        distance = np.minimum(distance, np.hypot(x - ax - t * (bx - ax), y - ay - t * (by - ay)))
    below = np.where(y > np.interp(x, jaw[:, 0], jaw[:, 1]), distance, -distance)
    t = np.clip(0.5 - below / JAW_FADE_PX, 0, 1)
    return (t * t * (3 - 2 * t)).astype(np.float32)


def resolution_note(v: np.ndarray, tris: np.ndarray, mm_per_unit: float, pixel: float, size: int) -> str:
    """One sentence: the median edge of the face's triangles in mm against the map's `pixel` (mm), and so what
    detail the map can hold."""
    edge = np.median(np.linalg.norm(v[tris] - v[np.roll(tris, 1, axis=1)], axis=2)) * mm_per_unit
    if edge > 1.5 * pixel:  # where the facet low-pass starts to bite (FACET_SIGMA, PIXEL_SIGMA)
        return (f"the scan's edges are {edge:.1f} mm ({edge / pixel:.0f} px of this {size} map): detail finer "
                "than that is left out, so the map shows the scan's surface rather than its flat facets")
    return (f"the scan's edges are {edge:.2g} mm and the map's pixels {pixel:.2g} mm: the map keeps its detail "
            f"down to {max(edge, pixel):.2g} mm")


def face_patch(covered: np.ndarray) -> np.ndarray:
    """The face alone: the largest connected patch of what the scan covers, its holes (eyes, mouth) kept.
    Ears and the neck land beside it as patches of their own, cut off by the edge-on side of the head and
    the underside of the chin (GRAZING)."""
    labels, count = ndimage.label(covered)
    if count <= 1:
        return covered
    largest = 1 + int(np.argmax(np.bincount(labels.ravel())[1:]))
    return labels == largest


def scan_to_displacement(scan, landmarks: dict, mm_per_unit: float | None = None,
                         smoothing: int = SMOOTHING_ITERATIONS, size: int = MAP_SIZE,
                         notes: list | None = None) -> np.ndarray:
    """A scan (path or trimesh) and its landmarks -> float32 (size, size) displacement in model units; `size`
    one of MAP_SIZES, every length in pixels of the 256 frame (region, erosion, high-pass) scaled with it.
    `notes`, a list, gets the sentence saying how fine a detail the scan's edges carry (`resolution_note`)."""
    if mm_per_unit is not None:
        mm_per_unit = checked(mm_per_unit, "millimetres per scan unit", MM_PER_UNIT_LIMITS[0], MM_PER_UNIT_LIMITS[1])
    smoothing = checked(smoothing, "the smoothing iterations", 0, MAX_SMOOTHING, integer=True)
    size = checked(size, "the map size", MAP_SIZES[0], MAP_SIZES[-1], integer=True)
    size = check_size(size, "the map size")
    mesh = load_scan(scan) if isinstance(scan, (str, Path)) else scan
    bad = int((~np.isfinite(np.asarray(mesh.vertices))).any(axis=1).sum())
    if bad:
        raise ScanError(f"{bad} of the scan's {len(mesh.vertices)} vertices are not numbers (NaN or infinite); "
                        "repair the mesh (e.g. delete loose or broken vertices) and try again")
    ids = landmark_vertices(mesh, landmarks)
    fit = fit_canonical_uv(mesh.vertices, mesh.faces, ids, fix_folds=False)
    if mm_per_unit is None:
        mm_per_unit = EYE_CORNERS_MM / float(np.linalg.norm(mesh.vertices[ids["45"]] - mesh.vertices[ids["36"]]))
    cell = None if size == MAP_SIZE else SMOOTHING_CELL_MM / mm_per_unit  # 256 px: as the official maps are made
    offsets = detail_offsets(mesh, smoothing, cell) * mm_per_unit / MM_PER_MODEL_UNIT
    tris = mesh.faces[fit.region]
    normal = np.cross(fit.local[tris[:, 1]] - fit.local[tris[:, 0]], fit.local[tris[:, 2]] - fit.local[tris[:, 0]])
    tris = tris[normal[:, 2] > GRAZING * np.linalg.norm(normal, axis=1)]  # facing the viewer
    a, b = ids["36"], ids["45"]  # the map's pixel in scan units: the eye corners' distance over theirs in the map
    pixel = np.linalg.norm(mesh.vertices[b] - mesh.vertices[a]) / (np.linalg.norm(fit.uv[b] - fit.uv[a]) * size)
    # px: the surface's own edge lengths, not their layout, which squeezes edge-on and folded triangles
    spacing = vertex_spacing(mesh.vertices, tris) / pixel
    if notes is not None:
        notes.append(resolution_note(mesh.vertices, tris, mm_per_unit, pixel * mm_per_unit, size))
    raster, covered = rasterise(fit.uv, np.stack([offsets, spacing], 1), fit.local[:, 2], tris, size)
    fade = jaw_fade(size)
    covered = face_patch(covered & face_region(size) & (fade > 0))
    sigma = np.sqrt(np.maximum((FACET_SIGMA * raster[..., 1]) ** 2 - PIXEL_SIGMA ** 2, 0))  # the pixel's own blur off
    value, covered = smooth_limit(raster[..., 0], sigma, covered)
    covered &= face_region(size) & (fade > 0)
    if covered.sum() < 0.2 * size ** 2:
        raise ScanError(f"the scan covers only {covered.mean():.0%} of the canonical frame; check the landmarks "
                        "(is the face found?) and that the scan includes the front of the face")
    scale = size // MAP_SIZE
    covered = ndimage.binary_erosion(covered, iterations=scale) & ndimage.binary_fill_holes(covered)
    if size == MAP_SIZE:
        return high_pass(value.astype(np.float32), mask=covered) * fade
    # Above 256 the bilateral is left out: on a 2048 scan of 0.2 mm pores (tests/model/test_scan.py), scaled with
    # the map (diameter 40, spatial sigma 16 px: 1.7 mm) it erased every pore and took 100 s; even at 256's
    # 5 and 2 px it kept 24 % of them. Pores are shallower than its value sigma (0.05 units, 0.15 mm), so it
    # cannot tell them from noise; without it all were found.
    return high_pass(value.astype(np.float32), GAUSSIAN_SIGMA * scale, bilateral_sigma_value=0, mask=covered,
                     size=size, blur=fft_gaussian) * fade


def fft_gaussian(x: np.ndarray, sigma: float) -> np.ndarray:
    """`image_ops.gaussian_blur(x, sigma, border="reflect")` to float rounding through SciPy's FFT, one axis
    at a time: 0.5 s at 2048 where its dense filter matrices take 2.5 s (SciPy's direct filter, 3.9 s)."""
    k = gaussian_kernel(sigma).astype(np.float32)
    r = len(k) // 2
    x = np.asarray(x, np.float32)
    for axis in (1, 0):
        n = x.shape[axis]
        padded = np.pad(x, [(r, r) if a == axis else (0, 0) for a in range(2)], mode="symmetric")
        length = fft.next_fast_len(padded.shape[axis] + len(k) - 1, real=True)
        spectrum = fft.rfft(k, length).astype(np.complex64)
        y = fft.irfft(fft.rfft(padded, length, axis=axis) * (spectrum if axis == 1 else spectrum[:, None]),
                      length, axis=axis)
        x = (y[:, 2 * r:2 * r + n] if axis == 1 else y[2 * r:2 * r + n]).astype(np.float32)
    return x


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m semm_model.face.scan", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scan", help="OBJ, PLY or GLB head scan")
    p.add_argument("--landmarks", required=True, help="`NAME X Y Z` or `NAME VERTEX_ID` per line (iBUG numbers)")
    p.add_argument("--out", required=True, help="displacement map to write (.exr or 16-bit .png)")
    p.add_argument("--mm-per-unit", type=argument("--mm-per-unit", *MM_PER_UNIT_LIMITS), default=None,
                   help="millimetres per scan unit (default: from the eye-corner distance, about 90 mm)")
    p.add_argument("--smoothing", type=argument("--smoothing", 0, MAX_SMOOTHING, integer=True),
                   default=SMOOTHING_ITERATIONS, help="Taubin smoothing iterations")
    p.add_argument("--size", type=int, choices=MAP_SIZES, default=MAP_SIZE, metavar="N",
                   help=f"the map's width and height in pixels, one of {', '.join(map(str, MAP_SIZES))} "
                        "(default 256; a dense scan's pores need 2048 or more)")
    args = p.parse_args(argv)
    try:
        notes = []
        d = scan_to_displacement(args.scan, read_landmark_file(args.landmarks), args.mm_per_unit, args.smoothing,
                                 args.size, notes)
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        write_map(args.out, d)
    except (SEMMError, OSError) as exc:
        print(f"scan: {exc}", file=sys.stderr)
        return 1
    print(*(f"scan: {note}" for note in notes), sep="\n")
    print(f"{args.size} x {args.size} displacement map written to {args.out} (std {d[d != 0].std():.4f} model units)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
