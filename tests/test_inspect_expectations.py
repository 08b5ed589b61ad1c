"""The program expectations of ``weldemu inspect`` and the dwell measurement against hand-computed figures.

- L-type (docs/pattern.md legs, wall left, θ = 90°): root (0, 0), wall end
  l_w·(sin 45°, cos 45°), floor end l_f·(−sin 45°, cos 45°) in (y left, z up):
  with l_w = 3, l_f = 4 the mid-range is y = (3 − 4)·sin 45°/2 = −0.35355 mm,
  z = 4·cos 45°/2 = 1.41421 mm.
- custom: the dwells at the lateral extremes are the points' ``stay_s``.
- The dwell estimator on an analytic rest-to-rest stroke whose corner
  blends are short (the corner smoothing of a slow stroke), with known dwells.
- examples/weave_triangle.toml (robot-stop dwells in distance mode): the measured dwell lies
  between the hold and the hold plus the carrier's braking time v/a.
- examples/weave_l_type.toml run and inspected: the centre and dwells match
  the figures above and the program's 0.1 s dwells.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from firmware_py.pattern.params import WeaveParams, WeavePoint
from weldemu.cli import main as cli_main
from weldemu.inspect.compare import expected_amplitude_mm, expected_centre_offset_mm, expected_dwells_s
from weldemu.inspect.path import measure_cycles

REPO = Path(__file__).resolve().parent.parent
TICK_S = 0.001
S45 = math.sqrt(0.5)


def test_l_type_centre_is_the_mid_range_of_root_and_leg_ends():
    weave = WeaveParams(pattern="l_type", amplitude_mm=3.0, frequency_hz=0.8, l_wall_mm=3.0, l_floor_mm=4.0,
                        l_angle_deg=90.0, l_wall_side="left", dwell_left_s=0.1, dwell_right_s=0.05)
    assert expected_centre_offset_mm(weave) == pytest.approx(((3.0 - 4.0) * S45 / 2, 4.0 * S45 / 2))
    assert expected_amplitude_mm(weave) == pytest.approx((3.0 + 4.0) * S45 / 2)
    assert expected_dwells_s(weave, TICK_S) == pytest.approx((0.1, 0.05))
    # wall on the right: mirrored in y, and the wall end's dwell is at the −W extreme
    right = WeaveParams(**{**weave.__dict__, "l_wall_side": "right"})
    assert expected_centre_offset_mm(right) == pytest.approx(((4.0 - 3.0) * S45 / 2, 4.0 * S45 / 2))
    assert expected_dwells_s(right, TICK_S) == pytest.approx((0.05, 0.1))


def test_custom_dwells_are_the_stays_of_the_extreme_points():
    weave = WeaveParams(pattern="custom", frequency_hz=1.0, points=(
        WeavePoint(0.0, 0.0), WeavePoint(2.0, 0.5, stay_s=0.1), WeavePoint(0.0, 1.0),
        WeavePoint(-1.0, 0.5, normal_mm=0.4, stay_s=0.0304)))
    assert expected_dwells_s(weave, TICK_S) == pytest.approx((0.1, 0.030))   # whole ticks
    assert expected_centre_offset_mm(weave) == pytest.approx(((2.0 - 1.0) / 2, -0.4 / 2))


def _rest_to_rest(distance_mm: float, duration_s: float, blend_s: float, t_s: np.ndarray) -> np.ndarray:
    """Position along a stroke: constant acceleration for blend_s, cruise, symmetric deceleration."""
    v = distance_mm / (duration_s - blend_s)
    a = v / blend_s
    t = np.clip(t_s, 0.0, duration_s)
    rising = 0.5 * a * np.minimum(t, blend_s) ** 2
    cruise = v * np.clip(t - blend_s, 0.0, duration_s - 2 * blend_s)
    tail = np.clip(t - (duration_s - blend_s), 0.0, blend_s)
    return rising + cruise + v * tail - 0.5 * a * tail**2


def test_dwell_measured_with_short_corner_blends():
    """±1.5 mm strokes of 0.3125 s with 3 ms blends (15 µm of the stroke), dwells 0.1 s left, 0.06 s right.

    A band 4δ beyond the blend (δ = 1 % of 1.5 mm) measured the dwells 3 ms short.
    """
    half_mm, stroke_s, blend_s, left_s, right_s = 1.5, 0.3125, 0.003, 0.1, 0.06
    period_s = 2 * stroke_s + left_s + right_s
    t = np.arange(0.0, 8 * period_s, TICK_S)
    phase = t % period_s
    down = -half_mm + 2 * half_mm - _rest_to_rest(2 * half_mm, stroke_s, blend_s, phase - left_s)
    up = -half_mm + _rest_to_rest(2 * half_mm, stroke_s, blend_s, phase - (left_s + stroke_s + right_s))
    x = np.where(phase < left_s, half_mm, np.where(phase < left_s + stroke_s + right_s, down, up))
    cycles = measure_cycles(t, x)
    assert len(cycles) >= 6
    assert np.median(cycles.amplitude_mm) == pytest.approx(half_mm, abs=1e-3)
    assert np.median(cycles.period_s) == pytest.approx(period_s, abs=1e-4)
    assert np.median(cycles.dwell_left_s) == pytest.approx(left_s, abs=1.5e-3)
    assert np.median(cycles.dwell_right_s) == pytest.approx(right_s, abs=1.5e-3)


def _passed_checks_of_example(name: str, tmp_path: Path, capsys) -> dict[str, dict]:
    """examples/<name>.toml run and inspected with --check: every verdict passed; the checks by name."""
    program = REPO / "examples" / f"{name}.toml"
    log = tmp_path / f"{name}.log"
    assert cli_main(["run", str(program), "--quiet", "--log", str(log)]) == 0
    capsys.readouterr()
    code = cli_main(["inspect", str(log), "--program", str(program), "--check", "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert code == 0 and doc["passed"], [c for c in doc["checks"] if not c["passed"]]
    return {c["name"]: c for c in doc["checks"]}


def test_l_type_example_measures_its_centre_and_dwells(tmp_path, capsys):
    checks = _passed_checks_of_example("weave_l_type", tmp_path, capsys)
    assert checks["pass 1 centre y"]["expected"] == pytest.approx(-0.5 * S45)
    assert checks["pass 1 centre z"]["expected"] == pytest.approx(2.0 * S45)
    assert checks["pass 1 centre y"]["measured"] == pytest.approx(-0.5 * S45, abs=0.01)
    assert checks["pass 1 centre z"]["measured"] == pytest.approx(2.0 * S45, abs=0.01)
    assert checks["pass 1 dwell left"]["measured"] == pytest.approx(0.1, abs=2e-3)
    assert checks["pass 1 dwell right"]["measured"] == pytest.approx(0.1, abs=2e-3)


def test_robot_stop_in_distance_mode_measures_the_hold_and_the_braking_approach(tmp_path, capsys):
    """examples/weave_triangle.toml: 0.05 s robot-stop dwells in distance mode at 7 mm/s, 1000 mm/s^2. The
    carrier brakes into each dwell over v/a = 7 ms, and the phase, following it, slows the torch into the
    extreme as much: the torch stays at the extreme at least the 0.05 s hold and at most that plus v/a."""
    checks = _passed_checks_of_example("weave_triangle", tmp_path, capsys)
    for side in ("left", "right"):
        assert 0.05 <= checks[f"pass 1 dwell {side}"]["measured"] <= 0.05 + 7.0 / 1000.0
        assert checks[f"pass 1 dwell {side}"]["expected"] == pytest.approx(0.05 + 0.0035)
