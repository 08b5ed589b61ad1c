"""Corner blends of the seam path (firmware_py.pattern.seam), the zone keys of the program file, and stops.

Expectations are analytic: the blend's chord runs from zone before to zone after the vertex, its tangent
angle is turn · (3σ² − 2σ³) (measured here from finite differences of positions), its length follows from
that angle by quadrature, the zone is clipped to half the shorter segment.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.spatial.transform import Rotation, Slerp

from canbus.errors import UserError
from firmware_py.pattern.seam import Seam, TeachPoint
from firmware_py.pattern.stitch import ArcFeedback, ArcSettings, CraterSettings, MotionSettings, StitchSequencer
from firmware_py.pattern.stitch import StitchSpan, StitchState
from firmware_py.program import parse_program

DOWN = (180.0, 0.0, 0.0)


def corner_seam(turn_deg: float, zone_mm: float, first_mm: float = 100.0, second_mm: float = 100.0,
                rpy=(DOWN, DOWN, DOWN)) -> Seam:
    out = (math.cos(math.radians(turn_deg)), math.sin(math.radians(turn_deg)), 0.0)
    points = [TeachPoint((0.0, 0.0, 0.0), rpy[0]), TeachPoint((first_mm, 0.0, 0.0), rpy[1]),
              TeachPoint(tuple(first_mm * (i == 0) + second_mm * c for i, c in enumerate(out)), rpy[2])]
    return Seam(points, corner_zone_mm=zone_mm)


def expected_length_mm(zone_mm: float, turn_rad: float) -> float:
    cx = quad(lambda u: math.cos(turn_rad * u * u * (3 - 2 * u)), 0.0, 1.0)[0]
    cy = quad(lambda u: math.sin(turn_rad * u * u * (3 - 2 * u)), 0.0, 1.0)[0]
    return 2.0 * zone_mm * math.cos(turn_rad / 2) / math.hypot(cx, cy)


@pytest.mark.parametrize("turn_deg", [10.0, 45.0, 90.0, 135.0, 170.0])
@pytest.mark.parametrize("zone_mm", [0.5, 2.0, 10.0])
def test_blend_leaves_and_joins_the_segments_zone_from_the_vertex(turn_deg, zone_mm):
    seam = corner_seam(turn_deg, zone_mm)
    turn = math.radians(turn_deg)
    (corner,) = seam.corners
    d_out = np.array([math.cos(turn), math.sin(turn), 0.0])
    vertex = np.array([100.0, 0.0, 0.0])
    assert corner.zone_mm == zone_mm and corner.turn_deg == pytest.approx(turn_deg)
    assert corner.start_s_mm == pytest.approx(100.0 - zone_mm)
    length = expected_length_mm(zone_mm, turn)
    assert corner.end_s_mm - corner.start_s_mm == pytest.approx(length, rel=1e-9)
    assert seam.length_mm == pytest.approx(200.0 - 2 * zone_mm + length, rel=1e-12)
    assert seam.position_mm(corner.start_s_mm) == pytest.approx(vertex - [zone_mm, 0, 0], abs=1e-9)
    assert seam.position_mm(corner.end_s_mm) == pytest.approx(vertex + zone_mm * d_out, abs=1e-9)
    s = np.linspace(corner.start_s_mm, corner.end_s_mm, 4001)
    p = seam.positions_mm(s)
    assert np.linalg.norm(p - vertex, axis=1).max() <= zone_mm * (1 + 1e-9)      # never beyond the zone
    assert np.abs(p[:, 2]).max() < 1e-12                                          # in the corner's plane
    # arc-length parametrised: |dp/ds| = 1 (to the table's Hermite interpolation)
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(s)
    assert speed == pytest.approx(np.ones_like(speed), abs=1e-5)
    # the tangent angle (from finite differences) is turn * smoothstep(σ), so the curvature is 0 at the ends
    angle = np.unwrap(np.arctan2(np.diff(p[:, 1]), np.diff(p[:, 0])))
    sigma = (0.5 * (s[1:] + s[:-1]) - corner.start_s_mm) / length
    assert angle == pytest.approx(turn * sigma**2 * (3 - 2 * sigma), abs=1e-5)
    assert corner.min_radius_mm == pytest.approx(length / (1.5 * turn), rel=1e-12)


def test_tangent_and_curvature_are_continuous_where_the_blend_meets_the_lines():
    seam = corner_seam(90.0, 2.0)
    (corner,) = seam.corners
    for s0 in (corner.start_s_mm, corner.end_s_mm):
        before, after = seam.tangent(s0 - 1e-9), seam.tangent(s0 + 1e-9)
        assert np.linalg.norm(before - after) < 1e-6
        h = 1e-3                                    # curvature from three points each side
        for side in (-1, 1):
            a, b, c = (seam.position_mm(s0 + side * k * h) for k in (1, 2, 3))
            assert np.linalg.norm(a - 2 * b + c) / h**2 < 0.01     # κ ≈ 0 (the middle has 0.71 /mm)
    s = np.linspace(0.0, seam.length_mm, 20001)
    t = seam.tangents(s)
    kappa_max = 1.5 * (math.pi / 2) / expected_length_mm(2.0, math.pi / 2)       # the tangent turns no faster
    assert np.linalg.norm(np.diff(t, axis=0), axis=1).max() < kappa_max * np.diff(s)[0] * 1.01


def test_zone_is_clipped_to_half_the_shorter_segment():
    seam = corner_seam(90.0, 5.0, first_mm=3.0, second_mm=100.0)
    assert seam.corners[0].zone_mm == pytest.approx(1.5)
    assert seam.corners[0].start_s_mm == pytest.approx(1.5)
    # Two corners on one 6 mm segment: each takes half, the straight piece between vanishes
    points = [TeachPoint((0, 0, 0), DOWN), TeachPoint((50, 0, 0), DOWN), TeachPoint((50, 6, 0), DOWN),
              TeachPoint((0, 6, 0), DOWN)]
    seam = Seam(points, corner_zone_mm=5.0)
    first, second = seam.corners
    assert first.zone_mm == second.zone_mm == pytest.approx(3.0)
    assert first.end_s_mm == pytest.approx(second.start_s_mm)
    assert seam.position_mm(first.end_s_mm) == pytest.approx([50.0, 3.0, 0.0], abs=1e-9)


def test_point_zone_overrides_the_seam_zone_and_zero_is_a_stop():
    points = [TeachPoint((0, 0, 0), DOWN), TeachPoint((50, 0, 0), DOWN, zone_mm=0.0),
              TeachPoint((50, 40, 0), DOWN, zone_mm=4.0), TeachPoint((0, 40, 0), DOWN),
              TeachPoint((-30, 40, 0), DOWN, zone_mm=0.0)]        # collinear: no corner, no stop
    seam = Seam(points, corner_zone_mm=2.0)
    assert seam.stops_mm == (50.0,)
    assert [c.point for c in seam.corners] == [2] and seam.corners[0].zone_mm == 4.0
    assert seam.position_mm(50.0) == pytest.approx([50, 0, 0])     # the path goes through the stop's vertex


def test_corner_next_to_an_arc_is_a_stop_and_a_tangent_arc_is_no_corner():
    # line along +x into a half circle that starts tangentially (centre (50, 10)), then a line at an angle
    points = [TeachPoint((0, 0, 0), DOWN), TeachPoint((50, 0, 0), DOWN),
              TeachPoint((50, 20, 0), DOWN, via_mm=(60, 10, 0)), TeachPoint((0, 40, 0), DOWN)]
    seam = Seam(points, corner_zone_mm=2.0)
    assert seam.corners == ()
    assert seam.stops_mm == (pytest.approx(50.0 + math.pi * 10.0),)


def test_orientation_blends_from_the_incoming_to_the_outgoing_slerp():
    rpy = (DOWN, (180.0, 0.0, 40.0), (180.0, 0.0, 90.0))
    seam = corner_seam(90.0, 2.0, rpy=rpy)
    (corner,) = seam.corners
    taught = Rotation.from_euler("xyz", rpy, degrees=True)       # R = Rz·Ry·Rx
    incoming = Slerp([0.0, 100.0], taught[:2])
    outgoing = Slerp([0.0, 100.0], taught[1:])
    # On the straights the taught slerp, over the blend from the one at its start to the one at its end
    assert np.allclose(seam.rotation(50.0), incoming([50.0]).as_matrix()[0], atol=1e-9)
    assert np.allclose(seam.rotation(corner.start_s_mm), incoming([98.0]).as_matrix()[0], atol=1e-9)
    assert np.allclose(seam.rotation(corner.end_s_mm), outgoing([2.0]).as_matrix()[0], atol=1e-9)
    across = Slerp([corner.start_s_mm, corner.end_s_mm], Rotation.concatenate([incoming([98.0]), outgoing([2.0])]))
    s = np.linspace(corner.start_s_mm, corner.end_s_mm, 11)
    assert np.allclose(seam.rotations(s), across(s).as_matrix(), atol=1e-9)


def test_weave_direction_turns_with_the_path_through_the_corner():
    seam = corner_seam(90.0, 2.0)
    s = np.linspace(90.0, 110.0, 2001)
    w = np.cross(seam.tangents(s), seam.rotations(s)[:, :, 2])           # W = T x A, torch down
    assert np.linalg.norm(np.diff(w, axis=0), axis=1).max() < 0.01       # no jump (a sharp corner: 1.41)
    assert w[0] == pytest.approx([0, 1, 0]) and w[-1] == pytest.approx([-1, 0, 0])


BASE = """
[motion]
{motion}
[[seam]]
points = [ {{ pos_mm = [450, -10, 100], rpy_deg = [180, 0, 0] }},
           {{ pos_mm = [450, 20, 100], rpy_deg = [180, 0, 0]{point} }},
           {{ pos_mm = [420, 20, 100], rpy_deg = [180, 0, 0] }} ]
