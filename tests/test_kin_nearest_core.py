"""The C core of the per-tick IK (``_nearest_core``) against the Python reference, bit for bit.

The reference is ``nearest.nearest_closed_form`` (the pure-Python search over
``ClosedFormSolver``'s stages), itself checked against brute force in
test_kin_nearest_scalar.py. The C core must return the same 6 floats (same
bytes, signed zeros included), None in the same cases and raise the same
exception where the reference's ``round()`` does (NaN, infinite angles).
"""
from __future__ import annotations

import math
import struct
import sys
from functools import partial
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from implementations import c_extension
from kin_poses import shoulder_singular_q
from test_kin_nearest_scalar import LIMITS, ROBOT, assert_fk_exact, in_limit_configurations, outcome

from firmware_py.kinematics import DHRobot, UnreachablePoseError, builtin_robot, closed_form, dh, wrap_to_pi
from firmware_py.kinematics.angles import HALF_INV_PI
from firmware_py.kinematics.nearest import nearest_closed_form
from firmware_py.transforms import pose_mm_deg

if sys.implementation.name != "cpython":
    pytest.skip("the C core uses CPython's C API (setup.py builds it on CPython only)", allow_module_level=True)
_nearest_core = c_extension("firmware_py.kinematics._nearest_core")    # skips where WELDEMU_NO_C turns it off

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TOOLED = ROBOT.with_tool(pose_mm_deg([10.0, -5.0, 80.0], [0.0, 30.0, 5.0]))
# every offset and twist the closed form allows, non-trivial (test_kin_closed_form's second arm), with limits
OTHER_ARM = DHRobot(a=[0.15, 0.4, 0.05, 0, 0, 0.02], alpha=[np.pi / 2, 0, 1.1, 0.7, -2.0, 0.3],
                    d=[0.3, 0.05, -0.04, 0.35, 0, 0.1], theta_offset=[0.3, -1.2, 2.0, 0.1, -0.5, 3.0],
                    joint_sign=[1, -1, -1, 1, -1, 1], limits=np.radians([[-160, 150], [-90, 200], [-170, 170],
                                                                         [-300, 300], [-120, 125], [-400, 400]]))


def reference(robot: DHRobot, rows, q_ref):
    """The Python reference's outcome: its list or None, or (exception type, message)."""
    try:
        return nearest_closed_form(robot._closed_form, rows, q_ref, robot._joint_maps)
    except (ValueError, OverflowError) as exc:
        return type(exc), str(exc)


def c_core(robot: DHRobot, rows, q_ref):
    """The C core's outcome, in the form of :func:`reference`."""
    try:
        return _nearest_core.NearestCore(robot._closed_form, robot._joint_maps).nearest(rows, q_ref)
    except (ValueError, OverflowError) as exc:
        return type(exc), str(exc)


def assert_same(robot: DHRobot, rows, q_ref):
    """C core and reference agree exactly; returns the reference's outcome."""
    expected, got = reference(robot, rows, q_ref), c_core(robot, rows, q_ref)
    if isinstance(expected, list):
        assert type(got) is list and len(got) == 6 and all(type(x) is float for x in got)
        assert struct.pack("<6d", *got) == struct.pack("<6d", *expected), (got, expected)
    else:
        assert got == expected
    return expected


def assert_same_pose(robot: DHRobot, q_pose, q_ref):
    """assert_same on the flange pose of FK(q_pose); returns (outcome, TCP pose)."""
    t = robot.fk(np.asarray(q_pose, dtype=float))
    return assert_same(robot, robot.flange_pose(t).tolist(), np.asarray(q_ref, dtype=float).tolist()), t


# ------------------------------------------------------------ building blocks
def test_constants_equal_the_python_ones():
    assert _nearest_core.SINGULAR_RADIUS == closed_form.SINGULAR_RADIUS
    assert _nearest_core.REACH_SLACK == closed_form.REACH_SLACK


