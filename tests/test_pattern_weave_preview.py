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
    (dict(pattern="sine", amplitude_mm=20.0, frequency_hz=5.0), SPEED,
     r"^weave\.frequency_hz: 5 needs a peak lateral acceleration of 19739 mm/s\^2 > max_lateral_accel_mm_s2 = 10000; "
     r"maximum frequency_hz here 3\.56$"),
    # Distance mode: 20 mm sine, pitch 2 mm at 7 mm/s is 3.5 Hz: 9672 mm/s^2 > 5000; minimum pitch 2 * sqrt(9672/5000).
    (dict(pattern="sine", amplitude_mm=20.0, pitch_mm=2.0, max_lateral_accel_mm_s2=5000.0), SPEED,
     r"^weave\.pitch_mm: 2 needs a peak lateral acceleration of 9672 mm/s\^2 > max_lateral_accel_mm_s2 = 5000; "
     r"minimum pitch_mm here 2\.78$"),
    (dict(pattern="sine", amplitude_mm=2.0, pitch_mm=1.0), SPEED, r"^weave\.pitch_mm: must be in \[1\.4, 100\]"),
    (dict(pattern="sine", amplitude_mm=2.0, frequency_hz=1.0), 0.0, r"^motion\.travel_speed_mm_s: must be > 0"),
    (dict(pattern="sine", amplitude_mm=-1.0, frequency_hz=1.0), SPEED, r"^weave\.amplitude_mm: must be in \(0, 20\], got -1$"),
    (dict(pattern="trapezoid", frequency_hz=2.0, dwell_left_s=0.3, dwell_right_s=0.3), SPEED,
     r"^weave\.dwell_left_s: trapezoid plateaus .* = 0\.6 s must be shorter than the cycle 0\.5 s$"),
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


def test_trapezoid_plateaus_reported_as_dwell_inside_the_cycle():
    r = _preview(length_mm=50.0, pattern="trapezoid", amplitude_mm=2.0, frequency_hz=1.0, dwell_left_s=0.2,
                 dwell_right_s=0.1)
    assert r.dwell_s["dwell_left"] == pytest.approx(0.2, abs=TICK_S)
    assert r.dwell_s["dwell_right"] == pytest.approx(0.1, abs=TICK_S)
    assert r.cycle_s == pytest.approx(1.0, abs=TICK_S)          # the period includes the plateaus
    left = np.array([s.value == "dwell_left" for s in r.states])
    assert np.allclose(r.offset_mm[left, 1], 2.0)


def test_circular_torch_speed_along_the_seam_varies_by_r_omega():
    r_mm, f = 2.0, 1.0
    r = _preview(pattern="circular", amplitude_mm=r_mm, frequency_hz=f)
    vx = np.diff(r.torch_mm[:, 0]) / TICK_S
    w = 2 * math.pi * f
    assert np.max(vx) == pytest.approx(SPEED + r_mm * w, rel=1e-3)
    assert np.min(vx) == pytest.approx(SPEED - r_mm * w, rel=1e-3)     # negative: the torch runs backwards
