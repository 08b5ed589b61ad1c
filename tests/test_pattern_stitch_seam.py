"""Seam polyline geometry and the trapezoidal speed profile, against hand geometry."""
from __future__ import annotations

import math

import numpy as np
import pytest

from canbus.errors import UserError
from firmware_py.pattern.seam import Seam, TeachPoint, TrapezoidMove, whole_ticks

DOWN = (180.0, 0.0, 0.0)  # Rx(180): tool z = -Z, torch pointing down


def l_seam():
    # 300 mm along +x, then 400 mm along +y: total 700 mm.
    return Seam([TeachPoint((400.0, -200.0, 100.0), DOWN), TeachPoint((700.0, -200.0, 100.0), DOWN),
                 TeachPoint((700.0, 200.0, 100.0), (180.0, 0.0, 90.0))])


def test_arc_length_position_and_tangent():
    seam = l_seam()
    assert seam.length_mm == 700.0
    assert seam.position_mm(150.0) == pytest.approx([550.0, -200.0, 100.0])
    assert seam.position_mm(500.0) == pytest.approx([700.0, 0.0, 100.0])
    assert seam.tangent(100.0) == pytest.approx([1, 0, 0]) and seam.tangent(300.0) == pytest.approx([0, 1, 0])
    assert seam.positions_mm([0.0, 150.0, 700.0, 900.0]) == pytest.approx(
        np.array([[400, -200, 100], [550, -200, 100], [700, 200, 100], [700, 200, 100]]))


def test_orientation_slerp_halfway():
    seam = l_seam()
    # Halfway along the second segment the yaw is halfway between 0 and 90 deg: Rz(45)·Rx(180).
    r = seam.rotation(500.0)
    c = math.cos(math.radians(45))
    assert r == pytest.approx(np.array([[c, c, 0], [c, -c, 0], [0, 0, -1]]), abs=1e-12)


def test_groove_frame_left_of_travel_and_up():
    seam = l_seam()
    # Travel +x, torch down: y = +Y (left), z = +Z.
    assert seam.groove_frame(100.0) == pytest.approx(np.eye(3), abs=1e-12)
    # Travel +y, torch down: left of travel is -X.
    assert seam.groove_frame(500.0) == pytest.approx(np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]]), abs=1e-12)


def test_groove_frame_falls_back_when_torch_is_along_travel():
    # Torch pointing along +x (rpy (0, 90, 0): tool z = +X) while travelling +x.
    seam = Seam([TeachPoint((0, 0, 0), (0.0, 90.0, 0.0)), TeachPoint((100, 0, 0), (0.0, 90.0, 0.0))])
    frame = seam.groove_frame(50.0)
    assert frame[:, 2] == pytest.approx([0, 0, 1]) and frame[:, 1] == pytest.approx([0, 1, 0])


def test_bad_seams_name_the_point():
    with pytest.raises(UserError, match=r"seam\.points: a seam needs at least 2 teach points, got 1"):
        Seam([TeachPoint((0, 0, 0), DOWN)])
    with pytest.raises(UserError, match=r"seam\.points\[1\]: coincides with the previous point"):
        Seam([TeachPoint((0, 0, 0), DOWN), TeachPoint((0, 0, 0), DOWN)])


def test_trapezoid_profile():
    # 30 mm at 7 mm/s, 1000 mm/s^2: ramps of 7 ms / 0.0245 mm, cruise 29.951 mm.
    move = TrapezoidMove.plan(30.0, 7.0, 1000.0)
    assert move.duration_s == pytest.approx(30 / 7 + 0.007)
    assert move.position_mm(0.007) == pytest.approx(0.0245)
    assert move.position_mm(1.0) == pytest.approx(0.0245 + 7 * (1.0 - 0.007))
    assert move.speed_mm_s(0.0035) == pytest.approx(3.5)
    assert move.position_mm(10.0) == 30.0 and move.ticks(0.001) == 4293


