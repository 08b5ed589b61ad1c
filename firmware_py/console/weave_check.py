"""The check of a live ``$WEAVE`` change: the rest of the pass, dry-run and checked as pre-flight does.

:func:`check_rest_of_pass` steps a copy of the pass being welded
(:meth:`CellSequencer.pass_snapshot`, the change already requested on it)
to the pass's end through the same :class:`firmware_py.job.PassRuntime`
code as the loop, with pre-flight's nominal power source, solves the IK
along the torch poses from the joints' current setpoints and checks every
sample and tick-to-tick step against the joint limits, the velocity and
the acceleration limits (:mod:`firmware_py.preflight`). The change's blend
is part of the stepped path, so the check covers it.

It costs about as much per tick as the loop's own pass work (~0.1 ms), so a
long pass takes seconds: the console runs it in a worker thread unless the
cell runs on emulated time (docs/console.md, Live weave changes).
"""
from __future__ import annotations

import threading
from array import array
from collections.abc import Sequence

import numpy as np

from firmware_py.job import PassRuntime
from firmware_py.kinematics import DHRobot, UnreachablePoseError
from firmware_py.pattern.stitch import ArcMode, StitchState
from firmware_py.preflight import MAX_PASS_TICKS, NominalPowerSource, PreflightError, check_rates

ARC_ON_PRIMING_LIMIT = 10_000     # ticks; the nominal source reports the arc after ARC_DETECT_S


class CheckAbandoned(Exception):
    """The check was cancelled (the run ended, the console closed)."""


class ChangeTooLate(PreflightError):
    """The pass ends before the change would apply."""


def check_rest_of_pass(runtime: PassRuntime, q_rad: Sequence[float], mode: ArcMode, arc_established: bool,
                       robot: DHRobot, tick_s: float, cancel: threading.Event | None = None) -> None:
    """Dry-run ``runtime`` (a copy: it is used up) to the end of its pass; raise PreflightError at the
    first limit the joint path from ``q_rad`` would break, ChangeTooLate if the requested change never
    applies, CheckAbandoned when ``cancel`` is set. ``mode``/``arc_established``: the live arc now."""
    source = NominalPowerSource(tick_s)
    if arc_established:          # the arc burns already: the nominal source must not light it anew
        for _ in range(ARC_ON_PRIMING_LIMIT):
            if source.feedback(ArcMode.ARC_ON).arc_established:
                break
    job = runtime.job
    rows = array("d")        # the top three rows of each pose, packed: 96 bytes a tick
    s_mm = array("d")
    while not runtime.finished:
        cmd, pose = runtime.step(source.feedback(mode))
        mode = cmd.mode
        rows.extend(pose[0])
        rows.extend(pose[1])
        rows.extend(pose[2])
        s_mm.append(cmd.s_mm)
        if cancel is not None and cancel.is_set():
            raise CheckAbandoned()
        if len(s_mm) > MAX_PASS_TICKS:
            raise PreflightError(f"{job.label}: does not finish within {MAX_PASS_TICKS} ticks")
    if runtime.sequencer.state is StitchState.FAULT:
        raise PreflightError(f"{job.label}: the sequence faults even with a nominal power source "
                             f"({runtime.sequencer.fault.value})")
    weave = runtime.torch.weave
    if weave.change_pending:
        raise ChangeTooLate(f"{job.label}: the pass ends at weave cycle {weave.cycles}, before the change applies")
    if not s_mm:
        return
    poses = np.zeros((len(s_mm), 4, 4))
    poses[:, :3, :] = np.frombuffer(rows, dtype=np.float64).reshape(-1, 3, 4)
    poses[:, 3, 3] = 1.0
    start = np.asarray(q_rad, dtype=float)
    try:
        q = robot.ik_nearest_path(poses, start)
    except UnreachablePoseError as exc:
        k = exc.pose_index if exc.pose_index is not None else 0
        raise PreflightError(f"{job.label}: unreachable at {s_mm[k]:.1f} mm along {job.seam_name} ({exc})") from None
    samples = np.frombuffer(s_mm, dtype=np.float64)
    check_rates(job, np.vstack([start, q]), np.concatenate([samples[:1], samples]), robot, tick_s)
