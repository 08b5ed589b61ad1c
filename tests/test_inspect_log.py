"""weldemu inspect on a synthetic log with known figures (tests/inspect_synthetic.py).

Expectations are the generator's constants and analytic formulas: the
cycle period of a sine with the phase held D at both peaks is 1/f + 2D.
Tolerances: amplitude 0.01 mm and dwell 3 ms (1 µrad joint quantisation,
1 ms sampling), frequency 0.5 %, travel speed 0.05 mm/s, event times
exact to the µs of the candump format.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import inspect_synthetic as syn

from firmware_py.kinematics import builtin_robot
from firmware_py.program import parse_program
from weldemu.cli import main as cli_main
from weldemu.inspect.analysis import inspect_log
from weldemu.inspect.timeline import StitchEnd

REPO = Path(__file__).resolve().parent.parent
CYCLE_HZ = 1.0 / (1.0 / syn.FREQUENCY_HZ + 2 * syn.DWELL_S)


@pytest.fixture(scope="module")
def log_path(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("inspect") / "synthetic.log"
    syn.write_log(path)
    return path


@pytest.fixture(scope="module")
def inspection(log_path):
    return inspect_log(log_path, builtin_robot("ninh2022"))


def test_frame_counts_and_duration(inspection):
    bus = inspection.bus
    assert bus.counts["JointSetpoints"] == syn.N_TICKS
    assert bus.counts["SYNC"] == syn.N_TICKS - 1
    assert bus.counts["EMCY_Drive2"] == 1
    assert bus.duration_s == pytest.approx((syn.N_TICKS - 1) * syn.TICK_S, abs=1e-6)
    assert bus.rejected == {}


def test_lost_late_and_gaps(inspection):
    bus = inspection.bus
    drives = {d.joint: d for d in bus.drives}
    assert drives[3].lost == len(syn.DROPPED_DRIVE3)
    assert [c for _, c in drives[3].lost_counters_first] == [k % 256 for k in syn.DROPPED_DRIVE3]
    assert drives[5].late == 1 and drives[5].lost == 0
    assert all(d.lost == 0 and d.late == 0 for j, d in drives.items() if j not in (3, 5))
    assert bus.lost_total == 3 and bus.late_total == 1
    assert len(bus.sync_gaps) == 1 and bus.sync_missing == 1
    assert bus.sync_gaps[0].t_s == pytest.approx((syn.MISSING_SYNC + 1) * syn.TICK_S, abs=1e-6)
    assert bus.sync_period_s == pytest.approx(syn.TICK_S, abs=1e-9)
    jumps = {c.message: c for c in bus.counters}
    assert jumps["SYNC"].jumps == 1 and jumps["JointSetpoints"].jumps == 0
    # drive 3: the missing SYNC + the two drop runs; every other drive: the missing SYNC only
    assert jumps["DriveFeedback3"].jumps == 3 and jumps["DriveFeedback1"].jumps == 1


def test_stitches_and_passes(inspection):
    stitches = inspection.timeline.stitches
    assert len(stitches) == 3
    for s, on, est, crater, off, out in zip(stitches, syn.ARC_ON, syn.ARC_EST, syn.CRATER, syn.OFF, syn.ARC_OUT):
        assert (s.command_on_s, s.arc_established_s, s.crater_s, s.command_off_s, s.arc_out_s) == \
            pytest.approx((on, est, crater, off, out), abs=1e-6)
        assert s.end is StitchEnd.COMMANDED
    assert [[s.number for s in p.stitches] for p in inspection.passes] == [[1, 2], [3]]
    assert inspection.timeline.arc_on_s == pytest.approx(sum(o - e for e, o in zip(syn.ARC_EST, syn.ARC_OUT)),
                                                         abs=2e-3)


def test_faults(inspection):
    (emcy,) = inspection.faults.emcy
    assert (emcy.node, emcy.code_name, emcy.info) == ("Drive2", "FOLLOWING_ERROR", 1234)
    assert emcy.t_s == pytest.approx(syn.EMCY_T_S, abs=1e-6)
    silent = {h.node: h.silent_from_s for h in inspection.faults.heartbeats}
    assert silent["Drive4"] == pytest.approx(syn.DRIVE4_SILENT_S, abs=1e-6)
    assert silent["Controller"] is None


@pytest.mark.parametrize("source", ["JointSetpoints", "DriveFeedback"])
def test_weave_recovered_on_both_paths(inspection, source):
    first = inspection.measured[source][0].stitches[0]
    assert len(first.cycles) >= 5
    fig = inspection.measured[source][0].figures
    assert fig.amplitude_mm == pytest.approx(syn.AMPLITUDE_MM, abs=0.01)
    assert fig.frequency_hz == pytest.approx(CYCLE_HZ, rel=5e-3)
    assert fig.dwell_left_s == pytest.approx(syn.DWELL_S, abs=3e-3)
    assert fig.dwell_right_s == pytest.approx(syn.DWELL_S, abs=3e-3)
    assert fig.travel_speed_mm_s == pytest.approx(syn.SPEED_MM_S, abs=0.05)
    assert first.weld_length_mm == pytest.approx(syn.SPEED_MM_S * (syn.CRATER[0] - syn.ARC_EST[0]), abs=0.1)


def test_unwoven_stitch_has_no_cycles(inspection):
    third = inspection.measured["JointSetpoints"][1].stitches[0]
    assert len(third.cycles) == 0
    assert third.travel_speed_mm_s == pytest.approx(syn.SPEED_MM_S, abs=0.05)


def test_program_comparison(log_path, tmp_path):
    program = parse_program(syn.PROGRAM_TOML)
    ins = inspect_log(log_path, program.robot.build(), program)
    from weldemu.inspect.report import to_dict

    rows = {c["quantity"]: c for c in to_dict(ins)["weave"]["JointSetpoints"]["passes"][0]["comparison"]}
    assert rows["weave amplitude"]["expected"] == pytest.approx(syn.AMPLITUDE_MM)
    assert rows["weave cycle frequency"]["expected"] == pytest.approx(CYCLE_HZ)
    assert rows["dwell left"]["expected"] == pytest.approx(syn.DWELL_S)
    assert rows["travel speed"]["expected"] == pytest.approx(syn.SPEED_MM_S)
    assert abs(rows["weave amplitude"]["difference"]) < 0.01
    assert abs(rows["weave cycle frequency"]["difference"]) < 5e-3 * CYCLE_HZ
    assert abs(rows["dwell right"]["difference"]) < 3e-3
    # the seam of the program is the analytic carrier: the centre offsets are zero
    assert abs(rows["centre y (groove, left)"]["measured"]) < 0.01
    assert abs(rows["centre z (groove, up)"]["measured"]) < 0.01


def test_other_python_can_format(log_path, tmp_path):
    """The same frames as BLF (python-can's writer) give the same stitches and weave."""
    import can

    blf = tmp_path / "synthetic.blf"
    with can.LogReader(str(log_path)) as reader, can.Logger(str(blf)) as writer:
        for msg in reader:
            writer(msg)
    ins = inspect_log(blf, builtin_robot("ninh2022"))
    assert len(ins.timeline.stitches) == 3
    assert ins.bus.lost_total == 3
    assert ins.overall["JointSetpoints"].amplitude_mm == pytest.approx(syn.AMPLITUDE_MM, abs=0.01)


def test_cli_json_and_plot(log_path, tmp_path, capsys):
    figs = tmp_path / "figs"
    assert cli_main(["inspect", str(log_path), "--json", "--plot", str(figs)]) == 0
    doc = json.loads(capsys.readouterr().out)   # the figures' names are not printed into the JSON
    assert doc["lost_total"] == 3 and len(doc["stitches"]) == 3 and len(doc["passes"]) == 2
    assert (figs / "path.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("argv, needle", [
    (["inspect", "/nonexistent/x.log"], "no such file"),
    (["inspect", "{log}", "--dbc", "/nonexistent.dbc"], "--dbc"),
    (["inspect", "{log}", "--program", "/nonexistent.toml"], "cannot read program"),
])
def test_cli_user_errors(argv, needle, log_path, capsys):
    assert cli_main([a.format(log=log_path) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1


def test_cli_unreadable_format(tmp_path, capsys):
    bad = tmp_path / "x.unknownformat"
    bad.write_text("garbage\n")
    assert cli_main(["inspect", str(bad)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_cli_bad_flag_exits_2():
    with pytest.raises(SystemExit) as exc:
        cli_main(["inspect", "x.log", "--robot", "nosuch"])
    assert exc.value.code == 2


def test_cantools_decode_reads_the_same_log(log_path):
    """`python -m cantools decode --single-line dbc/weld_cell.dbc < LOG`: one decoded line per frame."""
    with open(log_path, "rb") as stdin:
        out = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line",
                              str(REPO / "dbc" / "weld_cell.dbc")], stdin=stdin, capture_output=True,
                             check=True, text=True).stdout.splitlines()
    assert len(out) == len(log_path.read_text().splitlines())
    assert sum(" :: SYNC(" in line for line in out) == syn.N_TICKS - 1
    assert sum(" :: JointSetpoints(" in line for line in out) == syn.N_TICKS
    emcy = [line for line in out if "EMCY_Drive2(" in line]
    assert len(emcy) == 1 and "EMCY_ErrorCode: FOLLOWING_ERROR" in emcy[0]
    assert np.isclose(float(emcy[0].split(")")[0].lstrip("(")), syn.EMCY_T_S)
