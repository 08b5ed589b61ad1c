"""The per-tick shortcuts in the seam and bead pose give exactly what the plain definitions give."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.pattern.multipass import BeadPass, bead_pose_base
from firmware_py.pattern.seam import Seam, TeachPoint, TrapezoidMove

TURNING = Seam([TeachPoint((450, -190, 100), (180, 0, 0)), TeachPoint((450, 0, 100), (180, 0, 0)),
                TeachPoint((500, 50, 120), (170, 10, 30))])


def definition_pose(seam: Seam, s_mm: float, y_mm: float, z_mm: float) -> np.ndarray:
    """bead_pose_base without work angle, written with numpy array arithmetic."""
    rotation, frame = seam.rotation_and_groove_frame(s_mm)
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:3, 3] = (seam.position_mm(s_mm) + frame[:, 1] * y_mm + frame[:, 2] * z_mm) / 1000.0
    return pose


@settings(max_examples=500, deadline=None)
@given(st.floats(-5.0, TURNING.length_mm + 5.0), st.floats(-20, 20), st.floats(-5, 25))
def test_bead_pose_is_the_array_formula(s_mm, y_mm, z_mm):
    bead = BeadPass(layer=1, index=1, y_mm=y_mm, z_mm=z_mm, work_angle_deg=0.0)
    assert bead_pose_base(TURNING, s_mm, bead).tobytes() == definition_pose(TURNING, s_mm, y_mm, z_mm).tobytes()


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-5.0, TURNING.length_mm + 5.0), min_size=1, max_size=6))
def test_repeated_and_alternating_arc_lengths_give_fresh_answers(s_values):
    for s_mm in s_values + s_values[::-1] + s_values:
        fresh = Seam(TURNING.points)
        assert TURNING.rotation(s_mm).tobytes() == fresh.rotation(s_mm).tobytes()
        assert TURNING.position_mm(s_mm).tobytes() == fresh.position_mm(s_mm).tobytes()
        assert TURNING.tangent(s_mm).tobytes() == fresh.tangent(s_mm).tobytes()


def test_signed_zero_is_not_served_from_the_memo():
    seam = Seam(TURNING.points)
    seam.position_mm(0.0)
    assert math.copysign(1.0, seam._locate(-0.0)[1]) == -1.0


def test_constant_orientation_segment_returns_the_teach_matrix():
    r = TURNING.rotation(100.0)
    np.testing.assert_array_equal(r, TURNING.rotation(0.0))
    r[0, 0] = 5.0                                   # a copy: the seam's own matrix is untouched
    assert TURNING.rotation(100.0)[0, 0] != 5.0


def test_trapezoid_phases_are_computed_once_and_unchanged():
    move = TrapezoidMove.plan(10.0, 7.0, 1000.0)
    # accelerate 7 ms, cruise (10 - 2 * 0.0245) / 7 s, decelerate 7 ms
    assert move.duration_s == move.duration_s == pytest.approx(0.007 + (10.0 - 0.049) / 7.0 + 0.007, rel=1e-12)


def definition_frame(seam: Seam, s_mm: float) -> np.ndarray:
    """The groove frame by its definition (module docstring of seam.py), in numpy vector operations."""
    x = seam.tangent(s_mm)
    for candidate in (-seam.rotation(s_mm)[:, 2], np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])):
        z = candidate - np.dot(candidate, x) * x
        if np.linalg.norm(z) > 1e-6:
            break
    z = z / np.linalg.norm(z)
    return np.column_stack([x, np.cross(z, x), z])


@settings(max_examples=500, deadline=None)
@given(st.floats(-5.0, TURNING.length_mm + 5.0))
def test_float_rows_are_the_array_definitions(s_mm):
    rot, frame = TURNING.rotation_and_groove_rows(s_mm)
    assert np.array(rot).tobytes() == TURNING.rotation(s_mm).tobytes()
    np.testing.assert_allclose(np.array(frame), definition_frame(TURNING, s_mm), rtol=0.0, atol=1e-15)
    seg = np.clip(s_mm, 0.0, TURNING.length_mm)
    np.testing.assert_allclose(TURNING.position_floats_mm(s_mm), TURNING.positions_mm(seg), rtol=0.0, atol=1e-12)
    assert all(type(v) is float for row in frame for v in row)


def test_torch_along_the_travel_takes_the_world_fallbacks():
    along = Seam([TeachPoint((0, 0, 0), (0, 90, 0)), TeachPoint((100, 0, 0), (0, 90, 0))])   # tool z = +X = travel
    frame = np.array(along.rotation_and_groove_rows(50.0)[1])
    np.testing.assert_allclose(frame, definition_frame(along, 50.0), atol=1e-15)
    np.testing.assert_allclose(frame[:, 2], [0.0, 0.0, 1.0], atol=1e-15)    # world Z stands in for -A
