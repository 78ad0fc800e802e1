"""A face's wrinkle animation for a game engine (`write`), and the reference evaluation from those files alone
(`evaluate`, plain numpy: what an engine's shader must match).

The folder holds `semm_identity.png` (16-bit RGB PNG, as a layered bake's: R the face's map, G its line weight
halved, both (value - 32768) / 32768 in model units), `semm_basis_0.exr`.. (half-float RGBA EXR, 256 x 256: a
`face_basis.FaceBasis`' fields, 4 channels a texture in its `packing` order, or "atlas" (format 3) tiles of
them in larger textures; "per_input": component k is input k's own fields, so a is the inputs scaled,
mixing's diagonal) and `semm_engine.json`, written
last, so a folder with it is complete. Per frame: x = [the 51 channels' shape-key weights clamped to 0..1,
years = age - age_reference], a = M x, fields = mean + sum_k a_k C_k, frame = map + up(S) + up(P) * line weight
+ up(D) * map, up the cubic B-spline upsample to the map's size (a texture's Cubic filter), depth in mm =
frame * mm_per_unit. `evaluate` refuses shape-key names the file does not list (a typo would silently be 0);
listed keys not given are 0.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import OpenEXR

from .maps import continuation
from . import vocabulary
from .io.bake_files import BakeFolder, remove_stale_temporaries
from .change_model import SIZE, compose
from .maps.detail_maps import LINE_WEIGHT_SCALE, MAP_SIZES, MM_PER_MODEL_UNIT, check_map
from .errors import DetailMapError, InputError
from .face_basis import FIELDS, GUTTER, MAX_TILES, N_INPUTS, RGBA, UV_RANGE, FaceBasis, texture_plane
from .io.map_files import atomic_write, identity_png, image_shape, read_identity_png, write_exr_channels
from .input_checks import checked
from .region_strengths import ACTIVATION_FLOOR, REGIONS, RegionStrengths, mask_textures

FORMAT_VERSION = 3  # 2: an optional "regions" block (per-region strength); 3: an optional "atlas" block (the
# basis in atlases of tiles); an export with neither is written as 1
ENGINE_FILE = "semm_engine.json"
IDENTITY_FILE = "semm_identity.png"
TEXTURE_FILE = "semm_basis_{}.exr"
REGION_FILE = "semm_regions_{}.exr"  # the region masks, 4 a texture (R, G, B, A) in the regions' order
REGION_FORMULA = ("per region r (names order): act_r = max over channels c of w_c * drive[c][r] (1 for every r "
                  "when drive is null); g_r = strength_r * max(act_r, 0.001) ** (curve_r - 1); h_r = strength_r; "
                  "G = overall * (1 + sum_r mask_r * (g_r - 1)), H = overall * (1 + sum_r mask_r * (h_r - 1)), "
                  "mask_r from its texture channel (256, same coordinates as the basis); the fields become "
                  "G * sum_k (mixing[k][0..50] @ w) * C_k + H * (mean + sum_k mixing[k][51] * years * C_k)")
FORMULA = ("x = [w_0 .. w_50, years]: w_c the weight of channel c's shape key clamped to 0..1 (0 without one), "
           "years = age - age_reference; a = mixing @ x (one weight per component); for each field F of S, P, D: "
           "F = sum_k a_k * (component k's F channel) + (the mean's F channel, where packed); up() = cubic B-spline "
           "upsample of a 256 field to the identity's size (pixel centres aligned, edges clamped: a texture's "
           "Cubic filter); frame = map + up(S) + up(P) * line_weight + up(D) * map in model units, map and "
           "line_weight from the identity image (R, and G times 2); depth in mm = frame * mm_per_unit")
ATLAS_FORMULA = ("each texture holds tiles x tiles tiles of 256 x 256 texels with a gutter of edge copies round "
                 "each; a packing entry's tile [row, column] counts from the top left; read a tile's fields at "
                 "its own uv (v up) clamped to uv_range, then at uv * scale + offset in its texture: scale = "
                 "256 / texture_size, offset = ((column * (256 + 2 * gutter) + gutter) / texture_size, "
                 "(texture_size - row * (256 + 2 * gutter) - gutter - 256) / texture_size), as a 256 x 256 "
                 "texture with EXTEND reads")
MAX_JSON_BYTES = 1 << 22  # a 52-component export's JSON is about 100 kB
MAX_MIXING = 1e6  # an export's mixing entries are below 1 (its components scale to 1); far larger overflow a frame
MAX_MM_PER_UNIT = 100.0  # the rig's Depth at most


class EngineExportError(InputError):
    """An engine export folder lacks a file, cannot be read, or was written by a newer version."""


def write(directory: str | os.PathLike, basis: FaceBasis, detail: np.ndarray, line_weight: np.ndarray,
          names: Mapping[int, str], mm_per_unit: float = MM_PER_MODEL_UNIT, regions: RegionStrengths | None = None,
          region_drive: np.ndarray | None = None) -> Path:
    """Write the face's engine export to `directory` (made if needed; relative to the working folder, never
    empty nor a link): its identity image from `detail` and `line_weight` (N x N, e.g. the code's `detail` and
    `detail_line_weight`), the basis' textures and the JSON, whose shape-key names are `names` (channel index
    -> the face's shape-key name). The folder is held as a bake holds its own (`BakeFolder`), and its JSON is
    removed first and written last, atomically, so a folder with one is a complete export. With `regions`
    (`RegionStrengths`) it also holds the region masks and their weights (format version 2; without, the
    files are as version 1 wrote them), and `region_drive` ((51, regions), `ChangeModel.region_drive`; None:
    the curves do nothing, as for a model without a change model) for the curves."""
    if not str(directory).strip():
        raise EngineExportError("the output folder is empty; name the folder to write the engine export into")
    directory = Path(directory).absolute()
    if directory.is_symlink():
        raise EngineExportError(f"{directory} is a link; export into the folder it points to "
                                f"({os.path.realpath(directory)}) or another folder")
    detail = check_map(detail, "the face's map", size=None, limit=1.0)
    weight = check_map(line_weight, "the line weight", size=detail.shape[0], limit=LINE_WEIGHT_SCALE)
    keys = _shape_keys(names)
    mm = checked(mm_per_unit, "mm_per_unit", hi=MAX_MM_PER_UNIT)
    if mm <= 0:
        raise InputError(f"mm_per_unit (the rig's Depth) is {mm:g}, so the export would show no wrinkles; set a "
                         f"depth above 0 mm per unit ({MM_PER_MODEL_UNIT:g} is FaceScape's) and export again")
    if regions is not None and not isinstance(regions, RegionStrengths):
        raise InputError(f"regions must be a RegionStrengths, not {type(regions).__name__}")
    drive = None if region_drive is None else np.asarray(region_drive, np.float64)
    if drive is not None and (drive.shape != (vocabulary.N_CHANNELS, len(REGIONS)) or not np.isfinite(drive).all()
                              or drive.min() < 0 or drive.max() > 1):
        raise InputError(f"region_drive must be finite (51, {len(REGIONS)}) values 0..1 "
                         "(ChangeModel.region_drive), not of shape {np.shape(region_drive)}")
    with BakeFolder(directory, "engine export"):
        remove_stale_temporaries(directory)
        (directory / ENGINE_FILE).unlink(missing_ok=True)
        atomic_write(directory / IDENTITY_FILE, identity_png(detail, weight))
        textures = []
        for i, texture in enumerate(basis.textures()):
            textures.append(TEXTURE_FILE.format(i))
            write_exr_channels(directory / textures[-1], {"RGBA": texture}, half=True)
        stale = len(textures)  # a larger basis' textures from an earlier export, which the JSON no longer lists
        while (directory / TEXTURE_FILE.format(stale)).is_file():
            (directory / TEXTURE_FILE.format(stale)).unlink()
            stale += 1
        doc = _document(basis, keys, mm, detail.shape[0], textures)
        if basis.tiles > 1:
            doc["format_version"] = 3
            doc["atlas"] = {"formula": ATLAS_FORMULA, "tiles": basis.tiles, "tile_size": SIZE, "gutter": GUTTER,
                            "uv_range": list(UV_RANGE)}
        masks = []
        if regions is not None:
            for i, planes in enumerate(mask_textures()):
                masks.append(REGION_FILE.format(i))
                write_exr_channels(directory / masks[-1], {"RGBA": planes}, half=True)
            doc["format_version"] = max(doc["format_version"], 2)
            doc["regions"] = {"formula": REGION_FORMULA, "names": list(REGIONS), "masks": masks,
                              "strength": regions.strength, "strengths": [regions.strengths[r] for r in REGIONS],
                              "curves": [regions.curves[r] for r in REGIONS],
                              "drive": None if drive is None else drive.tolist()}
        stale = len(masks)
        while (directory / REGION_FILE.format(stale)).is_file():
            (directory / REGION_FILE.format(stale)).unlink()
            stale += 1
        atomic_write(directory / ENGINE_FILE, json.dumps(doc, indent=1).encode())
    return directory / ENGINE_FILE


def _document(basis: FaceBasis, keys: dict[int, str], mm: float, size: int, textures: list[str]) -> dict:
    """The JSON of an export (what `read` checks)."""
    return {"format": "semm_engine", "format_version": 1, "formula": FORMULA,
            "channels": [{"index": c.index, "shape_key": keys.get(c.index), "arkit": c.arkit,
                          "faceshift": c.facescape} for c in vocabulary.CHANNELS],
            "inputs": "x: the 51 channels' weights in `channels` order, then years = age - age_reference",
            "age_reference": basis.age, "mixing": basis.mixing.tolist(), "components": basis.size,
            "per_input": basis.per_input,  # component k is input k's fields: a_k = mixing[k][k] * x_k
            "mm_per_unit": mm, "features": basis.features,
            "identity": {"file": IDENTITY_FILE, "size": size, "R": "map", "G": "line weight / "
                         f"{LINE_WEIGHT_SCALE:g}", "encoding": "16-bit, model units = (value - 32768) / 32768"},
            "textures": textures, "texture_size": basis.texture_size, "texture_format": "half-float RGBA EXR, ZIP",
            "packing": basis.packing,
            "continuation": {"what": "above the canonical frame (a head's v > 1 - band[0]/256) the identity is "
                                     "read at two copies and blended, the basis at a mirrored v, and the frame "
                                     "is multiplied by a fade: semm_model.maps.continuation (copies, blend, frame_v, "
                                     "fade) is the reference", "band_rows": list(continuation.BAND),
                             "fade_rows": list(continuation.FADE_ROWS),
                             "stagger": [list(s) for s in continuation.STAGGER],
                             "shift": continuation.SHIFT, "sides": list(continuation.SIDES),
                             "edge_fade_px": continuation.EDGE_FADE_PX}}


def evaluate(directory: str | os.PathLike, weights: Mapping[str, float], age: float,
             regions: RegionStrengths | None = None) -> np.ndarray:
    """The frame (N x N float32, model units) for shape-key `weights` (name -> value) and `age` in years, from
    the export's files alone; with its region weights (its "regions" block), or `regions` instead (as an
    engine animates them; an export without region masks takes none but the defaults)."""
    doc, directory = read(directory), Path(directory)
    keys: dict[str, list[int]] = {}
    for c in doc["channels"]:
        if c["shape_key"] is not None:
            keys.setdefault(c["shape_key"], []).append(c["index"])
    if not isinstance(weights, Mapping):
        raise InputError(f"weights must map shape-key names to values, got {type(weights).__name__}")
    unknown = [n for n in weights if n not in keys]
    if unknown:
        raise InputError(f"shape keys {', '.join(map(repr, unknown[:5]))} drive no channel of this export; pass "
                         f"only the keys its {ENGINE_FILE} lists (e.g. {', '.join(map(repr, list(keys)[:3]))})")
    x = np.zeros(N_INPUTS)
    for name, value in weights.items():
        x[keys[name]] = np.clip(checked(value, f"the weight of shape key {name!r}"), 0.0, 1.0)
    x[-1] = vocabulary.check_age(age) - doc["age_reference"]
    if regions is not None and not isinstance(regions, RegionStrengths):
        raise InputError(f"regions must be a RegionStrengths, not {type(regions).__name__}")
    block = doc.get("regions")
    if regions is None and block is not None:
        regions = RegionStrengths(block["strength"], dict(zip(REGIONS, block["strengths"])),
                                  dict(zip(REGIONS, block["curves"])))
    if regions is not None and not regions.is_default and block is None:
        raise EngineExportError(f"{directory} holds no region masks, so region strengths cannot apply: export it "
                                "again with its regions")
    mixing = np.asarray(doc["mixing"], np.float64)
    textures = [_read_texture(directory / name, doc["texture_size"]) for name in doc["textures"]]
    if regions is None or regions.is_default:
        fields = _fields(doc, textures, mixing @ x, True)
    else:
        moving = x.copy()
        moving[-1] = 0.0
        masks = np.concatenate([_read_texture(directory / name, SIZE) for name in block["masks"]], axis=2)
        masks = masks.transpose(2, 0, 1)[:len(REGIONS)]
        drive = None if block["drive"] is None else np.asarray(block["drive"], np.float64)
        act = (np.ones(len(REGIONS)) if drive is None
               else np.clip((x[:-1, None] * drive).max(0, initial=0.0), 0.0, 1.0))
        s = np.array([regions.strengths[r] for r in REGIONS])
        p = np.array([regions.curves[r] for r in REGIONS])
        gain = [np.float32(regions.strength) * (np.float32(1.0) + np.tensordot((g - 1.0).astype(np.float32), masks, 1))
                for g in (s * np.maximum(act, ACTIVATION_FLOOR) ** (p - 1.0), s)]
        fields = (gain[0] * _fields(doc, textures, mixing @ moving, False)
                  + gain[1] * _fields(doc, textures, mixing @ (x - moving), True)).astype(np.float32)
    path, size = directory / doc["identity"]["file"], doc["identity"]["size"]
    try:
        detail, weight = read_identity_png(path, size)
    except DetailMapError as exc:
        raise EngineExportError(f"{path} is not the {size} x {size} identity image {ENGINE_FILE} lists ({exc}): "
                                "write the export again") from None
    return compose(fields, detail, weight)


def _fields(doc: dict, textures: list[np.ndarray], a: np.ndarray, mean: bool) -> np.ndarray:
    """sum_k a_k C_k (3, 256, 256) float32 from the export's textures, plus the mean where `mean`."""
    fields = np.zeros((3, SIZE, SIZE), np.float32)
    for p in doc["packing"]:
        plane = texture_plane(textures[p["texture"]], p)
        if p["component"] != "mean":
            fields[FIELDS.index(p["field"])] += np.float32(a[p["component"]]) * plane
        elif mean:
            fields[FIELDS.index(p["field"])] += plane
    return fields


