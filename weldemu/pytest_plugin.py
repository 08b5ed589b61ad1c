"""The weldemu pytest plugin: a weld program run, decoded and judged, in one fixture.

Installed with weldemu (entry point ``pytest11``), so any test of a project
that has weldemu installed can ask for it::

    def test_my_seam(weldemu_run):
        run = weldemu_run("my_seam.toml")
        assert run.ok, run.failed_checks
        assert run.report["stitches"] == 4

``weldemu_run(program, *flags)`` runs ``weldemu run program --log ... --report
...`` (extra ``flags`` as on the command line, e.g. ``"--inject",
"wps:arc_loss=2"``) on the in-process lockstep bus with the emulated nodes,
in the test's ``tmp_path``, and returns a :class:`WeldRun`: the exit code,
the run report, the decoded frames, and the verdicts of ``weldemu inspect
--program program --check`` on the log. ``pytest --weldemu-interface
socketcan [--weldemu-channel vcan0]`` runs the same tests on a real bus
(a vcan, with the nodes still in process).
"""
from __future__ import annotations

import itertools
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest


@dataclass(frozen=True)
class Frame:
    """One decoded frame of the log: time (s, emulated from 0), message name, signals (value-table
    signals compare equal to their names: ``frame.signals["ArcCmd_Mode"] == "ARC_ON"``)."""

    t_s: float
    name: str
    signals: dict[str, Any]


@dataclass(frozen=True)
class WeldRun:
    """What ``weldemu_run`` returns: see the module docstring."""

    exit_code: int
    report: dict[str, Any]
    log_path: Path
    frames: list[Frame] = field(repr=False)
    rejected_frames: int
    checks: tuple[Any, ...] = field(repr=False)     # weldemu.inspect.checks.Check, every --check verdict

    def of(self, name: str) -> list[Frame]:
        """The frames of message ``name`` (a DBC message name, e.g. ``"ArcCommand"``), in log order."""
        return [frame for frame in self.frames if frame.name == name]

    @property
    def failed_checks(self) -> list[str]:
        """The failed verdicts, one line each as ``weldemu inspect --check`` prints them."""
        return [check.line() for check in self.checks if not check.passed]

    @property
    def ok(self) -> bool:
        """The run ended ``ok`` (exit 0) and every check passed."""
        return self.exit_code == 0 and not self.failed_checks


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("weldemu")
    group.addoption("--weldemu-interface", default=None, metavar="INTERFACE",
                    help="python-can interface of weldemu_run (default: weldemu-lockstep, in process)")
    group.addoption("--weldemu-channel", default=None, metavar="CHANNEL",
                    help="channel of weldemu_run's bus (default: the interface's, e.g. vcan0 for socketcan)")


@pytest.fixture
def weldemu_run(request: pytest.FixtureRequest, tmp_path: Path) -> Callable[..., WeldRun]:
    """Run a weld program and return a :class:`WeldRun` (module docstring)."""
    bus_flags = []
    for option, flag in (("weldemu_interface", "--interface"), ("weldemu_channel", "--channel")):
        value = request.config.getoption(option)
        if value is not None:
            bus_flags += [flag, value]
    runs = itertools.count(1)

    def run(program: str | Path, *flags: str) -> WeldRun:
        # Imported here: a project's pytest start-up does not pay for the emulator unless a test runs one.
        from canbus.codec import CellCodec, FrameRejected
        from canbus.io import LOG_EPOCH_S, read_log
        from firmware_py.program import load_program
        from weldemu.cli import main
        from weldemu.inspect.analysis import inspect_log
        from weldemu.inspect.checks import run_checks

        number = next(runs)
        log_path, report_path = tmp_path / f"weldemu_run{number}.log", tmp_path / f"weldemu_run{number}.json"
        exit_code = main(["run", str(program), "--quiet", "--log", str(log_path), "--report", str(report_path),
                          *bus_flags, *flags])
        if not report_path.is_file():
            pytest.fail(f"weldemu run {program} {' '.join(flags)}: exit {exit_code} before the run (see stderr)")
        codec = CellCodec()
        frames: list[Frame] = []
        rejected = 0
        for msg in read_log(log_path):
            try:
                name, signals = codec.decode(msg)
            except FrameRejected:
                rejected += 1
                continue
            frames.append(Frame(round(msg.timestamp - LOG_EPOCH_S, 6), name, signals))
        plan = load_program(program)
        checks = run_checks(inspect_log(log_path, plan.robot.build(), plan))
        return WeldRun(exit_code, json.loads(report_path.read_text()), log_path, frames, rejected, checks)

    return run
