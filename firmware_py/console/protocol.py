"""The console's line protocol (modelled on grbl's): bytes in, events and reply lines out.

Pure logic, no I/O. :class:`LineAssembler` turns received bytes into
events: the real-time characters ``?`` ``!`` ``~`` and Ctrl-X (0x18) are
reported the moment they arrive, even in the middle of a line, and are never
part of a line; LF or CR ends a line (CR LF is one end, empty lines are
ignored); a line longer than :data:`MAX_LINE_CHARS` or holding a byte that is
not printable ASCII (0x20-0x7E) is reported as a :class:`BadLine` when it
ends. Ctrl-X also discards the partial line (grbl's soft reset does).

:func:`parse_command` turns a line into a :class:`Command`; arguments are
only ever split and converted (``float`` of a strictly numeric token), never
evaluated. Every line is answered by exactly one ``ok`` or
``error:<code> <message>`` (:class:`ErrorCode`); information lines before
it are bracketed (``[MSG:...]``, ``[HELP:...]``); the status report is
``<State|Seam:1|Pass:2/5|Pos:x,y,z|Arc:WELD,182A,22.1V|Tick:12345>``.
Line ends sent are CR LF. docs/console.md has the tables.
"""
from __future__ import annotations

import enum
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

MAX_LINE_CHARS = 200
EOL = b"\r\n"
ESTOP_BYTE = 0x18
PRINTABLE = range(0x20, 0x7F)
_NUMBER = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?\Z")

# $WEAVE keys: the numeric WeaveParams fields an operator may change while welding
# (pattern and dwell mode change the sequence itself and stay as programmed).
WEAVE_KEYS = ("amplitude_mm", "frequency_hz", "pitch_mm", "dwell_left_s", "dwell_right_s", "dwell_center_s",
              "bias_mm", "longitudinal_amplitude_mm", "tilt_deg", "travel_angle_deg")


class Realtime(enum.Enum):
    """Single characters acted on at once."""

    STATUS = "?"
    FEED_HOLD = "!"
    RESUME = "~"
    ESTOP = "\x18"


REALTIME_BYTES = {ord(r.value): r for r in Realtime}


class ErrorCode(enum.IntEnum):
    """``error:<code>`` values (docs/console.md)."""

    EXPECTED_COMMAND = 1    # a line that does not start with $
    UNKNOWN_COMMAND = 2
    BAD_ARGUMENT = 3        # missing, extra or malformed argument
    LINE_TOO_LONG = 4
    NON_PRINTABLE = 5
    BUSY = 6                # a program is running ($LOAD, $RUN, $CLEAR)
    NOT_RUNNING = 7         # nothing to act on ($STOP, $WEAVE outside a weld)
    NO_PROGRAM = 8          # $RUN before a successful $LOAD
    FAULT_LATCHED = 9       # $RUN after a fault until $CLEAR
    PATH_REFUSED = 10       # outside the program directory, absolute, .., not a .toml file
    PROGRAM_INVALID = 11    # the file does not read or validate
    PREFLIGHT_FAILED = 12
    OUT_OF_RANGE = 13       # a $WEAVE value rejected by the program file's limits
    NOT_WEAVING = 14        # $WEAVE on a pass without weaving
    NOT_SUPPORTED = 15      # a command this console mode does not offer
    INTERNAL = 16           # a command failed unexpectedly (a bug): the message names the exception


