"""A detailed head scan -> a displacement map in the canonical frame, ready to encode as an identity.

`python -m semm_model.scan SCAN --landmarks FILE --out MAP.exr|.png [--mm-per-unit X] [--smoothing N] [--size N]`

Steps: load (OBJ/PLY/GLB through trimesh) -> Taubin smoothing gives the face's broad shape -> each vertex's
offset from it along the smoothed normal is the detail -> every vertex gets its canonical (u, v) from the
scan's landmarks (`canonical_frame.fit_canonical_uv`) -> the offsets are rasterised straight into the
256 x 256 frame, or N x N with `--size` (up to 4096, where a dense scan's pores survive) (front-most surface
wins; surfaces seen edge-on, such as the ears, are left out, and so is everything outside the face region
real maps cover) -> the official high-pass (`high_pass`) inside it, its lengths scaled by N / 256.
Rasterising in the canonical frame directly needs no intermediate atlas (and so no xatlas) and resamples
the scan once. Landmarks are `NAME X Y Z` points (snapped to the nearest vertex) or `NAME VERTEX_ID` lines.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from .canonical_frame import (EYE_CORNERS_MM, REQUIRED_LANDMARKS, SNAP_HELP as LANDMARK_FILE_HELP, LandmarkError,
                              face_region, fit_canonical_uv, landmark_vertices as canonical_landmark_vertices,
                              read_landmark_file, require_landmarks)
from .detail_maps import MAP_SIZE, MAP_SIZES, MM_PER_MODEL_UNIT, check_size, write_map
from . import gltf_mesh
from .errors import SEMMError
from .numbers import argument, checked
from .high_pass import GAUSSIAN_SIGMA, high_pass
from .image_ops import gaussian_kernel
from .optional import fft, ndimage, sparse, spatial, trimesh

SMOOTHING_ITERATIONS = 100  # more keeps wider details in the offsets (the high-pass removes the rest)
SMOOTHING_CELL_MM = 1.0  # above 256 px the scan is smoothed clustered to cells this size, so pores stay detail
MAX_SMOOTHING = 1000
MM_PER_UNIT_LIMITS = (1e-6, 1e7)  # nanometre to 10-kilometre units: anything else is a typo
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
        mesh = trimesh.load(path, force="mesh", process=False)
    except SEMMError:
        raise
    except Exception as exc:  # trimesh raises many kinds for unreadable files
        raise ScanError(f"cannot read {path} as a mesh ({type(exc).__name__}: {exc}); use OBJ, PLY or GLB") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ScanError(f"{path} has no faces (a point cloud?); the scan must be a triangle mesh")
    return mesh


def landmark_vertices(mesh, landmarks: dict) -> dict[str, int]:
    """Landmarks as vertex ids of the scan (`canonical_frame.landmark_vertices`, shared with Blender's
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
    """Interpolate per-vertex `values` over `tris` laid out by `uv` into a (size, size) map, the largest
    `depth` (nearest the viewer) winning where triangles overlap; returns (map, covered mask). Triangles go
    in batches of about RASTER_PAIRS (triangle, pixel) candidates, so a 4K map needs about 0.6 GB."""
    xy = np.stack([uv[:, 0] * size - 0.5, (1.0 - uv[:, 1]) * size - 0.5], axis=1)
    p = xy[tris]  # (T, 3, 2)
    lo = np.clip(np.ceil(p.min(1)), 0, size - 1).astype(np.int64)
    hi = np.clip(np.floor(p.max(1)), 0, size - 1).astype(np.int64)
    keep = (hi >= lo).all(1) & (p.max(1) >= 0).all(1) & (p.min(1) <= size - 1).all(1)
    tris, p, lo, hi = tris[keep], p[keep], lo[keep], hi[keep]
    span = hi - lo + 1
    count = span[:, 0] * span[:, 1]
    out, nearest = np.zeros(size * size, np.float64), np.full(size * size, -np.inf)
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
    return out.reshape(size, size), np.isfinite(nearest).reshape(size, size)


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
    return py * size + px, (w * values[corner]).sum(1), (w * depth[corner]).sum(1)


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
                         smoothing: int = SMOOTHING_ITERATIONS, size: int = MAP_SIZE) -> np.ndarray:
    """A scan (path or trimesh) and its landmarks -> float32 (size, size) displacement in model units; `size`
    one of MAP_SIZES, every length in pixels of the 256 frame (region, erosion, high-pass) scaled with it."""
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
    facing = normal[:, 2] > GRAZING * np.linalg.norm(normal, axis=1)
    value, covered = rasterise(fit.uv, offsets, fit.local[:, 2], tris[facing], size)
    covered = face_patch(covered & face_region(size))
    if covered.sum() < 0.2 * size ** 2:
        raise ScanError(f"the scan covers only {covered.mean():.0%} of the canonical frame; check the landmarks "
                        "(is the face found?) and that the scan includes the front of the face")
    scale = size // MAP_SIZE
    covered = ndimage.binary_erosion(covered, iterations=scale) & ndimage.binary_fill_holes(covered)
    if size == MAP_SIZE:
        return high_pass(value.astype(np.float32), mask=covered)
    # Above 256 the bilateral is left out: on a 2048 scan of 0.2 mm pores (tests/test_scan.py), scaled with
    # the map (diameter 40, spatial sigma 16 px: 1.7 mm) it erased every pore and took 100 s; even at 256's
    # 5 and 2 px it kept 24 % of them. Pores are shallower than its value sigma (0.05 units, 0.15 mm), so it
    # cannot tell them from noise; without it all were found.
    return high_pass(value.astype(np.float32), GAUSSIAN_SIGMA * scale, bilateral_sigma_value=0, mask=covered,
                     size=size, blur=fft_gaussian)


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
    p = argparse.ArgumentParser(prog="python -m semm_model.scan", description=__doc__,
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
        d = scan_to_displacement(args.scan, read_landmark_file(args.landmarks), args.mm_per_unit, args.smoothing,
                                 args.size)
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        write_map(args.out, d)
    except (SEMMError, OSError) as exc:
        print(f"scan: {exc}", file=sys.stderr)
        return 1
    print(f"{args.size} x {args.size} displacement map written to {args.out} (std {d[d != 0].std():.4f} model units)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
