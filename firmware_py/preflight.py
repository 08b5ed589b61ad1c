"""Pre-flight: prove the whole program executable before anything moves.

The dry run steps every pass through the same :class:`firmware_py.job.PassRuntime`
code as the live loop, with a nominal power source (the arc is established
``ARC_DETECT_S`` after ARC_ON and goes out at OFF), collects the torch pose of
every tick, solves the inverse kinematics along it on one branch and checks
every sample against the joint limits and every tick-to-tick step against
the joint velocity and acceleration limits (each joint's rating, capped by
the emulated drives' limits: :func:`cell_robot`). The first violation is reported
with the seam, the pass, the distance along the seam and the joint.

Corner slowdowns: when the first violation of a pass lies on a corner blend
(or within ``SLOWDOWN_MARGIN_MM`` of it), the pass is dry-run again with that
blend welded slower (``SLOWDOWN_FACTOR`` of its speed each time, down to the
sanity minimum of travel speeds); the live run follows the same slowed job,
and the run report lists every slowdown. Elsewhere a violation is an error.

The joint moves between passes (MOVE_TO_START, to the next pass, HOME) are
planned within the limits by :class:`firmware_py.motion.JointMove` and need
no check beyond their end points, which are the passes' start and end.
"""
from __future__ import annotations

from array import array

import threading
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from canbus.errors import UserError
from firmware_py.job import CornerSlowdown, PassJob, PassRuntime, plan_passes
from firmware_py.kinematics import DHRobot, UnreachablePoseError
from firmware_py.pattern.checks import TRAVEL_SPEED_MIN_MM_S
from firmware_py.pattern.stitch import ArcFeedback, ArcMode, StitchState
from firmware_py.program import MAX_PASS_TICKS, Program
from firmware_py.weave_limits import cell_robot, check_fits

Array = NDArray[np.float64]

ARC_DETECT_S = 0.016          # the Yaskawa EH500 figure (shared/notes/welding.md)
SLOWDOWN_FACTOR = 0.7        # a corner the joints cannot follow is retried at this share of its speed
SLOWDOWN_MARGIN_MM = 3.0     # a violation this close to a blend is the blend's (the weave and the ramps spread it)
_POSE_CHUNK = 8192             # poses a dry run keeps as lists before packing them into an array
# MAX_PASS_TICKS (firmware_py.program): loading refuses a pass whose estimated ticks exceed it, and
# the estimate bounds the dry run from above, so here it is only the runaway guard.


class PreflightError(UserError):
    """The program cannot be executed; the message names where and why."""


class RateLimitError(PreflightError):
    """A joint speed or acceleration above its limit at ``s_mm`` along the seam."""

    def __init__(self, message: str, s_mm: float) -> None:
        super().__init__(message)
        self.s_mm = s_mm


@dataclass(frozen=True)
class PassPlan:
    """The dry-run result of one pass: joint path and carrier positions per tick."""

    job: PassJob
    q_rad: Array          # (N, 6), the IK branch followed from the pass start
    s_mm: Array           # (N,), carrier arc length per tick

    @property
    def q_start(self) -> Array:
        return self.q_rad[0]

    @property
    def q_end(self) -> Array:
        return self.q_rad[-1]


@dataclass(frozen=True)
class FlightPlan:
    """Everything the live run needs: the robot, home and the checked passes."""

    program: Program
    robot: DHRobot
    q_home_rad: Array
    passes: tuple[PassPlan, ...]
    peak_velocity_ratio: float      # max |dq/dt| / limit over all passes
    peak_accel_ratio: float

    @property
    def weld_ticks(self) -> int:
        return sum(len(p.s_mm) for p in self.passes)

    @property
    def corner_slowdowns(self) -> list[dict[str, object]]:
        """Every corner blend welded below the travel speed (the run report's ``corner_slowdowns``):
        seam, pass, the blend's middle along the seam and its (lowest) speed."""
        return [{"seam": p.job.seam_name, "pass": p.job.number,
                 "at_mm": round(0.5 * (sd.start_mm + sd.end_mm), 3), "speed_mm_s": round(sd.speed_mm_s, 4)}
                for p in self.passes for sd in p.job.slowdowns]

    @property
    def skipped_stitches(self) -> list[dict[str, object]]:
        """The stitch remainders left unwelded, one entry per seam (the run report's ``skipped_stitches``)."""
        seams = {p.job.seam_index: p.job for p in self.passes if p.job.skipped_stitch is not None}
        return [{"seam": job.seam_name, "start_mm": round(job.skipped_stitch.start_mm, 6),
                 "length_mm": round(job.skipped_stitch.length_mm, 6), "reason": job.skipped_reason}
                for _, job in sorted(seams.items())]


