"""weldemu run's progress (weldemu/progress.py): plain lines off a terminal, the weld share and its ETA."""
from __future__ import annotations

import io
from types import SimpleNamespace

from firmware_py.sequencer import CellState
from run_log import write_program
from weldemu.cli import main
from weldemu.progress import PLAIN_PERIOD_S, RunProgress


class FakeController:
    """What the hook reads of a controller: the sequencer's state and pass count, the tick count."""

    def __init__(self) -> None:
        self.tick_s = 0.001
        self.counters = SimpleNamespace(ticks=0)
        self.sequencer = SimpleNamespace(state=CellState.MOVE_TO_START, passes_done=0)


def test_off_a_terminal_a_plain_line_every_period_with_the_weld_share_and_its_eta():
    """1000 weld ticks planned, 10 ms of wall per tick, 100 move ticks then WELD. At the first redraw
    (tick 500: 0.5 s emulated, 5 s of wall) 400 weld ticks are done, 40 %; the other 60 % at that rate
    take 7.5 s. The next line is due PLAIN_PERIOD_S (10 s) later, after the 600 ticks fed here."""
    stream, wall = io.StringIO(), {"s": 0.0}
    progress = RunProgress(1000, 2, stream=stream, wall_clock=lambda: wall["s"])
    ctrl = FakeController()
    for tick in range(1, 601):
        ctrl.counters.ticks = tick
        ctrl.sequencer.state = CellState.MOVE_TO_START if tick <= 100 else CellState.WELD
        wall["s"] = tick * 0.01
        progress(ctrl)
    progress.close()
    assert PLAIN_PERIOD_S == 10.0
    assert stream.getvalue().splitlines() == [
        "weldemu run: weld 40%, WELD pass 1/2, t=0.5 s emulated, 5 s wall, about 8 s of weld left"]


def test_a_run_off_a_terminal_says_its_pre_flight_and_progress(tmp_path, capsys):
    assert main(["run", str(write_program(tmp_path, length_mm=3.0))]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0] == "weldemu run: pre-flight: dry run of 1 pass, IK and joint limits at every tick"
    assert err[1].startswith("weldemu run: pre-flight passed in ")
    assert err[2].startswith("weldemu run: weld 0%, MOVE_TO_START pass 1/1, t=0.5 s emulated")
