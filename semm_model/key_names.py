"""Names to channels: which of the 51 channels a shape-key or capture name drives (any rig's spelling), and
expression vectors given by such names or as numbers, with the paper's 29-column condition."""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from types import MappingProxyType

import numpy as np

from .errors import InputError
from .vocabulary import CHANNELS, N_CHANNELS, PAPER_COLUMNS


# ---- matching shape-key / capture names to channels ----------------------------------------------------

_SIDE_WORDS = {"L": ("l", "left"), "R": ("r", "right")}
_CENTRE_WORDS = ("c", "center", "centre")
# Single (centre) channels that rigs such as ICT-FaceKit split into _L/_R halves: channel -> stems of the halves.
SPLIT_CHANNELS: Mapping[int, tuple[str, ...]] = MappingProxyType({16: ("browInnerUp",), 48: ("cheekPuff", "Puff")})
_IGNORED = frozenset({"tongueout"})  # ARKit keys with no FaceScape channel


def _squash(text: str) -> str:
    return re.sub(r"[^0-9a-z]", "", text.lower())


def _build_lookup() -> dict[str, tuple[int, str]]:
    """Squashed name -> (channel, half); half is "" for the whole channel, "L"/"R" for a split half."""
    table: dict[str, tuple[int, str]] = {}

    def add(key: str, value: tuple[int, str]) -> None:
        if table.setdefault(key, value) != value:
            raise RuntimeError(f"ambiguous name variant {key!r}")  # a bug in the tables above

    for c in CHANNELS:
        side = c.facescape[-1] if c.facescape[-2:] in ("_L", "_R") else ""
        if not side:  # centre or directional (jawLeft, mouthLeft): no side to vary
            for n in (c.facescape, c.arkit):
                add(_squash(n), (c.index, ""))
            continue
        word = "Left" if side == "L" else "Right"
        for stem in (_squash(c.facescape[:-2]), _squash(c.arkit[: -len(word)])):
            for w in _SIDE_WORDS[side]:
                add(stem + w, (c.index, ""))
                add(w + stem, (c.index, ""))
    for w in _CENTRE_WORDS:
        add("browinnerup" + w, (16, ""))
        add("browsu" + w, (16, ""))
    for index, stems in SPLIT_CHANNELS.items():
        for stem in stems:
            for half, words in _SIDE_WORDS.items():
                for w in words:
                    add(_squash(stem) + w, (index, half))
    return table


_LOOKUP = _build_lookup()
_SEPARATOR = re.compile(r"[._:|/\\\-\s]+")


def _candidates(name: str) -> Iterable[str]:
    """`name` and its tails after each separator (drops "blendShape1.", "BS_", "ARKit_", "A01_", "head:")."""
    name = name.strip()
    for text in dict.fromkeys((name, re.sub(r"\.\d{3}$", "", name))):  # Blender's ".001" duplicates
        yield text
        for m in _SEPARATOR.finditer(text):
            yield text[m.end():]


def _resolve(name: str) -> tuple[int, str] | str | None:
    """(channel, half), "ignored" for tongueOut, or None."""
    if not isinstance(name, str):
        raise InputError(f"shape-key names must be strings, got {type(name).__name__}")
    for text in _candidates(name):
        key = _squash(text)
        if key in _LOOKUP:
            return _LOOKUP[key]
        if key in _IGNORED:
            return "ignored"
    return None


def channel_index(name: str) -> int | None:
    """The channel a shape-key or capture name drives, or None (tongueOut and unknown names).

    Case and separators are ignored, so "eyeBlinkLeft", "EyeBlinkLeft" (Live Link Face), "eyeBlink_L"
    (ICT-FaceKit), "eyeBlink.L", "eye_blink_left", "EyeBlinkL", "L_eyeBlink" and the FaceScape/FaceShift names
    ("EyeBlink_L", "BrowsU_C", "LipsPucker", "Sneer_L") all match. Namespace prefixes ending in a separator are
    dropped ("blendShape1.", "BS_", "ARKit_", "A01_", "head:") as is Blender's ".001" suffix. The halves of a
    split centre channel ("browInnerUp_L", "cheekPuff_R") return that centre channel. Directional channels
    take no side letter: "jawLeft" matches, "jaw_L" does not. Beware that FaceScape's "BrowsU_L" is ARKit's
    browOuterUpLeft (17), not a half of browInnerUp (16), and "EyeOpen_L" is eyeWideLeft.
    """
    hit = _resolve(name)
    return hit[0] if isinstance(hit, tuple) else None


