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
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import OpenEXR

from . import continuation, vocabulary
from .change_model import SIZE, compose
from .detail_maps import (LINE_WEIGHT_SCALE, MM_PER_MODEL_UNIT, atomic_write, check_map, identity_png,
                          read_identity_png, write_exr_channels)
from .errors import InputError
from .face_basis import FIELDS, N_INPUTS, RGBA, FaceBasis
from .numbers import checked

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


class EngineExportError(InputError):
    """An engine export folder lacks a file, cannot be read, or was written by a newer version."""


def write(directory: str | os.PathLike, basis: FaceBasis, detail: np.ndarray, line_weight: np.ndarray,
          names: Mapping[int, str], mm_per_unit: float = MM_PER_MODEL_UNIT) -> Path:
    """Write the face's engine export to `directory` (made if needed): its identity image from `detail` and
    `line_weight` (N x N, e.g. the code's `detail` and `detail_line_weight`), the basis' textures and the
    JSON, whose shape-key names are `names` (channel index -> the face's shape-key name); atomic files."""
    directory = Path(directory)
    detail = check_map(detail, "the face's map", size=None)
    weight = check_map(line_weight, "the line weight", size=detail.shape[0])
    keys = _shape_keys(names)
    mm = checked(mm_per_unit, "mm_per_unit", positive=True)
    directory.mkdir(parents=True, exist_ok=True)
    atomic_write(directory / IDENTITY_FILE, identity_png(detail, weight))
    textures = []
    for i, texture in enumerate(basis.textures()):
        textures.append(TEXTURE_FILE.format(i))
        write_exr_channels(directory / textures[-1], {"RGBA": texture}, half=True)
    doc = {"format": "semm_engine", "format_version": FORMAT_VERSION, "formula": FORMULA,
           "channels": [{"index": c.index, "shape_key": keys.get(c.index), "arkit": c.arkit, "faceshift": c.facescape}
                        for c in vocabulary.CHANNELS],
           "inputs": "x: the 51 channels' weights in `channels` order, then years = age - age_reference",
           "age_reference": basis.age, "mixing": basis.mixing.tolist(), "components": basis.size,
           "mm_per_unit": mm, "features": basis.features,
           "identity": {"file": IDENTITY_FILE, "size": detail.shape[0], "R": "map", "G": "line weight / "
                        f"{LINE_WEIGHT_SCALE:g}", "encoding": "16-bit, model units = (value - 32768) / 32768"},
           "textures": textures, "texture_size": SIZE, "texture_format": "half-float RGBA EXR, ZIP",
           "packing": basis.packing,
           "continuation": {"what": "above the canonical frame (a head's v > 1 - band[0]/256) the identity is "
                                    "read at two copies and blended, the basis at a mirrored v, and the frame "
                                    "is multiplied by a fade: semm_model.continuation (copies, blend, frame_v, "
                                    "fade) is the reference", "band_rows": list(continuation.BAND),
                            "fade_rows": list(continuation.FADE_ROWS),
                            "stagger": [list(s) for s in continuation.STAGGER],
                            "shift": continuation.SHIFT, "sides": list(continuation.SIDES),
                            "edge_fade_px": continuation.EDGE_FADE_PX}}
    atomic_write(directory / ENGINE_FILE, json.dumps(doc, indent=1).encode())
    stale = len(textures)  # a larger basis' textures from an earlier export, which the JSON no longer lists
    while (directory / TEXTURE_FILE.format(stale)).is_file():
        (directory / TEXTURE_FILE.format(stale)).unlink()
        stale += 1
    return directory / ENGINE_FILE


def evaluate(directory: str | os.PathLike, weights: Mapping[str, float], age: float) -> np.ndarray:
    """The frame (N x N float32, model units) for shape-key `weights` (name -> value) and `age` in years, from
    the export's files alone."""
    doc, directory = read(directory), Path(directory)
    keys: dict[str, list[int]] = {}
    for c in doc["channels"]:
        if c.get("shape_key") is not None:
            keys.setdefault(c["shape_key"], []).append(int(c["index"]))
    if not isinstance(weights, Mapping):
        raise InputError(f"weights must map shape-key names to values, got {type(weights).__name__}")
    unknown = [n for n in weights if n not in keys]
    if unknown:
        raise InputError(f"shape keys {', '.join(map(repr, unknown[:5]))} drive no channel of this export; pass "
                         f"only the keys its {ENGINE_FILE} lists (e.g. {', '.join(map(repr, list(keys)[:3]))})")
    x = np.zeros(N_INPUTS)
    for name, value in weights.items():
        x[keys[name]] = np.clip(checked(value, f"the weight of shape key {name!r}"), 0.0, 1.0)
    x[-1] = vocabulary.check_age(age) - float(doc["age_reference"])
    a = np.asarray(doc["mixing"], np.float64) @ x
    textures = [_read_texture(directory / name) for name in doc["textures"]]
    fields = np.zeros((3, SIZE, SIZE), np.float32)
    for p in doc["packing"]:
        plane = textures[p["texture"]][..., RGBA.index(p["channel"])]
        fields[FIELDS.index(p["field"])] += plane if p["component"] == "mean" else np.float32(a[p["component"]]) * plane
    detail, weight = read_identity_png(directory / doc["identity"]["file"])
    return compose(fields, detail, weight)


def read(directory: str | os.PathLike) -> dict:
    """The export's `semm_engine.json`, checked: its version, its mixing matrix and packing, its files present."""
    directory = Path(directory)
    path = directory / ENGINE_FILE
    if not path.is_file():
        raise EngineExportError(f"{directory} holds no {ENGINE_FILE}: choose a folder written by engine_export.write")
    try:
        doc = json.loads(path.read_bytes())
        version = doc["format_version"]
    except (ValueError, KeyError, TypeError):
        raise EngineExportError(f"{path} is not a readable SEMM engine file: write the export again") from None
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise EngineExportError(f"{path} has format version {version!r}, newer than this SEMM reads "
                                f"({FORMAT_VERSION}): update SEMM")
    try:
        mixing = np.asarray(doc["mixing"], np.float64)
        k, used = mixing.shape[0], {p["component"] for p in doc["packing"]} - {"mean"}
        ok = (mixing.shape == (k, N_INPUTS) and np.isfinite(mixing).all() and used == set(range(k))
              and len(doc["channels"]) == vocabulary.N_CHANNELS
              and all(p["field"] in FIELDS and p["channel"] in RGBA and 0 <= p["texture"] < len(doc["textures"])
                      for p in doc["packing"]))
        files = [doc["identity"]["file"], *doc["textures"]]
        ok = ok and all(isinstance(f, str) and Path(f).name == f for f in files)
    except (ValueError, KeyError, TypeError):
        ok = False
    if not ok:
        raise EngineExportError(f"{path} is corrupt (its mixing matrix, packing or file list do not fit): "
                                "write the export again")
    missing = [f for f in files if not (directory / f).is_file()]
    if missing:
        raise EngineExportError(f"{directory} lacks {', '.join(missing)}, which {ENGINE_FILE} lists: write the "
                                "export again")
    return doc


def _read_texture(path: Path) -> np.ndarray:
    """A basis texture (256, 256, 4) float32."""
    try:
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
