"""Each weave pattern against its analytic formula (weave-frame coefficients)."""
import math

import numpy as np
import pytest

from canbus.errors import UserError
from firmware_py.pattern.params import WeavePoint, WeaveParams
from firmware_py.pattern.sinlut import MathTrig
from firmware_py.pattern.waveforms import Basis, build_shape

TICK_S = 0.001
PHASES = np.linspace(0.0, 2 * math.pi, 721)[:-1]
SHARP = 50_000.0           # the largest allowed limit: strokes are almost sharp at low frequency


def _shape(**kw):
    p = WeaveParams(**kw)
    return build_shape(p, MathTrig(), 2 * math.pi * p.frequency_hz, TICK_S)


def _coeffs(shape):
    return np.array([shape.coeffs(float(phi)) for phi in PHASES])


def test_sine():
    c = _coeffs(_shape(pattern="sine", amplitude_mm=3.0, frequency_hz=1.0))
    assert c[:, 0] == pytest.approx(3.0 * np.sin(PHASES), abs=1e-12)
    assert np.all(c[:, 1:] == 0.0)


def test_triangle_matches_arcsin_form_and_key_points():
    a = 2.5
    shape = _shape(pattern="triangle", amplitude_mm=a, frequency_hz=0.2, max_lateral_accel_mm_s2=SHARP)
    c = _coeffs(shape)
    # Independent closed form of the sharp triangle: (2A/pi) asin(sin phi).
    assert c[:, 0] == pytest.approx(2 * a / math.pi * np.arcsin(np.sin(PHASES)), abs=1e-3)
    for phi, want in ((0.0, 0.0), (math.pi / 2, a), (math.pi, 0.0), (3 * math.pi / 2, -a)):
        assert shape.coeffs(phi)[0] == pytest.approx(want, abs=1e-9)


def test_circular():
    c = _coeffs(_shape(pattern="circular", amplitude_mm=2.0, frequency_hz=1.0))
    assert c[:, 0] == pytest.approx(2.0 * np.cos(PHASES), abs=1e-12)
    assert c[:, 1] == pytest.approx(2.0 * np.sin(PHASES), abs=1e-12)


@pytest.mark.parametrize("a_long, expected", [(None, 1.5), (0.8, 0.8)])
def test_figure8_gerono(a_long, expected):
    c = _coeffs(_shape(pattern="figure8", amplitude_mm=3.0, frequency_hz=1.0, longitudinal_amplitude_mm=a_long))
    assert c[:, 0] == pytest.approx(3.0 * np.sin(PHASES), abs=1e-12)
    assert c[:, 1] == pytest.approx(expected * np.sin(PHASES) * np.cos(PHASES), abs=1e-12)
    # Implicit lemniscate of Gerono x^4 = x^2 - y^2 with x = W / A, y = T / A_long.
    x, y = c[:, 0] / 3.0, c[:, 1] / expected
    assert x ** 4 == pytest.approx(x ** 2 - y ** 2, abs=1e-12)


def test_trapezoid_strokes_are_the_triangle_and_its_plateaus_are_dwell_points():
    # Seed 3.2.3: a trapezoid is the triangle with flats at +-A "defined by the dwell times" (section 4):
    # the strokes keep the triangle's phase (2A/pi) asin(sin phi); the flats are where the phase is held.
    a = 2.0
    shape = _shape(pattern="trapezoid", amplitude_mm=a, frequency_hz=0.2, dwell_left_s=0.2, dwell_right_s=0.1,
                   dwell_center_s=0.05, max_lateral_accel_mm_s2=SHARP)
    assert _coeffs(shape)[:, 0] == pytest.approx(2 * a / math.pi * np.arcsin(np.sin(PHASES)), abs=1e-3)
    held = {(round(pt.phase_rad, 12), pt.state.value, pt.ticks) for pt in shape.dwell_points}
    assert held == {(round(math.pi / 2, 12), "dwell_left", 200), (round(3 * math.pi / 2, 12), "dwell_right", 100),
                    (0.0, "dwell_center", 50), (round(math.pi, 12), "dwell_center", 50)}


