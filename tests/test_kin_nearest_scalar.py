"""The per-tick IK (``ik_nearest``, ``ik_nearest_scalar``): the pruned closed-form search
against brute force.

Brute force is the vectorised definition (representatives, squared distance,
first minimum) over every closed-form branch; the search must pick the same
branch and return the same bits, raise the same errors, and agree with the
independent vectorised ``ik_batch`` and with FK.
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.kinematics import DHRobot, KinematicsError, UnreachablePoseError, builtin_robot, wrap_to_pi
from firmware_py.kinematics.nearest import _representatives, nearest_closed_form, select_nearest
from firmware_py.transforms import pose_error, pose_mm_deg
from kin_poses import shoulder_singular_q

ROBOT = builtin_robot("ninh2022")
LIMITS = ROBOT.limits
FK_TOL = 1e-9  # m and rad


def numpy_choice(candidates, q_ref, limits):
    """The vectorised definition: representatives, squared distance, first minimum (None if none fits)."""
    if len(candidates) == 0:
        return None
    reps, dist = _representatives(np.asarray(candidates, dtype=float), np.asarray(q_ref, dtype=float), limits)
    total = np.sum(dist * dist, axis=-1)
    k = int(np.argmin(total))
    return reps[k] if np.isfinite(total[k]) else None


def branches(robot, t, q_ref):
    """Every closed-form branch ik_nearest chooses from (free angles from q_ref), as joint values (n, 6)."""
    theta_ref = robot.dh_angles(q_ref)
    theta = robot._closed_form.solve_fast(robot.flange_pose(t).tolist(), theta_ref[0], theta_ref[3])
    return robot.joints_from_dh(np.array(theta).reshape(-1, 6))


def outcome(fn):
    """fn()'s value, or (message, joint, limit_rad) of the UnreachablePoseError it raises."""
    try:
        return fn()
    except UnreachablePoseError as exc:
        return str(exc), exc.joint, exc.limit_rad


def assert_brute_force(robot, t, q_ref):
    """ik_nearest and ik_nearest_scalar equal brute force over the branches (bits, or the same error)."""
    got = outcome(lambda: robot.ik_nearest(t, q_ref))
    got_scalar = outcome(lambda: robot.ik_nearest_scalar(np.asarray(t).tolist(), np.asarray(q_ref, dtype=float).tolist()))
    expected = numpy_choice(branches(robot, t, q_ref), q_ref, robot.limits)
    if expected is None:
        assert isinstance(got, tuple) and got == got_scalar
        assert got == outcome(lambda: select_nearest(branches(robot, t, q_ref), q_ref, robot.limits))
        return None
    assert isinstance(got, np.ndarray) and got.dtype == np.float64 and got.shape == (6,)
    assert got.tobytes() == expected.tobytes()
    assert type(got_scalar) is list and all(type(x) is float for x in got_scalar)
    assert np.array(got_scalar).tobytes() == expected.tobytes()
    return got


def assert_fk_exact(robot, q, t):
    pos, rot = pose_error(robot.fk(q)[None], np.asarray(t)[None])
    assert np.all(np.isfinite(q)) and pos.max() <= FK_TOL and rot.max() <= FK_TOL


def in_limit_configurations(robot, n, seed):
    lo, hi = np.maximum(robot.limits[:, 0], -np.pi), np.minimum(robot.limits[:, 1], np.pi)
    return np.random.default_rng(seed).uniform(lo, hi, (n, 6))


# ------------------------------------------------- the search on a stand-in tree
class TreeSolver:
    """Stand-in for ClosedFormSolver: the search only walks its tree of DH angles.

    Each level is a function of the angles above it (as in the real solver);
    ``None`` marks an unreachable level."""

    def __init__(self, shoulder, elbows, wrists, rests):
        self.shoulder, self.elbows, self.wrists, self.rests = shoulder, elbows, wrists, rests

    def target(self, rows):
        return None

    def shoulder_roots(self, target, ref1):
        return self.shoulder

    def elbow_roots(self, target, th1):
        return self.elbows[th1]

    def wrist_axes(self, target, th1, th2, th3):
        return (th1, th2, th3), None

    def wrist_roots(self, m, ref4):
        return self.wrists[m]

    def wrist_rest(self, m, n, th4):
        return self.rests[m + (th4,)]

    def all_branches(self):
        """DH angles of every branch in branch-index order (4·i1 + 2·i3 + i4)."""
        out = []
        for th1 in self.shoulder or ():
            for th2, th3 in self.elbows[th1] or ():
                for th4 in self.wrists[(th1, th2, th3)] or ():
                    out.append((th1, th2, th3, th4) + self.rests[(th1, th2, th3, th4)])
        return out