"""


@pytest.mark.parametrize("motion, point, message", [
    ("corner_zone_mm = -1.0", "", "motion.corner_zone_mm: must be in [0, 200], got -1"),
    ("corner_zone_mm = inf", "", "motion.corner_zone_mm: must be finite, got inf"),
    ("corner_zone_mm = nan", "", "motion.corner_zone_mm: must be finite, got nan"),
    ("", ", zone_mm = -0.5", "seam[0].points[1].zone_mm: must be in [0, 200], got -0.5"),
    ("", ", zone_mm = nan", "seam[0].points[1].zone_mm: must be finite, got nan"),
    ("", ', zone_mm = "big"', "seam[0].points[1].zone_mm: must be a number, got str 'big'"),
])
def test_bad_zones_are_refused_at_load_naming_the_key(motion, point, message):
    with pytest.raises(UserError) as err:
        parse_program(BASE.format(motion=motion, point=point))
    assert str(err.value) == message


def test_zones_reach_the_seam_geometry():
    program = parse_program(BASE.format(motion="corner_zone_mm = 3.0", point=""))
    assert program.seams[0].geometry().corners[0].zone_mm == 3.0
    program = parse_program(BASE.format(motion="", point=", zone_mm = 1.0"))
    assert program.seams[0].geometry().corners[0].zone_mm == 1.0
    assert parse_program(BASE.format(motion="", point="")).seams[0].geometry().corners[0].zone_mm == 2.0
    assert parse_program(BASE.format(motion="", point=", zone_mm = 0")).seams[0].geometry().stops_mm == (30.0,)


def test_weld_comes_to_rest_at_a_stop():
    motion = MotionSettings(travel_speed_mm_s=10.0, accel_mm_s2=1000.0)
    arc = ArcSettings(preflow_s=0.0, ignition_timeout_s=0.5, postflow_s=0.0, burnback_s=0.0)
    seq = StitchSequencer([StitchSpan(0.0, 30.0)], arc, CraterSettings(time_s=0.0), motion, stops_mm=(12.0,))
    rows = []
    while not seq.finished and len(rows) < 100000:
        cmd = seq.step(ArcFeedback(arc_established=seq.state is not StitchState.PREFLOW))
        if seq.state is StitchState.WELD or cmd.speed_mm_s:
            rows.append((cmd.s_mm, cmd.speed_mm_s))
    s, v = np.array(rows).T
    at_stop = np.flatnonzero(np.isclose(s, 12.0, atol=1e-12))
    assert len(at_stop) >= 1 and np.abs(v[at_stop]).max() < 1e-9        # at rest on the vertex
    assert v.max() == pytest.approx(10.0)
    # it decelerates into the stop at the motion acceleration: v^2 = 2 a (12 - s) just before
    before = (s < 12.0) & (s > 11.96)
    assert np.all(v[before] <= np.sqrt(2 * 1000.0 * (12.0 - s[before])) + 1000.0 * motion.tick_s + 1e-9)
    assert s.max() == pytest.approx(30.0)
