"""The expression and age vocabulary of SEMM: 51 FaceScape channels, ARKit names, key expressions, age units
(reading names and vectors as users give them: `key_names`)."""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from .errors import InputError
from .input_checks import checked

N_CHANNELS = 51


@dataclass(frozen=True)
class Channel:
    """One of the 51 FaceScape/FaceShift blendshape channels of an expression vector."""

    index: int
    facescape: str
    arkit: str
    used_by_paper: bool


# (facescape name, arkit name, read by the official 29-column model), in FaceScape order
# (copied from shared/data/blendshapes/facescape51_arkit52.tsv; ARKit's tongueOut has no channel).
_CHANNEL_TABLE = (
    ("EyeBlink_L", "eyeBlinkLeft", True), ("EyeBlink_R", "eyeBlinkRight", True),
    ("EyeSquint_L", "eyeSquintLeft", False), ("EyeSquint_R", "eyeSquintRight", False),
    ("EyeDown_L", "eyeLookDownLeft", False), ("EyeDown_R", "eyeLookDownRight", False),
    ("EyeIn_L", "eyeLookInLeft", False), ("EyeIn_R", "eyeLookInRight", False),
    ("EyeOpen_L", "eyeWideLeft", False), ("EyeOpen_R", "eyeWideRight", False),
    ("EyeOut_L", "eyeLookOutLeft", False), ("EyeOut_R", "eyeLookOutRight", False),
    ("EyeUp_L", "eyeLookUpLeft", True), ("EyeUp_R", "eyeLookUpRight", True),
    ("BrowsD_L", "browDownLeft", True), ("BrowsD_R", "browDownRight", True),
    ("BrowsU_C", "browInnerUp", True),
    ("BrowsU_L", "browOuterUpLeft", True), ("BrowsU_R", "browOuterUpRight", True),
    ("JawOpen", "jawOpen", True), ("LipsTogether", "mouthClose", False),
    ("JawLeft", "jawLeft", True), ("JawRight", "jawRight", True), ("JawFwd", "jawForward", True),
    ("LipsUpperUp_L", "mouthUpperUpLeft", False), ("LipsUpperUp_R", "mouthUpperUpRight", False),
    ("LipsLowerDown_L", "mouthLowerDownLeft", False), ("LipsLowerDown_R", "mouthLowerDownRight", False),
    ("LipsUpperClose", "mouthRollUpper", True), ("LipsLowerClose", "mouthRollLower", True),
    ("MouthSmile_L", "mouthSmileLeft", True), ("MouthSmile_R", "mouthSmileRight", True),
    ("MouthDimple_L", "mouthDimpleLeft", True), ("MouthDimple_R", "mouthDimpleRight", True),
    ("LipsStretch_L", "mouthStretchLeft", False), ("LipsStretch_R", "mouthStretchRight", False),
    ("MouthFrown_L", "mouthFrownLeft", True), ("MouthFrown_R", "mouthFrownRight", True),
    ("MouthPress_L", "mouthPressLeft", False), ("MouthPress_R", "mouthPressRight", False),
    ("LipsPucker", "mouthPucker", True), ("LipsFunnel", "mouthFunnel", True),
    ("MouthLeft", "mouthLeft", True), ("MouthRight", "mouthRight", True),
    ("ChinLowerRaise", "mouthShrugLower", False), ("ChinUpperRaise", "mouthShrugUpper", True),
    ("Sneer_L", "noseSneerLeft", False), ("Sneer_R", "noseSneerRight", False),
    ("Puff", "cheekPuff", True), ("CheekSquint_L", "cheekSquintLeft", True),
    ("CheekSquint_R", "cheekSquintRight", True),
)

CHANNELS: tuple[Channel, ...] = tuple(Channel(i, fs, ak, used) for i, (fs, ak, used) in enumerate(_CHANNEL_TABLE))
PAPER_COLUMNS: tuple[int, ...] = tuple(c.index for c in CHANNELS if c.used_by_paper)