# ------------------------------------------------------------- reachable poses
@settings(max_examples=3000, deadline=None)
@given(st.lists(st.floats(-np.pi, np.pi), min_size=6, max_size=6),
       st.lists(st.floats(-0.2, 0.2), min_size=6, max_size=6),
       st.lists(st.floats(-7.0, 7.0), min_size=6, max_size=6),
       st.sampled_from(["near", "far", "across_pi"]), st.sampled_from(["ninh2022", "tooled", "other arm"]))
def test_fk_poses_equal_the_reference(q, noise, far, kind, arm):
    robot = {"ninh2022": ROBOT, "tooled": TOOLED, "other arm": OTHER_ARM}[arm]
    q = np.array(q)
    q_ref = {"near": q + noise, "far": np.array(far),
             "across_pi": q + np.where(np.arange(6) % 2, 1e-6, 2 * np.pi - 1e-6)}
    expected, t = assert_same_pose(robot, q, q_ref[kind])
    if isinstance(expected, list):
        assert_fk_exact(robot, np.array(expected), t)


def test_near_ties_between_branches_equal_the_reference():
    # q_ref midway between two branches: the totals of both nearly (sometimes exactly) equal
    rng = np.random.default_rng(72)
    compared = 0
    for q in in_limit_configurations(ROBOT, 2000, 73):
        t = ROBOT.fk(q)
        sols = ROBOT.ik(t)
        if len(sols) < 2:
            continue
        i, j = rng.choice(len(sols), 2, replace=False)
        assert_same_pose(ROBOT, q, (sols[i] + sols[j]) / 2)
        compared += 1
    assert compared > 1000


def test_every_branch_wins_somewhere():
    """The pruned search order: each of the 8 branches is the answer for some q_ref, in both implementations."""
    rng = np.random.default_rng(74)
    winners = set()
    for q in in_limit_configurations(ROBOT, 3000, 75):
        expected, t = assert_same_pose(ROBOT, q, rng.uniform(-3.5, 3.5, 6))
        if isinstance(expected, list):
            q_branches, valid = ROBOT.ik_batch(t[None])
            distance = np.abs(wrap_to_pi(q_branches[0] - expected)).max(axis=1)
            winners.add(int(np.argmin(np.where(valid[0], distance, np.inf))))
    assert winners == set(range(8))


# ----------------------------------------------------------------- singularities
def test_shoulder_singularity():
    q = shoulder_singular_q(ROBOT)
    rows = ROBOT.fk(q).tolist()
    solver = ROBOT._closed_form
    assert solver.shoulder_roots(solver.target(rows), 0.123) == (0.123, 0.123)  # θ1 free: this case is exercised
    for dq1 in (0.0, 0.4, -2.0, 2.5):
        q_ref = q + [dq1, 0.01, -0.01, 0.02, 0.0, 0.01]
        expected, t = assert_same_pose(ROBOT, q, q_ref)
        assert_fk_exact(ROBOT, np.array(expected), t)
        assert expected[0] == pytest.approx(q_ref[0], abs=1e-12)  # θ1 taken from the reference
    assert assert_same_pose(ROBOT, q, q + [3.0, 0, 0, 0, 0, 0])[0] is None  # q1 = 3 rad is beyond the limit
    lo, hi = LIMITS[0]
    for q1 in (lo, hi, np.nextafter(lo, -9.0), np.nextafter(hi, 9.0)):  # exactly on / a hair beyond a bound
        expected, _ = assert_same_pose(ROBOT, q, np.where(np.arange(6) == 0, q1, q))
        assert expected is None if abs(q1) > hi else expected[0] == q1


@pytest.mark.parametrize("q5", [0.0, -0.0, 1e-13, 1e-12, 1e-9, -1e-7, np.pi, -np.pi])
def test_wrist_singularity(q5):
    for q in in_limit_configurations(ROBOT, 50, 76):
        q[4] = q5
        for q_ref in (q, q + [0.01, -0.02, 0.01, 0.9, 0.0, -0.5], np.zeros(6)):
            expected, t = assert_same_pose(ROBOT, q, q_ref)
            if isinstance(expected, list):
                assert_fk_exact(ROBOT, np.array(expected), t)


