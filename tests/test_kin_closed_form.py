"""Closed-form IK of spherical-wrist arms: round trips, batch = scalar, singular poses."""
import numpy as np
import pytest

from firmware_py.kinematics import DHRobot, KinematicsError, UnreachablePoseError, builtin_robot
from firmware_py.transforms import pose_error, pose_mm_deg
from kin_poses import shoulder_singular_q

FK_TOL = 1e-9


def wrapped_distance(solutions, q):
    """Largest per-joint angle difference (rad, wrapped) from q to each solution."""
    return np.abs(np.mod(solutions - q + np.pi, 2 * np.pi) - np.pi).max(axis=-1)


def assert_exact(robot, solutions, target):
    assert np.all(np.isfinite(solutions))
    pos, rot = pose_error(robot.fk_batch(solutions), target)
    assert pos.max() <= FK_TOL and rot.max() <= FK_TOL


def test_round_trip_1000_random_configurations():
    robot = builtin_robot("ninh2022")
    q_all = np.random.default_rng(10).uniform(-np.pi, np.pi, (1000, 6))
    for q in q_all:
        target = robot.fk(q)
        sols = robot.ik(target, method="closed_form")
        assert 1 <= len(sols) <= 8
        assert_exact(robot, sols, target)
        assert wrapped_distance(sols, q).min() < 1e-9


def test_batched_and_scalar_paths_agree_with_single():
    robot = builtin_robot("ninh2022")
    q_all = np.random.default_rng(11).uniform(-np.pi, np.pi, (200, 6))
    targets = robot.fk_batch(q_all)
    batch, valid = robot.ik_batch(targets)
    assert batch.shape == (200, 8, 6) and valid.shape == (200, 8)
    for k, target in enumerate(targets):
        single = robot.ik(target, method="closed_form")
        np.testing.assert_allclose(batch[k][valid[k]], single, atol=1e-12)
        fast = robot._closed_form.solve_fast(robot.flange_pose(target).tolist(), 0.0, 0.0)  # free DH angles 0
        np.testing.assert_allclose(robot.joints_from_dh(np.array(fast)), single, atol=1e-12)


def test_other_spherical_wrist_twists_and_offsets():
    # any non-zero α4, α5 and shoulder/elbow offsets d2, d3 are within the closed form's scope
    robot = DHRobot(a=[0.15, 0.4, 0.05, 0, 0, 0.02], alpha=[np.pi / 2, 0, 1.1, 0.7, -2.0, 0.3],
                    d=[0.3, 0.05, -0.04, 0.35, 0, 0.1])
    for q in np.random.default_rng(12).uniform(-np.pi, np.pi, (200, 6)):
        target = robot.fk(q)
        sols = robot.ik(target, method="closed_form")
        assert_exact(robot, sols, target)
        assert wrapped_distance(sols, q).min() < 1e-8


@pytest.mark.parametrize("q5", [0.0, 1e-9, -1e-7, np.pi])
def test_wrist_singularity_returns_exact_finite_solutions(q5):
    robot = builtin_robot("ninh2022")
    q = np.array([0.3, 2.3, 1.0, 0.7, q5, -0.4])
    target = robot.fk(q)
    sols = robot.ik(target, method="closed_form")
    assert len(sols) >= 1
    assert_exact(robot, sols, target)
    near = robot.ik_nearest(target, q)
    assert_exact(robot, near[None], target)


def test_shoulder_singularity_returns_exact_finite_solutions():
    robot = builtin_robot("ninh2022")
    q = shoulder_singular_q(robot)
    target = robot.fk(q)
    sols = robot.ik(target, method="closed_form")
    assert len(sols) >= 1
    assert_exact(robot, sols, target)


def test_stretched_arm_on_the_reach_boundary():
    robot = builtin_robot("ninh2022")
    phi3 = np.arctan2(robot.d[3], robot.a[2])  # elbow link direction (a3, d4) since α3 = −π/2
    q = np.array([0.2, 2.5, -phi3, 0.3, 0.9, 0.1])  # θ3 + φ3 = 0: fully stretched
    target = robot.fk(q)
    sols = robot.ik(target, method="closed_form")
    assert len(sols) >= 1
    assert_exact(robot, sols, target)


def test_unreachable_pose_gives_empty_set_and_clear_error():
    robot = builtin_robot("ninh2022")
    far = pose_mm_deg([2000.0, 0.0, 0.0], [180.0, 0.0, 0.0])
    assert robot.ik(far).shape == (0, 6)
    with pytest.raises(UnreachablePoseError, match="out of reach") as info:
        robot.ik_nearest(far, np.zeros(6))
    assert info.value.joint is None


def test_closed_form_refuses_an_arm_without_spherical_wrist():
    with pytest.raises(KinematicsError, match="no spherical wrist"):
        builtin_robot("manocha1994").ik(np.eye(4), method="closed_form")