# few distinct values: many exact ties, values across ±π and outside ±π, some outside the limits
ANGLES = st.sampled_from([-3.5, -np.pi, -3.0, -1.0, -0.5, -0.25, 0.0, 0.25, 0.5, 1.0, 3.0, np.pi, 3.5, 6.5])


@st.composite
def trees(draw):
    def pair(element):  # a level's two roots, or None (unreachable) one time in six
        return None if draw(st.integers(0, 5)) == 0 else draw(st.tuples(element, element))

    shoulder = pair(ANGLES)
    elbows, wrists, rests = {}, {}, {}
    for th1 in shoulder or ():
        elbows.setdefault(th1, pair(st.tuples(ANGLES, ANGLES)))
        for th2, th3 in elbows[th1] or ():
            wrists.setdefault((th1, th2, th3), pair(ANGLES))
            for th4 in wrists[(th1, th2, th3)] or ():
                rests.setdefault((th1, th2, th3, th4), (draw(ANGLES), draw(ANGLES)))
    return TreeSolver(shoulder, elbows, wrists, rests)


@settings(max_examples=3000, deadline=None)
@given(trees(), st.lists(ANGLES, min_size=6, max_size=6), st.booleans())
def test_search_equals_brute_force_on_any_branch_tree(tree, q_ref, narrow):
    limits = LIMITS.copy()
    if narrow:  # many branches outside the limits
        limits[[0, 3]] = [[-1.2, 1.2], [-0.6, 0.6]]
    robot = DHRobot(ROBOT.a, ROBOT.alpha, ROBOT.d, ROBOT.theta_offset, ROBOT.joint_sign, limits)
    candidates = robot.joints_from_dh(np.array(tree.all_branches()).reshape(-1, 6))
    expected = numpy_choice(candidates, q_ref, limits)
    got = nearest_closed_form(tree, None, q_ref, robot._joint_maps)
    if expected is None:
        assert got is None
    else:
        assert np.array(got).tobytes() == expected.tobytes()


def test_equal_distances_take_the_lower_branch_index():
    # θ1 roots ±0.5 around q1 = 0 and elbows mirrored: every total ties; the first branch must win
    tree = TreeSolver((0.5, -0.5), {0.5: ((1.0, 0.2), (1.0, 0.2)), -0.5: ((1.0, 0.2), (1.0, 0.2))},
                      {(t1, 1.0, 0.2): (0.3, -0.3) for t1 in (0.5, -0.5)},
                      {(t1, 1.0, 0.2, t4): (0.1, 0.0) for t1 in (0.5, -0.5) for t4 in (0.3, -0.3)})
    q_ref = [0.0, np.pi / 2 - 1.0, 0.2, 0.0, 0.1, 0.0]
    assert nearest_closed_form(tree, None, q_ref, ROBOT._joint_maps)[:4] == [0.5, np.pi / 2 - 1.0, 0.2, 0.3]


def test_equal_total_found_later_still_takes_the_lower_branch_index():
    # θ1 root 1 (−0.25) is nearer in joint 1 and searched first; its best branch totals
    # 4·0.25² = 0.25, exactly root 0's 0.5²: root 0's subtree (lower index) must not be pruned
    robot = DHRobot(ROBOT.a, ROBOT.alpha, ROBOT.d, limits=LIMITS)  # q = θ: distances exact
    tree = TreeSolver((0.5, -0.25), {0.5: ((0.0, 0.0), (3.0, 3.0)), -0.25: ((0.25, 0.25), (3.0, 3.0))},
                      {(0.5, 0.0, 0.0): (0.0, 3.0), (-0.25, 0.25, 0.25): (0.25, 3.0),
                       (0.5, 3.0, 3.0): None, (-0.25, 3.0, 3.0): None},
                      {(0.5, 0.0, 0.0, 0.0): (0.0, 0.0), (0.5, 0.0, 0.0, 3.0): (0.0, 0.0),
                       (-0.25, 0.25, 0.25, 0.25): (0.0, 0.0), (-0.25, 0.25, 0.25, 3.0): (0.0, 0.0)})
    q_ref = [0.0] * 6
    got = nearest_closed_form(tree, None, q_ref, robot._joint_maps)
    assert got == [0.5, 0.0, 0.0, 0.0, 0.0, 0.0]
    expected = numpy_choice(robot.joints_from_dh(np.array(tree.all_branches())), q_ref, LIMITS)
    assert np.array(got).tobytes() == expected.tobytes()