class ConsoleError(Exception):
    """A command refused: becomes one ``error:<code> <message>`` line."""

    def __init__(self, code: ErrorCode, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


@dataclass(frozen=True)
class Line:
    text: str


@dataclass(frozen=True)
class BadLine:
    error: ConsoleError


Event = Realtime | Line | BadLine


class LineAssembler:
    """Bytes → events (see the module docstring). State: the partial line."""

    def __init__(self, max_line_chars: int = MAX_LINE_CHARS) -> None:
        self.max_line_chars = max_line_chars
        self._buf = bytearray()
        self._length = 0             # characters received in this line (kept or not)
        self._bad: tuple[int, int] | None = None   # (byte, column) of the first non-printable
        self._last_cr = False

    def feed(self, data: bytes) -> list[Event]:
        events: list[Event] = []
        for b in data:
            rt = REALTIME_BYTES.get(b)
            if rt is not None:
                if rt is Realtime.ESTOP:
                    self._reset()
                events.append(rt)
                self._last_cr = False
                continue
            if b in (0x0A, 0x0D):
                if not (b == 0x0A and self._last_cr):
                    event = self._end_line()
                    if event is not None:
                        events.append(event)
                self._last_cr = b == 0x0D
                continue
            self._last_cr = False
            self._length += 1
            if b not in PRINTABLE:
                if self._bad is None:
                    self._bad = (b, self._length)
            elif self._length <= self.max_line_chars:
                self._buf.append(b)
        return events

    def _end_line(self) -> Event | None:
        length, bad, text = self._length, self._bad, self._buf.decode("ascii")
        self._reset()
        if length == 0:
            return None
        if length > self.max_line_chars:
            return BadLine(ConsoleError(ErrorCode.LINE_TOO_LONG,
                                        f"line of {length} characters, at most {self.max_line_chars}"))
        if bad is not None:
            return BadLine(ConsoleError(ErrorCode.NON_PRINTABLE,
                                        f"byte 0x{bad[0]:02X} at column {bad[1]}: only printable ASCII"))
        return Line(text)

    def _reset(self) -> None:
        self._buf.clear()
        self._length = 0
        self._bad = None


@dataclass(frozen=True)
class Command:
    """``$NAME argument``: ``name`` upper case without the ``$``; ``argument`` the stripped rest."""

    name: str
    argument: str


COMMANDS: dict[str, str] = {
    "HELP": "$HELP  this list",
    "LOAD": "$LOAD <program.toml>  read and pre-flight a program from the program directory",
    "RUN": "$RUN  weld the loaded program",
    "STOP": "$STOP  controlled end: crater, arc off, home",
    "STATUS": "$STATUS  detailed state",
    "WEAVE": "$WEAVE key=value ...  change the weave: checked for the rest of the pass, blended in at a cycle "
             "boundary (" + ", ".join(WEAVE_KEYS) + ")",
    "PARAM": "$PARAM  current parameters",
    "FAULTS": "$FAULTS  fault, EMCY and console event history",
    "CLEAR": "$CLEAR  clear a latched fault",
}
REALTIME_HELP = ("?  status report", "!  feed hold", "~  resume", "Ctrl-X  emergency stop (arc off now)")
TAKES_ARGUMENT = ("LOAD", "WEAVE")


def parse_command(text: str) -> Command:
    """A command line → :class:`Command`; raises :class:`ConsoleError` (codes 1-3)."""
    line = text.strip()
    if not line.startswith("$"):
        raise ConsoleError(ErrorCode.EXPECTED_COMMAND, f"expected a $ command, got {line[:20]!r}")
    head, _, rest = line[1:].partition(" ")
    name, argument = head.upper(), rest.strip()
    if name not in COMMANDS:
        raise ConsoleError(ErrorCode.UNKNOWN_COMMAND, f"unknown command ${head[:20]} ($HELP lists them)")
    if name in TAKES_ARGUMENT and not argument:
        raise ConsoleError(ErrorCode.BAD_ARGUMENT, f"${name}: argument required ({COMMANDS[name]})")
    if name not in TAKES_ARGUMENT and argument:
        raise ConsoleError(ErrorCode.BAD_ARGUMENT, f"${name}: takes no argument, got {argument[:20]!r}")
    return Command(name, argument)


def parse_weave_arguments(argument: str) -> dict[str, float]:
    """``amplitude_mm=3 frequency_hz=1.2`` → {key: value}; keys from :data:`WEAVE_KEYS`, finite numbers."""
    out: dict[str, float] = {}
    for token in argument.split():
        key, sep, value = token.partition("=")
        if not sep or key not in WEAVE_KEYS:
            raise ConsoleError(ErrorCode.BAD_ARGUMENT,
                               f"$WEAVE: expected key=value with key one of {', '.join(WEAVE_KEYS)}, got {token[:30]!r}")
        if key in out:
            raise ConsoleError(ErrorCode.BAD_ARGUMENT, f"$WEAVE: {key} given twice")
        if not _NUMBER.match(value) or not math.isfinite(float(value)):
            raise ConsoleError(ErrorCode.BAD_ARGUMENT, f"$WEAVE: {key} must be a number, got {value[:20]!r}")
        out[key] = float(value)
    return out


def _ascii(text: str) -> bytes:
    """One reply line's bytes: printable ASCII only (messages may quote user text or use unicode)."""
    text = text.replace("\n", " ")
    if not (text.isascii() and text.isprintable()):       # the usual case checks in C
        text = "".join(c if 0x20 <= ord(c) < 0x7F else "?" for c in text)
    return text.encode("ascii") + EOL


def ok_line() -> bytes:
    return b"ok" + EOL


def error_line(error: ConsoleError) -> bytes:
    return _ascii(f"error:{int(error.code)} {error.message}")


def info_line(tag: str, text: str) -> bytes:
    return _ascii(f"[{tag}:{text}]")


def status_line(state: str, seam: int, pass_number: int, passes: int, pos_mm: Sequence[float],
                arc_state: str, current_a: float, voltage_v: float, tick: int) -> bytes:
    """``<State|Seam:1|Pass:2/5|Pos:x,y,z|Arc:WELD,182A,22.1V|Tick:12345>`` (Pos: TCP, base frame, mm)."""
    x, y, z = pos_mm
    return _ascii(f"<{state}|Seam:{seam}|Pass:{pass_number}/{passes}|Pos:{x:.3f},{y:.3f},{z:.3f}|"
                  f"Arc:{arc_state},{current_a:.0f}A,{voltage_v:.1f}V|Tick:{tick}>")
