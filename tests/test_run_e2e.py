"""End-to-end runs on the virtual bus, judged from the decoded candump log.

Each test writes a short program, runs ``weldemu run`` in-process (lockstep,
emulated drives and power source) and checks the frames against the
program's own numbers: preflow, crater and burnback durations, stitch
lengths, the V-groove bead count of the report's formula, the robot's joint
velocity limits.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from firmware_py.kinematics import builtin_robot
from run_log import WPS_STATES, run_program, write_program

TICK_S = 0.001


def _first(changes, mode, after=-1.0):
    return next(t for t, m in changes if m == mode and t > after)


@pytest.fixture(scope="module")
def line_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("line")
    return run_program(tmp, write_program(tmp, length_mm=20.0, preflow=0.2, crater=0.2))


def test_line_runs_ok_with_one_stitch_and_no_lost_feedback(line_run):
    assert line_run.exit_code == 0
    r = line_run.report
    assert (r["result"], r["fault"], r["stitches"], r["passes"], r["missed_feedback"]) == ("ok", None, 1, 1, 0)


def test_arc_modes_come_in_the_welding_order(line_run):
    modes = [m for _, m in line_run.arc_changes()]
    assert modes == ["OFF", "GAS", "ARC_ON", "CRATER", "OFF"]


def test_preflow_lasts_the_programmed_time(line_run):
    changes = line_run.arc_changes()
    preflow = _first(changes, "ARC_ON") - _first(changes, "GAS")
    assert preflow == pytest.approx(0.2, abs=TICK_S)


def test_crater_lasts_the_programmed_time(line_run):
    changes = line_run.arc_changes()
    crater_start = _first(changes, "CRATER")
    assert _first(changes, "OFF", after=crater_start) - crater_start == pytest.approx(0.2, abs=TICK_S)


def test_no_travel_before_the_arc_is_established(line_run):
    changes = line_run.arc_changes()
    arc_on = _first(changes, "ARC_ON")
    established = next(t for t, s in line_run.of("WpsStatus") if s["Wps_ArcEstablished"] == 1)
    assert established > arc_on
    t, tcp = line_run.tcp_mm()
    still = tcp[(t >= arc_on) & (t <= established)]
    assert np.ptp(still, axis=0).max() < 1e-3          # below 1 um: the torch waits on the seam start


def test_torch_stays_still_during_burnback(line_run):
    changes = line_run.arc_changes()
    off = _first(changes, "OFF", after=_first(changes, "CRATER"))
    t, tcp = line_run.tcp_mm()
    still = tcp[(t >= off) & (t <= off + 0.08)]
    assert np.ptp(still, axis=0).max() < 1e-3


def test_weld_covers_the_seam_at_the_programmed_speed(line_run):
    changes = line_run.arc_changes()
    established = next(t for t, s in line_run.of("WpsStatus") if s["Wps_ArcEstablished"] == 1)
    crater = _first(changes, "CRATER")
    t, tcp = line_run.tcp_mm()
    start, end = tcp[np.searchsorted(t, established)], tcp[np.searchsorted(t, crater)]
    assert np.linalg.norm(end - start) == pytest.approx(20.0, abs=0.01)
    # cruising speed between accelerations: 10 mm/s
    i, k = np.searchsorted(t, [established + 0.5, crater - 0.5])
    speed = np.linalg.norm(tcp[k] - tcp[i]) / (t[k] - t[i])
    assert speed == pytest.approx(10.0, rel=1e-4)


def test_arc_command_is_sent_at_least_every_four_ms(line_run):
    times = np.array([t for t, _ in line_run.of("ArcCommand")])
    assert np.diff(times).max() <= 0.004 + 1e-9


def test_setpoints_never_jump_beyond_the_joint_velocity_limits(line_run):
    _, q = line_run.setpoints()
    v_max = builtin_robot("ninh2022").max_velocity_rad_s
    steps = np.abs(np.diff(q, axis=0)).max(axis=0)
    assert np.all(steps <= v_max * TICK_S + 2e-6)       # + one count of the 1 urad resolution


def test_every_sync_is_answered_by_every_drive(line_run):
    syncs = [s["SYNC_Counter"] for _, s in line_run.of("SYNC")]
    for j in range(1, 7):
        answered = [s[f"DF{j}_Counter"] for _, s in line_run.of(f"DriveFeedback{j}")]
        # Answers are logged when the controller reads them, at the next tick:
        # the last SYNC's answers are never read. Before NMT start (tick 0) no drive answers.
        first = len(syncs) - 1 - len(answered)
        assert first <= 1
        assert answered == syncs[first:first + len(answered)]


def test_stitches_have_the_programmed_count_and_length(tmp_path):
    # 25 mm seam, 5 mm stitches every 10 mm: starts 0, 10, 20, the last ends at 25.
    program = write_program(tmp_path, "[stitch]\nlength_mm = 5\npitch_mm = 10\n", length_mm=25.0)
    run = run_program(tmp_path, program)
    assert run.exit_code == 0 and run.report["stitches"] == 3
    t, tcp = run.tcp_mm()
    changes = run.arc_changes()
    on_times = [tt for tt, m in changes if m == "ARC_ON"]
    crater_times = [tt for tt, m in changes if m == "CRATER"]
    assert len(on_times) == len(crater_times) == 3
    established = [next(tt for tt, s in run.of("WpsStatus") if s["Wps_ArcEstablished"] == 1 and tt > on)
                   for on in on_times]
    starts = [tcp[np.searchsorted(t, e)] for e in established]
    ends = [tcp[np.searchsorted(t, c)] for c in crater_times]
    lengths = [np.linalg.norm(e - s) for s, e in zip(starts, ends)]
    assert lengths == pytest.approx([5.0, 5.0, 5.0], abs=0.01)
    pitches = [np.linalg.norm(b - a) for a, b in zip(starts, starts[1:])]
    assert pitches == pytest.approx([10.0, 10.0], abs=0.01)


def test_v_groove_runs_the_reports_number_of_passes(tmp_path):
    extra = """
