"""Fault-injection specs for the emulated nodes (``weldemu nodes --inject ...``).

Grammar (one spec; several are given as repeated ``--inject`` flags or
separated by commas)::

    spec     := node ":" kind [ "=" value ] [ "@" start [ "+" duration ] ]
    node     := "drive1" .. "drive6" | "wps"
    start    := number [ "s" | "ms" ]       time on the node's clock
    duration := number [ "s" | "ms" ]       default: until the end

The node's clock is the emulated time passed to ``on_message``/``poll`` in
lockstep, and the seconds since start-up for ``weldemu nodes``. A spec is
active while ``start <= now < start + duration``; ``start`` defaults to 0.

=============  ======  ==========================================================
kind           node    meaning (value)
=============  ======  ==========================================================
drop           drive   off the bus: sends nothing and hears nothing
freeze         drive   hung application: keeps answering SYNC with the last
                       feedback frame, byte for byte (same counter), processes
                       nothing but NMT; heartbeats continue (the CAN stack lives)
noise=STD      drive   Gaussian noise of STD rad on the reported position
bias=OFFSET    drive   constant OFFSET rad added to the reported position
ignition_fail=N  wps   the first N ignition attempts (started while active) fail
arc_loss[=T]   wps     the arc is lost at the first poll at or after ``start``
                       while WELD or CRATER (once); with T (s), only once the
                       arc has burnt T seconds in WELD: a time relative to the
                       weld, the same under any clock
wire_stick[=N]   wps   the next N (default 1) burnbacks end with the wire stuck
gas_fault      wps     no gas flow: any state that opens the gas valve faults
drop           wps     as for a drive
=============  ======  ==========================================================

Examples: ``drive3:drop@2.0s``, ``drive3:drop@2s+0.5s``, ``wps:ignition_fail=2``,
``wps:arc_loss@5.0s``, ``wps:arc_loss=0.3``, ``wps:wire_stick``, ``wps:gas_fault``,
``drive2:freeze@1.0s``, ``drive1:noise=1e-4``, ``drive1:bias=0.01``.
Bad specs raise ``UserError`` naming the spec and what was expected: every
number must be finite, times and noise >= 0, durations > 0, counts whole >= 1.
A reported position (with bias and noise) that DF<n>_ActualPos cannot carry
is the drive's fault at run time (``drive.py``: saturated, POSITION_LIMIT);
a bias that leaves that range at every position within the drive's limits
is refused when the drive is built.
"""
from __future__ import annotations

import enum
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass

from canbus import ids
from canbus.errors import UserError

WPS_NAME = "wps"
DRIVE_NAMES = tuple(f"drive{j}" for j in range(1, ids.JOINT_COUNT + 1))
NODE_NAMES = (*DRIVE_NAMES, WPS_NAME)


class FaultKind(enum.Enum):
    """What an injection does; the value is the spec keyword."""

    DROP = "drop"
    FREEZE = "freeze"
    NOISE = "noise"
    BIAS = "bias"
    IGNITION_FAIL = "ignition_fail"
    ARC_LOSS = "arc_loss"
    WIRE_STICK = "wire_stick"
    GAS_FAULT = "gas_fault"


class _Value(enum.Enum):
    NONE = "no value"
    REAL = "a real number"
    COUNT = "a whole number >= 1"
    OPTIONAL_COUNT = "an optional whole number >= 1"
    OPTIONAL_SECONDS = "an optional time >= 0 in seconds"


_DRIVE_KINDS = {FaultKind.DROP: _Value.NONE, FaultKind.FREEZE: _Value.NONE,
                FaultKind.NOISE: _Value.REAL, FaultKind.BIAS: _Value.REAL}
_WPS_KINDS = {FaultKind.DROP: _Value.NONE, FaultKind.IGNITION_FAIL: _Value.COUNT,
              FaultKind.ARC_LOSS: _Value.OPTIONAL_SECONDS, FaultKind.WIRE_STICK: _Value.OPTIONAL_COUNT,
              FaultKind.GAS_FAULT: _Value.NONE}

# Empty value and time parts match, so that the message names them.
_SPEC_RE = re.compile(
    r"^(?P<node>[a-z0-9]+):(?P<kind>[a-z_]+)(?:=(?P<value>[^@]*))?"
    r"(?:@(?P<start>[^+]*)(?:\+(?P<duration>.*))?)?$")
# No sign: times count from the node's start.
_TIME_RE = re.compile(r"^(?P<number>(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?)(?P<unit>s|ms)?$")