class NominalPowerSource:
    """Ideal arc feedback for the dry run (see the module docstring)."""

    def __init__(self, tick_s: float) -> None:
        self._detect_ticks = max(1, round(ARC_DETECT_S / tick_s))
        self._on_ticks = 0

    def feedback(self, mode: ArcMode) -> ArcFeedback:
        self._on_ticks = self._on_ticks + 1 if mode in (ArcMode.ARC_ON, ArcMode.CRATER) else 0
        return ArcFeedback(arc_established=self._on_ticks > self._detect_ticks)


def home_position(program: Program, robot: DHRobot) -> Array:
    """The program's home (``robot.home_deg``) or the all-zero joint vector."""
    q = program.robot.home_rad()
    low, high = robot.limits[:, 0], robot.limits[:, 1]
    bad = np.flatnonzero((q < low) | (q > high))
    if bad.size:
        j = int(bad[0])
        raise PreflightError(f"robot.home_deg[{j}]: {np.degrees(q[j]):g} deg is outside joint {j + 1}'s "
                             f"limits [{np.degrees(low[j]):g}, {np.degrees(high[j]):g}] deg")
    return q


class DryRunCancelled(Exception):
    """A dry run's ``cancel`` event was set (the run ended, the console closed)."""


def step_to_end(runtime: PassRuntime, source: NominalPowerSource, mode: ArcMode = ArcMode.OFF,
                first: tuple[Array, float] | None = None,
                cancel: threading.Event | None = None) -> tuple[Array, Array]:
    """(poses (N, 4, 4) m, s_mm (N,)) of ``runtime`` stepped to its pass's end (it is used up) by the
    loop's code with the nominal ``source``, from the arc command ``mode``; ``first`` (pose, s_mm)
    leads the samples. Raises PreflightError when the pass does not finish or its sequence faults,
    DryRunCancelled as soon as ``cancel`` is set."""
    job = runtime.job
    # Poses go into arrays a chunk at a time: as nested lists a long pass would take ~2 KB a tick.
    chunks: list[Array] = []
    pending = [first[0]] if first is not None else []
    s_mm = array("d", [first[1]] if first is not None else [])
    while not runtime.finished:
        cmd, pose = runtime.step(source.feedback(mode))
        mode = cmd.mode
        pending.append(pose)
        s_mm.append(cmd.s_mm)
        if cancel is not None and cancel.is_set():
            raise DryRunCancelled()
        if len(pending) == _POSE_CHUNK:
            chunks.append(np.array(pending))
            pending = []
            if len(s_mm) > MAX_PASS_TICKS:
                raise PreflightError(f"{job.label}: does not finish within {MAX_PASS_TICKS} ticks")
    if runtime.sequencer.state is StitchState.FAULT:
        raise PreflightError(f"{job.label}: the sequence faults even with a nominal power source "
                             f"({runtime.sequencer.fault.value})")
    if pending:
        chunks.append(np.array(pending))
    poses = np.concatenate(chunks) if chunks else np.zeros((0, 4, 4))
    return poses, np.frombuffer(s_mm, dtype=np.float64)


def dry_run(program: Program, job: PassJob) -> tuple[Array, Array]:
    """(poses (N, 4, 4) m, s_mm (N,)) of one pass with the nominal power source, its start pose first."""
    runtime = job.runtime(program)
    return step_to_end(runtime, NominalPowerSource(program.motion.tick_s),
                       first=(runtime.start_pose(), job.stitches[0].start_mm))