[multipass]
groove = "v"
angle_deg = 60
root_gap_mm = 2
bead_width_mm = 8
layer_height_mm = 3
overlap = 0.5
layers = 2
"""
    run = run_program(tmp_path, write_program(tmp_path, extra, length_mm=6.0))
    # Report section 6.2: W_n = G + 2 n h tan(a/2), N = max(1, ceil((W_n - w) / (w (1 - ov))) + 1)
    expected = 0
    for n in (1, 2):
        width = 2 + 2 * n * 3 * math.tan(math.radians(30))
        expected += max(1, math.ceil((width - 8) / (8 * 0.5)) + 1)
    assert expected == 3
    assert run.exit_code == 0 and run.report["passes"] == expected
    assert [m for _, m in run.arc_changes()].count("ARC_ON") == expected


def _arc_off_within_one_tick(run, detected_s: float) -> None:
    """The first ArcCommand at or after the detection is OFF, sent no later than one tick after it."""
    after = [(t, s["ArcCmd_Mode"]) for t, s in run.of("ArcCommand") if t >= detected_s - 1e-9]
    assert after, "no ArcCommand after the fault"
    t_off, mode = after[0]
    assert mode == 0 and t_off <= detected_s + TICK_S + 1e-9
    assert all(m == 0 for _, m in after)


def test_power_source_fault_puts_the_arc_out_within_one_tick(tmp_path):
    run = run_program(tmp_path, write_program(tmp_path, length_mm=20.0), "--inject", "wps:gas_fault@1.5s")
    assert run.exit_code == 3 and run.report["fault"].startswith("power_source")
    detected = next(t for t, s in run.of("WpsStatus") if WPS_STATES[s["Wps_State"]] == "FAULT")
    _arc_off_within_one_tick(run, detected)


def test_ignition_failure_retries_then_aborts(tmp_path):
    # retries = 1: two attempts, then the named fault; the source never ignites.
    run = run_program(tmp_path, write_program(tmp_path, retries=1), "--inject", "wps:ignition_fail=5")
    assert run.exit_code == 3 and run.report["fault"].startswith("ignition_failed")
    modes = [m for _, m in run.arc_changes()]
    assert modes.count("ARC_ON") == 2 and "WIRE_RETRACT" in modes and modes[-1] == "OFF"
    assert not any(s["Wps_ArcEstablished"] for _, s in run.of("WpsStatus"))


def test_ignition_succeeds_within_the_retries(tmp_path):
    run = run_program(tmp_path, write_program(tmp_path, retries=2), "--inject", "wps:ignition_fail=1")
    assert run.exit_code == 0 and run.report["result"] == "ok"
    assert [m for _, m in run.arc_changes()].count("ARC_ON") == 2


def test_silent_drive_stops_the_cell_with_the_arc_off(tmp_path):
    run = run_program(tmp_path, write_program(tmp_path, length_mm=20.0), "--inject", "drive3:drop@2.0s")
    assert run.exit_code == 3 and run.report["fault"].startswith("feedback_lost: Drive3")
    last_answer = max(t for t, _ in run.of("DriveFeedback3"))
    # Ten unanswered SYNCs after the last answer: the fault is detected at the tenth.
    _arc_off_within_one_tick(run, last_answer + 10 * TICK_S)


def test_drive_silences_shorter_than_the_loss_limit_are_counted_and_do_not_stop_the_cell(tmp_path):
    # Ten one-tick silences of drive 3, 50 ms apart (off the tick grid, so each covers exactly one
    # SYNC): more than FEEDBACK_LOSS_TICKS in all, but never two in a row.
    drops = [arg for k in range(10) for arg in ("--inject", f"drive3:drop@{1.2005 + 0.05 * k:.4f}+0.001")]
    run = run_program(tmp_path, write_program(tmp_path, length_mm=20.0), *drops)
    assert (run.exit_code, run.report["result"], run.report["fault"]) == (0, "ok", None)
    assert run.report["missed_feedback"] == 10
    answered = {round(t, 6) for t, _ in run.of("DriveFeedback3")}
    first = min(answered)
    unanswered = [t for t, _ in run.of("SYNC") if t > first and round(t, 6) not in answered]
    assert len(unanswered) == 10 and np.diff(unanswered) == pytest.approx([0.05] * 9, abs=1e-9)


def test_arc_loss_restarts_with_overlap(tmp_path):
    extra = "[arc.loss]\nmode = \"restart\"\noverlap_mm = 3.0\n"
    run = run_program(tmp_path, write_program(tmp_path, extra, length_mm=20.0), "--inject", "wps:arc_loss@2.0s")
    assert run.exit_code == 0 and run.report["result"] == "ok"
    assert run.report["stitches"] == 1          # one stitch, welded in two goes
    assert run.report["restarts"] == 1
    lost = next(t for t, s in run.of("WpsStatus") if s["Wps_Fault"] == 2)
    t, tcp = run.tcp_mm()
    at_loss = tcp[np.searchsorted(t, lost)]
    on_times = [tt for tt, m in run.arc_changes() if m == "ARC_ON"]
    assert len(on_times) == 2
    restart = tcp[np.searchsorted(t, on_times[1])]
    # Backed up along the seam (-y to +y travel) by the overlap, give or take the stopping distance.
    assert at_loss[1] - restart[1] == pytest.approx(3.0, abs=0.05)


@pytest.mark.parametrize("tick_hz", [250, 4000])
def test_drives_model_the_controllers_sync_period(tmp_path, tick_hz):
    # The in-process drives step their servo model by one SYNC period (1/tick_hz), not by a fixed
    # 1 ms: at 250 Hz with a 1 ms model the axes fell behind in the move to the 380 mm line's start
    # (four setpoints' worth of motion asked in one modelled millisecond, clamped by the speed limit)
    # and the run aborted with a following error at tick 70. 4000 Hz, the other end of the allowed
    # range, passed with the 1 ms model too (there it over-reaches per millisecond and still lands on
    # each setpoint): it checks the range end, not the bug.
    text = (Path(__file__).parent.parent / "examples" / "line_380mm.toml").read_text()
    assert "tick_hz = 1000" in text and "travel_speed_mm_s = 7.0" in text
    program = tmp_path / "line_380mm.toml"
    program.write_text(text.replace("tick_hz = 1000", f"tick_hz = {tick_hz}")
                           .replace("travel_speed_mm_s = 7.0", "travel_speed_mm_s = 100.0"))
    run = run_program(tmp_path, program)
    assert run.exit_code == 0, run.report["fault"]
    assert (run.report["result"], run.report["tick_hz"], run.report["missed_feedback"]) == ("ok", tick_hz, 0)
    # Every drive's reported position settles on the last setpoint (home) within its target window.
    _, q = run.setpoints()
    final = [run.of(f"DriveFeedback{j}")[-1][1][f"DF{j}_ActualPos"] for j in range(1, 7)]
    np.testing.assert_allclose(final, q[-1], atol=1e-4)
