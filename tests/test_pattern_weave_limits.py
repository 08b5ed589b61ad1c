"""Weave limits from the arm (docs/pattern.md, "Limits from the arm") and robot-stop dwells, end to end.

Expectations: the programs' own numbers (amplitude, legs, pitch, dwell), the L-type leg geometry of
docs/pattern.md, the triangle's feasibility bound a >= 32 A f^2 (smoothing.py's D / tau^2 <= a / 4 with
D = 2A, tau = 1 / (2f)) and the joint accelerations of an independent Jacobian (finite differences of
``dh_fk``). TCP positions come from the decoded log through ``dh_fk``.
"""
from __future__ import annotations

import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import dh_fk
from canbus.errors import UserError
from firmware_py.job import plan_passes
from firmware_py.pattern.dwell import WeaveState
from firmware_py.pattern.params import WeaveParams
from firmware_py.pattern.stitch import ArcMode
from firmware_py.preflight import NominalPowerSource, preflight
from firmware_py.program import parse_program
from firmware_py.weave_limits import MARGIN
from run_log import Run, run_program
from weldemu.inspect.compare import expected_period_s, expected_speed_mm_s

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
S45 = math.sqrt(0.5)
Y0_MM, LENGTH_MM = -15.0, 30.0          # the seam: +y at x = 450, z = 100, torch down (W = -x, up = +z)


def program_text(weave: str, length_mm: float = LENGTH_MM) -> str:
    """examples/weave_trapezoid.toml with a shorter seam and the given [weave] body (no acceleration limit)."""
    text = (EXAMPLES / "weave_trapezoid.toml").read_text()
    head, rest = text.split("[weave]\n")
    text = head + "[weave]\n" + weave + "\n" + rest[rest.index("[arc]"):]
    return (text.replace("[450, -100, 100]", f"[450, {Y0_MM:g}, 100]")
                .replace("[450, 100, 100]", f"[450, {Y0_MM + length_mm:g}, 100]"))


def run_text(tmp_path: Path, text: str) -> Run:
    path = tmp_path / "program.toml"
    path.write_text(text)
    run = run_program(tmp_path, path)
    assert run.exit_code == 0
    return run


def steady_tcp_mm(run: Run) -> np.ndarray:
    """TCP (mm) from arc established + the 0.2 s weave ramp to the crater command."""
    t, q = run.setpoints()
    changes = run.arc_changes()
    on = next(tt for tt, m in changes if m == "ARC_ON")
    established = next(tt for tt, s in run.of("WpsStatus") if s["Wps_ArcEstablished"] == 1 and tt > on)
    crater = next(tt for tt, m in changes if m == "CRATER")
    return dh_fk.tcp_mm(q[(t > established + 0.25) & (t < crater)])


CORNER_WEAVES = {
    "triangle 2 mm 1 Hz": ('pattern = "triangle"\namplitude_mm = 2.0\nfrequency_hz = 1.0\n', 2.0),
    "triangle 3 mm 2 Hz": ('pattern = "triangle"\namplitude_mm = 3.0\nfrequency_hz = 2.0\n', 3.0),
    "trapezoid 3 mm 0.8 Hz": ('pattern = "trapezoid"\namplitude_mm = 3.0\nfrequency_hz = 0.8\n'
                              'dwell_left_s = 0.2\ndwell_right_s = 0.2\n', 3.0),
}


@pytest.mark.parametrize("name", CORNER_WEAVES)
def test_corner_weaves_run_with_the_derived_limit_and_keep_their_amplitude(tmp_path, name):
    weave, amplitude_mm = CORNER_WEAVES[name]
    text = program_text(weave)
    preflight(parse_program(text))
    lateral = -(steady_tcp_mm(run_text(tmp_path, text))[:, 0] - 450.0)        # W = -x
    assert lateral.max() == pytest.approx(amplitude_mm, rel=0.03)
    assert -lateral.min() == pytest.approx(amplitude_mm, rel=0.03)


def test_l_type_example_runs_with_the_derived_limit_and_reaches_its_leg_ends(tmp_path):
    # examples/weave_l_type.toml: wall 3 mm on the left, floor 4 mm, 90 deg; legs at 45 deg up from the root.
    body = (EXAMPLES / "weave_l_type.toml").read_text().split("[weave]\n")[1].split("[arc]")[0]
    assert "max_lateral_accel_mm_s2" not in body
    text = program_text(body)
    preflight(parse_program(text))
    tcp = steady_tcp_mm(run_text(tmp_path, text))
    lateral, up = -(tcp[:, 0] - 450.0), tcp[:, 2] - 100.0
    assert lateral.max() == pytest.approx(3.0 * S45, rel=0.03)        # wall end
    assert -lateral.min() == pytest.approx(4.0 * S45, rel=0.03)       # floor end
    assert up.max() == pytest.approx(4.0 * S45, rel=0.03)
    assert up.min() == pytest.approx(0.0, abs=0.03)                   # the root, on the seam