def test_triangular_profile_and_ramps():
    move = TrapezoidMove.plan(10.0, 150.0, 1000.0)   # peak sqrt(a·d) = 100 mm/s < 150
    assert move.v_peak_mm_s == pytest.approx(100.0) and move.duration_s == pytest.approx(0.2)
    ramp = TrapezoidMove.plan(1.4, 7.0, 17.5, v_start_mm_s=7.0)  # 7 mm/s to 0 in 0.4 s
    assert ramp.duration_s == pytest.approx(0.4) and ramp.position_mm(0.2) == pytest.approx(7 * 0.2 - 17.5 * 0.02)
    with pytest.raises(ValueError):
        TrapezoidMove.plan(0.01, 7.0, 1000.0, v_end_mm_s=7.0)   # needs 0.0245 mm to reach 7 mm/s


def test_whole_ticks_rounds_up_but_ignores_float_noise():
    assert whole_ticks(0.3, 0.001) == 300 and whole_ticks(0.08, 0.004) == 20
    assert whole_ticks(0.0333, 0.001) == 34 and whole_ticks(0.0, 0.001) == 0


def test_vectorised_geometry_matches_the_scalar_path():
    # Scalar orientation uses Rodrigues on per-segment rotation vectors, the vectorised one
    # scipy's Slerp: two implementations of the same geodesic interpolation.
    seam = Seam([TeachPoint((400, -200, 100), (180, 0, 0)), TeachPoint((700, -200, 120), (150, 20, 30)),
                 TeachPoint((650, 200, 90), (200, -10, 120)), TeachPoint((500, 250, 100), (0.0, 90.0, 0.0))])
    s = np.linspace(-5.0, seam.length_mm + 5.0, 97)
    assert seam.rotations(s) == pytest.approx(np.array([seam.rotation(x) for x in s]), abs=1e-12)
    assert seam.tangents(s) == pytest.approx(np.array([seam.tangent(x) for x in s]), abs=1e-15)
    assert seam.groove_frames(s) == pytest.approx(np.array([seam.groove_frame(x) for x in s]), abs=1e-12)
    frames = seam.groove_frames(s)
    assert np.einsum("nji,njk->nik", frames, frames) == pytest.approx(np.broadcast_to(np.eye(3), (97, 3, 3)))
    assert np.linalg.det(frames) == pytest.approx(np.ones(97))


# ---- circular segments (via_mm) ----------------------------------------------------------

def quarter_arc_seam(end_rpy=DOWN):
    # Quarter circle about [500, 0, 100], radius 50, from +x through 45 deg to +y (counter-clockwise seen from +z),
    # then 100 mm straight along -x.
    r = 50.0
    via = (500.0 + r / math.sqrt(2), r / math.sqrt(2), 100.0)
    return Seam([TeachPoint((550.0, 0.0, 100.0), DOWN), TeachPoint((500.0, 50.0, 100.0), end_rpy, via),
                 TeachPoint((400.0, 50.0, 100.0), end_rpy)])


def test_arc_length_position_and_tangent_are_the_circles():
    seam = quarter_arc_seam()
    r = 50.0
    assert seam.length_mm == pytest.approx(math.pi * r / 2 + 100.0, rel=1e-12)
    for phi in np.linspace(0.0, math.pi / 2, 7):
        s = r * phi
        assert seam.position_mm(s) == pytest.approx([500.0 + r * math.cos(phi), r * math.sin(phi), 100.0], abs=1e-9)
        assert seam.tangent(s) == pytest.approx([-math.sin(phi), math.cos(phi), 0.0], abs=1e-12)
    assert seam.position_mm(math.pi * r / 2 + 30.0) == pytest.approx([470.0, 50.0, 100.0], abs=1e-9)
    # The groove frame turns with the arc: y (left of travel, the weave's +W) points to the centre.
    frame = seam.groove_frame(r * math.pi / 4)
    assert frame[:, 1] == pytest.approx([-math.sqrt(0.5), -math.sqrt(0.5), 0.0], abs=1e-12)


