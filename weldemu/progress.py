"""What ``weldemu run`` says while it runs: pre-flight and weld progress on stderr.

On a terminal a tqdm bar, redrawn every 0.5 s of emulated time; otherwise (a
CI log, a pipe) one plain line every ``PLAIN_PERIOD_S`` of wall time, so a
long run is never silent. The bar measures the weld: the pre-flight's dry
run gives the ticks each pass spends welding (``FlightPlan.weld_ticks``),
and the bar counts the ticks the sequencer spends in WELD, so it is full
when the last pass ends, not while the arm is still welding or going home;
the moves before, between and after passes show as the state's name. The
ETA is the weld's remaining share at the rate so far.
"""
from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

from tqdm import tqdm

from firmware_py.controller import Controller
from firmware_py.sequencer import CellState

PLAIN_PERIOD_S = 10.0       # wall time between two plain progress lines
UPDATE_PERIOD_S = 0.5       # emulated time between two redraws of the bar


def say(text: str, stream: TextIO | None = None) -> None:
    """One line of ``weldemu run`` on stderr."""
    print(f"weldemu run: {text}", file=stream or sys.stderr, flush=True)


class RunProgress:
    """The progress hook of :meth:`Controller.run` (called every tick); :meth:`close` when the run ends."""

    def __init__(self, weld_ticks: int, pass_count: int, stream: TextIO | None = None,
                 wall_clock: Callable[[], float] = time.monotonic) -> None:
        self._stream = stream or sys.stderr
        self._weld_ticks = max(1, weld_ticks)
        self._pass_count = pass_count
        self._welded = 0
        self._wall_clock = wall_clock
        self._started_s = self._next_line_s = wall_clock()
        self._bar = tqdm(total=self._weld_ticks, file=self._stream, unit="tick", unit_scale=True, leave=True,
                         bar_format="weld {percentage:3.0f}%|{bar:30}| {elapsed}<{remaining} {desc}",
                         ) if self._stream.isatty() else None
        self._shown = 0

    def __call__(self, ctrl: Controller) -> None:
        seq = ctrl.sequencer
        if seq.state is CellState.WELD:
            self._welded += 1
        if ctrl.counters.ticks % max(1, round(UPDATE_PERIOD_S / ctrl.tick_s)):
            return
        welded = min(self._welded, self._weld_ticks)
        where = f"{seq.state.value} pass {min(seq.passes_done + 1, self._pass_count)}/{self._pass_count}"
        emulated = f"t={ctrl.counters.ticks * ctrl.tick_s:.1f} s"
        if self._bar is not None:
            self._bar.update(welded - self._shown)
            self._shown = welded
            self._bar.set_description_str(f"{where} {emulated}", refresh=True)
            return
        now_s = self._wall_clock()
        if now_s < self._next_line_s:
            return
        self._next_line_s = now_s + PLAIN_PERIOD_S
        share = welded / self._weld_ticks
        elapsed_s = now_s - self._started_s
        eta = f", about {elapsed_s * (1.0 - share) / share:.0f} s of weld left" if 0.0 < share < 1.0 else ""
        say(f"weld {100 * share:.0f}%, {where}, {emulated} emulated, {elapsed_s:.0f} s wall{eta}", self._stream)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