@pytest.mark.parametrize("side, sign", [("left", 1.0), ("right", -1.0)])
def test_l_type_derived_from_tool(side, sign):
    lw, lf, b = 4.0, 3.0, 0.5
    shape = _shape(pattern="l_type", frequency_hz=0.2, l_wall_mm=lw, l_floor_mm=lf, l_wall_bias_mm=b,
                   l_wall_side=side, max_lateral_accel_mm_s2=SHARP)
    assert shape.basis is Basis.WEAVE
    r = 1 / math.sqrt(2)
    wall_dir = np.array([sign * r, 0.0, -r])          # up the wall: lateral to its side, against N
    floor_dir = np.array([-sign * r, 0.0, -r])
    root = b * wall_dir
    assert shape.coeffs(0.0) == pytest.approx(root)
    assert shape.coeffs(math.pi) == pytest.approx(root)
    assert shape.coeffs(math.pi / 2) == pytest.approx(root + lw * wall_dir)
    assert shape.coeffs(3 * math.pi / 2) == pytest.approx(root + lf * floor_dir)
    # The seed's rule: 0 <= phi < pi on the wall leg, pi <= phi < 2 pi on the floor leg.
    for phi in np.linspace(0.05, math.pi - 0.05, 9):
        d = np.array(shape.coeffs(float(phi))) - root
        assert np.cross(d, wall_dir) == pytest.approx(np.zeros(3), abs=1e-12) and np.dot(d, wall_dir) > 0
    for phi in np.linspace(math.pi + 0.05, 2 * math.pi - 0.05, 9):
        d = np.array(shape.coeffs(float(phi))) - root
        assert np.cross(d, floor_dir) == pytest.approx(np.zeros(3), abs=1e-12) and np.dot(d, floor_dir) > 0


def test_l_type_given_vectors_use_leg_basis():
    shape = _shape(pattern="l_type", frequency_hz=0.2, amplitude_mm=2.0, l_wall_vector=(0, 0, 1),
                   l_floor_vector=(0, 1, 0), max_lateral_accel_mm_s2=SHARP)
    assert shape.basis is Basis.LEGS
    assert shape.coeffs(math.pi / 2) == pytest.approx((2.0, 0.0, 0.0))
    assert shape.coeffs(3 * math.pi / 2) == pytest.approx((0.0, 2.0, 0.0))


def test_custom_points_visited_at_length_shares():
    pts = (WeavePoint(0, 0, 0), WeavePoint(3, 0, 0), WeavePoint(3, 4, 0))   # sides 3, 4, 5
    shape = _shape(pattern="custom", frequency_hz=0.2, points=pts, max_lateral_accel_mm_s2=SHARP)
    assert shape.coeffs(0.0) == pytest.approx((0, 0, 0))
    assert shape.coeffs(2 * math.pi * 3 / 12) == pytest.approx((3, 0, 0))
    assert shape.coeffs(2 * math.pi * 7 / 12) == pytest.approx((3, 4, 0))
    assert shape.coeffs(2 * math.pi * 9.5 / 12) == pytest.approx((1.5, 2.0, 0), abs=1e-3)   # mid hypotenuse


@pytest.mark.parametrize("pattern, name", [("sine", "dwell_center_s"), ("circular", "dwell_left_s"),
                                           ("figure8", "dwell_right_s"), ("custom", "dwell_left_s")])
def test_dwell_on_a_pattern_that_never_rests_there_is_rejected(pattern, name):
    pts = (WeavePoint(1, 0, 0), WeavePoint(-1, 0, 0))
    with pytest.raises(UserError, match=rf"weave\.{name}: must be 0 for {pattern}"):
        _shape(pattern=pattern, frequency_hz=1.0, points=pts, **{name: 0.1})
