"""A face's wrinkle animation for a game engine (`write`), and the reference evaluation from those files alone
(`evaluate`, plain numpy: what an engine's shader must match).

The folder holds `semm_identity.png` (16-bit RGB PNG, as a layered bake's: R the face's map, G its line weight
halved, both (value - 32768) / 32768 in model units), `semm_basis_0.exr`.. (half-float RGBA EXR, 256 x 256: a
`face_basis.FaceBasis`' fields, 4 channels a texture in its `packing` order) and `semm_engine.json`, written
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
from .face_basis import FIELDS, N_INPUTS, RGBA, FaceBasis
from .io.map_files import atomic_write, identity_png, image_shape, read_identity_png, write_exr_channels
from .input_checks import checked

FORMAT_VERSION = 1
ENGINE_FILE = "semm_engine.json"
IDENTITY_FILE = "semm_identity.png"
TEXTURE_FILE = "semm_basis_{}.exr"
FORMULA = ("x = [w_0 .. w_50, years]: w_c the weight of channel c's shape key clamped to 0..1 (0 without one), "
           "years = age - age_reference; a = mixing @ x (one weight per component); for each field F of S, P, D: "
           "F = sum_k a_k * (component k's F channel) + (the mean's F channel, where packed); up() = cubic B-spline "
           "upsample of a 256 field to the identity's size (pixel centres aligned, edges clamped: a texture's "
           "Cubic filter); frame = map + up(S) + up(P) * line_weight + up(D) * map in model units, map and "
           "line_weight from the identity image (R, and G times 2); depth in mm = frame * mm_per_unit")
MAX_JSON_BYTES = 1 << 22  # a 52-component export's JSON is about 100 kB
MAX_MIXING = 1e6  # an export's mixing entries are below 1 (its components scale to 1); far larger overflow a frame
MAX_MM_PER_UNIT = 100.0  # the rig's Depth at most


class EngineExportError(InputError):
    """An engine export folder lacks a file, cannot be read, or was written by a newer version."""


def write(directory: str | os.PathLike, basis: FaceBasis, detail: np.ndarray, line_weight: np.ndarray,
          names: Mapping[int, str], mm_per_unit: float = MM_PER_MODEL_UNIT) -> Path:
    """Write the face's engine export to `directory` (made if needed; relative to the working folder, never
    empty nor a link): its identity image from `detail` and `line_weight` (N x N, e.g. the code's `detail` and
    `detail_line_weight`), the basis' textures and the JSON, whose shape-key names are `names` (channel index
    -> the face's shape-key name). The folder is held as a bake holds its own (`BakeFolder`), and its JSON is
    removed first and written last, atomically, so a folder with one is a complete export."""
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
        atomic_write(directory / ENGINE_FILE, json.dumps(_document(basis, keys, mm, detail.shape[0], textures),
                                                         indent=1).encode())
    return directory / ENGINE_FILE


def _document(basis: FaceBasis, keys: dict[int, str], mm: float, size: int, textures: list[str]) -> dict:
    """The JSON of an export (what `read` checks)."""
    return {"format": "semm_engine", "format_version": FORMAT_VERSION, "formula": FORMULA,
            "channels": [{"index": c.index, "shape_key": keys.get(c.index), "arkit": c.arkit,
                          "faceshift": c.facescape} for c in vocabulary.CHANNELS],
            "inputs": "x: the 51 channels' weights in `channels` order, then years = age - age_reference",
            "age_reference": basis.age, "mixing": basis.mixing.tolist(), "components": basis.size,
            "mm_per_unit": mm, "features": basis.features,
            "identity": {"file": IDENTITY_FILE, "size": size, "R": "map", "G": "line weight / "
                         f"{LINE_WEIGHT_SCALE:g}", "encoding": "16-bit, model units = (value - 32768) / 32768"},
            "textures": textures, "texture_size": SIZE, "texture_format": "half-float RGBA EXR, ZIP",
            "packing": basis.packing,
            "continuation": {"what": "above the canonical frame (a head's v > 1 - band[0]/256) the identity is "
                                     "read at two copies and blended, the basis at a mirrored v, and the frame "
                                     "is multiplied by a fade: semm_model.maps.continuation (copies, blend, frame_v, "
                                     "fade) is the reference", "band_rows": list(continuation.BAND),
                             "fade_rows": list(continuation.FADE_ROWS),
                             "stagger": [list(s) for s in continuation.STAGGER],
                             "shift": continuation.SHIFT, "sides": list(continuation.SIDES),
                             "edge_fade_px": continuation.EDGE_FADE_PX}}


def evaluate(directory: str | os.PathLike, weights: Mapping[str, float], age: float) -> np.ndarray:
    """The frame (N x N float32, model units) for shape-key `weights` (name -> value) and `age` in years, from
    the export's files alone."""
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
    a = np.asarray(doc["mixing"], np.float64) @ x
    textures = [_read_texture(directory / name) for name in doc["textures"]]
    fields = np.zeros((3, SIZE, SIZE), np.float32)
    for p in doc["packing"]:
        plane = textures[p["texture"]][..., RGBA.index(p["channel"])]
        fields[FIELDS.index(p["field"])] += plane if p["component"] == "mean" else np.float32(a[p["component"]]) * plane
    path, size = directory / doc["identity"]["file"], doc["identity"]["size"]
    try:
        detail, weight = read_identity_png(path, size)
    except DetailMapError as exc:
        raise EngineExportError(f"{path} is not the {size} x {size} identity image {ENGINE_FILE} lists ({exc}): "
                                "write the export again") from None
    return compose(fields, detail, weight)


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
    textures = get(doc, "textures")
    most = -(-3 * (k + 1) // 4)  # 3 fields a component and the mean's, 4 a texture
    need(isinstance(textures, list) and all(map(_plain, textures)), '"textures"', textures,
         "a list of plain file names")
    need(len(set(textures)) == len(textures) and identity["file"] not in textures, '"textures"', textures,
         "a list of distinct files (each listed once, none the identity)")
    need(1 <= len(textures) <= most, '"textures"', textures, f"a list of 1 to {most} files")
    need(get(doc, "texture_size") == SIZE and _integer(doc["texture_size"]), '"texture_size"',
         get(doc, "texture_size"), str(SIZE))
    packing = get(doc, "packing")
    need(isinstance(packing, list) and 1 <= len(packing) <= 4 * len(textures), '"packing"', packing,
         f"a list of 1 to {4 * len(textures)} texture channels")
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
    slots = {(p["texture"], p["channel"]) for p in packing}
    held = {(p["component"], p["field"]) for p in packing}
    need(len(slots) == len(held) == len(packing) and {p["component"] for p in packing} - {"mean"} == set(range(k)),
         '"packing"', packing, "each component's fields once each, in distinct texture channels")
    missing_files = [f for f in [identity["file"], *textures] if not (directory / f).is_file()]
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


def _read_texture(path: Path) -> np.ndarray:
    """A basis texture (256, 256, 4) float32; its size is read from its header before any pixel."""
    try:
        pixels = None
        if image_shape(path, SIZE * SIZE * 4 * 4) == (SIZE, SIZE):
            with OpenEXR.File(str(path)) as f:
                pixels = np.array(f.channels()["RGBA"].pixels, np.float32)
    except Exception:
        pixels = None
    if pixels is None or pixels.shape != (SIZE, SIZE, 4) or not np.isfinite(pixels).all():
        raise EngineExportError(f"{path} is not a 256 x 256 RGBA basis texture: write the export again")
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
