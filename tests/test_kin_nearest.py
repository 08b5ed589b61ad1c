"""Branch choice: nearest in-limit solution, angle wrapping, path following, the 380 mm line."""
import numpy as np
import pytest

from canbus.errors import UserError
from firmware_py.kinematics import DHRobot, UnreachablePoseError, builtin_robot
from firmware_py.transforms import pose_error, pose_mm_deg


def test_nearest_returns_the_generating_configuration():
    robot = builtin_robot("ninh2022")
    rng = np.random.default_rng(30)
    lo, hi = robot.limits[:, 0], robot.limits[:, 1]
    for _ in range(300):
        q = rng.uniform(np.maximum(lo, -np.pi), np.minimum(hi, np.pi))
        q_ref = q + rng.normal(0.0, 0.01, 6)
        for method in ("closed_form", "general"):
            np.testing.assert_allclose(robot.ik_nearest(robot.fk(q), q_ref, method=method), q, atol=1e-8)


def test_wrapping_across_pi_stays_on_the_reference_side():
    robot = builtin_robot("ninh2022")  # joint 6 may turn ±360°
    q = np.array([0.1, 2.4, 1.0, 0.2, 0.6, np.pi - 0.01])
    q_ref = q.copy()
    q_ref[5] = -np.pi + 0.02  # 0.03 rad away across the ±π cut
    got = robot.ik_nearest(robot.fk(q), q_ref)
    np.testing.assert_allclose(got, [0.1, 2.4, 1.0, 0.2, 0.6, np.pi - 0.01 - 2 * np.pi], atol=1e-9)


def test_limit_violation_names_the_joint_and_bound():
    base = builtin_robot("ninh2022")
    limits = base.limits.copy()
    limits[0] = [-0.1, 0.1]
    robot = DHRobot(base.a, base.alpha, base.d, base.theta_offset, base.joint_sign, limits)
    q = np.array([0.5, 2.4, 1.0, 0.2, 0.6, 0.3])  # every solution has q1 = 0.5 or 0.5 − π
    with pytest.raises(UnreachablePoseError, match="joint 1") as info:
        robot.ik_nearest(robot.fk(q), q)
    assert isinstance(info.value, UserError)
    assert info.value.joint == 0 and info.value.limit_rad == pytest.approx(0.1)


def line_poses(start_mm, direction, length_mm, speed_mm_s, rate_hz, rpy_deg):
    n = int(np.floor(length_mm / speed_mm_s * rate_hz + 1e-9)) + 1
    s = speed_mm_s * np.arange(n) / rate_hz
    pos = np.asarray(start_mm) + s[:, None] * np.asarray(direction)
    return pose_mm_deg(pos, np.broadcast_to(rpy_deg, pos.shape)), pos


def test_paper_380mm_line_at_7mm_s_1khz_keeps_one_branch():
    robot = builtin_robot("ninh2022")
    poses, pos_mm = line_poses([400.0, -190.0, -250.0], [0.0, 1.0, 0.0], 380.0, 7.0, 1000.0, [180.0, 0.0, 0.0])
    assert len(poses) == 54_286
    q = robot.ik_nearest_path(poses, np.radians([-25.0, 140.0, 60.0, 0.0, 10.0, -25.0]))
    assert q.shape == (54_286, 6)
    pos_err, rot_err = pose_error(robot.fk_batch(q), poses)
    assert pos_err.max() <= 1e-9 and rot_err.max() <= 1e-9
    assert np.abs(np.diff(q, axis=0)).max() < 1e-3
    assert np.all((q >= robot.limits[:, 0]) & (q <= robot.limits[:, 1]))
    # one branch: elbow and wrist configuration never flip (q3 and q5 keep their sign)
    assert np.all(np.sign(q[:, 2]) == np.sign(q[0, 2])) and np.all(np.sign(q[:, 4]) == np.sign(q[0, 4]))
    # the torch point moves along the straight line (mm), FK of the end samples
    np.testing.assert_allclose(robot.fk(q[-1])[:3, 3] * 1000.0, [400.0, -190.0 + 379.995, -250.0], atol=1e-9)


def test_path_reports_the_first_unreachable_sample():
    robot = builtin_robot("ninh2022")
    poses, pos_mm = line_poses([400.0, 0.0, -250.0], [1.0, 0.0, 0.0], 400.0, 100.0, 100.0, [180.0, 0.0, 0.0])
    # reach: wrist centre (TCP + d6 up) within a2 + |(a3, d4)| of the joint-2 axis at (a1, 0, d1), θ1 = 0
    wrist = pos_mm / 1000.0 + [0.0, 0.0, robot.d[5]]
    reach = robot.a[1] + np.hypot(robot.a[2], robot.d[3])
    dist = np.hypot(wrist[:, 0] - robot.a[0], wrist[:, 2] - robot.d[0])
    first_out = int(np.argmax(dist > reach))
    assert first_out > 0
    with pytest.raises(UnreachablePoseError) as info:
        robot.ik_nearest_path(poses, np.radians([0.0, 146.0, 72.0, 0.0, 16.0, 0.0]))
    assert info.value.pose_index == first_out
    assert info.value.joint is None


def test_path_with_general_method_on_a_general_arm():
    robot = builtin_robot("manocha1994")
    q0 = np.array([0.3, -0.4, 1.2, 0.5, 0.9, -0.2])
    q_path = q0 + np.linspace(0.0, 0.05, 40)[:, None] * np.array([1, -1, 0.5, 1, 0.3, 1])
    poses = robot.fk_batch(q_path)
    got = robot.ik_nearest_path(poses, q0)
    np.testing.assert_allclose(got, q_path, atol=1e-8)
