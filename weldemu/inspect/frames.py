"""Read a CAN log once and decode every frame through the DBC into columns.

Frames come from :func:`canbus.io.read_log` (python-can ``LogReader``: candump
``-L`` ``.log``, ``.asc``, ``.blf``, ``.trc``, ``.csv``, ...) and are decoded
by :class:`canbus.codec.CellCodec` (cantools, with the E2E CRC and range
checks of a receiver). Raw values (``decode_choices=False``): enumerations
are their integers, positions rad, currents A, voltages V.

Result: one :class:`Table` per DBC message name. A table holds one numpy
column per signal plus ``t_s`` (s from the log's first frame, whose own
timestamp is ``LogData.start_s``: a weldemu log's emulated epoch, a candump
capture's Unix time) and ``index`` (uint32, the
frame's position in the file, 0-based: the order a receiver saw frames in,
which the answer matching uses because emulated logs stamp a tick's frames
with equal times). Frames a receiver would drop are counted by reason, not
decoded.

Streaming: a frame's values go into a flat growable array of its message
(``array.array``: one C call per frame, no per-frame objects kept), through
the codec's typed decoder of the message (:meth:`CellCodec.frame_decoder`,
the C payload codec); every ``CHUNK_FRAMES`` frames those rows are appended
to typed growable columns and emptied, so the row arrays stay small and the
columns grow at their final size, in place. Columns of scaled signals are float64, of
integer signals the smallest integer dtype holding the signal's DBC value
range (a counter is uint8): equal values to cantools' decode, a fraction of
the memory. A multiplexed message is refused (its signals vary per frame).
"""
from __future__ import annotations

import itertools
from array import array
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np
from cantools.database.can import Message, Signal
from numpy.typing import NDArray

from canbus.codec import CellCodec, FrameRejected
from canbus.errors import UserError
from canbus.io import read_log

Table = dict[str, NDArray]
MAX_REJECTION_EXAMPLES = 5
MAX_FRAMES = 1 << 32         # the index column is uint32
CHUNK_FRAMES = 1 << 16       # frames between moves of the rows into the columns: bounds the row arrays


@dataclass
class LogData:
    """Every decoded frame of one log, by message name."""

    path: Path
    frame_count: int
    start_s: float                           # timestamp of the first frame, as in the file
    last_t_s: float                          # of the last frame, from the first
    tables: dict[str, Table]
    counts: Counter[str]                     # frames per message name (rejected ones included)
    rejected: Counter[str]                   # rejection reason -> frames
    rejection_examples: list[str] = field(default_factory=list)
    error_frames: int = 0

    @property
    def duration_s(self) -> float:
        return self.last_t_s

    def table(self, name: str) -> Table:
        """Columns of message ``name``; an empty table (every column length 0) if absent."""
        return self.tables.get(name, {"t_s": np.zeros(0), "index": np.zeros(0, dtype=np.uint32)})


def _name_of(codec: CellCodec, msg: can.Message) -> str:
    if not msg.is_extended_id:
        try:
            return codec.db.get_message_by_frame_id(msg.arbitration_id).name
        except KeyError:
            pass
    width = 8 if msg.is_extended_id else 3
    return f"0x{msg.arbitration_id:0{width}X} (not in DBC)"


