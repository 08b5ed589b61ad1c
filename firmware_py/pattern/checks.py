"""Value checks shared by the program file and the settings it fills.

Each raises :class:`canbus.errors.UserError` with the key path, the rule
and the value: ``weave.amplitude_mm: must be in (0, 20], got -3``. The
ranges of the values that go into CAN signals come from the DBC
(:func:`signal_range`), so the program is refused at load rather than the
encoder mid-move. The sanity minimums below are listed with their reasons
in docs/program.md ("Validation limits").
"""
from __future__ import annotations

import functools
import math
import re
import reprlib
from typing import Any

from canbus.errors import UserError

# Sanity minimums of positive quantities (docs/program.md, "Validation limits"): below them a
# value is a typo, not a weld, and some would keep a move or the pre-flight going for days.
TRAVEL_SPEED_MIN_MM_S = 0.5      # 30 mm/min: below the slowest arc-welding travel
AIR_SPEED_MIN_MM_S = 1.0         # positioning moves
ACCEL_MIN_MM_S2 = 100.0          # 0.01 g: every carrier move ramps within v/a <= 10 s
CURRENT_MIN_A = 5.0              # the smallest output of industrial arc power sources
VOLTAGE_MIN_V = 5.0              # below any arc (TIG arcs run at 8-15 V)
WIRE_FEED_MIN_M_MIN = 0.5        # below this no GMAW arc is sustained; wire feeders start at 0.5-1
BACK_STEP_MIN_MM = 0.5           # a back-step shorter than the wire's diameter is no step
STITCH_LENGTH_MIN_MM = 1.0       # the shortest tack weld
STITCH_GAP_MIN_MM = 1.0          # closer stitches are a continuous seam
INT_ABS_MAX = 2 ** 53            # integers beyond this are typos (and lose precision as floats)

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]{1,64}")
_SHOWN = reprlib.Repr()
_SHOWN.maxstring, _SHOWN.maxother, _SHOWN.maxlist, _SHOWN.maxdict, _SHOWN.maxlevel = 40, 40, 4, 4, 2


def shown(value: Any) -> str:
    """``repr(value)`` cut to a few dozen characters (on one line): user values in messages."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > INT_ABS_MAX:
        return f"an integer of {_digits(value)} digits"
    return _SHOWN.repr(value)


def shown_key(key: str) -> str:
    """A table key as it would be typed: bare, or quoted (and cut) when it is not a bare key."""
    return key if _BARE_KEY.fullmatch(key) else shown(key)


def _digits(value: int) -> int:
    try:
        return len(str(abs(value)))
    except ValueError:      # beyond sys.get_int_max_str_digits(): from the bit length (may be one short)
        return math.floor((abs(value).bit_length() - 1) * math.log10(2)) + 1


def in_range(prefix: str, name: str, value: float, lo: float, hi: float,
             lo_open: bool = False, hi_open: bool = False, note: str = "") -> None:
    """``prefix.name`` must lie in [lo, hi] (ends open as flagged)."""
    ok_lo = value > lo if lo_open else value >= lo
    ok_hi = value < hi if hi_open else value <= hi
    if not (ok_lo and ok_hi) or math.isnan(value):
        interval = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
        raise UserError(f"{prefix}.{name}: must be in {interval}{note}, got {value:g}")


def at_least(key: str, value: float, minimum: float, unit: str, why: str = "") -> None:
    """``key`` must be at least the sanity ``minimum`` (in ``unit``; ``why``: a reason shown with it)."""
    if value < minimum:
        reason = f" ({why})" if why else ""
        raise UserError(f"{key}: must be at least {minimum:g} {unit}{reason}, got {value:g}")


def as_float(path: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UserError(f"{path}: must be a number, got {type(value).__name__} {shown(value)}")
    if isinstance(value, int) and abs(value) > INT_ABS_MAX:
        raise UserError(f"{path}: must be a number of magnitude at most 2^53, got {shown(value)}")
    if not math.isfinite(value):
        raise UserError(f"{path}: must be finite, got {value!r}")
    return float(value)


def as_int(path: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise UserError(f"{path}: must be an integer, got {type(value).__name__} {shown(value)}")
    if abs(value) > INT_ABS_MAX:
        raise UserError(f"{path}: must be an integer of magnitude at most 2^53, got {shown(value)}")
    return value


def as_bool(path: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise UserError(f"{path}: must be true or false, got {type(value).__name__} {shown(value)}")
    return value


def as_str(path: str, value: Any) -> str:
    if not isinstance(value, str):
        raise UserError(f"{path}: must be a string, got {type(value).__name__} {shown(value)}")
    return value


def as_name(path: str, value: Any) -> str:
    """A name shown in messages, reports and the console: one printable line of at most 64 characters."""
    name = as_str(path, value)
    if not name or len(name) > 64 or not name.isprintable():
        raise UserError(f"{path}: must be 1 to 64 printable characters on one line, got {shown(name)}")
    return name


def as_vector(path: str, value: Any) -> tuple[float, float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise UserError(f"{path}: must be an array of 3 numbers, got {shown(value)}")
    x, y, z = (as_float(f"{path}[{i}]", v) for i, v in enumerate(value))
    return (x, y, z)


def as_floats(path: str, value: Any, n: int | None = None) -> tuple[float, ...]:
    if not isinstance(value, list) or (n is not None and len(value) != n):
        size = f"{n} numbers" if n is not None else "numbers"
        raise UserError(f"{path}: must be an array of {size}, got {shown(value)}")
    return tuple(as_float(f"{path}[{i}]", v) for i, v in enumerate(value))


@functools.cache
def signal_range(message: str, signal: str) -> tuple[float, float, float]:
    """(minimum, maximum, scale) of ``message.signal`` in dbc/weld_cell.dbc: what its frames can carry.

    The codec refuses to encode a value outside [minimum, maximum]; a value
    rounds to a multiple of ``scale``.
    """
    from canbus.codec import load_database  # cantools and python-can only when a range is asked for

    sig = load_database().get_message_by_name(message).get_signal_by_name(signal)
    if sig.minimum is None or sig.maximum is None:
        raise ValueError(f"dbc: {message}.{signal} has no range")
    return float(sig.minimum), float(sig.maximum), float(sig.conversion.scale)


def signal_max(message: str, signal: str) -> float:
    """The largest value ``message.signal`` carries (:func:`signal_range`)."""
    return signal_range(message, signal)[1]