def test_arc_orientation_is_slerped_along_the_arc_length():
    # Yaw 0 -> 90 deg about the vertical: halfway along the arc the tool is at yaw 45 deg.
    seam = quarter_arc_seam(end_rpy=(180.0, 0.0, 90.0))
    half = math.pi * 50.0 / 4
    from firmware_py.transforms import rpy_to_matrix
    assert seam.rotation(half) == pytest.approx(rpy_to_matrix(np.radians([180.0, 0.0, 45.0])), abs=1e-12)


def test_arc_vectorised_geometry_matches_the_scalar_path():
    seam = quarter_arc_seam(end_rpy=(170.0, 10.0, 60.0))
    s = np.linspace(-5.0, seam.length_mm + 5.0, 101)
    assert seam.positions_mm(s) == pytest.approx(np.array([seam.position_mm(x) for x in s]), abs=1e-9)
    assert seam.tangents(s) == pytest.approx(np.array([seam.tangent(x) for x in s]), abs=1e-12)
    assert seam.groove_frames(s) == pytest.approx(np.array([seam.groove_frame(x) for x in s]), abs=1e-12)


def test_arc_above_a_half_turn_and_the_largest_turn():
    # Start +x, via -x, end +y: the arc through -x runs clockwise past -y, 270 deg.
    seam = Seam([TeachPoint((10.0, 0.0, 0.0), DOWN), TeachPoint((0.0, 10.0, 0.0), DOWN, (-10.0, 0.0, 0.0))])
    assert seam.length_mm == pytest.approx(10.0 * 1.5 * math.pi, rel=1e-12)
    assert seam.position_mm(10.0 * math.pi / 2) == pytest.approx([0.0, -10.0, 0.0], abs=1e-9)
    near_full = math.radians(358.0)
    end = (10.0 * math.cos(near_full), 10.0 * math.sin(near_full), 0.0)
    assert Seam([TeachPoint((10.0, 0.0, 0.0), DOWN), TeachPoint(end, DOWN, (-10.0, 0.0, 0.0))]).length_mm == \
        pytest.approx(10.0 * near_full, rel=1e-9)
    beyond = math.radians(359.5)
    end = (10.0 * math.cos(beyond), 10.0 * math.sin(beyond), 0.0)
    with pytest.raises(UserError, match=r"^seam\.points\[1\]\.via_mm: the arc through it turns 359\.5 deg, above "
                                        r"the 359 deg an arc may turn; split the circle into two arcs$"):
        Seam([TeachPoint((10.0, 0.0, 0.0), DOWN), TeachPoint(end, DOWN, (-10.0, 0.0, 0.0))])


@pytest.mark.parametrize("via, message", [
    ((20.0, 0.0, 0.0), r"^seam\.points\[1\]\.via_mm: \[20, 0, 0\] is in line with the previous point and pos_mm"),
    ((40.0, 0.0, 0.0), r"in line with the previous point and pos_mm"),      # beyond the end, still on the line
    ((0.0, 0.0, 0.0), r"^seam\.points\[1\]\.via_mm: coincides with the previous point"),
    ((30.0, 0.0, 0.0), r"^seam\.points\[1\]\.via_mm: coincides with pos_mm"),
])
def test_collinear_or_coincident_arc_points_are_errors_naming_the_point(via, message):
    with pytest.raises(UserError, match=message):
        Seam([TeachPoint((0.0, 0.0, 0.0), DOWN), TeachPoint((30.0, 0.0, 0.0), DOWN, via)])


def test_via_on_the_first_point_is_an_error():
    with pytest.raises(UserError, match=r"^seam\.points\[0\]\.via_mm: the first point starts the seam"):
        Seam([TeachPoint((0.0, 0.0, 0.0), DOWN, (1.0, 1.0, 0.0)), TeachPoint((30.0, 0.0, 0.0), DOWN)])
