"""Record and replay bus traffic through python-can's own log writers and readers.

The file format follows the suffix, as ``can.Logger``/``can.LogReader``
choose it: ``.log`` (candump ``-L``), ``.asc`` (Vector ASCII), ``.blf``
(Vector binary), ``.trc``, ``.csv``, ``.mf4`` (with asammdf). Nothing here
writes a format by hand.

``FrameRecorder`` logs every frame in both directions: register it on a
``can.Notifier`` for the received ones and call ``record_sent`` for the
frames its owner transmits (or open a separate tap bus on the same in-process
channel, which receives everyone's frames). Timestamps come from an
injectable clock, so the controller's lockstep loop can stamp emulated time
(seconds since its start) instead of the wall clock.
"""
from __future__ import annotations

import copy
from collections.abc import Callable, Iterator
from pathlib import Path

import can

from canbus.errors import UserError


#: The log timestamp of emulated time 0: 1 000 000 s of Unix time (1970-01-12 13:46:40 UTC). A log from 0
#: trips can-utils' log2asc (a timestamp with zero seconds reads as "no start yet": the ASC header is
#: written again before every frame of the first second); a round number reads back by eye
#: (1000012.345678 is 12.345678 s emulated), and one this small keeps a tick's 1 ms exact to 1e-10 s in a
#: double (at today's Unix time the quantum is 0.24 us: ticks would read back 1 ms +- 0.1 us).
LOG_EPOCH_S = 1_000_000.0


class FrameRecorder(can.Listener):
    """A ``can.Listener`` writing frames to ``path`` with a python-can ``Logger``.

    ``clock()`` gives each frame's timestamp (s); ``None`` keeps the frame's
    own timestamp. ``channel`` names the bus in every line (``None``: the
    frame's own channel; on the in-process ``weldemu-lockstep`` bus that is
    the sender's). Frames are copied before restamping: the caller's
    ``can.Message`` is never modified. Use as a context manager or call
    ``stop()`` to flush and close the file.

    ``deferred``: frames are stamped when recorded but copied and written
    (formatted by the Logger) only at ``write_pending()``, so a fixed-step
    loop keeps the file I/O out of its tick and writes between ticks; the
    caller must not change a recorded frame before then.
    """

    def __init__(self, path: str | Path, clock: Callable[[], float] | None = None, *,
                 deferred: bool = False, channel: str | None = None) -> None:
        try:
            self._writer = can.Logger(str(path))
        except (OSError, ValueError) as exc:
            raise UserError(f"log: cannot write {path}: {exc}") from exc
        self._clock = clock
        self._channel = channel
        self._pending: list[tuple[can.Message, bool, float | None]] | None = [] if deferred else None
        self.path = Path(path)
        self.count = 0
        self.error: str | None = None     # why the log ended early (see abandon)

    def _write(self, msg: can.Message, is_rx: bool) -> None:
        timestamp = None if self._clock is None else self._clock()
        if self._pending is not None:
            self._pending.append((msg, is_rx, timestamp))
        else:
            self._log(msg, is_rx, timestamp)
        self.count += 1

    def _log(self, msg: can.Message, is_rx: bool, timestamp: float | None) -> None:
        stamped = copy.copy(msg)
        stamped.is_rx = is_rx
        if timestamp is not None:
            stamped.timestamp = timestamp
        if self._channel is not None:
            stamped.channel = self._channel
        self._writer.on_message_received(stamped)

    def write_pending(self) -> None:
        """Write the frames recorded since the last call (``deferred`` recorders)."""
        pending = self._pending
        if pending:
            for record in pending:
                self._log(*record)
            pending.clear()

    def on_message_received(self, msg: can.Message) -> None:
        """Record a received frame (the ``can.Listener`` callback)."""
        self._write(msg, is_rx=True)

    def record_sent(self, msg: can.Message) -> None:
        """Record a frame the owner of this recorder transmitted."""
        self._write(msg, is_rx=False)

    def stop(self) -> None:
        """Write what is pending, flush and close the log file (nothing after :meth:`abandon`)."""
        if self.error is None:
            self.write_pending()
            self._writer.stop()

    def abandon(self, error: str) -> None:
        """Close after a failed write (a full disk): drop what is pending, keep what reached the file.

        ``error`` says why (kept in :attr:`error`). Raises nothing; the file
        ends at the last write the disk took."""
        self.error = error
        if self._pending is not None:
            self._pending.clear()
        try:
            self._writer.stop()
        except (OSError, ValueError):
            pass

    def __enter__(self) -> FrameRecorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()


#: python-can's text-format readers, which take an open file: read through a line counter for error messages.
TEXT_READERS: dict[str, type[can.io.generic.TextIOMessageReader]] = {
    ".log": can.CanutilsLogReader, ".asc": can.ASCReader, ".trc": can.TRCReader, ".csv": can.CSVReader}


class _CountedLines:
    """A text file whose line iteration counts the lines taken (the reader's position, for errors)."""

    def __init__(self, path: Path) -> None:
        self._file = open(path, encoding="utf-8", errors="replace")  # noqa: SIM115 - the reader closes it
        self.line = 0

    def __iter__(self) -> _CountedLines:
        return self

    def __next__(self) -> str:
        text = next(self._file)
        self.line += 1
        return text

    def close(self) -> None:
        self._file.close()


def read_log(path: str | Path) -> Iterator[can.Message]:
    """The frames of a log file, in file order, through python-can's readers.

    ASC and BLF store times relative to the start of the measurement; their
    timestamps come back relative to it (emulated time starting at 0 reads
    back unchanged). A file the reader cannot parse is a ``UserError``
    naming the file and the line (text formats) or the frame it failed after.
    """
    path = Path(path)
    if not path.is_file():
        raise UserError(f"log: no such file {path}")
    lines = None
    try:
        text_reader = TEXT_READERS.get(path.suffix.lower())
        if text_reader is not None:
            lines = _CountedLines(path)
            reader = text_reader(file=lines)
        else:
            reader = can.LogReader(str(path))
    except OSError as exc:
        raise UserError(f"log: cannot read {path}: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - python-can's parsers raise any type on a malformed file
        raise UserError(f"log: cannot read {path}: {type(exc).__name__}: {exc}") from None
    frames = 0
    with reader:
        iterator = iter(reader)
        while True:
            try:
                msg = next(iterator)
            except StopIteration:
                return
            except Exception as exc:  # noqa: BLE001 - as above
                where = f"line {lines.line}" if lines is not None else f"after frame {frames}"
                raise UserError(f"log: cannot read {path} at {where}: {type(exc).__name__}: {exc}") from None
            frames += 1
            yield msg


def replay(path: str | Path, bus: can.BusABC, *, paced: bool = False) -> int:
    """Send every frame of a log file on ``bus``; returns the number sent.

    With ``paced`` the original gaps between frames are kept (python-can's
    ``MessageSync``, as ``can_player`` does); otherwise frames go out
    back-to-back. Error frames are skipped.
    """
    frames = (m for m in read_log(path) if not m.is_error_frame)
    source = can.MessageSync(frames, timestamps=True) if paced else frames
    sent = 0
    for msg in source:
        bus.send(msg)
        sent += 1
    return sent
