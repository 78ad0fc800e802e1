"""What drives each wrinkle family: per family, the weighted channels that deepen it (`DRIVES`, the one place
that says which channel drives which family)."""

from __future__ import annotations

import numpy as np

from ..vocabulary import N_CHANNELS
from .constants import channel_number as _ch


def _sided(side: str, **weights: float) -> dict[int, float]:
    """Channel weights where names ending in '_' get the side's suffix (Left/Right)."""
    out: dict[int, float] = {}
    for name, w in weights.items():
        key = name[:-1] + ("Left" if side == "L" else "Right") if name.endswith("_") else name
        out[_ch(key)] = out.get(_ch(key), 0.0) + w
    return out


def _drive_table() -> dict[str, dict[int, float]]:
    t: dict[str, dict[int, float]] = {
        "none": {},
        "forehead_C": {_ch("browInnerUp"): 1.0, _ch("browOuterUpLeft"): 0.25, _ch("browOuterUpRight"): 0.25},
        "procerus": {_ch("browDownLeft"): 0.5, _ch("browDownRight"): 0.5, _ch("noseSneerLeft"): 0.35,
                     _ch("noseSneerRight"): 0.35},
        "perioral": {_ch("mouthPucker"): 1.0, _ch("mouthFunnel"): 0.8, _ch("mouthPressLeft"): 0.2,
                     _ch("mouthPressRight"): 0.2, _ch("mouthRollUpper"): 0.3, _ch("mouthRollLower"): 0.2},
        "chin": {_ch("mouthShrugLower"): 1.0, _ch("mouthShrugUpper"): 0.8, _ch("mouthPressLeft"): 0.2,
                 _ch("mouthPressRight"): 0.2, _ch("mouthFrownLeft"): 0.2, _ch("mouthFrownRight"): 0.2},
        "mentolabial": {_ch("mouthShrugUpper"): 0.8, _ch("mouthShrugLower"): 0.5, _ch("mouthRollLower"): 0.6,
                        _ch("mouthPucker"): 0.3, _ch("mouthFrownLeft"): 0.2, _ch("mouthFrownRight"): 0.2},
        "lip": {_ch("mouthPucker"): 1.0, _ch("mouthFunnel"): 0.6},
    }
    for s in "LR":
        other = "Right" if s == "L" else "Left"
        t["forehead_" + s] = _sided(s, browOuterUp_=1.0, browInnerUp=0.4)
        t["glabella_" + s] = _sided(s, browDown_=1.0, noseSneer_=0.3, eyeSquint_=0.15)
        t["crow_" + s] = _sided(s, eyeSquint_=0.7, cheekSquint_=0.7, mouthSmile_=0.55, eyeBlink_=0.35)
        t["undereye_" + s] = _sided(s, eyeSquint_=0.6, cheekSquint_=0.6, mouthSmile_=0.35)
        t["nasolabial_" + s] = _sided(s, mouthSmile_=1.0, cheekSquint_=0.6, noseSneer_=0.6, mouthUpperUp_=0.5,
                                      mouthDimple_=0.3, mouthStretch_=0.25, jawOpen=0.15)
        t["nasolabial_" + s][_ch("mouth" + ("Left" if s == "L" else "Right"))] = 0.5
        t["bunny_" + s] = _sided(s, noseSneer_=1.0, cheekSquint_=0.25, browDown_=0.2)
        t["marionette_" + s] = _sided(s, mouthFrown_=1.0, mouthStretch_=0.3)
        t["marionette_" + s][_ch("mouth" + other)] = 0.3
        t["dimple_" + s] = _sided(s, mouthDimple_=1.0, mouthSmile_=0.3, mouthPress_=0.3)
        t["eyelid_" + s] = _sided(s, eyeBlink_=1.0, eyeSquint_=0.3)
    return t


DRIVES: dict[str, dict[int, float]] = _drive_table()
# Channels whose fitted anatomy response stays above the nose tip (see anatomy_response).
UPPER_FACE_CHANNELS = ("browInnerUp",) + tuple(
    f"{stem}{side}" for stem in ("eyeBlink", "eyeSquint", "eyeWide", "eyeLookDown", "eyeLookIn", "eyeLookOut",
                                 "eyeLookUp", "browDown", "browOuterUp") for side in ("Left", "Right"))
DRIVE_NAMES: tuple[str, ...] = tuple(DRIVES)
DRIVE_MATRIX = np.zeros((len(DRIVE_NAMES), N_CHANNELS), np.float32)
for _k, _name in enumerate(DRIVE_NAMES):
    for _c, _w in DRIVES[_name].items():
        DRIVE_MATRIX[_k, _c] = _w
# Cheek puff and jaw opening stretch the skin and flatten these families.
STRETCHED = {"nasolabial", "perioral", "marionette", "mentolabial", "chin", "dimple"}