def test_exact_wrist_singularity_is_the_free_angle_case():
    q = np.array([0.3, 2.3, 1.0, 0.7, 0.0, -0.4])
    rows = ROBOT.fk(q).tolist()
    solver = ROBOT._closed_form
    target = solver.target(rows)
    th1 = solver.shoulder_roots(target, 0.0)[0]
    th2, th3 = solver.elbow_roots(target, th1)[0]
    m, _ = solver.wrist_axes(target, th1, th2, th3)
    assert solver.wrist_roots(m, 0.25) == (0.25, 0.25)  # θ4 free for at least one branch
    expected, _ = assert_same_pose(ROBOT, q, q + [0.0, 0.0, 0.0, 0.9, 0.0, 0.0])
    assert expected[3] == q[3] + 0.9
    for q4 in (*LIMITS[3], *np.nextafter(LIMITS[3], [-9.0, 9.0]), np.pi, -np.pi, np.nextafter(np.pi, 9.0)):
        assert_same_pose(ROBOT, q, np.where(np.arange(6) == 3, q4, q))  # θ4 = q_ref[3], beyond ±π


# ------------------------------------------------------------ angle wrapping
def half_turn_angles(n: int, seed: int) -> np.ndarray:
    """Angles x (rad) with x / 2π exactly k + ½ in floats: round() (half to even) and C's
    round() (half away from zero) wrap about half of them differently."""
    k = np.random.default_rng(seed).integers(-10**7, 10**7, n).astype(float)
    x = (k + 0.5) / HALF_INV_PI
    steps = [x]
    for direction in (np.inf, -np.inf):
        y = x
        for _ in range(3):
            y = np.nextafter(y, direction)
            steps.append(y)
    x = np.concatenate(steps)
    v = x * HALF_INV_PI
    return x[v == np.floor(v) + 0.5]


def test_wrapping_at_exact_half_turns():
    # joints turning ±1e8 rad: far references still give in-limit results, so every bit of the wrap shows
    robot = DHRobot(ROBOT.a, ROBOT.alpha, ROBOT.d, ROBOT.theta_offset, ROBOT.joint_sign, np.tile([-1e8, 1e8], (6, 1)))
    half = half_turn_angles(3000, 97)
    assert len(half) > 3000
    # shoulder singularity: θ1 = q_ref[0] (offset 0, sign 1), wrapped as is
    q = shoulder_singular_q(robot)
    for x in half[:1500]:
        assert_same_pose(robot, q, np.where(np.arange(6) == 0, x, q))
    # elsewhere: q_ref = solution − x, so that q − q_ref is (about) x on every joint
    rng = np.random.default_rng(98)
    exact = 0
    for q in in_limit_configurations(ROBOT, 500, 99):
        xs = rng.choice(half, 6)
        expected, _ = assert_same_pose(robot, q, q)
        q_ref = np.array(expected) - xs
        exact += int(np.sum((np.array(expected) - q_ref) == xs))
        assert isinstance(assert_same_pose(robot, q, q_ref)[0], list)
    assert exact > 1000


# ---------------------------------------------------------------------- limits
@pytest.mark.parametrize("joint", range(6))
def test_joint_values_on_the_limits(joint):
    lo, hi = LIMITS[joint]
    rng = np.random.default_rng(77 + joint)
    for bound in (lo, hi, np.nextafter(lo, 0.0), np.nextafter(hi, 0.0), np.nextafter(lo, -9.0), np.nextafter(hi, 9.0)):
        for q in in_limit_configurations(ROBOT, 30, 80 + joint):
            q[joint] = bound
            for q_ref in (q, q + rng.normal(0.0, 0.3, 6)):  # q_ref = q: the representative lands on the bound
                assert_same_pose(ROBOT, q, q_ref)


@pytest.mark.parametrize("joint, bounds", [(0, [-0.1, 0.1]), (2, [0.0, 0.3]), (3, [-0.6, 0.6]), (4, [0.2, 0.5]),
                                           (5, [-0.05, 0.05])])
