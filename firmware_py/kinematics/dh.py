"""Standard Denavit–Hartenberg serial arm: model, forward kinematics, IK dispatch.

Conventions
- Link transform (the paper's A_i): ``A_i = Rz(θ_i) · Tz(d_i) · Tx(a_i) · Rx(α_i)``.
- DH angle of joint i: ``θ_i = theta_offset[i] + joint_sign[i] * q[i]`` (the
  paper's Table 1 writes θ2 as ``π/2 − θ2``: offset π/2, sign −1).
- Metres and radians throughout; ``fk`` returns ``T_base_tcp`` =
  ``A_1 ··· A_6 · tool`` (tool = ``T_flange_tcp``, identity by default).
- Joint vectors returned by IK are wrapped to (−π, π]; ``ik_nearest`` moves
  each joint by multiples of 2π to the representative nearest the reference
  that lies inside the limits.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from canbus.c_extensions import load_c_extension
from firmware_py.kinematics.angles import wrap_to_pi
from firmware_py.kinematics.errors import KinematicsError
from firmware_py.kinematics.nearest import follow_branch, nearest_closed_form, select_nearest, unreachable_error
from firmware_py.transforms import invert_transform

# C copy of nearest_closed_form, bit for bit; None where not built or WELDEMU_NO_C is set (the reference
# then gives the same results, slower)
_nearest_core = load_c_extension("firmware_py.kinematics._nearest_core")

Array = NDArray[np.float64]

GEOMETRY_TOL = 1e-12  # below this a length (m) or sin(twist) counts as zero
IK_METHODS = ("auto", "closed_form", "general")
BATCH_CHUNK = 2048  # poses per vectorised closed-form pass (measured fastest on 2 cores)


def _vector6(name: str, value: ArrayLike | None, default: float) -> Array:
    arr = np.full(6, default) if value is None else np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (6,) or np.any(np.isnan(arr)) or (np.isfinite(default) and not np.all(np.isfinite(arr))):
        raise KinematicsError(f"{name}: need 6 finite numbers, got {value!r}")
    return arr.copy()


def link_transforms(theta: ArrayLike, a: Array, alpha: Array, d: Array) -> Array:
    """(…, 6, 4, 4) standard DH link transforms A_i for DH angles ``theta`` (…, 6)."""
    th = np.asarray(theta, dtype=float)
    c, s = np.cos(th), np.sin(th)
    lam, mu = np.cos(alpha), np.sin(alpha)
    out = np.zeros(th.shape + (4, 4))
    out[..., 0, 0] = c
    out[..., 0, 1] = -s * lam
    out[..., 0, 2] = s * mu
    out[..., 0, 3] = a * c
    out[..., 1, 0] = s
    out[..., 1, 1] = c * lam
    out[..., 1, 2] = -c * mu
    out[..., 1, 3] = a * s
    out[..., 2, 1] = mu
    out[..., 2, 2] = lam
    out[..., 2, 3] = d
    out[..., 3, 3] = 1.0
    return out


@dataclass(frozen=True, eq=False)
class DHRobot:
    """A 6R serial arm in standard DH parameters (metres, radians).

    ``limits`` is (6, 2) [min, max] in joint coordinates q (rad);
    ``max_velocity_rad_s`` and ``max_accel_rad_s2`` are (6,) and are used by
    the controller and pre-flight, not by the kinematics itself.
    ``tool`` is ``T_flange_tcp`` (4, 4).
    """

    a: ArrayLike
    alpha: ArrayLike
    d: ArrayLike
    theta_offset: ArrayLike | None = None
    joint_sign: ArrayLike | None = None
    limits: ArrayLike | None = None
    max_velocity_rad_s: ArrayLike | None = None
    max_accel_rad_s2: ArrayLike | None = None
    tool: ArrayLike | None = None
    name: str = "custom"

    def __post_init__(self) -> None:
        put = object.__setattr__
        put(self, "a", _vector6("a", self.a, 0.0))
        put(self, "alpha", _vector6("alpha", self.alpha, 0.0))
        put(self, "d", _vector6("d", self.d, 0.0))
        put(self, "theta_offset", _vector6("theta_offset", self.theta_offset, 0.0))
        sign = _vector6("joint_sign", self.joint_sign, 1.0)
        if not np.all(np.abs(sign) == 1.0):
            raise KinematicsError(f"joint_sign: each must be +1 or -1, got {sign.tolist()}")
        put(self, "joint_sign", sign)
        lim = np.tile([-np.pi, np.pi], (6, 1)) if self.limits is None else np.asarray(self.limits, float)
        if lim.shape != (6, 2) or not np.all(lim[:, 0] < lim[:, 1]):
            raise KinematicsError(f"limits: need (6, 2) [min, max] with min < max, got {self.limits!r}")
        put(self, "limits", lim.copy())
        put(self, "max_velocity_rad_s", _vector6("max_velocity_rad_s", self.max_velocity_rad_s, np.inf))
        put(self, "max_accel_rad_s2", _vector6("max_accel_rad_s2", self.max_accel_rad_s2, np.inf))
        tool = np.eye(4) if self.tool is None else np.asarray(self.tool, dtype=float)
        if tool.shape != (4, 4) or not np.allclose(tool[3], [0, 0, 0, 1]):
            raise KinematicsError(f"tool: need a (4, 4) homogeneous transform, got shape {tool.shape}")
        put(self, "tool", tool.copy())
        for arr in (self.a, self.alpha, self.d, self.theta_offset, self.joint_sign,
                    self.limits, self.max_velocity_rad_s, self.max_accel_rad_s2, self.tool):
            arr.flags.writeable = False

    # ----------------------------------------------------------- joint maps
    def dh_angles(self, q: ArrayLike) -> Array:
        """DH angles θ = theta_offset + joint_sign · q, batched over (…, 6)."""
        return self.theta_offset + self.joint_sign * np.asarray(q, dtype=float)

    def joints_from_dh(self, theta: ArrayLike) -> Array:
        """Joint coordinates q (wrapped to (−π, π]) from DH angles, batched."""
        return wrap_to_pi(self.joint_sign * (np.asarray(theta, dtype=float) - self.theta_offset))

    # ------------------------------------------------------------ geometry
    @cached_property
    def has_spherical_wrist(self) -> bool:
        """True if the axes of joints 4, 5, 6 meet in one point (a4 = a5 = d5 = 0,
        with non-zero twists α4, α5 so the three axes are not parallel)."""
        tol = GEOMETRY_TOL
        return bool(
            abs(self.a[3]) < tol and abs(self.a[4]) < tol and abs(self.d[4]) < tol
            and abs(np.sin(self.alpha[3])) > 1e-9 and abs(np.sin(self.alpha[4])) > 1e-9
        )

    @cached_property
    def closed_form_reason(self) -> str | None:
        """Why the closed-form solver cannot serve this arm (None if it can)."""
        if not self.has_spherical_wrist:
            return ("no spherical wrist (needs a4 = a5 = d5 = 0 and non-zero α4, α5; "
                    f"got a4={self.a[3]:g}, a5={self.a[4]:g}, d5={self.d[4]:g} m)")
        if abs(np.sin(self.alpha[0])) < 1e-9:
            return f"joints 1 and 2 parallel (α1 = {self.alpha[0]:g} rad): θ1 is not decoupled"
        if abs(np.sin(self.alpha[1])) > GEOMETRY_TOL or np.cos(self.alpha[1]) < 0:
            return f"joints 2 and 3 not parallel with α2 = 0 (got α2 = {self.alpha[1]:g} rad)"
        if abs(self.a[1]) < GEOMETRY_TOL:
            return "a2 = 0: the shoulder-elbow plane is degenerate"
        return None

    def with_tool(self, tool: ArrayLike) -> DHRobot:
        """Same arm with TCP transform ``T_flange_tcp`` (4, 4)."""
        return DHRobot(self.a, self.alpha, self.d, self.theta_offset, self.joint_sign, self.limits,
                       self.max_velocity_rad_s, self.max_accel_rad_s2, tool, self.name)

    def with_rates_capped(self, max_velocity_rad_s: float, max_accel_rad_s2: float) -> DHRobot:
        """Same arm with every joint's speed and acceleration rating at most the given ones
        (the limits of the drives it runs on; a rating left unset, inf, becomes the drive's)."""
        return DHRobot(self.a, self.alpha, self.d, self.theta_offset, self.joint_sign, self.limits,
                       np.minimum(self.max_velocity_rad_s, max_velocity_rad_s),
                       np.minimum(self.max_accel_rad_s2, max_accel_rad_s2), self.tool, self.name)

    @cached_property
    def tool_inverse(self) -> Array:
        return invert_transform(self.tool)

    def flange_pose(self, t_base_tcp: ArrayLike) -> Array:
        """Flange pose(s) ``T_base_flange`` for TCP pose(s) (…, 4, 4)."""
        t = np.asarray(t_base_tcp, dtype=float)
        if t.shape[-2:] != (4, 4):
            raise KinematicsError(f"pose: need (4, 4) transform(s), got shape {t.shape}")
        return t @ self.tool_inverse

    # ------------------------------------------------------- forward kinematics
    def fk_batch(self, q: ArrayLike) -> Array:
        """(N, 4, 4) ``T_base_tcp`` for joint vectors ``q`` (N, 6) in rad."""
        qq = np.asarray(q, dtype=float)
        if qq.ndim != 2 or qq.shape[1] != 6:
            raise KinematicsError(f"q: need shape (N, 6), got {qq.shape}")
        links = link_transforms(self.dh_angles(qq), self.a, self.alpha, self.d)
        out = links[:, 0]
        for i in range(1, 6):
            out = out @ links[:, i]
        return out @ self.tool

    def fk(self, q: ArrayLike) -> Array:
        """(4, 4) ``T_base_tcp`` for one joint vector ``q`` (6,) in rad."""
        qq = np.asarray(q, dtype=float)
        if qq.shape != (6,):
            raise KinematicsError(f"q: need 6 joint angles, got shape {qq.shape}")
        return self.fk_batch(qq[None])[0]

    # ------------------------------------------------------- inverse kinematics
    @cached_property
    def _general_solver(self):
        from firmware_py.kinematics.general6r import General6RSolver

        return General6RSolver(self)

    @cached_property
    def _closed_form(self):
        from firmware_py.kinematics.closed_form import ClosedFormSolver

        reason = self.closed_form_reason
        if reason is not None:
            raise KinematicsError(f"method 'closed_form' not available for arm {self.name!r}: {reason}")
        return ClosedFormSolver(self)

    def _method(self, method: str) -> str:
        if method not in IK_METHODS:
            raise KinematicsError(f"method: must be one of {', '.join(IK_METHODS)}, got {method!r}")
        if method == "auto":
            return "closed_form" if self.closed_form_reason is None else "general"
        return method

    def ik(self, t_base_tcp: ArrayLike, method: str = "auto") -> Array:
        """Every real IK solution (n, 6) in rad, wrapped to (−π, π]; n may be 0.

        ``method``: "closed_form" (spherical wrist, α2 = 0), "general"
        (Raghavan–Roth / Manocha–Canny, any 6R) or "auto" (closed form when
        available). Joint limits are not applied here.
        """
        t = self.flange_pose(t_base_tcp)
        if t.shape != (4, 4):
            raise KinematicsError(f"pose: need one (4, 4) transform, got shape {t.shape}")
        if self._method(method) == "closed_form":
            free = float(self.theta_offset[0]), float(self.theta_offset[3])  # q = 0 where θ1 / θ4 are free
            theta = np.array(self._closed_form.solve_fast(t.tolist(), *free)).reshape(-1, 6)
        else:
            theta = self._general_solver.solve(t)
        return self.joints_from_dh(theta)

    def ik_batch(self, t_base_tcp: ArrayLike) -> tuple[Array, NDArray[np.bool_]]:
        """Closed form over a batch: ((N, 8, 6) q in rad, (N, 8) valid mask).

        Slot k is the same branch (shoulder, elbow, wrist choice) for every
        pose; at singularities the free joint is taken as q = 0.
        """
        t = self.flange_pose(t_base_tcp)
        if t.ndim != 3:
            raise KinematicsError(f"poses: need shape (N, 4, 4), got {t.shape}")
        q = np.empty((len(t), 8, 6))
        valid = np.empty((len(t), 8), dtype=bool)
        for k in range(0, len(t), BATCH_CHUNK):  # chunks keep the temporaries in cache
            theta, valid[k : k + BATCH_CHUNK] = self._closed_form.solve_batch(t[k : k + BATCH_CHUNK],
                                                                               self.theta_offset)
            q[k : k + BATCH_CHUNK] = self.joints_from_dh(theta)
        return q, valid

    def ik_nearest(self, t_base_tcp: ArrayLike, q_ref: ArrayLike, method: str = "auto") -> Array:
        """The solution inside the joint limits nearest ``q_ref`` (6,), rad.

        Raises :class:`UnreachablePoseError` naming the joint and limit when
        no solution lies inside the limits, or when the pose has none.
        """
        q = np.asarray(q_ref, dtype=float)
        if q.shape != (6,):
            raise KinematicsError(f"q_ref: need 6 joint angles, got shape {q.shape}")
        if self._method(method) == "general":
            return select_nearest(self.ik(t_base_tcp, method="general"), q, self.limits)
        t = np.asarray(t_base_tcp, dtype=float)
        if t.shape != (4, 4):
            raise KinematicsError(f"pose: need one (4, 4) transform, got shape {t.shape}")
        flange = t if self._tool_is_identity else self.flange_pose(t)
        return np.array(self._nearest_closed_form(flange.tolist(), q.tolist()))

    def ik_nearest_scalar(self, t_base_tcp_rows: list[list[float]], q_ref: list[float]) -> list[float]:
        """:meth:`ik_nearest` in plain Python floats (the per-tick call).

        ``t_base_tcp_rows``: ``T_base_tcp`` as 4 rows of 4 floats (metres), e.g.
        ``pose.tolist()``; ``q_ref``: 6 floats (rad). Returns a new list of 6
        floats (rad), the values :meth:`ik_nearest` returns, bit for bit; raises
        the same :class:`UnreachablePoseError`. Inputs are not validated (6
        finite numbers). An arm without the closed form takes the general
        solver through :meth:`ik_nearest` (no speed-up there).
        """
        if self.closed_form_reason is not None:
            return self.ik_nearest(np.array(t_base_tcp_rows), q_ref).tolist()
        if self._tool_is_identity:
            return self._nearest_closed_form(t_base_tcp_rows, q_ref)
        return self._nearest_closed_form(self.flange_pose(t_base_tcp_rows).tolist(), q_ref)

    def _nearest_closed_form(self, flange_rows: list[list[float]], q_ref: list[float]) -> list[float]:
        """The in-limit closed-form solution nearest ``q_ref`` (6 floats, rad) for a flange pose
        given as rows of floats; raises :class:`UnreachablePoseError` as :func:`select_nearest`."""
        best = self._nearest_search(flange_rows, q_ref)
        if best is None:  # rare: every branch, for the error message
            theta_ref = self.dh_angles(q_ref)
            theta = self._closed_form.solve_fast(flange_rows, float(theta_ref[0]), float(theta_ref[3]))
            raise unreachable_error(self.joints_from_dh(np.array(theta).reshape(-1, 6)), np.array(q_ref),
                                    self.limits)
        return best

    @cached_property
    def _nearest_search(self) -> Callable[[list[list[float]], list[float]], list[float] | None]:
        """``nearest_closed_form`` bound to this arm's solver and joint maps: the C core
        (``_nearest_core.NearestCore``) when it is built, else the Python reference."""
        solver, joints = self._closed_form, self._joint_maps
        if _nearest_core is None:
            return lambda flange_rows, q_ref: nearest_closed_form(solver, flange_rows, q_ref, joints)
        return _nearest_core.NearestCore(solver, joints).nearest

    @cached_property
    def _tool_is_identity(self) -> bool:
        """The TCP is the flange: IK can use the TCP pose as the flange pose unchanged."""
        return bool(np.array_equal(self.tool, np.eye(4)))

    @cached_property
    def _joint_maps(self) -> list[tuple[float, float, float, float]]:
        """Per joint (theta_offset, joint_sign, lo, hi) as floats (rad), for the scalar IK path."""
        return [(float(o), float(g), float(lo), float(hi))
                for o, g, (lo, hi) in zip(self.theta_offset, self.joint_sign, self.limits)]

    def ik_nearest_path(self, t_base_tcp: ArrayLike, q_start: ArrayLike) -> Array:
        """Follow one IK branch along sampled poses (N, 4, 4) from ``q_start``.

        Returns (N, 6) rad: sample k is the in-limit solution nearest sample
        k − 1 (sample 0: nearest ``q_start``). Raises
        :class:`UnreachablePoseError` with ``pose_index`` of the first sample
        that has no in-limit solution.
        """
        t = np.asarray(t_base_tcp, dtype=float)
        if t.ndim != 3 or t.shape[1:] != (4, 4):
            raise KinematicsError(f"poses: need shape (N, 4, 4), got {t.shape}")
        if self.closed_form_reason is None:
            candidates, valid = self.ik_batch(t)
        else:
            sols = [self.ik(ti, method="general") for ti in t]
            n_max = max([len(s) for s in sols] + [1])
            candidates = np.zeros((len(sols), n_max, 6))
            valid = np.zeros((len(sols), n_max), dtype=bool)
            for k, s in enumerate(sols):
                candidates[k, : len(s)] = s
                valid[k, : len(s)] = True
        return follow_branch(candidates, valid, np.asarray(q_start, dtype=float), self.limits)
