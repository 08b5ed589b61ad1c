"""``weldemu inspect LOG --program P --check`` on captures this test makes by running weldemu.

Expectations are independent of the inspection code: the program's own
numbers (the amplitude of the program that made the capture against the one
it is judged by), SYNC frames counted straight from the log with python-can,
the injected fault, and the exit statuses of docs/inspect.md (0 clean, 1 a
check failed, 2 a user error).
"""
from __future__ import annotations

import json
from pathlib import Path

import can
import pytest

from canbus.io import LOG_EPOCH_S
from weldemu.cli import main as cli_main

REPO = Path(__file__).resolve().parent.parent
AMPLITUDE_MM = 1.0
DROP_AT_S = 1.5
TAIL_SYNCS = 2   # the capture's last SYNCs are pending, not lost (docs/inspect.md)

PROGRAM = """
name = "check"
[robot]
builtin = "ninh2022"
home_deg = [0, 90, -120, 0, -120, 0]
[motion]
tick_hz = 1000
travel_speed_mm_s = 10.0
air_speed_mm_s = 100.0
accel_mm_s2 = 1000.0
approach_lift_mm = 5.0
[[seam]]
name = "s1"
points = [ {{ pos_mm = [450, -10, 100], rpy_deg = [180, 0, 0] }}, {{ pos_mm = [450, 30, 100], rpy_deg = [180, 0, 0] }} ]
[weave]
pattern = "sine"
amplitude_mm = {amplitude}
frequency_hz = 3.0
[stitch]
length_mm = 15
pitch_mm = 25
[arc]
current_a = 180
voltage_v = 22
wire_feed_m_min = 6.5
preflow_s = 0.1
ignition_timeout_s = 0.5
ignition_retries = 1
burnback_s = 0.08
postflow_s = 0.1
[arc.crater]
mode = "time"
time_s = 0.2
current_a = 120
voltage_v = 18
"""


def _program(directory: Path, name: str, amplitude_mm: float) -> Path:
    path = directory / f"{name}.toml"
    path.write_text(PROGRAM.format(amplitude=amplitude_mm))
    return path


def _capture(directory: Path, program: Path, name: str, *flags: str) -> Path:
    log = directory / f"{name}.log"
    cli_main(["run", str(program), "--quiet", "--log", str(log), "--report", str(directory / f"{name}.json"), *flags])
    return log


