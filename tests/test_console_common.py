"""Shared harness of the console tests: a short program, a cell stepped tick by tick, a pty client."""
from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

import can
import serial

from canbus.bus import open_bus
from canbus.codec import CellCodec
from canbus.io import LOG_EPOCH_S, FrameRecorder, read_log
from canbus.nodes.runner import LockstepRunner
from firmware_py.clock import LockstepClock
from firmware_py.console.port import PtyPort
from firmware_py.console.service import ConsoleService
from firmware_py.controller import Controller
from firmware_py.preflight import preflight
from firmware_py.program import load_program
from weldemu.cell import nodes_for

# A 12 mm seam along +y, torch straight down, sine weave 2 mm at 2 Hz, at 7 mm/s.
PROGRAM = """
name = "console_test"
[robot]
builtin = "ninh2022"
home_deg = [0, 90, -120, 0, -120, 0]
[motion]
tick_hz = 1000
travel_speed_mm_s = 7.0
air_speed_mm_s = 150.0
accel_mm_s2 = 1000.0
approach_lift_mm = 0.0
[[seam]]
name = "short"
points = [
  { pos_mm = [450, -6, 100], rpy_deg = [180, 0, 0] },
  { pos_mm = [450, 6, 100], rpy_deg = [180, 0, 0] },
]
[weave]
pattern = "sine"
amplitude_mm = 2.0
frequency_hz = 2.0
[arc]
preflow_s = 0.05
postflow_s = 0.05
[arc.crater]
mode = "time"
time_s = 0.1
%s
"""

_channels = itertools.count()


def write_program(directory: Path, name: str = "short.toml", extra: str = "") -> Path:
    path = directory / name
    path.write_text(PROGRAM % extra)
    return path


@dataclass
class Cell:
    """A controller with in-process nodes, a pty console and its pyserial client."""

    ctrl: Controller
    service: ConsoleService
    client: serial.Serial
    log_path: Path
    recorder: FrameRecorder
    buses: tuple[can.BusABC, ...]

    def step(self, n: int = 1) -> None:
        """n ticks, each followed by the console poll (as Controller.run's progress hook does)."""
        for _ in range(n):
            self.ctrl.tick()
            self.service.poll()
            self.ctrl.clock.wait_next()

    def step_until(self, predicate, limit: int = 20000) -> int:
        for k in range(limit):
            if predicate():
                return k
            self.step()
        raise AssertionError("condition not reached")

    def send(self, data: bytes) -> None:
        self.client.write(data)
        self.client.flush()

    def replies(self, ticks: int = 3, expect: int | None = None) -> list[str]:
        """Step ``ticks`` ticks and return the reply lines received since the last call.

        A pty hands data over asynchronously (the kernel's flip buffer), so this waits for
        ``expect`` lines, or else until no byte has arrived for 50 ms, stepping the loop while
        the service still holds output the pty did not take.
        """
        self.step(ticks)
        data = b""
        self.client.timeout = 0.05
        for _ in range(2000):
            chunk = self.client.read(self.client.in_waiting or 1)
            data += chunk
            if self.service._pending:
                self.step()
                continue
            complete = data.endswith(b"\r\n") or not data
            if expect is not None and complete and data.count(b"\r\n") >= expect:
                break
            if expect is None and not chunk and complete:
                break
        text = data.decode("ascii")
        assert text == "" or text.endswith("\r\n"), text
        return text.split("\r\n")[:-1]

    def frames(self) -> list[can.Message]:
        """Every frame logged so far (the recording ends here), stamped in emulated time from 0."""
        if self.ctrl.recorder is not None:
            self.recorder.stop()
            self.ctrl.recorder = None
            self._frames = list(read_log(self.log_path))
            for msg in self._frames:
                msg.timestamp -= LOG_EPOCH_S
        return self._frames

    def close(self) -> None:
        self.client.close()
        self.service.port.close()
        for bus in self.buses:
            bus.shutdown()


def make_cell(directory: Path, extra: str = "", service_kwargs: dict | None = None) -> Cell:
    plan = preflight(load_program(write_program(directory, extra=extra)))
    codec = CellCodec()
    channel = f"console-test-{next(_channels)}"
    bus, node_bus = open_bus("virtual", channel), open_bus("virtual", channel)
    runner = LockstepRunner(node_bus, nodes_for(plan, codec))
    clock = LockstepClock(plan.program.motion.tick_s, hand_off=runner.step)
    ctrl = Controller(plan, bus, clock, codec=codec)
    log_path = directory / "frames.log"
    recorder = FrameRecorder(log_path, clock=lambda: LOG_EPOCH_S + ctrl.now_s())     # as weldemu.cell logs
    ctrl.recorder = recorder
    clock.start()
    port = PtyPort()
    client = serial.Serial(port.path, 115200, timeout=0.5)
    service = ConsoleService(port, directory, can_run=False, **(service_kwargs or {}))
    service.attach(ctrl)
    return Cell(ctrl, service, client, log_path, recorder, (bus, node_bus))
