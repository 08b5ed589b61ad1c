"""Helpers for the end-to-end tests: write a short program, run it, decode its log.

Expectations in the tests come from the program's own numbers (durations,
lengths, limits) and the robot's DH model, never from the controller code.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from canbus.codec import CellCodec
from canbus.io import LOG_EPOCH_S
from firmware_py.kinematics import builtin_robot
from weldemu.cli import main

CODEC = CellCodec()
ARC_MODES = {0: "OFF", 1: "GAS", 2: "ARC_ON", 3: "CRATER", 4: "WIRE_INCH", 5: "WIRE_RETRACT"}
WPS_STATES = {0: "IDLE", 1: "PREFLOW", 2: "IGNITION", 3: "WELD", 4: "CRATER", 5: "BURNBACK", 6: "POSTFLOW",
              7: "FAULT"}

BASE = """
name = "e2e"
[robot]
builtin = "ninh2022"
home_deg = [0, 90, -120, 0, -120, 0]
[motion]
tick_hz = 1000
travel_speed_mm_s = {speed}
air_speed_mm_s = 100.0
accel_mm_s2 = 1000.0
approach_lift_mm = 5.0
[[seam]]
name = "s1"
points = [ {{ pos_mm = [450, -10, 100], rpy_deg = [180, 0, 0] }}, {{ pos_mm = [450, {end_y}, 100], rpy_deg = [180, 0, 0] }} ]
[weave]
pattern = "none"
[arc]
current_a = 180
voltage_v = 22
wire_feed_m_min = 6.5
preflow_s = {preflow}
ignition_timeout_s = 0.5
ignition_retries = {retries}
burnback_s = 0.08
postflow_s = 0.1
[arc.crater]
mode = "time"
time_s = {crater}
current_a = 120
voltage_v = 18
"""


def write_program(tmp_path: Path, extra: str = "", *, length_mm: float = 20.0, speed: float = 10.0,
                  preflow: float = 0.2, crater: float = 0.2, retries: int = 1) -> Path:
    text = BASE.format(speed=speed, end_y=-10 + length_mm, preflow=preflow, crater=crater, retries=retries)
    path = tmp_path / "program.toml"
    path.write_text(text + extra)
    return path


@dataclass
class Run:
    exit_code: int
    report: dict
    frames: list[tuple[float, str, dict]] = field(default_factory=list)

    def of(self, name: str) -> list[tuple[float, dict]]:
        return [(t, s) for t, n, s in self.frames if n == name]

    def arc_changes(self) -> list[tuple[float, str]]:
        """(time, mode) of every ArcCommand whose mode differs from the previous one."""
        out: list[tuple[float, str]] = []
        for t, s in self.of("ArcCommand"):
            mode = ARC_MODES[s["ArcCmd_Mode"]]
            if not out or out[-1][1] != mode:
                out.append((t, mode))
        return out

    def setpoints(self) -> tuple[np.ndarray, np.ndarray]:
        """(times, (N, 6) joint setpoints in rad)."""
        rows = self.of("JointSetpoints")
        return (np.array([t for t, _ in rows]),
                np.array([[s[f"SP_J{j}"] for j in range(1, 7)] for _, s in rows]))

    def tcp_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """(times, (N, 3) TCP positions in mm) by forward kinematics of the setpoints."""
        t, q = self.setpoints()
        return t, builtin_robot("ninh2022").fk_batch(q)[:, :3, 3] * 1000.0


def run_program(tmp_path: Path, program: Path, *flags: str) -> Run:
    log = tmp_path / "run.log"
    report = tmp_path / "run.json"
    code = main(["run", str(program), "--quiet", "--log", str(log), "--report", str(report), *flags])
    frames = []
    for msg in can.LogReader(str(log)):
        name, signals = CODEC.decode(msg, decode_choices=False)
        frames.append((round(msg.timestamp - LOG_EPOCH_S, 6), name, signals))
    return Run(code, json.loads(report.read_text()), frames)