def read(directory: str | os.PathLike) -> dict:
    """The export's `semm_engine.json`, checked against what `write` writes in this one place (every field
    `evaluate` or an engine uses: types, ranges, the mixing matrix, the packing, plain and distinct file
    names) and its files present; EngineExportError naming the first field that does not fit."""
    directory = Path(directory)
    path = directory / ENGINE_FILE
    if not path.is_file():
        raise EngineExportError(f"{directory} holds no {ENGINE_FILE}: choose a folder written by engine_export.write")
    if path.stat().st_size > MAX_JSON_BYTES:
        raise EngineExportError(f"{path} is {path.stat().st_size / 2**20:.0f} MiB, far more than an export's "
                                "JSON (about 100 kB): write the export again")
    try:
        doc = json.loads(path.read_bytes(), parse_constant=_no_constant)
        version = doc["format_version"]
    except (ValueError, KeyError, TypeError, IndexError, RecursionError):  # NaN, Infinity, nesting 100,000 deep
        raise EngineExportError(f"{path} is not a readable SEMM engine file: write the export again") from None
    if _integer(version) and version > FORMAT_VERSION:
        raise EngineExportError(f"{path} has format version {version}, newer than this SEMM reads "
                                f"({FORMAT_VERSION}): update SEMM")
    if not _integer(version) or version < 1:
        raise EngineExportError(f"{path} has format version {_short(version)}, not a version SEMM writes (1 to "
                                f"{FORMAT_VERSION}): write the export again")

    def need(ok: bool, where: str, value, want: str) -> None:
        if not ok:
            raise EngineExportError(f"{path} is corrupt: its {where} is {_short(value)}, not {want}; write the "
                                    "export again")

    missing = object()
    get = lambda obj, key: obj.get(key, missing) if isinstance(obj, dict) else missing  # noqa: E731
    need(get(doc, "format") == "semm_engine", '"format"', get(doc, "format"), '"semm_engine"')
    k = get(doc, "components")
    need(_integer(k) and 1 <= k <= N_INPUTS, '"components"', k, f"a whole number 1..{N_INPUTS}")
    mixing = get(doc, "mixing")
    need(isinstance(mixing, list) and len(mixing) == k and all(
        isinstance(row, list) and len(row) == N_INPUTS and all(_number(v, MAX_MIXING) for v in row) for row in mixing),
        '"mixing"', mixing, f"{k} rows of {N_INPUTS} numbers within +-{MAX_MIXING:g}")
    per_input = get(doc, "per_input")  # absent in exports from before the per-input layout
    need(per_input is missing or per_input is False or (per_input is True and k == N_INPUTS and not np.any(
        np.asarray(mixing) - np.diag(np.diag(mixing)))), '"per_input"', per_input,
         f"false, or true with {N_INPUTS} components mixed by a diagonal matrix")
    lo, hi = vocabulary.AGE_LIMITS
    age = get(doc, "age_reference")
    need(_number(age) and lo <= age <= hi, '"age_reference"', age, f"an age in years {lo:g}..{hi:g}")
    mm = get(doc, "mm_per_unit")
    need(_number(mm) and 0 < mm <= MAX_MM_PER_UNIT, '"mm_per_unit"', mm, f"a depth above 0 and at most "
         f"{MAX_MM_PER_UNIT:g} mm per unit")
    features = get(doc, "features")
    need(_number(features) and 0 <= features <= 1, '"features"', features, "a strength 0..1")
    need(isinstance(get(doc, "continuation"), dict), '"continuation"', get(doc, "continuation"), "an object")
    channels = get(doc, "channels")
    need(isinstance(channels, list) and len(channels) == vocabulary.N_CHANNELS, '"channels"', channels,
         f"a list of the {vocabulary.N_CHANNELS} channels")
    for i, c in enumerate(channels):
        need(isinstance(c, dict), f"channel {i}", c, "an object")
        need(_integer(get(c, "index")) and c["index"] == i, f"channel {i}'s index", get(c, "index"), str(i))
        key = get(c, "shape_key")
        need(key is None or (isinstance(key, str) and bool(key.strip())), f"channel {i}'s shape_key", key,
             "a shape-key name or null")
    identity = get(doc, "identity")
    need(isinstance(identity, dict) and _plain(get(identity, "file")), '"identity"', identity,
         "an object naming its image file (a plain file name)")
    need(get(identity, "size") in MAP_SIZES and _integer(identity["size"]), "identity size",
         get(identity, "size"), f"one of {', '.join(map(str, MAP_SIZES))}")
    atlas = get(doc, "atlas")
    tiles = 1
    if atlas is not missing:
        tiles = get(atlas, "tiles")
        need(version >= 3 and isinstance(atlas, dict) and _integer(tiles) and 2 <= tiles <= MAX_TILES
             and get(atlas, "tile_size") == SIZE and get(atlas, "gutter") == GUTTER, '"atlas"', atlas,
             f"an object (format version 3) of 2 to {MAX_TILES} tiles a side, tile_size {SIZE}, gutter {GUTTER}")
    side = SIZE if tiles == 1 else tiles * (SIZE + 2 * GUTTER)
    textures = get(doc, "textures")
    most = -(-3 * (k + 1) // (4 * tiles * tiles))  # 3 fields a component and the mean's, 4 a tile
    need(isinstance(textures, list) and all(map(_plain, textures)), '"textures"', textures,
         "a list of plain file names")
    need(len(set(textures)) == len(textures) and identity["file"] not in textures, '"textures"', textures,
         "a list of distinct files (each listed once, none the identity)")
    need(1 <= len(textures) <= most, '"textures"', textures, f"a list of 1 to {most} files")
    need(get(doc, "texture_size") == side and _integer(doc["texture_size"]), '"texture_size"',
         get(doc, "texture_size"), str(side))
    packing = get(doc, "packing")
    need(isinstance(packing, list) and 1 <= len(packing) <= 4 * tiles * tiles * len(textures), '"packing"', packing,
         f"a list of 1 to {4 * tiles * tiles * len(textures)} texture channels")
    for i, p in enumerate(packing):
        need(isinstance(p, dict), f"packing entry {i}", p, "an object")
        need(get(p, "field") in FIELDS and isinstance(p["field"], str), f"packing entry {i}'s field",
             get(p, "field"), " or ".join(FIELDS))
        need(get(p, "channel") in tuple(RGBA) and isinstance(p["channel"], str), f"packing entry {i}'s channel",
             get(p, "channel"), "one of " + ", ".join(RGBA))
        need(_integer(get(p, "texture")) and 0 <= p["texture"] < len(textures), f"packing entry {i}'s texture",
             get(p, "texture"), f"a texture's number 0..{len(textures) - 1}")
        c = get(p, "component")
        need(c == "mean" or (_integer(c) and 0 <= c < k), f"packing entry {i}'s component", c,
             f'"mean" or a component 0..{k - 1}')
        tile = get(p, "tile")
        need((tile is missing) == (tiles == 1) and (tile is missing or (
            isinstance(tile, list) and len(tile) == 2 and all(_integer(t) and 0 <= t < tiles for t in tile))),
             f"packing entry {i}'s tile", tile, f"[row, column] in 0..{tiles - 1} in an atlas, absent without")
    slots = {(p["texture"], *p.get("tile", ()), p["channel"]) for p in packing}
    held = {(p["component"], p["field"]) for p in packing}
    need(len(slots) == len(held) == len(packing) and {p["component"] for p in packing} - {"mean"} == set(range(k)),
         '"packing"', packing, "each component's fields once each, in distinct texture channels")
    block = get(doc, "regions")
    masks = []
    if block is not missing:
        need(version >= 2 and isinstance(block, dict), '"regions"', block, "an object (format version 2)")
        need(get(block, "names") == list(REGIONS), "regions' names", get(block, "names"),
             f"the {len(REGIONS)} regions {', '.join(REGIONS[:3])}, ...")
        need(_number(get(block, "strength")) and 0 <= block["strength"] <= 2, "regions' strength",
             get(block, "strength"), "a strength 0..2")
        for name, lo, hi in (("strengths", 0.0, 2.0), ("curves", 0.25, 2.0)):
            values = get(block, name)
            need(isinstance(values, list) and len(values) == len(REGIONS) and all(
                _number(v) and lo <= v <= hi for v in values), f"regions' {name}", values,
                 f"{len(REGIONS)} numbers {lo:g}..{hi:g}")
        drive = get(block, "drive")
        need(drive is None or (isinstance(drive, list) and len(drive) == vocabulary.N_CHANNELS and all(
            isinstance(row, list) and len(row) == len(REGIONS) and all(_number(v) and 0 <= v <= 1 for v in row)
            for row in drive)), "regions' drive", drive, f"null or 51 rows of {len(REGIONS)} numbers 0..1")
        masks = get(block, "masks")
        need(isinstance(masks, list) and len(masks) == -(-len(REGIONS) // 4) and all(map(_plain, masks))
             and len(set(masks)) == len(masks) and not set(masks) & {identity["file"], *textures},
             "regions' masks", masks, f"{-(-len(REGIONS) // 4)} distinct plain file names, none another's")
    missing_files = [f for f in [identity["file"], *textures, *masks] if not (directory / f).is_file()]
    if missing_files:
        raise EngineExportError(f"{directory} lacks {', '.join(missing_files[:5])}, which {ENGINE_FILE} lists: write "
                                "the export again")
    return doc


def _no_constant(name: str):
    """json's hook for NaN and Infinity, which no export holds."""
    raise ValueError(name)


def _integer(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _number(value, limit: float = math.inf) -> bool:
    """A finite JSON number (not a bool) within +-`limit`."""
    try:
        return (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                and abs(value) <= limit)
    except OverflowError:  # an integer of hundreds of digits
        return False


def _plain(name) -> bool:
    """A file name alone (no folder, no '..'), as `write` writes them."""
    return (isinstance(name, str) and name not in ("", ".", "..") and Path(name).name == name
            and not {"\\", "\0"} & set(name))


def _short(value) -> str:
    """A JSON value in a message, cut to 40 characters."""
    try:
        text = repr(value)
    except RecursionError:  # nested nearly as deep as the parser goes
        return "a value nested hundreds deep"
    return text if len(text) <= 40 else text[:37] + "..."


def _read_texture(path: Path, size: int) -> np.ndarray:
    """A basis texture or atlas (size, size, 4) float32; its size is read from its header before any pixel."""
    try:
        pixels = None
        if image_shape(path, size * size * 4 * 4) == (size, size):
            with OpenEXR.File(str(path)) as f:
                pixels = np.array(f.channels()["RGBA"].pixels, np.float32)
    except Exception:
        pixels = None
    if pixels is None or pixels.shape != (size, size, 4) or not np.isfinite(pixels).all():
        raise EngineExportError(f"{path} is not a {size} x {size} RGBA basis texture: write the export again")
    return pixels


def _shape_keys(names: Mapping[int, str]) -> dict[int, str]:
    """`names` checked: channel indices 0..50 to non-empty shape-key names."""
    if not isinstance(names, Mapping):
        raise InputError(f"names must map channel indices (0..50) to shape-key names, got {type(names).__name__}")
    out = {}
    for index, name in names.items():
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < N_INPUTS - 1:
            raise InputError(f"names' keys must be channel indices 0..50, got {index!r}")
        if not isinstance(name, str) or not name.strip():
            raise InputError(f"channel {index}'s shape-key name must be a non-empty string, got {name!r}")
        out[int(index)] = name
    return out
