"""SIGINT, SIGTERM and SIGHUP as stop requests, for every command (docs/controller.md).

Until a command hands the signals to its loop (:meth:`StopSignals.deliver_to`),
each of them raises :class:`canbus.errors.Interrupted`: start-up (imports, loading,
pre-flight) has sent nothing, so it ends at once, with one line and exit
128 + the signal's number. From then on a signal only calls the loop's stop
hook with the signal's name (``"sigterm"``) and never raises, so a second
signal during the shutdown cannot cut it short.
"""
from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from types import FrameType, TracebackType

from canbus.errors import Interrupted

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class StopSignals:
    """A context manager owning the stop signals (see the module docstring)."""

    def __init__(self) -> None:
        self._target: Callable[[str], None] | None = None
        self._previous: dict[int, object] = {}
        self.restore_on_exit = True     # False for the console script (see weldemu.cli.entry)

    def __enter__(self) -> StopSignals:
        self._target = None
        if threading.current_thread() is threading.main_thread():    # Python takes signals only there
            for signum in STOP_SIGNALS:
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if not self.restore_on_exit:    # the process is about to exit: a late signal must not kill it
            self.ignore()
            return
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous.clear()
        self._target = None

    def deliver_to(self, on_stop: Callable[[str], None]) -> None:
        """From now on a stop signal calls ``on_stop(name)`` and nothing else."""
        self._target = on_stop

    def ignore(self) -> None:
        """From now on stop signals are dropped (the loop is over; the command is writing its results)."""
        self._target = _ignore

    def _handle(self, signum: int, _frame: FrameType | None) -> None:
        if self._target is None:
            raise Interrupted(signum)
        self._target(signal.Signals(signum).name.lower())


def _ignore(_name: str) -> None:
    pass


#: The process's stop signals, installed by ``weldemu.cli.main`` around every command.
stop_signals = StopSignals()
