"""Corner smoothing: bounded lateral acceleration, amplitude kept."""
import numpy as np
import pytest

from canbus.errors import UserError
from firmware_py.pattern.params import WeaveParams
from firmware_py.pattern.preview import preview
from firmware_py.pattern.smoothing import blend_fraction, min_accel_mm_s2, peak_accel_mm_s2, rest_to_rest

TICK_S, SPEED = 0.001, 7.0


def test_blend_fraction_hits_the_limit_exactly():
    d, tau, amax = 6.0, 0.25, 2000.0
    beta = blend_fraction(d, tau, amax)
    assert 0.0 < beta <= 0.5
    assert peak_accel_mm_s2(d, tau, beta) == pytest.approx(amax)
    # Feasibility edge: pure parabolas need 4 D / tau^2.
    assert min_accel_mm_s2(d, tau) == pytest.approx(4 * d / tau ** 2)
    assert blend_fraction(d, tau, 4 * d / tau ** 2) == pytest.approx(0.5)
    assert blend_fraction(d, tau, 0.99 * 4 * d / tau ** 2) is None


def test_rest_to_rest_profile_is_c1_and_reaches_the_end():
    beta = 0.2
    s = np.linspace(0.0, 1.0, 100_001)
    u = np.array([rest_to_rest(x, beta) for x in s])
    assert u[0] == 0.0 and u[-1] == pytest.approx(1.0) and rest_to_rest(0.5, beta) == pytest.approx(0.5)
    v = np.diff(u) / np.diff(s)
    assert v[0] == pytest.approx(0.0, abs=1e-4) and v[-1] == pytest.approx(0.0, abs=1e-4)
    assert np.max(np.abs(np.diff(v))) < 1e-3              # no velocity jump at the blend joints
    assert np.max(v) == pytest.approx(1 / (1 - beta), rel=1e-4)
    acc = np.diff(v) / np.diff(s)[1:]
    assert np.max(np.abs(acc)) == pytest.approx(1 / (beta * (1 - beta)), rel=1e-3)


CASES = [
    dict(pattern="triangle", amplitude_mm=5.0, frequency_hz=2.0, max_lateral_accel_mm_s2=5000.0),
    dict(pattern="triangle", amplitude_mm=3.0, frequency_hz=1.5, dwell_left_s=0.1, dwell_right_s=0.1,
         dwell_mode="robot_stop", max_lateral_accel_mm_s2=2000.0),
    # Just above the feasibility edge 32 A f^2 = 1152 mm/s^2: nearly pure parabolas.
    dict(pattern="triangle", amplitude_mm=4.0, frequency_hz=3.0, max_lateral_accel_mm_s2=1200.0),
    dict(pattern="trapezoid", amplitude_mm=4.0, frequency_hz=1.0, dwell_left_s=0.2, dwell_right_s=0.2,
         max_lateral_accel_mm_s2=3000.0),
    dict(pattern="l_type", amplitude_mm=6.0, frequency_hz=1.0, dwell_center_s=0.05, max_lateral_accel_mm_s2=3000.0),
]


@pytest.mark.parametrize("kw", CASES, ids=lambda kw: kw["pattern"])
def test_sampled_acceleration_within_limit_and_amplitude_within_2_percent(kw):
    params = WeaveParams(**kw)
    r = preview(params, [0, 0, 0], [60, 0, 0], [0, 0, -1], SPEED, TICK_S)
    acc = np.diff(r.offset_mm, n=2, axis=0) / TICK_S ** 2          # finite differences at 1 kHz
    assert np.max(np.linalg.norm(acc, axis=1)) <= kw["max_lateral_accel_mm_s2"] * (1 + 1e-9)
    if kw["pattern"] == "l_type":
        # Legs of 6 mm at 45 deg in the y-z plane (torch down, travel +x).
        reach = np.max(np.linalg.norm(r.offset_mm, axis=1))
        assert reach == pytest.approx(6.0, rel=0.02)
    else:
        assert np.max(r.offset_mm[:, 1]) == pytest.approx(kw["amplitude_mm"], rel=0.02)
        assert np.min(r.offset_mm[:, 1]) == pytest.approx(-kw["amplitude_mm"], rel=0.02)


def test_infeasible_stroke_rejected_with_needed_acceleration():
    # Triangle: the least acceleration for a 2A stroke in half a period is 32 A f^2 = 1440 mm/s^2.
    with pytest.raises(UserError, match=r"^weave\.frequency_hz: 3 needs a lateral acceleration of at least "
                                        r"1440 mm/s\^2 for a 10 mm stroke, limit max_lateral_accel_mm_s2 = 1000$"):
        WeaveParams(pattern="triangle", amplitude_mm=5.0, frequency_hz=3.0,
                    max_lateral_accel_mm_s2=1000.0).validate(TICK_S, SPEED)
