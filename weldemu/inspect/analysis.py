"""One inspection of a log: decode, bus summary, arc timeline, faults, paths, weave.

Found passes are matched to the program's planned passes
(:func:`firmware_py.job.plan_passes`) in execution order; a found pass
beyond the plan is measured against its best-fit line.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from canbus.codec import CellCodec
from firmware_py.job import PassJob, plan_passes
from firmware_py.kinematics import DHRobot
from firmware_py.program import Program
from weldemu.inspect.faults import FaultReport, fault_report
from weldemu.inspect.frames import LogData, decode_log
from weldemu.inspect.path import (
    StitchMeasurement,
    TcpPath,
    WeaveFigures,
    chord_deviation_mm,
    feedback_path,
    measure_stitch,
    setpoint_path,
    weave_figures,
)
from weldemu.inspect.summary import BusSummary, summarize
from weldemu.inspect.timeline import ArcTimeline, Pass, arc_timeline, group_passes


@dataclass(frozen=True)
class PassMeasurement:
    """A found pass measured on one path (setpoints or feedback)."""

    pass_number: int
    job: PassJob | None              # the planned pass it is matched to (with --program)
    stitches: tuple[StitchMeasurement, ...]
    figures: WeaveFigures


@dataclass(frozen=True)
class Inspection:
    data: LogData
    bus: BusSummary
    timeline: ArcTimeline
    passes: tuple[Pass, ...]
    faults: FaultReport
    robot: DHRobot
    program: Program | None
    jobs: tuple[PassJob, ...]                          # the program's planned passes (empty without)
    setpoint_path: TcpPath | None
    feedback_path: TcpPath | None
    measured: dict[str, tuple[PassMeasurement, ...]]   # path source -> per pass
    overall: dict[str, WeaveFigures]                   # path source -> all stitches


def _measure(path: TcpPath, passes: tuple[Pass, ...], jobs: tuple[PassJob, ...]) -> tuple[PassMeasurement, ...]:
    out = []
    for k, found in enumerate(passes):
        job = jobs[k] if k < len(jobs) else None
        seam = job.seam if job is not None else None
        stitches = tuple(m for m in (measure_stitch(path, s.number, run, seam) for s in found.stitches
                                     for run in s.runs) if m is not None)
        out.append(PassMeasurement(found.number, job, stitches, weave_figures(list(stitches))))
    return tuple(out)


def inspect_log(path: str | Path, robot: DHRobot, program: Program | None = None,
                dbc_path: str | Path | None = None) -> Inspection:
    """Inspect the log at ``path``; ``robot`` (with its tool) turns joints into TCP poses."""
    codec = CellCodec(dbc_path)
    data = decode_log(path, codec)
    bus, faults = summarize(data), fault_report(data, codec.db)    # before the paths: a lower memory peak
    timeline = arc_timeline(data)
    sp_path, fb_path = setpoint_path(data, robot), feedback_path(data, robot)
    chord = sp_path or fb_path
    passes = group_passes(timeline.stitches,
                          (lambda t0, t1: chord_deviation_mm(chord, t0, t1)) if chord is not None else None)
    jobs = plan_passes(program) if program is not None else ()
    measured, overall = {}, {}
    for p in (sp_path, fb_path):
        if p is None:
            continue
        measured[p.source] = _measure(p, passes, jobs)
        overall[p.source] = weave_figures([s for pm in measured[p.source] for s in pm.stitches])
    return Inspection(data, bus, timeline, passes, faults, robot, program, jobs, sp_path, fb_path, measured,
                      overall)