def test_narrow_limits_prune_and_reject_as_the_reference(joint, bounds):
    limits = LIMITS.copy()
    limits[joint] = bounds
    robot = DHRobot(ROBOT.a, ROBOT.alpha, ROBOT.d, ROBOT.theta_offset, ROBOT.joint_sign, limits)
    rng = np.random.default_rng(90 + joint)
    outcomes = [assert_same_pose(robot, q, q + rng.normal(0.0, 0.5, 6))[0]
                for q in rng.uniform(-np.pi, np.pi, (400, 6))]
    nones = sum(x is None for x in outcomes)
    assert 0 < nones < len(outcomes)


def test_unreachable_poses_give_none_in_both():
    for pos_mm in ([2000.0, 0.0, 0.0], [0.0, 0.0, 1500.0], [700.0, 700.0, 0.0]):
        rows = pose_mm_deg(pos_mm, [180.0, 0.0, 0.0]).tolist()
        assert reference(ROBOT, rows, [0.0] * 6) is None
        assert c_core(ROBOT, rows, [0.0] * 6) is None


# -------------------------------------------------------------- odd inputs
@settings(max_examples=3000, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([1e-6, 0.1, 0.3, 1.0, 10.0]))
def test_random_rows_not_a_rotation(seed, scale):
    rng = np.random.default_rng(seed)
    rows = (rng.normal(size=(3, 4)) * [1.0, 1.0, 1.0, scale]).tolist()
    assert_same(ROBOT, rows, rng.uniform(-3.5, 3.5, 6).tolist())
    assert_same(OTHER_ARM, rows + [[0.0, 0.0, 0.0, 1.0]], rng.uniform(-3.5, 3.5, 6).tolist())


SPECIALS = [math.nan, math.inf, -math.inf, 0.0, -0.0, 1e300, -1e300, 5e-324]


