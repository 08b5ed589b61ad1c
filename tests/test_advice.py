"""Warnings about valid programs that are probably slips (firmware_py.advice), and how a run says them."""
from __future__ import annotations

import json

from firmware_py.advice import program_warnings
from firmware_py.program import load_program
from run_log import write_program
from weldemu.cli import main


def test_an_acceleration_too_low_to_reach_travel_speed_is_named_with_one_that_would(tmp_path):
    """20 mm at 50 mm/s: up to speed and back to rest at a takes v^2/a = 25 mm at 100 mm/s^2; the carrier
    peaks at sqrt(a L) = 44.7 mm/s; v^2/L = 125 mm/s^2 would reach it."""
    path = write_program(tmp_path, length_mm=20.0, speed=50.0)
    path.write_text(path.read_text().replace("accel_mm_s2 = 1000.0", "accel_mm_s2 = 100.0"))
    assert program_warnings(load_program(path)) == [
        "motion.accel_mm_s2 = 100 mm/s^2: s1 (20 mm) never reaches its travel speed 50 mm/s (peaks at 44.7 mm/s); "
        "it would at 125 mm/s^2 or more"]
    path.write_text(path.read_text().replace("accel_mm_s2 = 100.0", "accel_mm_s2 = 125.0"))
    assert program_warnings(load_program(path)) == []


def test_a_crater_above_the_weld_is_warned_on_stderr_and_in_the_report(tmp_path, capsys):
    path = write_program(tmp_path, length_mm=3.0)
    path.write_text(path.read_text().replace("current_a = 120", "current_a = 200"))
    report = tmp_path / "r.json"
    assert main(["run", str(path), "--quiet", "--report", str(report)]) == 0
    expected = "arc.crater.current_a = 200 A is above the weld's 180 A (s1): crater fill steps down from the weld setpoints"
    assert capsys.readouterr().err.splitlines() == [f"weldemu run: warning: {expected}"]
    assert json.loads(report.read_text())["warnings"] == [expected]


def test_an_ordinary_program_has_no_warnings(tmp_path):
    assert program_warnings(load_program(write_program(tmp_path))) == []