def _integer_range(signal: Signal) -> tuple[int, int]:
    """(lowest, highest) value of an integer signal: its raw field's range, scaled."""
    raw_low, raw_high = ((-(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1) if signal.is_signed
                         else (0, (1 << signal.length) - 1))
    low, high = sorted((raw_low * signal.scale + signal.offset, raw_high * signal.scale + signal.offset))
    return low, high


def _column_dtype(signal: Signal, value: object) -> np.dtype:
    """float64 for a scaled signal (``value``, its first decoded value, is a float), else the smallest
    integer dtype holding :func:`_integer_range`."""
    if not isinstance(value, int):
        return np.dtype(np.float64)
    low, high = _integer_range(signal)
    return np.result_type(np.min_scalar_type(low), np.min_scalar_type(high))


class _Rows:
    """One message's decoded frames: the current chunk in flat growable arrays, earlier ones as columns."""

    def __init__(self, message: Message, first_values: tuple) -> None:
        if message.is_multiplexed():
            raise UserError(f"dbc: {message.name} is multiplexed: inspect decodes fixed layouts only")
        self.signals = tuple(signal.name for signal in message.signals)
        self.dtypes = tuple(_column_dtype(sg, v) for sg, v in zip(message.signals, first_values))
        integers = all(dtype.kind in "iu" for dtype in self.dtypes)
        # Values of a frame share one array: doubles beside a scaled signal (exact integers to 2**53).
        exact = (1 << 63) - 1 if integers else 1 << 53
        for signal, dtype in zip(message.signals, self.dtypes):
            if dtype.kind in "iu" and max(map(abs, _integer_range(signal))) > exact:
                raise UserError(f"dbc: {message.name}.{signal.name}: a {signal.length}-bit integer does not fit "
                                f"inspect's columns")
        self.stamps_s = array("d")            # timestamps as in the file (t_s at the end)
        self.positions = array("I")
        self.values = array("q" if integers else "d")     # row-major, len(signals) per frame
        # The columns grow in place (realloc: no copies, no freed chunks left behind) and become numpy
        # arrays without a copy at the end.
        self.columns = [array("d"), array("I"), *(array(dtype.char) for dtype in self.dtypes)]

    def add(self, timestamp: float, index: int, values: Iterable[object]) -> None:
        self.stamps_s.append(timestamp)
        self.positions.append(index)
        self.values.extend(values)

    def appenders(self) -> tuple[Callable[[float], None], Callable[[int], None], Callable[[Iterable], None]]:
        """:meth:`add` as its three calls (timestamp, index, values), for the per-frame loop."""
        return self.stamps_s.append, self.positions.append, self.values.extend

    def flush(self) -> None:
        """Append the row arrays' contents to the columns and empty them."""
        if not self.stamps_s:
            return
        self.columns[0].extend(self.stamps_s)
        self.columns[1].extend(self.positions)
        rows = np.frombuffer(self.values, dtype=self.values.typecode).reshape(len(self.stamps_s), -1)
        for k, (column, dtype) in enumerate(zip(self.columns[2:], self.dtypes)):
            column.frombytes(memoryview(rows[:, k].astype(dtype)).cast("B"))
        del rows      # a view: the arrays cannot shrink while it lives
        del self.stamps_s[:], self.positions[:], self.values[:]

    def table(self, start_s: float) -> Table:
        """The columns as numpy arrays over the same memory, ``t_s`` from ``start_s`` (call after the
        last :meth:`flush`)."""
        dtypes = (np.dtype(np.float64), np.dtype(np.uint32), *self.dtypes)
        table = {name: np.frombuffer(column, dtype=dtype)
                 for name, column, dtype in zip(("t_s", "index", *self.signals), self.columns, dtypes)}
        table["t_s"] -= start_s
        return table


def decode_log(path: str | Path, codec: CellCodec) -> LogData:
    """Read ``path`` and decode every frame with ``codec``.

    Raises ``UserError`` for a missing file, an unknown format or a file
    python-can cannot parse.
    """
    rows: dict[str, _Rows] = {}
    # frame id -> (typed decoder, its message's rows.appenders()): the loop of almost every frame
    fast: dict[int, tuple[Callable[[can.Message], tuple | None], Callable, Callable, Callable]] = {}
    counts: Counter[str] = Counter()          # rejected frames here; accepted ones are added at the end
    rejected: Counter[str] = Counter()
    examples: list[str] = []
    error_frames = 0
    start_s = last_s = 0.0
    index, msg = -1, None
    try:
        frames = read_log(path)
        first = next(frames, None)
        if first is not None:
            start_s = first.timestamp
            frames = itertools.chain((first,), frames)
        chunk_start = 0
        while True:
            if chunk_start + CHUNK_FRAMES > MAX_FRAMES:
                raise UserError(f"log: {path} has more than {MAX_FRAMES} frames (inspect numbers them in 32 bits)")
            for index, msg in zip(range(chunk_start, chunk_start + CHUNK_FRAMES), frames):
                entry = fast.get(msg.arbitration_id)
                if entry is not None:
                    decode, stamp, place, extend = entry
                    values = decode(msg)
                    if values is not None:
                        stamp(msg.timestamp)
                        place(index)
                        extend(values)
                        continue
                if msg.is_error_frame:
                    error_frames += 1
                    continue
                try:
                    name, signals = codec.decode(msg, decode_choices=False)
                except FrameRejected as exc:
                    counts[_name_of(codec, msg)] += 1
                    rejected[exc.rejection.reason.value] += 1
                    if len(examples) < MAX_REJECTION_EXAMPLES:
                        examples.append(f"t={msg.timestamp - start_s:.6f} s: {exc.rejection.detail}")
                    continue
                if name not in rows:
                    rows[name] = _Rows(codec.message(name), tuple(signals.values()))
                    decoder = codec.frame_decoder(msg.arbitration_id)
                    if decoder is not None:
                        fast[msg.arbitration_id] = (decoder, *rows[name].appenders())
                rows[name].add(msg.timestamp, index, signals.values())
            for r in rows.values():
                r.flush()
            if index + 1 < chunk_start + CHUNK_FRAMES:
                break
            chunk_start += CHUNK_FRAMES
        if msg is not None:
            last_s = msg.timestamp - start_s
    except UserError:
        raise
    except (OSError, ValueError, EOFError, UnicodeDecodeError) as exc:
        raise UserError(f"log: cannot read {path}: {exc}") from None
    tables = {name: r.table(start_s) for name, r in rows.items()}
    for name, table in tables.items():
        counts[name] += len(table["t_s"])
    return LogData(Path(path), index + 1, start_s, last_s, tables, counts, rejected, examples, error_frames)
