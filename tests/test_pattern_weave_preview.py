"""Preview figures and rejection of parameter sets that cannot be executed."""
import math

import numpy as np
import pytest

from canbus.errors import UserError
from firmware_py.pattern.params import WeaveParams
from firmware_py.pattern.preview import preview

TICK_S, SPEED = 0.001, 7.0
DOWN = [0.0, 0.0, -1.0]


def _preview(length_mm=40.0, speed=SPEED, **kw):
    return preview(WeaveParams(**kw), [0, 0, 0], [length_mm, 0, 0], DOWN, speed, TICK_S)


def test_sine_figures_match_the_analytic_values():
    a, f = 2.0, 2.0
    r = _preview(pattern="sine", amplitude_mm=a, frequency_hz=f)
    w = 2 * math.pi * f
    assert r.peak_lateral_speed_mm_s == pytest.approx(a * w, rel=1e-3)        # A omega
    assert r.peak_lateral_accel_mm_s2 == pytest.approx(a * w * w, rel=0.15)    # A omega^2 (+ table ripple)
    assert r.cycle_s == pytest.approx(1 / f, abs=TICK_S)
    assert r.cycle_length_mm == pytest.approx(SPEED / f, abs=SPEED * TICK_S)
    assert r.carrier_mm[-1, 0] == pytest.approx(40.0, abs=SPEED * TICK_S)
    assert r.dwell_s == {}


@pytest.mark.parametrize("mode, cycle_mm", [("weave_stop", SPEED * (1 / 1.5 + 0.101 + 0.1)),
                                            ("robot_stop", SPEED / 1.5)])
def test_effective_dwell_and_cycle_with_dwell(mode, cycle_mm):
    r = _preview(length_mm=60.0, pattern="triangle", amplitude_mm=2.0, frequency_hz=1.5, dwell_left_s=0.1006,
                 dwell_right_s=0.1004, dwell_mode=mode)
    assert r.dwell_s == {"dwell_left": pytest.approx(0.101), "dwell_right": pytest.approx(0.100)}
    assert r.cycle_s == pytest.approx(1 / 1.5 + 0.201, abs=TICK_S)
    assert r.cycle_length_mm == pytest.approx(cycle_mm, abs=2 * SPEED * TICK_S)


def test_distance_mode_cycle_length_is_the_pitch_plus_travel_during_dwell():
    r = _preview(pattern="sine", amplitude_mm=2.0, pitch_mm=4.0)
    assert r.cycle_length_mm == pytest.approx(4.0, abs=SPEED * TICK_S)
    r = _preview(pattern="sine", amplitude_mm=2.0, pitch_mm=4.0, dwell_left_s=0.1, dwell_right_s=0.1)
    assert r.cycle_length_mm == pytest.approx(4.0 + SPEED * 0.2, abs=2 * SPEED * TICK_S)


def test_circular_start_step_is_reported():
    r = _preview(pattern="circular", amplitude_mm=2.0, frequency_hz=1.0)
    assert r.start_offset_mm == pytest.approx(2.0, abs=1e-3)     # W = R cos(phi) starts at R
    assert _preview(pattern="sine", amplitude_mm=2.0, frequency_hz=1.0).start_offset_mm < 0.02


