"""Read a CAN log once and decode every frame through the DBC into columns.

Frames come from :func:`canbus.io.read_log` (python-can ``LogReader``: candump
``-L`` ``.log``, ``.asc``, ``.blf``, ``.trc``, ``.csv``, ...) and are decoded
by :class:`canbus.codec.CellCodec` (cantools, with the E2E CRC and range
checks of a receiver). Raw values (``decode_choices=False``): enumerations
are their integers, positions rad, currents A, voltages V.

Result: one :class:`Table` per DBC message name. A table holds one numpy
column per signal plus ``t_s`` (s from the log's first frame, whose own
timestamp is ``LogData.start_s``: a weldemu log's emulated epoch, a candump
capture's Unix time) and ``index`` (the
frame's position in the file, 0-based: the order a receiver saw frames in,
which the answer matching uses because emulated logs stamp a tick's frames
with equal times). Frames a receiver would drop are counted by reason, not
decoded.
"""
from __future__ import annotations

from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np
from numpy.typing import NDArray

from canbus.codec import CellCodec, FrameRejected
from canbus.errors import UserError
from canbus.io import read_log

Table = dict[str, NDArray]
MAX_REJECTION_EXAMPLES = 5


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
        return self.tables.get(name, {"t_s": np.zeros(0), "index": np.zeros(0, dtype=np.int64)})


def _name_of(codec: CellCodec, msg: can.Message) -> str:
    if not msg.is_extended_id:
        try:
            return codec.db.get_message_by_frame_id(msg.arbitration_id).name
        except KeyError:
            pass
    width = 8 if msg.is_extended_id else 3
    return f"0x{msg.arbitration_id:0{width}X} (not in DBC)"


def decode_log(path: str | Path, codec: CellCodec) -> LogData:
    """Read ``path`` and decode every frame with ``codec``.

    Raises ``UserError`` for a missing file, an unknown format or a file
    python-can cannot parse.
    """
    rows: dict[str, list[tuple[object, ...]]] = defaultdict(list)   # (t_s, index, *signal values)
    signal_names: dict[str, tuple[str, ...]] = {}
    counts: Counter[str] = Counter()
    rejected: Counter[str] = Counter()
    examples: list[str] = []
    error_frames = 0
    start_s = last_t_s = 0.0
    index = -1
    try:
        for index, msg in enumerate(read_log(path)):
            if index == 0:
                start_s = msg.timestamp
            t_s = last_t_s = msg.timestamp - start_s
            if msg.is_error_frame:
                error_frames += 1
                continue
            name = _name_of(codec, msg)
            counts[name] += 1
            try:
                decoded_name, signals = codec.decode(msg, decode_choices=False)
            except FrameRejected as exc:
                rejected[exc.rejection.reason.value] += 1
                if len(examples) < MAX_REJECTION_EXAMPLES:
                    examples.append(f"t={t_s:.6f} s: {exc.rejection.detail}")
                continue
            signal_names.setdefault(decoded_name, tuple(signals))
            rows[decoded_name].append((t_s, index, *signals.values()))
    except UserError:
        raise
    except (OSError, ValueError, EOFError, UnicodeDecodeError) as exc:
        raise UserError(f"log: cannot read {path}: {exc}") from None
    tables = {name: _columns(r, signal_names[name]) for name, r in rows.items()}
    return LogData(Path(path), index + 1, start_s, last_t_s, tables, counts, rejected, examples, error_frames)


def _columns(rows: list[tuple[object, ...]], signals: tuple[str, ...]) -> Table:
    """Rows (t_s, index, *values in ``signals`` order; cantools keeps the DBC order) as columns."""
    columns = list(zip(*rows))
    table: Table = {"t_s": np.array(columns[0], dtype=float), "index": np.array(columns[1], dtype=np.int64)}
    for name, values in zip(signals, columns[2:]):
        table[name] = np.array(values)
    return table
