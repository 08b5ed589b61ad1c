"""The weave limits an arm can follow at a seam's poses, and the check a weave must pass against them.

Derivation (docs/pattern.md, "Limits from the arm"): at ``SAMPLES`` poses
evenly spaced along the seam (the bead's poses, on the IK branch followed
from home) the Jacobian J (numerical, central differences of the FK) maps a
torch acceleration ``a`` (mm/s^2) along a unit direction ``u`` with fixed
orientation to the joint accelerations ``J^-1 [a u; 0]``. Per joint j,
``k_j = |row_j(J^-1)[:, :3]|`` is the worst case over every direction ``u``
(the weave offset may point anywhere: W, N for tilt and L legs, T for
circles), so ``a <= (MARGIN * alpha_j - c_j) / k_j`` keeps joint j within
``MARGIN`` of its limit ``alpha_j`` while the carrier uses ``c_j`` (its own
acceleration ``motion.accel_mm_s2`` along T: ramps and robot-stop holds
overlap the strokes). The smallest value over joints and samples is the
lateral acceleration limit; the lateral speed limit is the same with joint
speeds and the carrier's travel speed. ``1 - MARGIN`` is left for what the
model leaves out: velocity-product terms, the sine table's sampling ripple,
the weave envelope.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from canbus.errors import UserError
from canbus.nodes.servo import ServoLimits
from firmware_py.kinematics import DHRobot, UnreachablePoseError
from firmware_py.pattern.multipass import BeadPass, bead_pose_base
from firmware_py.pattern.params import (ACCEL_MAX_MM_S2, ACCEL_MIN_MM_S2, AMPLITUDE_MIN_MM, FREQUENCY_MIN_HZ,
                                        PITCH_MAX_MM, WeaveParams)
from firmware_py.pattern.seam import Seam
from firmware_py.pattern.sinlut import MathTrig
from firmware_py.program import Program
from firmware_py.pattern.waveforms import build_shape

Array = NDArray[np.float64]

SAMPLES = 9                 # poses along a seam: a straight 200 mm seam varies by 12 % end to middle
MARGIN = 0.8                # share of a joint's rating the weave and the carrier may use together
_JACOBIAN_STEP_RAD = 1e-6
_BISECTION_STEPS = 40


def cell_robot(program: Program, drive: ServoLimits = ServoLimits()) -> DHRobot:
    """The program's arm with its joint ratings capped by the drives' limits: what pre-flight checks
    and the joint moves are planned against, so no drive faults on a motion pre-flight passed."""
    return program.robot.build().with_rates_capped(drive.velocity_max_rad_s, drive.acceleration_max_rad_s2)


@dataclass(frozen=True)
class WeaveLimits:
    """What the arm allows the weave offset at a seam: the minimum over the samples and where it is."""

    accel_mm_s2: float
    accel_at_mm: float          # arc length of the sample that sets ``accel_mm_s2``
    speed_mm_s: float
    speed_at_mm: float


def jacobian(robot: DHRobot, q_rad: Array) -> Array:
    """(6, 6) geometric Jacobian at ``q_rad``: rows (linear m/rad; angular rad/rad), base frame."""
    h = _JACOBIAN_STEP_RAD
    steps = np.concatenate([np.eye(6), -np.eye(6)]) * h
    poses = robot.fk_batch(q_rad + steps)
    plus, minus = poses[:6], poses[6:]
    rotation = robot.fk(q_rad)[:3, :3]
    j = np.empty((6, 6))
    j[:3] = ((plus[:, :3, 3] - minus[:, :3, 3]) / (2.0 * h)).T
    for k in range(6):
        skew = (plus[k, :3, :3] - minus[k, :3, :3]) / (2.0 * h) @ rotation.T
        j[3:, k] = (skew[2, 1], skew[0, 2], skew[1, 0])
    return j


def derive_limits(robot: DHRobot, seam: Seam, bead: BeadPass, q_start_rad: Array,
                  travel_speed_mm_s: float, carrier_accel_mm_s2: float) -> WeaveLimits | None:
    """The weave limits at ``SAMPLES`` poses of ``seam`` (module docstring); None when a sample is out of
    reach (pre-flight then names the unreachable pose, the weave is checked against the loosest limit)."""
    s_mm = np.linspace(0.0, seam.length_mm, SAMPLES)
    poses = np.array([bead_pose_base(seam, s, bead) for s in s_mm])
    try:
        q = robot.ik_nearest_path(poses, q_start_rad)
    except UnreachablePoseError:
        return None
    accel, speed = [], []
    for s, qk in zip(s_mm, q):
        try:
            to_joints = np.linalg.inv(jacobian(robot, qk))[:, :3] * 1e-3       # rad per mm
        except np.linalg.LinAlgError:       # a singular pose: no torch acceleration is safe there
            accel.append(0.0)
            speed.append(0.0)
            continue
        worst = np.linalg.norm(to_joints, axis=1)
        along = np.abs(to_joints @ seam.tangent(float(s)))
        accel.append(float(np.min((MARGIN * robot.max_accel_rad_s2 - along * carrier_accel_mm_s2) / worst)))
        speed.append(float(np.min((MARGIN * robot.max_velocity_rad_s - along * travel_speed_mm_s) / worst)))
    ka, kv = int(np.argmin(accel)), int(np.argmin(speed))
    return WeaveLimits(min(max(accel[ka], ACCEL_MIN_MM_S2), ACCEL_MAX_MM_S2), float(s_mm[ka]),
                       max(speed[kv], 0.0), float(s_mm[kv]))


def with_limits(weave: WeaveParams, limits: WeaveLimits | None) -> WeaveParams:
    """``weave`` with the derived acceleration limit where the program gives none (an explicit one wins)."""
    if limits is None or not weave.enabled or weave.max_lateral_accel_mm_s2 is not None:
        return weave
    return replace(weave, max_lateral_accel_mm_s2=round(limits.accel_mm_s2, 1))


def fits(weave: WeaveParams, limits: WeaveLimits, tick_s: float, travel_speed_mm_s: float) -> bool:
    """Whether ``weave`` (its acceleration limit resolved) runs within its acceleration limit and the
    arm's lateral speed: the one check pre-flight applies and the suggestions search through."""
    try:
        weave.validate(tick_s, travel_speed_mm_s)
    except UserError:
        return False
    omega = 2.0 * math.pi * weave.nominal_frequency_hz(travel_speed_mm_s)
    return build_shape(weave, MathTrig(), omega, tick_s).peak_speed_mm_s(omega) <= limits.speed_mm_s


