"""Closed-form IK for spherical-wrist arms with the paper arm's offsets.

Applies to arms with a4 = a5 = d5 = 0 (axes 4, 5, 6 meet at the wrist
centre), α2 = 0 (joints 2 and 3 parallel) and sin α1 ≠ 0; offsets a1, a2,
a3, d1, d2, d3, d4, d6, a6 and any α1, α3, α4, α5, α6 are allowed (the
ninh2022 arm: a1, a3, d4, d6 non-zero). Works on DH angles θ and on the
*flange* pose (the caller removes the tool).

Steps (all exact, no iteration):
1. Wrist centre ``w = o6 − a6·x6 − d6·z5`` with ``z5 = R06·[0, sin α6, cos α6]``.
2. θ1 from the height of w above the joint-2/3 plane in frame 1,
   ``A cos θ1 + B sin θ1 = C`` (two roots).
3. θ3, θ2 from the planar two-link (a2, ρ3 = |(a3, −sin α3·d4)|) in frame 1.
4. θ4 from the third column m of ``M = R03ᵀ·R06·Rx(−α6) = Rz θ4·Rx α4·Rz θ5·Rx α5·Rz θ6``
   (the same trig equation form), then θ5 and θ6 by atan2.
Up to 2·2·2 = 8 solutions. At the shoulder singularity (w on axis 1) and
the wrist singularity (axis 6 on axis 4) the free angle is taken from the
reference DH angles, so the result stays finite and exact.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

SINGULAR_RADIUS = 1e-12  # |(A, B)| of a trig equation below this: free angle
REACH_SLACK = 1e-9  # |cos| up to 1 + this is clipped (pose on the boundary)


def _solve_trig(a: Array, b: Array, c: Array, ref: Array) -> tuple[Array, Array, Array]:
    """Roots of ``a cos x + b sin x = c``: (x_plus, x_minus, ok), batched.

    Where (a, b) vanishes the angle is free and ``ref`` is returned for both.
    """
    r = np.hypot(a, b)
    singular = r < SINGULAR_RADIUS
    ratio = np.divide(c, r, out=np.zeros_like(r), where=~singular)
    ok = np.where(singular, np.abs(c) < SINGULAR_RADIUS, np.abs(ratio) <= 1.0 + REACH_SLACK)
    phi = np.arctan2(b, a)
    delta = np.arccos(np.clip(ratio, -1.0, 1.0))
    return np.where(singular, ref, phi + delta), np.where(singular, ref, phi - delta), ok


def _clip_unit(x: float) -> float:
    """``max(-1.0, min(1.0, x))`` (NaN gives 1.0 as there), without the slow builtin calls."""
    x = x if x < 1.0 else 1.0
    return x if x > -1.0 else -1.0


def _solve_trig_scalar(a: float, b: float, c: float, ref: float) -> tuple[float, float] | None:
    """:func:`_solve_trig` for one equation: (x_plus, x_minus), or None without a root."""
    r = math.hypot(a, b)
    if r < SINGULAR_RADIUS:
        return (ref, ref) if abs(c) < SINGULAR_RADIUS else None
    ratio = c / r
    if abs(ratio) > 1.0 + REACH_SLACK:
        return None
    phi = math.atan2(b, a)
    delta = math.acos(_clip_unit(ratio))
    return phi + delta, phi - delta


class ClosedFormSolver:
    """Closed-form IK of one arm (precomputed constants), scalar and batched."""

    def __init__(self, robot) -> None:
        a, d, al = robot.a, robot.d, robot.alpha
        self.a1, self.a2, self.a6 = float(a[0]), float(a[1]), float(a[5])
        self.d1, self.d6 = float(d[0]), float(d[5])
        self.ca = [math.cos(x) for x in al]
        self.sa = [math.sin(x) for x in al]
        # height of the wrist centre above the joint-2/3 plane, in frame 1
        self.h = float(d[1] + d[2] + self.ca[2] * d[3])
        # elbow link in the joint-3 plane: (a3, −sin α3·d4) = ρ3·(cos φ3, sin φ3)
        bx, by = float(a[2]), float(-self.sa[2] * d[3])
        self.rho3, self.phi3 = math.hypot(bx, by), math.atan2(by, bx)
        # law of cosines at the elbow: cos(θ3 + φ3) = (|w|² − a2² − ρ3²) / (2·a2·ρ3)
        self.a2_sq, self.rho3_sq, self.two_a2_rho3 = self.a2**2, self.rho3**2, 2.0 * self.a2 * self.rho3
        self.sign5 = 1.0 if self.sa[4] > 0 else -1.0
        self.twists03 = tuple(zip(self.ca[:3], self.sa[:3]))  # (cos α_i, sin α_i) of joints 1–3

    # ---------------------------------------------------------------- batched
    def solve_batch(self, t_flange: Array, theta_ref: Array | None = None) -> tuple[Array, NDArray[np.bool_]]:
        """DH angles of all 8 branches for flange poses (N, 4, 4).

        Returns ((N, 8, 6) θ, (N, 8) valid). Branch index = 4·i1 + 2·i3 + i4
        (shoulder, elbow, wrist choice), stable along a path away from
        singularities.
        """
        t = np.asarray(t_flange, dtype=float)
        n = t.shape[0]
        ref = np.zeros((n, 6)) if theta_ref is None else np.broadcast_to(theta_ref, (n, 6))  # DH angles
        ca, sa = self.ca, self.sa
        rot = t[:, :3, :3]
        z5 = rot[:, :, 1] * sa[5] + rot[:, :, 2] * ca[5]
        w = t[:, :3, 3] - self.a6 * rot[:, :, 0] - self.d6 * z5
        px, py, pz = w[:, 0], w[:, 1], w[:, 2]

        # θ1: (N, 2)
        t1p, t1m, ok1 = _solve_trig(-sa[0] * py, sa[0] * px, self.h - ca[0] * (pz - self.d1), ref[:, 0])
        th1 = np.stack([t1p, t1m], axis=1)
        c1, s1 = np.cos(th1), np.sin(th1)
        # wrist centre in frame 1 (joint-2/3 plane coordinates u, v)
        u = c1 * px[:, None] + s1 * py[:, None] - self.a1
        v = ca[0] * (c1 * py[:, None] - s1 * px[:, None]) + sa[0] * (pz - self.d1)[:, None]

        # θ3, θ2: (N, 2, 2)
        cos_e = (u * u + v * v - self.a2**2 - self.rho3**2) / (2.0 * self.a2 * self.rho3)
        ok3 = np.abs(cos_e) <= 1.0 + REACH_SLACK
        elbow = np.arccos(np.clip(cos_e, -1.0, 1.0))
        e = np.stack([elbow, -elbow], axis=2)  # θ3 + φ3
        th3 = e - self.phi3
        th2 = np.arctan2(v, u)[:, :, None] - np.arctan2(self.rho3 * np.sin(e), self.a2 + self.rho3 * np.cos(e))

        # wrist: columns 2 (m) and 0 (n) of M = R03ᵀ · R06 · Rx(−α6)
        cs = [(c1[:, :, None], s1[:, :, None]), (np.cos(th2), np.sin(th2)), (np.cos(th3), np.sin(th3))]
        mx, my, mz = self._r03t_apply_batch(cs, z5)  # R06·Rx(−α6)·e_z = z5
        n0x, n0y, n0z = self._r03t_apply_batch(cs, rot[:, :, 0])
        t4p, t4m, ok4 = _solve_trig(-sa[3] * my, sa[3] * mx, ca[4] - ca[3] * mz, ref[:, 3, None, None])
        th4 = np.stack([t4p, t4m], axis=3)  # (N, 2, 2, 2)
        c4, s4 = np.cos(th4), np.sin(th4)
        mx4, my4, mz4 = mx[..., None], my[..., None], mz[..., None]
        wx = c4 * mx4 + s4 * my4
        wy = ca[3] * (-s4 * mx4 + c4 * my4) + sa[3] * mz4
        th5 = np.arctan2(self.sign5 * wx, -self.sign5 * wy)
        # θ6: n4 = Rx(−α5)·Rz(−θ5)·Rx(−α4)·Rz(−θ4)·(first column of M)
        n0x, n0y, n0z = n0x[..., None], n0y[..., None], n0z[..., None]
        n1x, n1y = c4 * n0x + s4 * n0y, -s4 * n0x + c4 * n0y
        n2y, n2z = ca[3] * n1y + sa[3] * n0z, -sa[3] * n1y + ca[3] * n0z
        c5, s5 = np.cos(th5), np.sin(th5)
        n3x, n3y = c5 * n1x + s5 * n2y, -s5 * n1x + c5 * n2y
        n4y = ca[4] * n3y + sa[4] * n2z
        th6 = np.arctan2(n4y, n3x)

        theta = np.empty(th4.shape + (6,))  # (N, 2, 2, 2, 6), broadcast writes
        theta[..., 0] = th1[:, :, None, None]
        theta[..., 1] = th2[..., None]
        theta[..., 2] = th3[..., None]
        theta[..., 3], theta[..., 4], theta[..., 5] = th4, th5, th6
        valid = np.empty(th4.shape, dtype=bool)
        valid[...] = ok1[:, None, None, None] & ok3[:, :, None, None] & ok4[..., None]
        return theta.reshape(n, 8, 6), valid.reshape(n, 8)

    def _r03t_apply_batch(self, cos_sin: list, vec: Array) -> tuple[Array, Array, Array]:
        """Components of R03ᵀ·vec, R_i = Rz(θ_i)·Rx(α_i); ``cos_sin`` of θ1..θ3 (N, 2, 2), vec (N, 3)."""
        x, y, z = (vec[:, k, None, None] for k in range(3))
        for i, (c, s) in enumerate(cos_sin):
            x, y = c * x + s * y, c * y - s * x  # Rz(−θ)
            y, z = self.ca[i] * y + self.sa[i] * z, self.ca[i] * z - self.sa[i] * y  # Rx(−α)
        return x, y, z

    # ----------------------------------------------------------------- scalar
    # One pose in plain floats (the single-pose and per-tick path), stage by stage
    # along the branch tree θ1 → (θ2, θ3) → θ4 → (θ5, θ6), so that a caller can
    # skip subtrees (nearest.nearest_closed_form). Angles are DH angles (rad);
    # a ``target`` is (px, py, pz, x6, z5): the wrist centre (m) and the flange's
    # x6 axis and joint-5 z axis (unit 3-tuples), all in the base frame.

    def target(self, rows) -> tuple:
        """Wrist centre ``w = o6 − a6·x6 − d6·z5`` and the axes x6, z5 of a flange pose
        given as its first three rows (4 floats each; a fourth row is ignored)."""
        (r00, r01, r02, ox), (r10, r11, r12, oy), (r20, r21, r22, oz) = rows[0], rows[1], rows[2]
        sa5, ca5 = self.sa[5], self.ca[5]
        zx, zy, zz = r01 * sa5 + r02 * ca5, r11 * sa5 + r12 * ca5, r21 * sa5 + r22 * ca5
        return (ox - self.a6 * r00 - self.d6 * zx, oy - self.a6 * r10 - self.d6 * zy,
                oz - self.a6 * r20 - self.d6 * zz, (r00, r10, r20), (zx, zy, zz))

    def shoulder_roots(self, target: tuple, ref1: float) -> tuple[float, float] | None:
        """θ1 (plus, minus root) from the wrist centre's height above the joint-2/3 plane;
        ``ref1`` for both where θ1 is free (wrist centre on axis 1); None if unreachable."""
        px, py, pz = target[0], target[1], target[2]
        return _solve_trig_scalar(-self.sa[0] * py, self.sa[0] * px, self.h - self.ca[0] * (pz - self.d1), ref1)

    def elbow_roots(self, target: tuple, th1: float) -> tuple[tuple[float, float], ...] | None:
        """((θ2, θ3) elbow +, (θ2, θ3) elbow −) for θ1: planar two-link in frame 1; None if out of reach."""
        px, py, pz = target[0], target[1], target[2]
        c1, s1 = math.cos(th1), math.sin(th1)
        u = c1 * px + s1 * py - self.a1
        v = self.ca[0] * (c1 * py - s1 * px) + self.sa[0] * (pz - self.d1)
        cos_e = (u * u + v * v - self.a2_sq - self.rho3_sq) / self.two_a2_rho3
        if abs(cos_e) > 1.0 + REACH_SLACK:
            return None
        elbow = math.acos(_clip_unit(cos_e))  # θ3 + φ3, elbow +
        to_wrist, a2, rho3, phi3 = math.atan2(v, u), self.a2, self.rho3, self.phi3
        return ((to_wrist - math.atan2(rho3 * math.sin(elbow), a2 + rho3 * math.cos(elbow)), elbow - phi3),
                (to_wrist - math.atan2(rho3 * math.sin(-elbow), a2 + rho3 * math.cos(-elbow)), -elbow - phi3))

    def wrist_axes(self, target: tuple, th1: float, th2: float, th3: float) -> tuple[tuple, tuple]:
        """(m, n): the target's z5 and x6 in frame 3, ``R03ᵀ·z5`` and ``R03ᵀ·x6``
        (columns 2 and 0 of ``M = R03ᵀ·R06·Rx(−α6)``), with R_i = Rz(θ_i)·Rx(α_i)."""
        (nx, ny, nz), (mx, my, mz) = target[3], target[4]
        for th, (ca, sa) in zip((th1, th2, th3), self.twists03):
            c, s = math.cos(th), math.sin(th)
            mx, my, nx, ny = c * mx + s * my, c * my - s * mx, c * nx + s * ny, c * ny - s * nx  # Rz(−θ)
            my, mz, ny, nz = ca * my + sa * mz, ca * mz - sa * my, ca * ny + sa * nz, ca * nz - sa * ny  # Rx(−α)
        return (mx, my, mz), (nx, ny, nz)

    def wrist_roots(self, m: tuple, ref4: float) -> tuple[float, float] | None:
        """θ4 (plus, minus root) from the third column m of M; ``ref4`` for both where θ4 is
        free (axis 6 on axis 4); None if the orientation is unreachable for this arm."""
        sa3 = self.sa[3]
        return _solve_trig_scalar(-sa3 * m[1], sa3 * m[0], self.ca[4] - self.ca[3] * m[2], ref4)

    def wrist_rest(self, m: tuple, n: tuple, th4: float) -> tuple[float, float]:
        """(θ5, θ6) for θ4: θ5 from m, θ6 from ``Rx(−α5)·Rz(−θ5)·Rx(−α4)·Rz(−θ4)·n``."""
        ca3, sa3, ca4, sa4 = self.ca[3], self.sa[3], self.ca[4], self.sa[4]
        c4, s4 = math.cos(th4), math.sin(th4)
        wx = c4 * m[0] + s4 * m[1]
        wy = ca3 * (c4 * m[1] - s4 * m[0]) + sa3 * m[2]
        th5 = math.atan2(self.sign5 * wx, -self.sign5 * wy)
        n1x, n1y = c4 * n[0] + s4 * n[1], c4 * n[1] - s4 * n[0]
        n2y, n2z = ca3 * n1y + sa3 * n[2], ca3 * n[2] - sa3 * n1y
        c5, s5 = math.cos(th5), math.sin(th5)
        n3x, n3y = c5 * n1x + s5 * n2y, c5 * n2y - s5 * n1x
        return th5, math.atan2(ca4 * n3y + sa4 * n2z, n3x)

    def solve_fast(self, rows, ref1: float, ref4: float) -> list[tuple[float, ...]]:
        """DH angles (θ1 … θ6) of every valid branch of one flange pose (rows as for
        :meth:`target`), in branch-index order; ``ref1``, ``ref4`` are the free θ1 / θ4
        at shoulder / wrist singularities."""
        target = self.target(rows)
        out = []
        for th1 in self.shoulder_roots(target, ref1) or ():
            for th2, th3 in self.elbow_roots(target, th1) or ():
                m, n = self.wrist_axes(target, th1, th2, th3)
                for th4 in self.wrist_roots(m, ref4) or ():
                    out.append((th1, th2, th3, th4, *self.wrist_rest(m, n, th4)))
        return out