@pytest.fixture(scope="module")
def captures(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("check")
    program = _program(d, "program", AMPLITUDE_MM)
    return {"dir": d, "program": program,
            "wrong": _program(d, "wrong", 2 * AMPLITUDE_MM),
            "clean": _capture(d, program, "clean"),
            "drop": _capture(d, program, "drop", "--inject", f"drive3:drop@{DROP_AT_S}s"),
            "arc_loss": _capture(d, REPO / "examples" / "stitch_ramp_down.toml", "arc_loss",
                                 "--inject", "wps:arc_loss=2")}


def _report(log: Path) -> dict:
    return json.loads(log.with_suffix(".json").read_text())


def _inspect(capsys, *argv: str) -> tuple[int, str]:
    capsys.readouterr()
    code = cli_main(["inspect", *map(str, argv)])
    return code, capsys.readouterr().out


def _verdicts(capsys, *argv: str) -> tuple[int, dict]:
    code, out = _inspect(capsys, *argv, "--check", "--json")
    return code, json.loads(out)


def _failed(doc: dict) -> dict[str, dict]:
    return {c["name"]: c for c in doc["checks"] if not c["passed"]}


def test_clean_capture_passes_every_check(captures, capsys):
    code, doc = _verdicts(capsys, captures["clean"], "--program", captures["program"])
    assert code == 0 and doc["passed"] is True and _failed(doc) == {}
    names = {c["name"] for c in doc["checks"]}
    # the measured quantities the program asks for are among the checks, not only the bus
    assert {"passes", "pass 1 stitches", "pass 1 stitch 2 length", "pass 1 stitch 2 crater time",
            "pass 1 weave amplitude", "pass 1 weave cycle frequency", "pass 1 travel speed",
            "lost drive answers", "EMCY frames"} <= names
    amplitude = next(c for c in doc["checks"] if c["name"] == "pass 1 weave amplitude")
    assert amplitude["expected"] == pytest.approx(AMPLITUDE_MM) and amplitude["tolerance"] > 0
    code, out = _inspect(capsys, captures["clean"], "--program", captures["program"], "--check")
    assert code == 0 and f"checks: {len(doc['checks'])} of {len(doc['checks'])} passed" in out
    assert "FAIL" not in out


def test_wrong_program_fails_on_the_amplitude(captures, capsys):
    code, doc = _verdicts(capsys, captures["clean"], "--program", captures["wrong"])
    assert code == 1 and doc["passed"] is False
    failed = _failed(doc)
    assert list(failed) == ["pass 1 weave amplitude"]
    assert failed["pass 1 weave amplitude"]["expected"] == pytest.approx(2 * AMPLITUDE_MM)
    assert failed["pass 1 weave amplitude"]["measured"] == pytest.approx(AMPLITUDE_MM, abs=0.01)
    code, out = _inspect(capsys, captures["clean"], "--program", captures["wrong"], "--check")
    fail_lines = [line.strip() for line in out.splitlines() if line.strip().startswith("FAIL")]
    assert code == 1 and len(fail_lines) == 1
    assert fail_lines[0].startswith("FAIL pass 1 weave amplitude: measured 1") and "expected 2 ± 0.04 mm" in fail_lines[0]


def test_dropped_drive_fails_on_lost_answers(captures, capsys):
    syncs_after_drop = sum(1 for m in can.LogReader(str(captures["drop"]))
                           if m.arbitration_id == 0x080 and m.timestamp - LOG_EPOCH_S >= DROP_AT_S)
    code, doc = _verdicts(capsys, captures["drop"], "--program", captures["program"])
    assert code == 1
    failed = _failed(doc)
    assert failed["lost drive answers"]["measured"] == pytest.approx(syncs_after_drop - TAIL_SYNCS, abs=1)
    assert failed["pass 1 stitches"]["measured"] < failed["pass 1 stitches"]["expected"] == 2
    # without --check the inspection reports and exits 0, as before
    code, out = _inspect(capsys, captures["drop"], "--program", captures["program"], "--json")
    assert code == 0 and "checks" not in json.loads(out)


def test_arc_loss_with_restart_fails(captures, capsys):
    code, doc = _verdicts(capsys, captures["arc_loss"], "--program", REPO / "examples" / "stitch_ramp_down.toml")
    assert code == 1
    assert _failed(doc)["EMCY frames"]["measured"] == 1


def test_empty_log_fails_the_check(tmp_path, capsys):
    empty = tmp_path / "empty.log"
    empty.write_text("")
    code, doc = _verdicts(capsys, empty)
    assert code == 1 and "frames in log" in _failed(doc)


@pytest.mark.parametrize("suffix, text, where", [
    (".log", "(0.000000) can0 080#\ngarbage here\n", "at line 2"),
    (".asc", "date x\nbase hex timestamps absolute\n 0.1 1 123 Rx d 8 zz\n", "at line 3"),
    (".blf", "not a blf file at all", "garbage.blf"),
])
def test_garbage_log_is_one_line_naming_file_and_line(tmp_path, capsys, suffix, text, where):
    bad = tmp_path / f"garbage{suffix}"
    bad.write_text(text)
    assert cli_main(["inspect", str(bad), "--check"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(bad) in err and where in err


def test_arc_loss_restart_is_one_stitch_as_in_the_run_report(captures, capsys):
    """stitch_ramp_down: 380 mm seam, 50 mm stitches every 100 mm: 4 stitches; the arc lost 2 s into the first."""
    code, doc = _verdicts(capsys, captures["arc_loss"], "--program", REPO / "examples" / "stitch_ramp_down.toml")
    report = _report(captures["arc_loss"])
    planned = int((380 - 50) // 100) + 1
    assert len(doc["stitches"]) == report["stitches"] == planned
    assert doc["restarts"] == report["restarts"] == 1
    first = doc["stitches"][0]
    assert first["restarts"] == 1 and [r["end"] for r in first["runs"]] == ["arc lost", "commanded off"]
    (emcy,) = report["emcy"]
    assert emcy["code"] == "ARC_LOST" and first["runs"][0]["arc_out_s"] == pytest.approx(emcy["t_s"], abs=1e-6)
    assert first["runs"][0]["arc_out_s"] - first["runs"][0]["arc_established_s"] == pytest.approx(2.0, abs=2e-3)
    assert [s["end"] for s in doc["stitches"]] == ["commanded off"] * planned
    failed = _failed(doc)
    assert failed["arc-loss restarts"]["measured"] == 1
    # the restarted stitch still covers its whole span (the restart backs up, it does not shorten it)
    assert "pass 1 stitch 1 length" not in failed and "pass 1 stitches" not in failed


def test_dropped_drive_stitch_ends_by_fault(captures, capsys):
    code, doc = _verdicts(capsys, captures["drop"])
    report = _report(captures["drop"])
    assert report["result"] == "aborted" and report["stitches"] == 0 and report["restarts"] == 0
    assert [s["end"] for s in doc["stitches"]] == ["fault"]
    assert _failed(doc)["stitch 1 end"]["measured"] == "fault"


def test_clean_stitches_as_in_the_run_report(captures, capsys):
    code, doc = _verdicts(capsys, captures["clean"])
    report = _report(captures["clean"])
    assert len(doc["stitches"]) == report["stitches"] == 2 and doc["restarts"] == report["restarts"] == 0
    assert all(s["end"] == "commanded off" and s["runs"][0]["end"] == "commanded off" for s in doc["stitches"])
