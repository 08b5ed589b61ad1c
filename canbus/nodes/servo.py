"""Discrete-time servo axis model of an emulated CiA 402 drive (one joint).

The model is stepped once per control cycle ``dt`` (the SYNC period), in
radians and seconds. One step from position ``p``, velocity ``v``,
acceleration ``a`` toward target ``T`` (with target velocity ``V``):

1. position loop with velocity feedforward::

       e     = T - p
       v_fb  = sign(e) * min(Kp * |e|, v_stop(|e|))
       v_ref = clamp(ff * V + v_fb, -v_max, +v_max)

   ``v_stop(d)`` is the largest velocity from which the axis can still stop
   within ``d`` at the acceleration limit (so a large step brakes without
   overshoot, see :func:`stopping_velocity`).
2. ideal velocity loop with acceleration (and optional jerk) limits::

       a_new = clamp((v_ref - v) / dt, -a_max, +a_max)       # no jerk limit
       v    += a_new * dt
       p    += v * dt          # the new velocity acts over the whole cycle

   With a jerk limit ``j_max`` the acceleration also moves by at most
   ``j_max * dt`` per cycle and is reduced early enough to land on ``v_ref``
   (``a**2/(2 j_max) + a*dt/2 <= |v_ref - v|``), and ``v_stop`` accounts for
   the jerk-limited ramp-down of the deceleration.

Consequences that tests check analytically: with ``Kp = 1/dt`` and no jerk
limit a long step is the time-optimal trapezoid (duration
``D/v_max + v_max/a_max``); following a ramp of slope ``V`` the steady-state
following error is ``(1 - ff) * V / Kp``; ``brake`` stops from ``v`` in
``ceil(|v| / (a * dt))`` cycles.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ServoLimits:
    """Limits and gains of one axis (SI units, radians).

    ``jerk_max_rad_s3`` ``None`` means no jerk limit. ``position_gain_1_s``
    is Kp of the position loop; ``velocity_feedforward`` is the fraction
    (0..1) of the target's velocity fed forward.
    """

    # Above every rating of the built-in arm (ninh2022: joint 6 at 400 deg/s = 6.98 rad/s, 1600
    # deg/s^2 = 27.9 rad/s^2): pre-flight holds each joint to min(its rating, these), so a program
    # it passes never trips a drive's VELOCITY_LIMIT.
    velocity_max_rad_s: float = 7.0
    acceleration_max_rad_s2: float = 30.0
    jerk_max_rad_s3: float | None = None
    position_gain_1_s: float = 300.0
    velocity_feedforward: float = 1.0

    def __post_init__(self) -> None:
        for name in ("velocity_max_rad_s", "acceleration_max_rad_s2", "position_gain_1_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")
        if self.jerk_max_rad_s3 is not None and not self.jerk_max_rad_s3 > 0:
            raise ValueError(f"jerk_max_rad_s3: must be > 0 or None, got {self.jerk_max_rad_s3}")
        if not 0.0 <= self.velocity_feedforward <= 1.0:
            raise ValueError(f"velocity_feedforward: must be in [0, 1], got {self.velocity_feedforward}")


def stopping_velocity(distance_rad: float, acceleration_rad_s2: float, dt_s: float,
                      jerk_rad_s3: float | None = None) -> float:
    """Largest speed (rad/s) from which the model stops within ``distance_rad``.

    Without a jerk limit this is exact for the discrete update above: after
    choosing velocity ``v`` the axis moves ``v*dt`` and then, braking by
    ``a*dt`` per cycle, another ``v**2/(2a) - v*dt/2``; solving
    ``v**2/(2a) + v*dt/2 = d`` gives ``a*dt*(sqrt(1/4 + 2d/(a*dt**2)) - 1/2)``.
    With a jerk limit the continuous S-curve stop from zero acceleration,
    ``d = v**2/(2a) + v*a/(2j)``, is solved for ``v`` and the discrete
    one-cycle term is added in the same way (an approximation).
    """
    if distance_rad <= 0.0:
        return 0.0
    a = acceleration_rad_s2
    if jerk_rad_s3 is None:
        return a * dt_s * (math.sqrt(0.25 + 2.0 * distance_rad / (a * dt_s * dt_s)) - 0.5)
    # v**2/(2a) + v*(a/(2j) + dt/2) = d
    b = a / (2.0 * jerk_rad_s3) + dt_s / 2.0
    return a * (-b + math.sqrt(b * b + 2.0 * distance_rad / a))


class ServoModel:
    """State (position, velocity, acceleration) of one axis; see the module docstring."""

    def __init__(self, limits: ServoLimits, cycle_s: float, position_rad: float = 0.0) -> None:
        if not cycle_s > 0:
            raise ValueError(f"cycle_s: must be > 0, got {cycle_s}")
        self.limits = limits
        self.cycle_s = cycle_s
        self.position_rad = float(position_rad)
        self.velocity_rad_s = 0.0
        self.acceleration_rad_s2 = 0.0

    @property
    def stationary(self) -> bool:
        """Whether the axis is at rest (velocity exactly zero)."""
        return self.velocity_rad_s == 0.0

    def step(self, target_rad: float, target_velocity_rad_s: float = 0.0) -> None:
        """Advance one cycle following ``target_rad`` (position loop, limits)."""
        # One method per cycle, min()/max() written out (same results: max first,
        # then min): this runs per axis per SYNC, and a call costs more than a comparison.
        lim = self.limits
        dt = self.cycle_s
        a_max = lim.acceleration_max_rad_s2
        jerk = lim.jerk_max_rad_s3
        # 1. position loop with velocity feed-forward
        error = target_rad - self.position_rad
        distance = abs(error)
        v_fb = lim.position_gain_1_s * distance
        v_stop = stopping_velocity(distance, a_max, dt, jerk)
        if v_stop < v_fb:
            v_fb = v_stop
        v_ref = lim.velocity_feedforward * target_velocity_rad_s + math.copysign(v_fb, error)
        v_max = lim.velocity_max_rad_s
        if v_ref < -v_max:
            v_ref = -v_max
        if v_ref > v_max:
            v_ref = v_max
        # 2. velocity loop with acceleration (and jerk) limits
        dv = v_ref - self.velocity_rad_s
        if jerk is None:
            a_cap = a_max
        else:
            # Ramping |a| down by jerk*dt per cycle still adds a**2/(2j) + a*dt/2 of speed.
            half = jerk * dt / 2.0
            a_cap = min(a_max, -half + math.sqrt(half * half + 2.0 * jerk * abs(dv)))
        accel = dv / dt
        if accel < -a_cap:
            accel = -a_cap
        if accel > a_cap:
            accel = a_cap
        if jerk is not None:
            previous = self.acceleration_rad_s2
            accel = min(max(accel, previous - jerk * dt), previous + jerk * dt)
        self.acceleration_rad_s2 = accel
        self.velocity_rad_s += accel * dt
        self.position_rad += self.velocity_rad_s * dt

    def brake(self, deceleration_rad_s2: float) -> None:
        """Advance one cycle decelerating toward standstill at ``deceleration_rad_s2``.

        Reaches exactly zero velocity (no jerk limit applies: a quick stop).
        """
        dv = deceleration_rad_s2 * self.cycle_s
        v = self.velocity_rad_s
        new_v = max(v - dv, 0.0) if v > 0.0 else min(v + dv, 0.0)
        self.acceleration_rad_s2 = (new_v - v) / self.cycle_s
        self.velocity_rad_s = new_v
        self.position_rad += new_v * self.cycle_s

    def hold(self) -> None:
        """Stand still (power stage off, brake engaged): velocity and acceleration zero."""
        self.velocity_rad_s = 0.0
        self.acceleration_rad_s2 = 0.0