@dataclass(frozen=True)
class FaultSpec:
    """One injected fault on node ``node`` (a ``NODE_NAMES`` entry)."""

    node: str
    kind: FaultKind
    value: float | None = None
    start_s: float = 0.0
    duration_s: float | None = None

    def active(self, now_s: float) -> bool:
        """Whether the fault acts at time ``now_s`` (node clock, s)."""
        if now_s < self.start_s:
            return False
        return self.duration_s is None or now_s < self.start_s + self.duration_s

    def __str__(self) -> str:
        text = f"{self.node}:{self.kind.value}"
        if self.value is not None:
            text += f"={self.value:g}"
        if self.start_s or self.duration_s is not None:
            text += f"@{self.start_s:g}s"
        if self.duration_s is not None:
            text += f"+{self.duration_s:g}s"
        return text


def _parse_time(spec: str, field: str, text: str) -> float:
    match = _TIME_RE.match(text.strip())
    if match is None:
        raise UserError(f"--inject {spec!r}: {field} must be a time such as 2.0s or 500ms, got {text!r}")
    seconds = float(match["number"]) * (1e-3 if match["unit"] == "ms" else 1.0)
    if not math.isfinite(seconds):     # 1e999 overflows to inf
        raise UserError(f"--inject {spec!r}: {field} must be finite, got {text!r}")
    if field == "duration" and seconds <= 0:
        raise UserError(f"--inject {spec!r}: duration must be > 0, got {text!r}")
    return seconds


def _parse_value(spec: str, kind: FaultKind, expected: _Value, text: str | None) -> float | None:
    if text is None:
        if expected in (_Value.REAL, _Value.COUNT):
            raise UserError(f"--inject {spec!r}: {kind.value} needs a value ({kind.value}=<{expected.value}>)")
        return 1.0 if expected is _Value.OPTIONAL_COUNT else None
    if expected is _Value.NONE:
        raise UserError(f"--inject {spec!r}: {kind.value} takes no value, got {text!r}")
    try:
        value = float(text)
    except ValueError:
        raise UserError(f"--inject {spec!r}: {kind.value} value must be {expected.value}, got {text!r}") from None
    if not math.isfinite(value):
        raise UserError(f"--inject {spec!r}: {kind.value} value must be finite, got {text!r}")
    if expected in (_Value.COUNT, _Value.OPTIONAL_COUNT) and (value < 1 or value != int(value)):
        raise UserError(f"--inject {spec!r}: {kind.value} value must be {expected.value}, got {text!r}")
    if expected is _Value.OPTIONAL_SECONDS and value < 0:
        raise UserError(f"--inject {spec!r}: {kind.value} value must be {expected.value}, got {text!r}")
    if kind is FaultKind.NOISE and value < 0:
        raise UserError(f"--inject {spec!r}: noise standard deviation must be >= 0 rad, got {text!r}")
    return value


def parse_fault(spec: str) -> FaultSpec:
    """Parse one spec (see the module docstring); raises ``UserError``."""
    text = spec.strip()
    match = _SPEC_RE.match(text)
    if match is None:
        raise UserError(f"--inject {spec!r}: expected NODE:KIND[=VALUE][@START[+DURATION]], "
                        f"e.g. drive3:drop@2.0s")
    node = match["node"]
    if node not in NODE_NAMES:
        raise UserError(f"--inject {spec!r}: unknown node {node!r} (expected one of {', '.join(NODE_NAMES)})")
    table = _WPS_KINDS if node == WPS_NAME else _DRIVE_KINDS
    try:
        kind = FaultKind(match["kind"])
    except ValueError:
        kind = None
    if kind not in table:
        names = ", ".join(k.value for k in table)
        raise UserError(f"--inject {spec!r}: unknown fault {match['kind']!r} for {node} (expected {names})")
    value = _parse_value(spec, kind, table[kind], match["value"])
    start = _parse_time(spec, "start", match["start"]) if match["start"] is not None else 0.0
    duration = _parse_time(spec, "duration", match["duration"]) if match["duration"] is not None else None
    return FaultSpec(node, kind, value, start, duration)


def parse_faults(specs: Iterable[str]) -> list[FaultSpec]:
    """Parse every spec of ``specs``, each possibly a comma-separated list."""
    return [parse_fault(part) for item in specs for part in item.split(",") if part.strip()]


def faults_for(node: str, faults: Iterable[FaultSpec]) -> tuple[FaultSpec, ...]:
    """The faults of ``faults`` that target ``node``."""
    return tuple(f for f in faults if f.node == node)