def test_ties_take_the_first_candidate():
    q_ref = np.zeros(6)
    candidates = np.array([[0.1, 0, 0, 0, 0, 0], [-0.1, 0, 0, 0, 0, 0]])
    assert select_nearest(candidates, q_ref, LIMITS)[0] == 0.1


# ------------------------------------------------------------- the real arm
@settings(max_examples=1500, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["near", "far", "across_pi"]))
def test_random_poses_equal_brute_force_over_branches(seed, kind):
    rng = np.random.default_rng(seed)
    q = in_limit_configurations(ROBOT, 1, seed)[0]
    if kind == "near":
        q_ref = q + rng.normal(0.0, 0.05, 6)
    elif kind == "far":
        q_ref = rng.uniform(-3.5, 3.5, 6)
    else:  # a hair from the solution, across the ±π cut on every other joint
        q_ref = q + np.where(np.arange(6) % 2, 1e-6, 2 * np.pi - 1e-6)
    t = ROBOT.fk(q)
    got = assert_brute_force(ROBOT, t, q_ref)
    if got is not None:
        assert_fk_exact(ROBOT, got, t)


def test_agrees_with_vectorised_ik_batch_on_10000_reachable_poses():
    q = in_limit_configurations(ROBOT, 10_000, 40)
    rng = np.random.default_rng(41)
    q_ref = np.where(rng.random((10_000, 1)) < 0.5, q + rng.normal(0.0, 0.3, q.shape), rng.uniform(-3, 3, q.shape))
    poses = ROBOT.fk_batch(q)
    batch, valid = ROBOT.ik_batch(poses)  # independent numpy implementation of the closed form
    reps, dist = _representatives(batch, q_ref[:, None, :], LIMITS)
    total = np.where(valid, np.sum(dist * dist, axis=-1), np.inf)
    slot = np.argmin(total, axis=1)
    expected = reps[np.arange(10_000), slot]
    got = np.array([ROBOT.ik_nearest(t, r) for t, r in zip(poses, q_ref)])  # each pose has its own solution
    np.testing.assert_allclose(got, expected, rtol=0.0, atol=1e-12)
    pos, rot = pose_error(ROBOT.fk_batch(got), poses)
    assert pos.max() <= FK_TOL and rot.max() <= FK_TOL


@pytest.mark.parametrize("q5", [0.0, 1e-13, 1e-9, -1e-7, 2.3])
def test_wrist_singularity(q5):
    q = np.array([0.3, 2.3, 1.0, 0.7, q5, -0.4])
    t = ROBOT.fk(q)
    for q_ref in (q, q + [0.01, -0.02, 0.01, 0.9, 0.0, -0.5]):
        got = assert_brute_force(ROBOT, t, q_ref)
        assert_fk_exact(ROBOT, got, t)
        if q5 == 0.0:  # θ4 free: taken from the reference, θ4 + θ6 from the pose
            assert got[3] == q_ref[3]
            assert got[3] + got[5] == pytest.approx(q[3] + q[5], abs=1e-12)


def test_shoulder_singularity():
    q = shoulder_singular_q(ROBOT)
    t = ROBOT.fk(q)
    for q_ref in (q, q + [0.4, 0.01, -0.01, 0.02, 0.0, 0.01]):
        got = assert_brute_force(ROBOT, t, q_ref)
        assert_fk_exact(ROBOT, got, t)


def test_stretched_arm_on_the_reach_boundary():
    q = np.array([0.2, 2.5, -np.arctan2(ROBOT.d[3], ROBOT.a[2]), 0.3, 0.9, 0.1])
    t = ROBOT.fk(q)
    assert_fk_exact(ROBOT, assert_brute_force(ROBOT, t, q), t)


@pytest.mark.parametrize("joint, bounds", [(0, [-0.1, 0.1]), (2, [0.0, 0.3]), (4, [0.2, 0.5]), (5, [-0.05, 0.05])])
def test_joint_limits_as_brute_force(joint, bounds):
    limits = LIMITS.copy()
    limits[joint] = bounds
    robot = DHRobot(ROBOT.a, ROBOT.alpha, ROBOT.d, ROBOT.theta_offset, ROBOT.joint_sign, limits)
    rng = np.random.default_rng(50 + joint)
    reported = []
    for q in rng.uniform(-np.pi, np.pi, (300, 6)):
        q_ref = q + rng.normal(0.0, 0.5, 6)  # sometimes outside the limits itself
        if assert_brute_force(robot, robot.fk(q), q_ref) is None:
            with pytest.raises(UnreachablePoseError, match="every solution violates a joint limit") as info:
                robot.ik_nearest(robot.fk(q), q_ref)
            reported.append(info.value.joint)
            assert info.value.limit_rad in limits[info.value.joint]
            assert f"joint {info.value.joint + 1} = " in str(info.value)
    assert 0 < len(reported) < 300 and reported.count(joint) > len(reported) / 2


