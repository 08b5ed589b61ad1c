"""A weld program turned into the ordered list of passes the controller runs.

:func:`plan_passes` expands every seam into its passes (one, or the beads of
its multi-pass plan, in execution order) with their resolved settings.
:meth:`PassJob.runtime` builds the stateful per-pass objects (stitch
sequencer, weave generator, torch path); the live run and the pre-flight
dry run both step passes through :meth:`PassRuntime.step`, so they follow
exactly the same torch path code.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from firmware_py.pattern.seam import Seam
from firmware_py.pattern.stitch import ArcFeedback, StitchCommand, StitchSequencer, StitchSpan, StitchState
from firmware_py.pattern.weave import WeaveGenerator
from firmware_py.program import PassSettings, Program
from firmware_py.torch import TorchPath
from firmware_py.weave_limits import WeaveLimits, cell_robot, derive_limits, with_limits

# Speed (docs/run_speed.md): the per-tick code compares module-level names, never an enum member
# looked up on its class (the enum metaclass's attribute hook slows every lookup on the class).
_WELD = StitchState.WELD


@dataclass(frozen=True)
class CornerSlowdown:
    """A stretch of the seam (a corner blend) welded at ``speed_mm_s`` below the travel speed: pre-flight's
    answer to a corner the joints cannot follow at full speed (:func:`firmware_py.preflight.preflight`)."""

    start_mm: float
    end_mm: float
    speed_mm_s: float


@dataclass(frozen=True)
class PassJob:
    """One run along one seam: which seam, which bead, with which settings."""

    number: int                 # 1-based position in the whole program
    seam_index: int
    seam_name: str
    seam: Seam
    settings: PassSettings
    stitches: tuple[StitchSpan, ...]
    weave_phase_continuous: bool
    interpass_wait_s: float
    skipped_stitch: StitchSpan | None = None     # the remainder at the seam end left unwelded (the layout's)
    skipped_reason: str = ""
    slowdowns: tuple[CornerSlowdown, ...] = ()
    weave_limits: WeaveLimits | None = None     # what the arm allows the weave here (None: no weave)

    @property
    def label(self) -> str:
        bead = self.settings.bead
        return f"{self.seam_name} pass {self.number} (layer {bead.layer} bead {bead.index})"

    def runtime(self, program: Program) -> "PassRuntime":
        motion = replace(program.motion, travel_speed_mm_s=self.settings.travel_speed_mm_s)
        weave = WeaveGenerator(self.settings.weave, motion.tick_s, motion.travel_speed_mm_s)
        sequencer = StitchSequencer(
            self.stitches, self.settings.arc, program.crater, motion, program.arc_loss,
            weave_enabled=self.settings.weave.enabled, weave_phase_continuous=self.weave_phase_continuous,
            stops_mm=self.seam.stops_mm,
        )
        torch = TorchPath(self.seam, self.settings.bead, weave, self.stitches[0].start_mm, motion.tick_s)
        return PassRuntime(self, sequencer, torch, motion.tick_s)


class PassRuntime:
    """The stateful objects of one pass, stepped once per tick."""

    def __init__(self, job: PassJob, sequencer: StitchSequencer, torch: TorchPath, tick_s: float) -> None:
        self.job = job
        self.sequencer = sequencer
        self.torch = torch
        motion = sequencer.motion
        self._feed = 1.0
        self._feed_step = motion.accel_mm_s2 * tick_s / motion.travel_speed_mm_s
        self._s_mm = job.stitches[0].start_mm
        # A slowdown is entered at its speed: the feed starts falling this far ahead (the braking distance
        # at the motion acceleration and two ticks), and it applies to WELD only.
        v = motion.travel_speed_mm_s
        self._slow = tuple((sd.start_mm - (v * v / (2.0 * motion.accel_mm_s2) + 2.0 * v * tick_s),
                            sd.end_mm + 2.0 * v * tick_s, sd.speed_mm_s / v) for sd in job.slowdowns)

    def start_pose(self) -> NDArray[np.float64]:
        """T_base_tcp (m) where the pass begins: above the first stitch by the approach lift."""
        return self.torch.pose_at(self.job.stitches[0].start_mm, self.sequencer.motion.approach_lift_mm)

    def step(self, feedback: ArcFeedback, feed_scale: float = 1.0) -> tuple[StitchCommand, list[list[float]]]:
        """One tick: weave, stitch sequencer, torch pose (T_base_tcp as 4 rows of 4 floats, metres).

        ``feed_scale`` (0..1) scales the carrier's travel on top of the
        weave's own robot-stop holds (0: feed hold).
        """
        welding = self.sequencer.state is _WELD
        motion = self.sequencer.motion
        # The carrier's feed follows holds (robot-stop dwell, feed hold) and corner slowdowns at the
        # motion acceleration, never in one tick: a step from travel speed to 0 would be an acceleration
        # of v/dt (7 m/s^2 at 7 mm/s), beyond the joints. A robot-stop dwell is anticipated, so the
        # carrier is at rest when the dwell begins rather than creeping into it.
        target = feed_scale
        if self._slow and welding:
            target = min([target] + [ratio for lo, hi, ratio in self._slow if lo <= self._s_mm <= hi])
        stop = self.torch.weave.robot_stop_feed(motion.travel_speed_mm_s, motion.accel_mm_s2) if welding else 1.0
        self._feed = min(max(target, self._feed - self._feed_step), self._feed + self._feed_step, stop)
        cmd = self.sequencer.step(feedback, feed_scale=self._feed)
        self.torch.weave_step(welding, cmd.s_mm)
        self._s_mm = cmd.s_mm
        return cmd, self.torch.pose(cmd)

    @property
    def finished(self) -> bool:
        return self.sequencer.finished


def plan_passes(program: Program) -> tuple[PassJob, ...]:
    """Every pass of the program in execution order."""
    jobs: list[PassJob] = []
    robot = None
    for seam_index, seam_spec in enumerate(program.seams):
        seam = seam_spec.geometry()
        layout = seam_spec.stitch.layout(seam.length_mm, f"seam[{seam_index}].stitch")
        wait_s = seam_spec.multipass.interpass_wait_s if seam_spec.multipass else 0.0
        for settings in program.passes(seam_index):
            limits = None
            if settings.weave.enabled:      # the weave's limits from the arm at this bead's poses
                robot = robot or cell_robot(program)
                limits = derive_limits(robot, seam, settings.bead, program.robot.home_rad(),
                                       settings.travel_speed_mm_s, program.motion.accel_mm_s2)
                settings = replace(settings, weave=with_limits(settings.weave, limits))
            jobs.append(PassJob(len(jobs) + 1, seam_index, seam_spec.name, seam, settings, layout.spans,
                                seam_spec.stitch.weave_phase_continuous, wait_s, layout.skipped,
                                layout.skipped_reason, weave_limits=limits))
    return tuple(jobs)