@settings(max_examples=3000, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(SPECIALS), st.integers(0, 17), st.booleans())
def test_nan_and_infinite_inputs(seed, special, where, also_q_ref):
    """Same result, both None, or the same exception (round() of a NaN / an infinity)."""
    rng = np.random.default_rng(seed)
    q = in_limit_configurations(ROBOT, 1, seed)[0]
    rows = ROBOT.fk(q)[:3]
    q_ref = q + rng.normal(0.0, 0.1, 6)
    if where < 12:
        rows[where // 4, where % 4] = special
    else:
        q_ref[where - 12] = special
    if also_q_ref:
        q_ref[rng.integers(6)] = rng.choice(SPECIALS)
    assert_same(ROBOT, rows.tolist(), q_ref.tolist())


def test_nan_reaching_a_joint_raises_round_s_error():
    rows = ROBOT.fk(np.full(6, 0.5)).tolist()
    rows[0][3] = math.nan
    expected = reference(ROBOT, rows, [0.5] * 6)
    assert expected == (ValueError, "cannot convert float NaN to integer")  # not a crash, not None
    assert c_core(ROBOT, rows, [0.5] * 6) == expected
    assert reference(ROBOT, ROBOT.fk(np.full(6, 0.5)).tolist(), [0.5, math.inf, 0, 0, 0, 0])[0] is OverflowError
    assert c_core(ROBOT, ROBOT.fk(np.full(6, 0.5)).tolist(), [0.5, math.inf, 0, 0, 0, 0])[0] is OverflowError


def test_ints_and_tuples_are_accepted_as_numbers():
    # torch along −x0 at the base origin, written with ints (the reference then computes with ints too)
    rows = [[0, 0, -1, 0], [0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 1]]
    for q_ref in ([0, 0, 0, 0, 0, 0], [1, 2, 0, -1, 1, 3]):
        expected = assert_same(ROBOT, rows, q_ref)
        assert isinstance(expected, list)
        assert c_core(ROBOT, tuple(map(tuple, rows)), tuple(map(float, q_ref))) == expected


@pytest.mark.parametrize("rows, q_ref, error", [
    ([[1.0, 0.0, 0.0, 0.0]] * 2, [0.0] * 6, ValueError),           # 2 rows
    ([[1.0, 0.0, 0.0]] * 4, [0.0] * 6, ValueError),                # rows of 3
    (np.eye(4).tolist(), [0.0] * 5, ValueError),                   # q_ref of 5
    (np.eye(4).tolist(), None, TypeError),
    (5.0, [0.0] * 6, TypeError),
    ([[1.0, 0.0, "x", 0.0]] * 4, [0.0] * 6, TypeError),
])
def test_bad_arguments_raise_instead_of_crashing(rows, q_ref, error):
    with pytest.raises(error):
        _nearest_core.NearestCore(ROBOT._closed_form, ROBOT._joint_maps).nearest(rows, q_ref)


def test_bad_construction_and_call_raise():
    with pytest.raises(TypeError):
        _nearest_core.NearestCore(ROBOT._closed_form, ROBOT._joint_maps).nearest(np.eye(4).tolist())
    with pytest.raises(ValueError, match="joints"):
        _nearest_core.NearestCore(ROBOT._closed_form, ROBOT._joint_maps[:5])
    with pytest.raises(AttributeError):
        _nearest_core.NearestCore(object(), ROBOT._joint_maps)


# ------------------------------------------------------------------ the wiring
def test_robots_use_the_c_core_and_fall_back_to_python(monkeypatch):
    with_core = builtin_robot("ninh2022")
    assert isinstance(with_core._nearest_search.__self__, _nearest_core.NearestCore)
    monkeypatch.setattr(dh, "_nearest_core", None)  # as if the extension were not built
    python_only = builtin_robot("ninh2022")
    assert not hasattr(python_only._nearest_search, "__self__")
    rng = np.random.default_rng(95)
    for q in in_limit_configurations(ROBOT, 300, 96):
        rows, q_ref = ROBOT.fk(q).tolist(), (q + rng.normal(0.0, 0.5, 6)).tolist()
        with_c = outcome(partial(with_core.ik_nearest_scalar, rows, q_ref))
        without = outcome(partial(python_only.ik_nearest_scalar, rows, q_ref))
        if isinstance(without, list):
            assert struct.pack("<6d", *with_c) == struct.pack("<6d", *without)
        else:
            assert with_c == without  # the same UnreachablePoseError message, joint and bound


def test_unreachable_error_unchanged():
    with pytest.raises(UnreachablePoseError, match=r"^pose has no inverse-kinematics solution \(out of reach\)$"):
        ROBOT.ik_nearest_scalar(pose_mm_deg([2000.0, 0.0, 0.0], [180.0, 0.0, 0.0]).tolist(), [0.0] * 6)


# -------------------------------------------------------- the example programs
@pytest.mark.parametrize("name", ["weave_sine.toml", "line_380mm.toml"])
def test_example_program_per_tick_equals_the_reference(name):
    """The controller's use: one call per tick from the previous setpoint, along the pre-flight dry run."""
    from firmware_py.job import plan_passes
    from firmware_py.preflight import dry_run, home_position
    from firmware_py.program import load_program

    program = load_program(EXAMPLES / name)
    robot = program.robot.build()
    job = plan_passes(program)[0]
    poses, _ = dry_run(program, job)
    q_start = home_position(program, robot)
    path = robot.ik_nearest_path(poses, q_start)
    q = path[0].tolist()
    solver, joints = robot._closed_form, robot._joint_maps
    ticks = []
    for t in poses:
        rows = robot.flange_pose(t).tolist()
        expected = nearest_closed_form(solver, rows, q, joints)
        q = robot.ik_nearest_scalar(t.tolist(), q)
        assert struct.pack("<6d", *q) == struct.pack("<6d", *expected)
        ticks.append(q)
    np.testing.assert_allclose(ticks, path, rtol=0.0, atol=1e-9)  # the same branch as the batched path