# The 20 FaceScape key expressions, nonzero entries only (copied from facescape_key_expressions.tsv).
_KEY_TABLE = (
    ("1_neutral", {}),
    ("2_smile", {30: 0.6, 31: 0.6}),
    ("3_mouth_stretch", {19: 0.7}),
    ("4_anger", {14: 1, 15: 1, 36: 0.3, 37: 0.3}),
    ("5_jaw_left", {21: 1}),
    ("6_jaw_right", {22: 1}),
    ("7_jaw_forward", {23: 1}),
    ("8_mouth_left", {42: 1}),
    ("9_mouth_right", {43: 1}),
    ("10_dimpler", {32: 1, 33: 1}),
    ("11_chin_raiser", {29: 0.6, 45: 1}),
    ("12_lip_puckerer", {40: 1}),
    ("13_lip_funneler", {41: 1}),
    ("14_sadness", {14: 0.5, 15: 0.5, 36: 0.8, 37: 0.8}),
    ("15_lip_roll", {19: 0.23, 28: 0.8, 29: 0.6}),
    ("16_grin", {30: 0.5, 31: 0.5, 45: 1, 49: 1, 50: 1}),
    ("17_cheek_blowing", {48: 1}),
    ("18_eye_closed", {0: 1, 1: 1}),
    ("19_brow_raiser", {12: 0.8, 13: 0.8, 16: 0.4, 17: 0.4, 18: 0.4}),
    ("20_brow_lower", {14: 1, 15: 1}),
)


def _key_row(entries: Mapping[int, float]) -> np.ndarray:
    row = np.zeros(N_CHANNELS, np.float32)
    for i, v in entries.items():
        row[i] = v
    row.setflags(write=False)
    return row


KEY_EXPRESSIONS: Mapping[str, np.ndarray] = MappingProxyType({n: _key_row(e) for n, e in _KEY_TABLE})


def key_expression(name: str | int) -> np.ndarray:
    """A key expression as a fresh float32 (51,) vector: "2_smile", "smile", "Mouth stretch", "2" or 2."""
    names = list(KEY_EXPRESSIONS)
    if isinstance(name, (int, np.integer)) and not isinstance(name, bool):
        if 1 <= name <= len(names):
            return KEY_EXPRESSIONS[names[int(name) - 1]].copy()
    elif isinstance(name, str):
        key = re.sub(r"[\s\-_.]+", "_", name.strip().lower())
        if key.isdigit():
            return key_expression(int(key))
        for full in names:
            if key in (full, full.split("_", 1)[1]):
                return KEY_EXPRESSIONS[full].copy()
    raise InputError(f"unknown key expression {name!r}; valid names: {', '.join(names)} (or their ids 1-20)")


# ---- age -----------------------------------------------------------------------------------------------

AGE_MIN = 16  # years at network value 0 (FaceScape's youngest subjects)
AGE_SPAN = 52  # years per network unit, so 1.0 is 68 years
AGE_MAX = AGE_MIN + AGE_SPAN
AGE_LIMITS = (0.0, 120.0)  # plausible years; outside this range is an input error
REFERENCE_AGE = 30.0  # the age a code is taken to show when nobody says (FaceScape's sample: 22 to 35)
N_AGE_GROUPS = 7
# The checkpoint's discriminator holds these 7 centres in its `age_cluster` buffer, (i + 0.5) / 7 in network
# units, and scores an age with the head whose centre is nearest: i.e. 7 equal-width bins over 16..68 years.
AGE_CLUSTER_CENTRES: tuple[float, ...] = tuple((i + 0.5) / N_AGE_GROUPS for i in range(N_AGE_GROUPS))
AGE_GROUPS: tuple[tuple[float, float], ...] = tuple(
    (AGE_MIN + AGE_SPAN * i / N_AGE_GROUPS, AGE_MIN + AGE_SPAN * (i + 1) / N_AGE_GROUPS) for i in range(N_AGE_GROUPS))


def check_age(years, what: str = "age") -> float:
    """`years` as a float when it is a finite number of years in AGE_LIMITS; else InputError."""
    lo, hi = AGE_LIMITS
    try:
        return checked(years, what, lo, hi)
    except InputError as exc:
        raise InputError(f"{exc} (years; the model was trained on {AGE_MIN}..{AGE_MAX})") from None


def age_to_network(years: float) -> float:
    """Years -> the network's age label, (years - 16) / 52; 16 -> 0.0, 68 -> 1.0 (0..120 years accepted)."""
    return (check_age(years) - AGE_MIN) / AGE_SPAN


def network_to_age(value: float) -> float:
    """The network's age label -> years, 16 + 52 * value; the result must lie in 0..120 years."""
    return check_age(AGE_MIN + AGE_SPAN * checked(value, "network age"), "age from network value")


def age_group(years: float) -> int:
    """Which of the discriminator's 7 age heads (0..6) scores `years`: the nearest AGE_CLUSTER_CENTRES entry.

    Equivalent to the AGE_GROUPS bin; ages below 16 fall in group 0 and above 68 in group 6.
    """
    x = age_to_network(years)
    return int(np.argmin([abs(x - c) for c in AGE_CLUSTER_CENTRES]))
