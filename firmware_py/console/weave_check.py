"""The check of a live ``$WEAVE`` change: the rest of the pass, dry-run and checked as pre-flight does.

:func:`check_rest_of_pass` steps a copy of the pass being welded
(:meth:`CellSequencer.pass_snapshot`, the change already requested on it)
to the pass's end with pre-flight's own dry run (:func:`firmware_py.preflight.step_to_end`,
the loop's code and the nominal power source), solves the IK along the torch
poses from the joints' current setpoints and checks every sample and
tick-to-tick step against the joint limits, the velocity and the
acceleration limits as pre-flight does. The change's blend
is part of the stepped path, so the check covers it.

It costs about as much per tick as the loop's own pass work (~0.1 ms), so a
long pass takes seconds: the console runs it in a worker thread unless the
cell runs on emulated time (docs/console.md, Live weave changes).
"""
from __future__ import annotations

import threading
from collections.abc import Sequence

import numpy as np

from firmware_py.job import PassRuntime
from firmware_py.kinematics import DHRobot
from firmware_py.pattern.stitch import ArcMode
from firmware_py.preflight import NominalPowerSource, PreflightError, check_rates, solve_pass, step_to_end

ARC_ON_PRIMING_LIMIT = 10_000     # ticks; the nominal source reports the arc after ARC_DETECT_S


class ChangeTooLate(PreflightError):
    """The pass ends before the change would apply."""


def check_rest_of_pass(runtime: PassRuntime, q_rad: Sequence[float], mode: ArcMode, arc_established: bool,
                       robot: DHRobot, tick_s: float, cancel: threading.Event | None = None) -> None:
    """Dry-run ``runtime`` (a copy: it is used up) to the end of its pass; raise PreflightError at the
    first limit the joint path from ``q_rad`` would break, ChangeTooLate if the requested change never
    applies, DryRunCancelled when ``cancel`` is set. ``mode``/``arc_established``: the live arc now."""
    source = NominalPowerSource(tick_s)
    if arc_established:          # the arc burns already: the nominal source must not light it anew
        for _ in range(ARC_ON_PRIMING_LIMIT):
            if source.feedback(ArcMode.ARC_ON).arc_established:
                break
    job = runtime.job
    poses, s_mm = step_to_end(runtime, source, mode, cancel=cancel)
    weave = runtime.torch.weave
    if weave.change_pending:
        raise ChangeTooLate(f"{job.label}: the pass ends at weave cycle {weave.cycles}, before the change applies")
    if not len(s_mm):
        return
    start = np.asarray(q_rad, dtype=float)
    q = solve_pass(job, poses, s_mm, robot, start)
    check_rates(job, np.vstack([start, q]), np.concatenate([s_mm[:1], s_mm]), robot, tick_s)