def check_fits(weave: WeaveParams, limits: WeaveLimits, tick_s: float, travel_speed_mm_s: float,
               prefix: str, seam_label: str) -> None:
    """Raise ``UserError`` naming the key to change and a value that fits when ``weave`` does not."""
    if not weave.enabled or fits(weave, limits, tick_s, travel_speed_mm_s):
        return
    where = f"on this arm at {seam_label} {limits.accel_at_mm:.0f} mm"
    amp = f"{weave.amplitude_mm:g} mm"
    if weave.distance_mode:
        pitch = _search(lambda p: replace(weave, pitch_mm=p), weave.pitch_mm, PITCH_MAX_MM,
                        limits, tick_s, travel_speed_mm_s)
        if pitch is not None:
            raise UserError(f"{prefix}.pitch_mm: at least {pitch:g} mm at {amp} {where}")
    else:
        freq = _search(lambda f: replace(weave, frequency_hz=f), weave.frequency_hz, FREQUENCY_MIN_HZ,
                       limits, tick_s, travel_speed_mm_s)
        if freq is not None:
            raise UserError(f"{prefix}.frequency_hz: at most {freq:g} Hz at {amp} {where}")
    amplitude = _search(lambda a: replace(weave, amplitude_mm=a), weave.amplitude_mm, AMPLITUDE_MIN_MM,
                        limits, tick_s, travel_speed_mm_s)
    rate = f"{weave.pitch_mm:g} mm pitch" if weave.distance_mode else f"{weave.frequency_hz:g} Hz"
    if amplitude is not None:
        raise UserError(f"{prefix}.amplitude_mm: at most {amplitude:g} mm at {rate} {where}")
    raise UserError(f"{prefix}: no frequency or amplitude fits {where} "
                    f"(max_lateral_accel_mm_s2 {limits.accel_mm_s2:.0f}, lateral speed {limits.speed_mm_s:.1f} mm/s)")


def _search(make: Callable[[float], WeaveParams], failing: float, safe: float, limits: WeaveLimits, tick_s: float,
            travel_speed_mm_s: float) -> float | None:
    """Bisection between ``failing`` and ``safe`` for the value nearest ``failing`` that fits; None when
    ``safe`` does not fit either."""
    def ok(value: float) -> bool:
        return fits(make(value), limits, tick_s, travel_speed_mm_s)

    if not ok(safe):
        return None
    for _ in range(_BISECTION_STEPS):
        middle = 0.5 * (failing + safe)
        if ok(middle):
            safe = middle
        else:
            failing = middle
    # The value shown is rounded to two figures towards the safe side; it must fit itself.
    shown = _round_up(safe) if safe > failing else _round_down(safe)
    return shown if ok(shown) else safe


def _round_down(value: float) -> float:
    step = 10.0 ** (math.floor(math.log10(value)) - 1)
    return math.floor(value / step + 1e-9) * step


def _round_up(value: float) -> float:
    step = 10.0 ** (math.floor(math.log10(value)) - 1)
    return math.ceil(value / step - 1e-9) * step