def solve_pass(job: PassJob, poses: Array, s_mm: Array, robot: DHRobot, q_start_rad: Array) -> Array:
    """The IK branch (N, 6) along ``poses`` nearest from ``q_start_rad``; raises naming an unreachable pose."""
    try:
        return robot.ik_nearest_path(poses, q_start_rad)
    except UnreachablePoseError as exc:
        k = exc.pose_index if exc.pose_index is not None else 0
        raise PreflightError(f"{job.label}: unreachable at {s_mm[k]:.1f} mm along {job.seam_name} "
                             f"({exc})") from None


def check_rates(job: PassJob, q: Array, s_mm: Array, robot: DHRobot, tick_s: float) -> tuple[float, float]:
    """Peak velocity and acceleration ratios of ``q``; raises naming the worst sample when a ratio is above 1."""
    velocity = np.diff(q, axis=0) / tick_s
    accel = np.diff(velocity, axis=0) / tick_s
    peaks = []
    for name, values, limit, unit in (("speed", velocity, robot.max_velocity_rad_s, "deg/s"),
                                      ("acceleration", accel, robot.max_accel_rad_s2, "deg/s^2")):
        if len(values) == 0:
            peaks.append(0.0)
            continue
        ratio = np.abs(values) / limit
        k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        if ratio[k, j] > 1.0:
            raise RateLimitError(
                f"{job.label}: joint {j + 1} {name} {np.degrees(abs(values[k, j])):.1f} {unit} exceeds its "
                f"limit {np.degrees(limit[j]):.1f} {unit} at {s_mm[k + 1]:.1f} mm along {job.seam_name}",
                float(s_mm[k + 1]))
        peaks.append(float(ratio[k, j]))
    return peaks[0], peaks[1]


def _fitted_pass(program: Program, job: PassJob, robot: DHRobot,
                 q_ref: Array) -> tuple[PassJob, Array, Array, tuple[float, float]]:
    """(job with the corner slowdowns it needs, joint path, s_mm, peak ratios); see the module docstring."""
    tick_s = program.motion.tick_s
    while True:
        poses, s_mm = dry_run(program, job)
        q = solve_pass(job, poses, s_mm, robot, q_ref)
        try:
            return job, q, s_mm, check_rates(job, q, s_mm, robot, tick_s)
        except RateLimitError as exc:
            corner = next((c for c in job.seam.corners if c.start_s_mm - SLOWDOWN_MARGIN_MM <= exc.s_mm
                           <= c.end_s_mm + SLOWDOWN_MARGIN_MM), None)
            if corner is None:
                raise
            slow = {(sd.start_mm, sd.end_mm): sd.speed_mm_s for sd in job.slowdowns}
            key = (corner.start_s_mm, corner.end_s_mm)
            speed = SLOWDOWN_FACTOR * slow.get(key, job.settings.travel_speed_mm_s)
            if speed < TRAVEL_SPEED_MIN_MM_S:
                raise PreflightError(f"{exc} (a corner blend, still at {speed / SLOWDOWN_FACTOR:.2g} mm/s: "
                                     f"raise seam[{job.seam_index}].points[{corner.point}].zone_mm)") from None
            slow[key] = speed
            job = replace(job, slowdowns=tuple(CornerSlowdown(lo, hi, v) for (lo, hi), v in sorted(slow.items())))


def preflight(program: Program) -> FlightPlan:
    """Dry-run and check the whole program; raises :class:`PreflightError` (a ``UserError``)."""
    robot = cell_robot(program)
    q_home = home_position(program, robot)
    plans = []
    q_ref = q_home
    peak_v = peak_a = 0.0
    for job in plan_passes(program):
        if job.weave_limits is not None:        # what no time scaling fixes: a key and a value that work
            try:
                check_fits(job.settings.weave, job.weave_limits, program.motion.tick_s,
                           job.settings.travel_speed_mm_s, "weave", f"seam[{job.seam_index}]")
            except UserError as exc:
                raise PreflightError(str(exc)) from None
        job, q, s_mm, (v, a) = _fitted_pass(program, job, robot, q_ref)
        peak_v, peak_a = max(peak_v, v), max(peak_a, a)
        plans.append(PassPlan(job, q, s_mm))
        q_ref = q[-1]
    return FlightPlan(program, robot, q_home, tuple(plans), peak_v, peak_a)