def match_shape_keys(names: Iterable[str]) -> dict[int, list[tuple[str, float]]]:
    """For each channel that some of `names` drive (ascending index): [(shape key, weight), ...].

    Reading a channel from the rig: channel value = sum(weight * key value). A key usually stands alone
    (weight 1.0); the ICT-FaceKit halves "browInnerUp_L"/"browInnerUp_R" (and cheekPuff) both land on the
    single channel with weight 0.5, so the channel is their mean; any other repeat (the same key on two
    meshes) is averaged the same way. Driving the rig from a 51-vector (the reverse direction, e.g. the
    Blender add-on) must NOT apply the weights: set every key listed for channel c to value[c], so both
    halves of browInnerUp get the channel value and their mean reproduces it. Names that match nothing
    (see `unmatched`) are left out, and channels no key drives are absent.
    """
    groups: dict[int, list[str]] = {}
    for name in names:
        index = channel_index(name)
        if index is not None:
            groups.setdefault(index, []).append(name)
    return {i: [(n, 1.0 / len(groups[i])) for n in groups[i]] for i in sorted(groups)}


def unmatched(names: Iterable[str]) -> list[str]:
    """The names, in order, that drive no channel (tongueOut included)."""
    return [n for n in names if channel_index(n) is None]


# ---- expression vectors --------------------------------------------------------------------------------

def _finite(values: np.ndarray, what: str, labels: Sequence[str] | None = None) -> None:
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        where = [labels[i] for i in bad[:5]] if labels is not None and values.ndim == 1 else bad[:5].tolist()
        raise InputError(f"{what} has non-finite values (NaN or inf) at {where}")


def _as_float_array(values, what: str) -> np.ndarray:
    if isinstance(values, (str, bytes)):
        raise InputError(f"{what} must be numbers, got a string")
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what} must be numbers ({exc})") from None
    return arr


def expression_vector(values: Mapping[str, float] | Sequence[float]) -> np.ndarray:
    """A validated float32 (51,) expression vector in FaceScape order.

    `values` is either 51 numbers in FaceScape order or a mapping from channel names (any variant that
    `channel_index` accepts) to weights; missing channels are 0, tongueOut is ignored, split halves
    ("browInnerUp_L"/"_R") are averaged and any other channel given twice is an error.
    """
    labels = [c.facescape for c in CHANNELS]
    if isinstance(values, Mapping):
        out = np.zeros(N_CHANNELS, np.float64)
        given: dict[int, dict[str, str]] = {}  # channel -> half -> name
        unknown = []
        for name, value in values.items():
            hit = _resolve(name)
            if hit is None:
                unknown.append(name)
                continue
            if hit == "ignored":
                continue
            index, half = hit
            halves = given.setdefault(index, {})
            if half in halves or (halves and (half == "" or "" in halves)):
                raise InputError(f"channel {labels[index]} given more than once: "
                                 f"{', '.join(map(repr, [*halves.values(), name]))}")
            halves[half] = name
            v = _as_float_array(value, f"value of {name!r}")
            if v.shape != ():
                raise InputError(f"value of {name!r} must be one number, got shape {v.shape}")
            out[index] += float(v)
        if unknown:
            raise InputError(f"unknown expression channel names: {', '.join(map(repr, unknown))}; use FaceScape "
                             "names (e.g. 'EyeBlink_L') or ARKit names (e.g. 'eyeBlinkLeft')")
        for index, halves in given.items():
            out[index] /= len(halves)
    else:
        out = _as_float_array(values, "expression vector")
        if out.shape != (N_CHANNELS,):
            got = out.shape[0] if out.ndim == 1 else f"an array of shape {out.shape}"
            hint = "; expand a 29-value paper condition with expand_paper_condition" if out.shape == (29,) else ""
            raise InputError(f"expression vector must have 51 values in FaceScape order, got {got}{hint}")
    _finite(out, "expression vector", labels)
    return out.astype(np.float32)


def paper_condition(expression51) -> np.ndarray:
    """The 29 channels the official model reads (PAPER_COLUMNS), float32 (29,) or (..., 29) for a batch."""
    if isinstance(expression51, Mapping):
        return expression_vector(expression51)[list(PAPER_COLUMNS)]
    arr = _as_float_array(expression51, "expression vector")
    if arr.ndim >= 2:
        if arr.shape[-1] != N_CHANNELS:
            raise InputError(f"expression vector must have 51 values in FaceScape order, got {arr.shape[-1]}")
        _finite(arr, "expression vectors")
        return arr[..., list(PAPER_COLUMNS)].astype(np.float32)
    return expression_vector(arr)[list(PAPER_COLUMNS)]


def expand_paper_condition(x29) -> np.ndarray:
    """Inverse of `paper_condition`: float32 (..., 51) with the 29 values at PAPER_COLUMNS, zeros elsewhere."""
    arr = _as_float_array(x29, "paper condition")
    if arr.ndim == 0 or arr.shape[-1] != len(PAPER_COLUMNS):
        got = arr.shape[-1] if arr.ndim else "a scalar"
        raise InputError(f"paper condition must have 29 values in PAPER_COLUMNS order, got {got}")
    _finite(arr, "paper condition")
    out = np.zeros(arr.shape[:-1] + (N_CHANNELS,), np.float32)
    out[..., list(PAPER_COLUMNS)] = arr
    return out
