"""Branch selection: the in-limit IK solution nearest a reference joint vector.

Each joint may be moved by a multiple of 2π (limits can exceed ±π); the
representative nearest the reference inside the limits is used, and
candidates are ranked by Euclidean joint distance (rad). ``select_nearest``
chooses among given solutions (numpy); ``nearest_closed_form`` makes the same
choice while solving the closed form, in plain floats (the per-tick path).
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from firmware_py.kinematics.angles import TWO_PI, wrap_float, wrap_to_pi
from firmware_py.kinematics.errors import UnreachablePoseError

Array = NDArray[np.float64]
_INF = math.inf


def _representatives(candidates: Array, q_ref: Array, limits: Array) -> tuple[Array, Array]:
    """Per-joint representative nearest q_ref inside the limits, and its distance (inf if none).

    ``candidates`` (…, 6) → ((…, 6) joint values, (…, 6) |distance|). The
    nearest representative is q_ref + wrap(q − q_ref); if it is below (above)
    the range, the next one up (down) is the nearest that can be inside.
    """
    lo, hi = limits[:, 0], limits[:, 1]
    reps = q_ref + wrap_to_pi(candidates - q_ref)
    reps = np.where(reps < lo, reps + TWO_PI, np.where(reps > hi, reps - TWO_PI, reps))
    dist = np.where((reps >= lo) & (reps <= hi), np.abs(reps - q_ref), np.inf)
    return reps, dist


def in_limit_representatives(q: Array, limits: Array) -> tuple[Array, NDArray[np.bool_]]:
    """For solutions (n, 6): each joint moved by 2π multiples into the limits
    where possible (nearest the given value), and whether the whole row fits."""
    reps, dist = _representatives(q, q, limits)
    return reps, np.all(np.isfinite(dist), axis=-1)


def _limit_violation(candidates: Array, q_ref: Array, limits: Array) -> tuple[int, float, Array]:
    """(joint, violated bound, candidate) for the candidate nearest q_ref ignoring limits."""
    near = q_ref + wrap_to_pi(candidates - q_ref)
    best = near[np.argmin(np.sum((near - q_ref) ** 2, axis=-1))]
    over = np.maximum(limits[:, 0] - best, best - limits[:, 1])
    joint = int(np.argmax(over))
    bound = limits[joint, 0] if best[joint] < limits[joint, 0] else limits[joint, 1]
    return joint, float(bound), best


def select_nearest(candidates: Array, q_ref: Array, limits: Array, pose_index: int | None = None) -> Array:
    """The candidate (n, 6) inside ``limits`` nearest ``q_ref`` (first of equals), as (6,) rad."""
    if len(candidates):
        reps, dist = _representatives(np.asarray(candidates, dtype=float), np.asarray(q_ref, dtype=float), limits)
        total = np.sum(dist * dist, axis=-1)
        k = int(np.argmin(total))
        if np.isfinite(total[k]):
            return reps[k]
    raise unreachable_error(candidates, q_ref, limits, pose_index)


def unreachable_error(candidates: Array, q_ref: Array, limits: Array,
                      pose_index: int | None = None) -> UnreachablePoseError:
    """The error for IK solutions ``candidates`` (n, 6) of which none lies inside ``limits``:
    "out of reach" if n = 0, else the joint and bound violated by the one nearest ``q_ref``."""
    where = "" if pose_index is None else f"pose {pose_index}: "
    if len(candidates) == 0:
        return UnreachablePoseError(f"{where}pose has no inverse-kinematics solution (out of reach)",
                                    pose_index=pose_index)
    joint, bound, best = _limit_violation(np.asarray(candidates, dtype=float), np.asarray(q_ref, dtype=float),
                                          np.asarray(limits, dtype=float))
    return UnreachablePoseError(
        f"{where}every solution violates a joint limit; nearest needs joint {joint + 1} = "
        f"{np.degrees(best[joint]):.2f} deg, limit {np.degrees(bound):.2f} deg",
        pose_index=pose_index, joint=joint, limit_rad=bound,
    )


# ------------------------------------------------- closed form, plain floats
# The per-tick path: select_nearest over the closed-form branches, in plain
# floats with the same operations in the same order (joints_from_dh, then
# _representatives; squared distances summed joint by joint as numpy sums 6
# elements), so the choice and the values are bit-identical.
# tests/test_kin_nearest_scalar.py checks it.

def _dh_step(theta: float, joint: tuple, r: float, total: float) -> tuple[float, float] | None:
    """(representative, total + its squared distance to ``r``) for DH angle ``theta`` (rad)
    of a joint ``(theta_offset, joint_sign, lo, hi)``; None outside the limits.

    Joint value ``q = wrap(sign·(θ − offset))`` as DHRobot.joints_from_dh, then of
    q + 2πk the value nearest ``r`` inside [lo, hi] as :func:`_representatives`.
    (wrap_float(−0) is −0 where numpy gives +0; r + wrap(q − r) is the same for both.)
    """
    offset, sign, lo, hi = joint
    q = sign * (theta - offset)
    if not -math.pi < q <= math.pi:  # wrap_float's no-op case tested here: this runs ~10 times a tick
        q = wrap_float(q)
    y = q - r
    if not -math.pi < y <= math.pi:
        y = wrap_float(y)
    rep = r + y
    if rep < lo:
        rep += TWO_PI
    elif rep > hi:
        rep -= TWO_PI
    if not lo <= rep <= hi:
        return None
    dist = abs(rep - r)
    return rep, total + dist * dist


def _roots_children(roots: tuple[float, float], joint: tuple, r: float, total: float, index: int,
                    stride: int) -> tuple[tuple, ...]:
    """The in-limit children (total, branch index, θ, q) of the two roots of a one-joint
    level, nearest first; root 1 has branch index ``index + stride``."""
    a = _dh_step(roots[0], joint, r, total)
    b = _dh_step(roots[1], joint, r, total)
    return _nearest_first(a and (a[1], index, roots[0], a[0]), b and (b[1], index + stride, roots[1], b[0]))


def _elbow_child(angles: tuple[float, float], joints: tuple, q_ref: tuple, total: float,
                 index: int) -> tuple | None:
    """(total, branch index, θ2, θ3, q2, q3) of one elbow branch, or None outside the limits."""
    step2 = _dh_step(angles[0], joints[0], q_ref[0], total)
    step3 = step2 and _dh_step(angles[1], joints[1], q_ref[1], step2[1])
    return None if step3 is None else (step3[1], index, angles[0], angles[1], step2[0], step3[0])


def _nearest_first(a: tuple | None, b: tuple | None) -> tuple[tuple, ...]:
    """Children a, b (total, branch index, …) that exist, smaller total first; b's index is
    the larger, so on equal totals a stays first."""
    if a is None:
        return () if b is None else (b,)
    if b is None:
        return (a,)
    return (b, a) if b[0] < a[0] else (a, b)


def nearest_closed_form(solver, rows, q_ref: list[float], joints: list[tuple]) -> list[float] | None:
    """The in-limit closed-form solution of a flange pose nearest ``q_ref`` (6 floats, rad),
    as 6 floats (rad), or None if no branch lies inside the limits.

    ``solver`` is a :class:`ClosedFormSolver`, ``rows`` the flange pose's rows
    (:meth:`ClosedFormSolver.target`), ``joints`` (theta_offset, joint_sign, lo, hi)
    per joint. The result equals :func:`select_nearest` over all branches of
    ``solver.solve_fast`` (as joint values) bit for bit, without computing the
    branches that cannot win: subtrees (a θ1 root, an elbow, a θ4 root) are
    visited nearest first and skipped once the squared distance of their first
    joints exceeds the best total (partial sums of non-negative terms only
    grow); equal totals go to the lower branch index 4·i1 + 2·i3 + i4, as the
    first of equals there.
    """
    j1, j4, j5, j6 = joints[0], joints[3], joints[4], joints[5]
    r1, r4, r5, r6 = q_ref[0], q_ref[3], q_ref[4], q_ref[5]
    elbow_joints, elbow_ref = (joints[1], joints[2]), (q_ref[1], q_ref[2])
    target = solver.target(rows)
    roots1 = solver.shoulder_roots(target, j1[0] + j1[1] * r1)
    if roots1 is None:
        return None
    best_total, best_index, best = _INF, 8, None
    for total1, index1, th1, q1 in _roots_children(roots1, j1, r1, 0.0, 0, 4):
        if total1 > best_total:
            break
        elbows = solver.elbow_roots(target, th1)
        if elbows is None:
            continue
        for total3, index3, th2, th3, q2, q3 in _nearest_first(
                _elbow_child(elbows[0], elbow_joints, elbow_ref, total1, index1),
                _elbow_child(elbows[1], elbow_joints, elbow_ref, total1, index1 + 2)):
            if total3 > best_total:
                break
            m, n = solver.wrist_axes(target, th1, th2, th3)
            roots4 = solver.wrist_roots(m, j4[0] + j4[1] * r4)
            if roots4 is None:
                continue
            for total4, index, th4, q4 in _roots_children(roots4, j4, r4, total3, index3, 1):
                if total4 > best_total:
                    break
                th5, th6 = solver.wrist_rest(m, n, th4)
                step5 = _dh_step(th5, j5, r5, total4)
                step6 = step5 and _dh_step(th6, j6, r6, step5[1])
                if step6 is not None and (step6[1] < best_total or (step6[1] == best_total and index < best_index)):
                    best_total, best_index, best = step6[1], index, [q1, q2, q3, q4, step5[0], step6[0]]
    return best


def follow_branch(candidates: Array, valid: NDArray[np.bool_], q_start: Array, limits: Array) -> Array:
    """Greedy branch following along a path.

    ``candidates`` (N, K, 6), ``valid`` (N, K). Sample k takes the in-limit
    candidate nearest the choice at k − 1 (k = 0: nearest ``q_start``).
    The branch slot index is kept while it stays nearest (the fast,
    vectorised case); the greedy scan runs only from the first sample where
    it does not.
    """
    n = candidates.shape[0]
    out = np.empty((n, 6))
    q_prev = q_start
    k = 0
    while k < n:
        out[k] = select_nearest(candidates[k][valid[k]], q_prev, limits, pose_index=k)
        # try to extend with the same slot: find the slot equal to the choice
        slot_dist = np.max(np.abs(wrap_to_pi(candidates[k] - out[k])), axis=-1)
        slot = int(np.argmin(np.where(valid[k], slot_dist, np.inf)))
        end = _same_slot_run(candidates, valid, k, slot, limits, out[k])
        if end > k + 1:
            seq = candidates[k + 1 : end, slot]
            steps = wrap_to_pi(np.diff(np.vstack([candidates[k, slot], seq]), axis=0))
            out[k + 1 : end] = out[k] + np.cumsum(steps, axis=0)
        q_prev = out[end - 1]
        k = end
    return out


def _same_slot_run(candidates: Array, valid: NDArray[np.bool_], k: int, slot: int, limits: Array,
                   q_k: Array) -> int:
    """End index (exclusive) of the run from k where slot stays valid, nearest and in limits."""
    n = candidates.shape[0]
    if k + 1 >= n:
        return k + 1
    prev = candidates[k:-1, slot]
    steps = wrap_to_pi(candidates[k + 1 :] - prev[:, None])  # (M, K, 6)
    dist = np.where(valid[k + 1 :], np.sum(steps**2, axis=-1), np.inf)
    own = dist[:, slot]
    others = np.where(np.arange(candidates.shape[1]) == slot, np.inf, dist)
    unrolled = q_k + np.cumsum(steps[:, slot], axis=0)
    inside = np.all((unrolled >= limits[:, 0]) & (unrolled <= limits[:, 1]), axis=-1)
    good = np.isfinite(own) & (own < np.min(others, axis=-1)) & inside
    bad = np.flatnonzero(~good)
    return n if len(bad) == 0 else k + 1 + int(bad[0])
