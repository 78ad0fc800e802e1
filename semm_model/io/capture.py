"""Facial capture files -> per-frame 51-channel expressions: FaceShift text streams, Live Link Face CSV.

Plain Python (no bpy). A malformed line is reported with its line number and skipped; good lines are kept.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..input_checks import FRAME_LIMIT, checked
from ..key_names import channel_index
from ..vocabulary import N_CHANNELS


@dataclass
class Capture:
    """Samples of a performance: expressions (n, 51) in FaceScape order, and times in seconds when the
    file carries time codes (None: one sample per frame at the capture's rate). `channels` (51 bools) says
    which channels the file carries: only those may be keyed, so an animator's other keys survive."""

    expressions: np.ndarray
    times: np.ndarray | None
    problems: list[str] = field(default_factory=list)
    source: str = ""
    channels: np.ndarray = field(default_factory=lambda: np.ones(N_CHANNELS, bool))

    def frames(self, frame_start: int, scene_fps: float, capture_fps: float | None = None) -> np.ndarray:
        """Scene frame of every sample. Time codes map through seconds; a stream without them maps one
        sample to one frame, or resamples from `capture_fps` when given."""
        if capture_fps is not None and not (np.isfinite(capture_fps) and capture_fps > 0):
            raise InputError(f"the capture's frame rate must be a positive number, not {capture_fps}")
        checked(frame_start, "the start frame", -FRAME_LIMIT, FRAME_LIMIT, integer=True)
        checked(scene_fps, "the scene's frame rate", positive=True)
        if self.times is not None:
            frames = frame_start + (self.times - self.times[0]) * scene_fps
        else:
            step = 1.0 if not capture_fps else scene_fps / capture_fps
            frames = frame_start + np.arange(len(self.expressions)) * step
        if not np.isfinite(frames).all() or np.abs(frames).max() > FRAME_LIMIT:
            raise InputError(f"{self.source or 'the capture'} runs to frame {frames.max():.6g}, past Blender's "
                             f"last frame ({FRAME_LIMIT}); check its time codes and frame rate")
        return frames


def read_capture(path: str | Path, timecode_fps: float = 60.0) -> Capture:
    """Read a FaceShift stream (lines `FS ... C 51 <coefficients> ...`) or a Live Link Face CSV."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"capture file not found: {path}")
    if not (np.isfinite(timecode_fps) and timecode_fps > 0):
        raise InputError(f"the capture's frame rate must be a positive number, not {timecode_fps}")
    text = decode_text(path.read_bytes())
    first = text.lstrip().split("\n", 1)[0]
    capture = read_live_link_csv(text, timecode_fps) if first.startswith("Timecode,") else read_faceshift(text)
    capture.source = str(path)
    if not len(capture.expressions):
        raise InputError(f"{path}: no usable frames ({'; '.join(capture.problems[:3]) or 'empty file'})")
    return capture


def decode_text(data: bytes) -> str:
    """A capture file's text: UTF-16 when it starts with a UTF-16 byte-order mark, else UTF-8 (a UTF-8
    byte-order mark dropped); undecodable bytes become U+FFFD, so the line they are on is reported."""
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        return data.decode("utf-16", errors="replace")
    return data.decode("utf-8-sig", errors="replace")


def read_faceshift(text: str) -> Capture:
    """FaceShift text stream: the 51 coefficients after `C 51` are already in our (FaceShift) order."""
    rows, problems = [], []
    for number, line in enumerate(text.splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        try:
            if parts[0] != "FS":
                raise ValueError("does not start with FS")
            at = parts.index("C")
            if int(parts[at + 1]) != N_CHANNELS:
                raise ValueError(f"has {parts[at + 1]} coefficients, expected {N_CHANNELS}")
            values = np.array([float(v) for v in parts[at + 2:at + 2 + N_CHANNELS]], np.float32)
            if values.size != N_CHANNELS or not np.isfinite(values).all():
                raise ValueError("coefficients are truncated or not numbers")
        except (ValueError, IndexError) as exc:
            problems.append(f"line {number}: {exc if str(exc) else 'malformed'}; skipped")
            continue
        rows.append(values)
    return Capture(np.array(rows, np.float32).reshape(-1, N_CHANNELS), None, problems)


def parse_timecode(code: str, fps: float) -> float:
    """`HH:MM:SS:FF[.sub]` (Live Link Face) in seconds, frames counted at `fps`; ValueError, saying what is
    wrong, for anything that is not a time of day (negative, hour 24 on, frame `fps` on, `inf`, `nan`)."""
    parts = code.strip().split(":")
    if len(parts) != 4 or not all(p.isdigit() for p in parts[:3]):
        raise ValueError(f"time code {code.strip()!r} is not HH:MM:SS:FF")
    h, m, s = (int(p) for p in parts[:3])
    if not re.fullmatch(r"\d+(\.\d*)?", parts[3]):
        raise ValueError(f"time code {code.strip()!r} has no frame number")
    f = float(parts[3])
    if h > 23 or m > 59 or s > 59 or f >= fps:
        raise ValueError(f"time code {code.strip()!r} is not a time of day at {fps:g} fps "
                         f"(hours 0-23, minutes and seconds 0-59, frames below {fps:g}: is the capture's frame rate right?)")
    return h * 3600 + m * 60 + s + f / fps


def read_live_link_csv(text: str, timecode_fps: float = 60.0) -> Capture:
    """Live Link Face CSV: `Timecode,BlendShapeCount,EyeBlinkLeft,...` (head and eye rotations ignored)."""
    reader = csv.reader(text.splitlines())
    header = next(reader)
    columns = [(i, channel_index(name)) for i, name in enumerate(header[2:], 2)]
    columns = [(i, c) for i, c in columns if c is not None]
    if not columns:
        raise InputError("the CSV header names no ARKit blend shape")
    seen: dict[int, str] = {}
    for i, c in columns:
        if c in seen:
            raise InputError(f"the CSV header names one channel twice ({seen[c]!r} and {header[i]!r}); "
                             "remove one of the columns")
        seen[c] = header[i]
    present = np.zeros(N_CHANNELS, bool)
    present[[c for _, c in columns]] = True
    rows, times, problems, day = [], [], [], 0.0
    for number, cells in enumerate(reader, 2):
        if not cells or not any(c.strip() for c in cells):
            continue
        try:
            t = parse_timecode(cells[0], timecode_fps) + day
            if times and t < times[-1]:
                if times[-1] - t > 12 * 3600:  # a take across midnight: the clock wrapped
                    day += 24 * 3600
                    t += 24 * 3600
                else:
                    raise InputError(f"line {number}: time code {cells[0].strip()} goes back before the line "
                                     "above; a Live Link take's time codes must not go backwards")
            values = np.zeros(N_CHANNELS, np.float32)
            for i, c in columns:
                values[c] = float(cells[i])
            if not np.isfinite(values).all():
                raise ValueError("values are not finite")
        except (ValueError, IndexError) as exc:
            problems.append(f"line {number}: {exc if str(exc) else 'malformed'}; skipped")
            continue
        rows.append(values)
        times.append(t)
    return Capture(np.array(rows, np.float32).reshape(-1, N_CHANNELS), np.array(times, np.float64), problems,
                   channels=present)
