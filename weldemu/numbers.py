"""Numbers as the commands print them: fixed places, never ``-0.000``, no float noise in JSON."""
from __future__ import annotations

from collections.abc import Iterable

#: Decimal places of a float in JSON output: 1e-9 mm or degree is far below any quantity of the cell
#: and far above double rounding noise (``-119.99999999999999`` prints as ``-120.0``).
JSON_PLACES = 9


def fixed(value: float, places: int = 3) -> str:
    """``value`` with ``places`` decimals; a value that rounds to zero prints without a sign."""
    return f"{round(float(value), places) + 0.0:.{places}f}"


def tidy(values: Iterable[float], places: int = JSON_PLACES) -> list[float]:
    """``values`` rounded to ``places`` decimals for JSON, negative zero as zero."""
    return [round(float(v), places) + 0.0 for v in values]


def bit_rate(bit_s: float) -> str:
    """A bit rate as CAN people write it: ``1 Mbit/s``, ``500 kbit/s``, ``83.333 kbit/s``."""
    for unit, scale in (("Mbit/s", 1e6), ("kbit/s", 1e3)):
        if bit_s >= scale:
            return f"{bit_s / scale:.6g} {unit}"
    return f"{bit_s:.6g} bit/s"