@pytest.mark.parametrize("kw, speed, pattern", [
    (dict(pattern="sine", amplitude_mm=25.0, frequency_hz=1.0), SPEED, r"^weave\.amplitude_mm: must be in \(0, 20\], got 25$"),
    (dict(pattern="sine", amplitude_mm=2.0, frequency_hz=7.0), SPEED, r"^weave\.frequency_hz: must be in \(0, 5\], got 7$"),
    # Sine 20 mm at 5 Hz needs A (2 pi f)^2 = 19739 mm/s^2; the limit 10000 allows f <= 3.56 Hz.
    (dict(pattern="sine", amplitude_mm=20.0, frequency_hz=5.0, max_lateral_accel_mm_s2=10000.0), SPEED,
     r"^weave\.frequency_hz: 5 needs a peak lateral acceleration of 19739 mm/s\^2 > max_lateral_accel_mm_s2 = 10000; "
     r"maximum frequency_hz here 3\.56$"),
    # Distance mode: 20 mm sine, pitch 2 mm at 7 mm/s is 3.5 Hz: 9672 mm/s^2 > 5000; minimum pitch 2 * sqrt(9672/5000).
    (dict(pattern="sine", amplitude_mm=20.0, pitch_mm=2.0, max_lateral_accel_mm_s2=5000.0), SPEED,
     r"^weave\.pitch_mm: 2 needs a peak lateral acceleration of 9672 mm/s\^2 > max_lateral_accel_mm_s2 = 5000; "
     r"minimum pitch_mm here 2\.78$"),
    (dict(pattern="sine", amplitude_mm=2.0, pitch_mm=1.0), SPEED, r"^weave\.pitch_mm: must be in \[1\.4, 100\]"),
    (dict(pattern="sine", amplitude_mm=2.0, frequency_hz=1.0), 0.0, r"^motion\.travel_speed_mm_s: must be > 0"),
    (dict(pattern="sine", amplitude_mm=-1.0, frequency_hz=1.0), SPEED, r"^weave\.amplitude_mm: must be in \(0, 20\], got -1$"),
    (dict(pattern="l_type", frequency_hz=1.0, l_wall_vector=(1.0, 0.0, 0.0), l_floor_vector=(0.0, 1.0, 0.0)), SPEED,
     r"^weave\.l_wall_vector: \[1\.0, 0\.0, 0\.0\] is parallel to the travel direction"),
])
def test_not_executable_is_rejected_before_any_motion(kw, speed, pattern):
    with pytest.raises(UserError, match=pattern):
        _preview(speed=speed, **kw)


def test_lateral_speed_limit():
    with pytest.raises(UserError, match=r"^weave\.amplitude_mm: peak lateral speed 25\.1 mm/s exceeds the limit 20 mm/s$"):
        preview(WeaveParams(pattern="sine", amplitude_mm=2.0, frequency_hz=2.0), [0, 0, 0], [20, 0, 0], DOWN,
                SPEED, TICK_S, max_lateral_speed_mm_s=20.0)


@pytest.mark.parametrize("mode", ["weave_stop", "robot_stop"])
def test_trapezoid_dwells_hold_the_phase_and_add_to_the_period(mode):
    # Seed section 4: in DWELL the phase stops at pi/2 or 3 pi/2 for the dwell time, so the cycle is
    # 1/f + dwell_left + dwell_right; robot_stop holds the TCP, so a cycle covers v/f of seam instead of
    # v (1/f + dwells). The strokes between the flats are the triangle's: 2A in 1/(2f).
    a, f, dl, dr = 2.0, 1.0, 0.2, 0.1
    r = _preview(length_mm=50.0, pattern="trapezoid", amplitude_mm=a, frequency_hz=f, dwell_left_s=dl,
                 dwell_right_s=dr, dwell_mode=mode)
    assert r.dwell_s["dwell_left"] == pytest.approx(dl, abs=TICK_S)
    assert r.dwell_s["dwell_right"] == pytest.approx(dr, abs=TICK_S)
    assert r.cycle_s == pytest.approx(1 / f + dl + dr, abs=TICK_S)
    assert r.cycle_length_mm == pytest.approx(SPEED / f if mode == "robot_stop" else SPEED * (1 / f + dl + dr), abs=0.01)
    left = np.array([s.value == "dwell_left" for s in r.states])
    right = np.array([s.value == "dwell_right" for s in r.states])
    assert np.allclose(r.offset_mm[left, 1], a) and np.allclose(r.offset_mm[right, 1], -a)
    moving = ~(left | right)
    lateral_speed = np.abs(np.diff(r.offset_mm[:, 1]))[moving[1:] & moving[:-1]] / TICK_S
    assert np.percentile(lateral_speed, 75) == pytest.approx(2 * a * 2 * f, rel=0.02)   # the cruise speed 4Af
    if mode == "robot_stop":
        carrier_speed = np.linalg.norm(np.diff(r.carrier_mm, axis=0), axis=1) / TICK_S
        assert np.all(carrier_speed[(left | right)[1:] & (left | right)[:-1]] == 0.0)


def test_circular_torch_speed_along_the_seam_varies_by_r_omega():
    r_mm, f = 2.0, 1.0
    r = _preview(pattern="circular", amplitude_mm=r_mm, frequency_hz=f)
    vx = np.diff(r.torch_mm[:, 0]) / TICK_S
    w = 2 * math.pi * f
    assert np.max(vx) == pytest.approx(SPEED + r_mm * w, rel=1e-3)
    assert np.min(vx) == pytest.approx(SPEED - r_mm * w, rel=1e-3)     # negative: the torch runs backwards
