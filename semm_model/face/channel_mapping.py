"""Shape keys -> the 51-channel expression vector: automatic matching by name, with a gain per channel.

Plain Python (no bpy) so tests call it directly; the rig stores the result in `object.semm.channels`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Iterable, Mapping, Sequence

import numpy as np

from ..key_names import match_shape_keys
from ..vocabulary import CHANNELS


@dataclass
class ChannelSource:
    """Where one channel reads its value: shape keys averaged (ICT's split halves), times `gain`."""

    index: int
    keys: tuple[str, ...] = ()
    gain: float = 1.0

    @property
    def name(self) -> str:
        return CHANNELS[self.index].arkit


def auto_mapping(shape_key_names: Iterable[str]) -> list[ChannelSource]:
    """One source per channel (all 51, in FaceScape order), filled from the names that match it.

    The basis key ("Basis", or whatever comes first in Blender's list) is the caller's to leave out."""
    matched = match_shape_keys(shape_key_names)
    return [ChannelSource(c.index, tuple(name for name, _ in matched.get(c.index, ()))) for c in CHANNELS]


def join_keys(names: Iterable[str]) -> str:
    """Shape-key names as the panel's one comma-separated text, a `,` or `\\` in a name escaped with `\\`
    (a name may hold a comma: `mouth,SmileLeft` is one key)."""
    return ",".join(n.replace("\\", "\\\\").replace(",", "\\,") for n in names)


def split_keys(text: str) -> tuple[str, ...]:
    """The names `join_keys` joined; a text from before the escaping (no `\\`) reads as it did."""
    if "\\" not in text:  # the common case, read on every frame: a plain split
        return tuple(k for k in text.split(",") if k)
    return tuple(re.sub(r"\\(.)", r"\1", k) for k in re.findall(r"(?:[^,\\]|\\.)+", text))


def expression_from_keys(mapping: Sequence[ChannelSource], values: Mapping[str, float]) -> np.ndarray:
    """The 51-vector from current shape-key values: mean of each channel's keys times its gain, in [0, 1].

    Keys that are gone from the mesh count as 0, so deleting a shape key never breaks playback."""
    out = np.zeros(len(CHANNELS), np.float32)
    for src in mapping:
        if src.keys:
            out[src.index] = src.gain * sum(float(values.get(k, 0.0)) for k in src.keys) / len(src.keys)
    return np.clip(out, 0.0, 1.0)
