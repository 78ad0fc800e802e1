"""Numbers from outside (command lines, properties, files, arguments), checked where they enter: finite,
in range, one sentence when not (`InputError`); `argument` is the same check as an argparse `type=`."""

from __future__ import annotations

import argparse
import math

import numpy as np

from .errors import InputError

FRAME_LIMIT = 1_048_574  # Blender's MAXFRAME: no scene frame lies beyond +-this


def checked(value, what: str, lo: float | None = None, hi: float | None = None, positive: bool = False,
            integer: bool = False) -> float | int:
    """`value` as a float (an int with `integer`) when it is a finite number in [lo, hi] (> 0 with
    `positive`); else InputError naming `what`: NaN, infinity, 1e30 and -5 never get further."""
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise InputError(f"{what} must be a number, not {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{what} must be a number, not {value!r}") from None
    if not math.isfinite(x):
        raise InputError(f"{what} must be a finite number, not {x}")
    if integer and x != int(x):
        raise InputError(f"{what} must be a whole number, not {_text(x)}")
    if (lo is not None and x < lo) or (hi is not None and x > hi) or (positive and x <= 0):
        raise InputError(f"{what} must be {_range(lo, hi, positive)}, not {_text(x)}")
    return int(x) if integer else x


def _text(x: float) -> str:
    """1048574 as 1048574, not 1.04857e+06; 1e30 as 1e+30."""
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e12 else f"{x:g}"


def _range(lo, hi, positive: bool) -> str:
    low = "above 0" if positive and (lo is None or lo <= 0) else None if lo is None else f"at least {_text(lo)}"
    if hi is None:
        return low or "a number"
    if lo is not None:
        return f"between {_text(lo)} and {_text(hi)}"
    return f"{low + ' and ' if low else ''}at most {_text(hi)}"


def argument(what: str, lo: float | None = None, hi: float | None = None, positive: bool = False,
             integer: bool = False):
    """An argparse `type=` for `checked`: a bad value is argparse's one-line usage error."""
    def parse(text: str):
        try:
            return checked(int(text) if integer else float(text), what, lo, hi, positive, integer)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} must be a {'whole ' if integer else ''}number, "
                                             f"not {text!r}") from None
        except InputError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    parse.__name__ = what  # argparse names the type in its message
    return parse