def test_joint_6_beyond_pi_follows_the_reference():
    for q6, turn in ((3.0, -1), (-3.0, 1), (1.0, -1), (-0.5, 1)):  # q6 + 2π·turn inside ±360°
        q = np.array([0.1, 2.4, 1.0, 0.2, 0.6, q6])
        q_ref = q + [0, 0, 0, 0, 0, 2 * np.pi * turn + 0.01]
        got = assert_brute_force(ROBOT, ROBOT.fk(q), q_ref)
        assert got[5] == pytest.approx(q6 + 2 * np.pi * turn, abs=1e-9)


def test_unreachable_pose_raises_out_of_reach():
    far = pose_mm_deg([2000.0, 0.0, 0.0], [180.0, 0.0, 0.0])
    for call in (lambda: ROBOT.ik_nearest(far, np.zeros(6)), lambda: ROBOT.ik_nearest_scalar(far.tolist(), [0.0] * 6)):
        with pytest.raises(UnreachablePoseError, match=r"^pose has no inverse-kinematics solution \(out of reach\)$") \
                as info:
            call()
        assert info.value.joint is None and info.value.limit_rad is None and info.value.pose_index is None
    assert_brute_force(ROBOT, far, np.zeros(6))


def test_with_a_tool():
    robot = ROBOT.with_tool(pose_mm_deg([10.0, -5.0, 80.0], [0.0, 30.0, 5.0]))
    rng = np.random.default_rng(60)
    for q in in_limit_configurations(robot, 300, 61):
        t = robot.fk(q)
        got = assert_brute_force(robot, t, q + rng.normal(0.0, 0.05, 6))
        assert_fk_exact(robot, got, t)


def test_paper_line_per_tick_equals_path_following():
    """The controller's use: one call per 1 ms tick from the previous setpoint, along the 380 mm line."""
    y_mm = -190.0 + 7.0 * np.arange(54_286) / 1000.0
    poses = pose_mm_deg(np.stack([np.full_like(y_mm, 400.0), y_mm, np.full_like(y_mm, -250.0)], axis=1),
                        np.broadcast_to([180.0, 0.0, 0.0], (len(y_mm), 3)))
    q = np.radians([-25.0, 140.0, 60.0, 0.0, 10.0, -25.0])
    ticks = np.empty((len(poses), 6))
    for k, t in enumerate(poses):
        q = ticks[k] = ROBOT.ik_nearest(t, q)
    batch, valid = ROBOT.ik_batch(poses)
    slot = int(np.argmin(np.abs(wrap_to_pi(batch[0] - ticks[0])).max(axis=-1)))
    assert valid[:, slot].all()  # one branch all along, equal to the vectorised closed form
    np.testing.assert_allclose(wrap_to_pi(ticks - batch[:, slot]), 0.0, rtol=0.0, atol=1e-12)
    # ik_nearest_path sums wrapped steps over 54,286 samples: equal to its rounding
    np.testing.assert_allclose(ticks, ROBOT.ik_nearest_path(poses, ticks[0]), rtol=0.0, atol=1e-9)


def test_input_checks_and_other_methods():
    with pytest.raises(KinematicsError, match="q_ref: need 6"):
        ROBOT.ik_nearest(np.eye(4), np.zeros(5))
    with pytest.raises(KinematicsError, match=r"pose: need one \(4, 4\)"):
        ROBOT.ik_nearest(np.eye(3), np.zeros(6))
    general = builtin_robot("manocha1994")
    q = np.array([0.3, -0.4, 1.2, 0.5, 0.9, -0.2])
    np.testing.assert_allclose(general.ik_nearest(general.fk(q), q), q, atol=1e-8)
    # Without the closed form the float entry point takes the general solver.
    by_rows = general.ik_nearest_scalar(general.fk(q).tolist(), q.tolist())
    assert type(by_rows) is list and len(by_rows) == 6
    np.testing.assert_allclose(by_rows, q, atol=1e-8)