def test_an_explicit_limit_overrides_the_derived_one():
    weave = 'pattern = "triangle"\namplitude_mm = 2.0\nfrequency_hz = 1.0\n'
    derived = plan_passes(parse_program(program_text(weave)))[0].settings.weave.max_lateral_accel_mm_s2
    given = plan_passes(parse_program(program_text(weave + "max_lateral_accel_mm_s2 = 300.0\n")))[0]
    assert given.settings.weave.max_lateral_accel_mm_s2 == 300.0 and derived != 300.0


def _jacobian_dh_fk(q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """(6, 6) geometric Jacobian by central differences of dh_fk: linear m/rad, angular rad/rad."""
    steps = dh_fk.poses(np.concatenate([q + h * np.eye(6), q - h * np.eye(6)]))
    rotation = dh_fk.poses(q)[0, :3, :3]
    j = np.zeros((6, 6))
    for i in range(6):
        plus, minus = steps[i], steps[6 + i]
        j[:3, i] = (plus[:3, 3] - minus[:3, 3]) / (2.0 * h)
        skew = (plus[:3, :3] - minus[:3, :3]) / (2.0 * h) @ rotation.T
        j[3:, i] = (skew[2, 1], skew[0, 2], skew[1, 0])
    return j


def test_derived_limit_puts_the_binding_joint_at_the_margin():
    # Independent check of the derivation: at the sample that sets the limit, the derived lateral
    # acceleration along the worst direction plus the carrier's own along +y load the most loaded
    # joint to MARGIN of its rating (dh_fk's Jacobian, position-only inverse: orientation held).
    program = parse_program(program_text('pattern = "sine"\namplitude_mm = 1.0\nfrequency_hz = 1.0\n'))
    limits = plan_passes(program)[0].weave_limits
    robot = preflight(program).robot
    seam_pose = np.diag([1.0, -1.0, -1.0, 1.0])                      # rpy (180, 0, 0)
    seam_pose[:3, 3] = np.array([450.0, Y0_MM + limits.accel_at_mm, 100.0]) / 1000.0
    q = robot.ik_nearest(seam_pose, np.zeros(6))
    assert dh_fk.poses(q)[0] == pytest.approx(seam_pose, abs=1e-9)
    to_joints = np.linalg.inv(_jacobian_dh_fk(q))[:, :3] * 1e-3       # rad/s^2 per mm/s^2
    used = (np.linalg.norm(to_joints, axis=1) * limits.accel_mm_s2
            + np.abs(to_joints @ [0.0, 1.0, 0.0]) * program.motion.accel_mm_s2) / robot.max_accel_rad_s2
    assert used.max() == pytest.approx(MARGIN, rel=1e-3)


TOO_FAST = 'pattern = "triangle"\namplitude_mm = 3.0\nfrequency_hz = 5.0\n'


def test_what_no_smoothing_fixes_names_the_key_and_a_frequency_that_works():
    with pytest.raises(UserError) as err:
        preflight(parse_program(program_text(TOO_FAST)))
    match = re.fullmatch(r"weave\.frequency_hz: at most ([\d.]+) Hz at 3 mm on this arm at seam\[0\] \d+ mm",
                         str(err.value))
    assert match, str(err.value)
    suggested = float(match.group(1))
    limit = plan_passes(parse_program(program_text(TOO_FAST)))[0].settings.weave.max_lateral_accel_mm_s2
    assert suggested <= math.sqrt(limit / (32.0 * 3.0)) * (1 + 1e-9)      # the triangle's feasibility bound
    preflight(parse_program(program_text(TOO_FAST.replace("5.0", f"{suggested:g}"))))
    with pytest.raises(UserError, match=r"^weave\.frequency_hz: at most"):
        preflight(parse_program(program_text(TOO_FAST.replace("5.0", f"{1.1 * suggested:g}"))))


def test_distance_mode_suggests_a_pitch_that_works():
    tight = 'pattern = "triangle"\namplitude_mm = 3.0\npitch_mm = 1.5\n'      # 7 mm/s: 4.7 Hz
    with pytest.raises(UserError) as err:
        preflight(parse_program(program_text(tight)))
    match = re.fullmatch(r"weave\.pitch_mm: at least ([\d.]+) mm at 3 mm on this arm at seam\[0\] \d+ mm",
                         str(err.value))
    assert match, str(err.value)
    suggested = float(match.group(1))
    preflight(parse_program(program_text(tight.replace("1.5", f"{suggested:g}"))))
    with pytest.raises(UserError, match=r"^weave\.pitch_mm: at least"):
        preflight(parse_program(program_text(tight.replace("1.5", f"{suggested / 1.1:g}"))))


def test_robot_stop_dwell_holds_the_carrier_and_distance_mode_keeps_the_pitch(tmp_path):
    # examples/weave_triangle.toml on a 30 mm seam: pitch 4 mm, 50 ms robot_stop dwells at both peaks.
    # Seed section 4.2: robot stop = the TCP stands still for the dwell; distance mode: the phase
    # advances with the carrier's arc length, so successive left peaks lie exactly one pitch apart.
    text = (EXAMPLES / "weave_triangle.toml").read_text()
    text = text.replace("[450, -100, 100]", "[450, -15, 100]").replace("[450, 100, 100]", "[450, 15, 100]")
    run = run_text(tmp_path, text)
    tcp = steady_tcp_mm(run)
    step_mm = np.linalg.norm(np.diff(tcp, axis=0), axis=1)
    still = step_mm < 2e-3                     # 1 urad setpoint quantisation: ~1 um of FK noise
    long_runs, a = [], None                    # [a, b): ticks whose step to the next is still
    for k, flag in enumerate(np.append(still, False)):
        if flag and a is None:
            a = k
        elif not flag and a is not None:
            if k - a >= 40:
                long_runs.append((a, k))
            a = None
    assert len(long_runs) >= 10
    for a, b in long_runs:
        # 50 dwell ticks, the departure tick, and the two carrier ticks either side that move less than
        # 2 um (the carrier slows and restarts in steps of a dt^2 = 1 um a tick at 1000 mm/s^2). A carrier
        # still slowing inside the dwell (it crept 21 um, in 7 ticks) shortens this run to ~46 ticks.
        assert b - a == pytest.approx(53, abs=1)
        assert abs(tcp[b - 3, 1] - tcp[a + 3, 1]) < 2e-3
    left = [tcp[a, 1] for a, b in long_runs if tcp[a, 0] < 450.0]     # +W = -x
    assert np.diff(left) == pytest.approx(np.full(len(left) - 1, 4.0), abs=5e-3)


def test_time_mode_robot_stop_holds_the_carrier_through_every_dwell_and_keeps_the_period():
    # Trapezoid 3 mm at 1 Hz, 0.15 s robot_stop plateaus: the phase runs on time, so the period is
    # 1/f + both dwells = 1.3 s exactly; the carrier stands still (to the float) on every plateau tick.
    weave = ('pattern = "trapezoid"\namplitude_mm = 3.0\nfrequency_hz = 1.0\ndwell_left_s = 0.15\n'
             'dwell_right_s = 0.15\ndwell_mode = "robot_stop"\n')
    program = parse_program(program_text(weave, length_mm=20.0))
    runtime = plan_passes(program)[0].runtime(program)
    source = NominalPowerSource(program.motion.tick_s)
    s_mm, held, wraps, mode = [], [], [], ArcMode.OFF
    while not runtime.finished:
        cmd, _ = runtime.step(source.feedback(mode))
        mode = cmd.mode
        out = runtime.torch.weave.out
        s_mm.append(cmd.s_mm)
        held.append(out.state is not WeaveState.MOVE and cmd.mode is ArcMode.ARC_ON)
        wraps.append(out.cycles)
    s_mm, held = np.array(s_mm), np.array(held)
    moved_mm = np.abs(np.diff(s_mm))[held[1:]]
    assert held.sum() >= 4 * 150 and moved_mm.max() == 0.0
    starts = np.flatnonzero(np.diff(wraps)) + 1
    assert np.diff(starts) == pytest.approx(np.full(len(starts) - 1, 1300), abs=1)


def test_inspect_expects_the_carrier_stop_and_restart_of_robot_stop_dwells():
    # Distance mode, pitch 4 mm at 7 mm/s, two 50 ms robot_stop dwells, carrier 1000 mm/s^2: each dwell
    # also costs v/a = 7 ms of travel time (docs/pattern.md), and the phase follows the carrier.
    weave = WeaveParams(pattern="triangle", amplitude_mm=2.5, pitch_mm=4.0, dwell_left_s=0.05,
                        dwell_right_s=0.05, dwell_mode="robot_stop")
    period_s = 4.0 / 7.0 + 0.1 + 2 * 0.007
    assert expected_period_s(weave, 7.0, 0.001, 1000.0) == pytest.approx(period_s)
    assert expected_speed_mm_s(weave, 7.0, 0.001, 1000.0) == pytest.approx(4.0 / period_s)
    timed = replace(weave, pitch_mm=None, frequency_hz=1.0)        # time mode: the period is the phase's
    assert expected_period_s(timed, 7.0, 0.001, 1000.0) == pytest.approx(1.1)
    assert expected_speed_mm_s(timed, 7.0, 0.001, 1000.0) == pytest.approx(7.0 * (1.1 - 0.1 - 0.014) / 1.1)
