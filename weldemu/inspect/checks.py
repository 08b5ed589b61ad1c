"""Pass/fail verdicts of an inspection, for ``weldemu inspect --check`` (docs/inspect.md, "Checks").

Bus and arc checks need only the log: no lost or late drive answers, no
missing SYNC, every counter +1 per frame, nothing rejected, no error frame,
no EMCY, no drive FAULT, no node fallen silent, no arc-loss restart, every
stitch ended as commanded. With the program the measured figures are set against it: the
number of passes and stitches, each stitch's length and crater time, and
per pass the travel speed, centre offsets and weave figures of
:func:`weldemu.inspect.compare.compare_pass`, each within a tolerance below.
The figures come from the setpoint path (what the controller commanded)
when the log has one, else from the drive feedback.
"""
from __future__ import annotations

from dataclasses import dataclass

from firmware_py.job import PassJob
from firmware_py.pattern.stitch import CraterSettings
from weldemu.inspect.analysis import Inspection, PassMeasurement
from weldemu.inspect.compare import compare_pass
from weldemu.inspect.path import seam_extent_mm
from weldemu.inspect.timeline import Stitch, StitchEnd

# Tolerances, the reason for each in docs/inspect.md ("Checks").
AMPLITUDE_TOL_MM = 0.02
AMPLITUDE_TOL_REL = 0.02
FREQUENCY_TOL_REL = 0.01
DWELL_TOL_S = 0.003
SPEED_TOL_REL = 0.01
CENTRE_TOL_MM = 0.05
STITCH_LENGTH_TOL_MM = 0.5
CRATER_TOL_TICKS = 2

#: compare_pass quantity -> (check name, tolerance as a function of the expected value)
FIGURE_TOLERANCES = {
    "travel speed": ("travel speed", lambda e: SPEED_TOL_REL * abs(e)),
    "centre y (groove, left)": ("centre y", lambda e: CENTRE_TOL_MM),
    "centre z (groove, up)": ("centre z", lambda e: CENTRE_TOL_MM),
    "weave amplitude": ("weave amplitude", lambda e: max(AMPLITUDE_TOL_MM, AMPLITUDE_TOL_REL * abs(e))),
    "weave cycle frequency": ("weave cycle frequency", lambda e: FREQUENCY_TOL_REL * abs(e)),
    "dwell left": ("dwell left", lambda e: DWELL_TOL_S),
    "dwell right": ("dwell right", lambda e: DWELL_TOL_S),
}


@dataclass(frozen=True)
class Check:
    """One verdict: ``passed`` when |measured − expected| <= tolerance (equal for text values)."""

    name: str
    unit: str
    measured: float | int | str | None
    expected: float | int | str | None
    tolerance: float | None
    passed: bool

    def line(self) -> str:
        """``name: measured X unit, expected Y ± T unit`` for the text report."""
        unit = f" {self.unit}" if self.unit else ""
        tol = f" ± {_num(self.tolerance)}" if self.tolerance else ""
        return f"{self.name}: measured {_num(self.measured)}{unit}, expected {_num(self.expected)}{tol}{unit}"


def _num(value: float | int | str | None) -> str:
    if value is None:
        return "none"
    if isinstance(value, float):
        return f"{value:.4g}" if abs(value) >= 1e-3 or value == 0.0 else f"{value:.3e}"
    return str(value)


def _within(name: str, unit: str, measured: float | None, expected: float, tolerance: float) -> Check:
    # 1e-9 absorbs float noise on exact expectations; an unmeasurable figure fails
    passed = measured is not None and abs(measured - expected) <= tolerance + 1e-9
    return Check(name, unit, measured, expected, tolerance, passed)


def _none(name: str, measured: int) -> Check:
    return Check(name, "", measured, 0, 0, measured == 0)


def bus_checks(ins: Inspection) -> list[Check]:
    """Checks that need only the log."""
    bus, faults = ins.bus, ins.faults
    checks = [Check("frames in log", "", bus.frame_count, "at least 1", None, bus.frame_count > 0),
              _none("lost drive answers", bus.lost_total),
              _none("late drive answers", bus.late_total),
              _none("missing SYNC slots", bus.sync_missing)]
    for c in bus.counters:
        checks += [_none(f"stale counter {c.message}", c.stale), _none(f"counter jumps {c.message}", c.jumps)]
    checks += [_none("rejected frames", sum(bus.rejected.values())),
               _none("error frames", bus.error_frames),
               _none("EMCY frames", sum(1 for e in faults.emcy if e.code != 0)),
               _none("drive FAULT edges", sum(1 for e in faults.status_edges if e.bit == "FAULT" and e.set)),
               _none("nodes fallen silent", sum(1 for h in faults.heartbeats if h.silent_from_s is not None))]
    checks.append(_none("arc-loss restarts", sum(s.restarts for s in ins.timeline.stitches)))
    checks += [Check(f"stitch {s.number} end", "", s.end.value, StitchEnd.COMMANDED.value, None,
                     s.end is StitchEnd.COMMANDED) for s in ins.timeline.stitches]
    return checks


def expected_crater_s(crater: CraterSettings, travel_speed_mm_s: float, accel_mm_s2: float) -> float:
    """ArcCommand CRATER to OFF: ``time_s``; a back-step adds its trapezoid move (d/v + v/a, or 2√(d/a))."""
    if crater.mode != "back_step":
        return crater.time_s
    d, v, a = crater.back_step_mm, crater.back_step_speed_mm_s or travel_speed_mm_s, accel_mm_s2
    move_s = d / v + v / a if d >= v * v / a else 2.0 * (d / a) ** 0.5
    return crater.time_s + move_s


def _stitch_checks(ins: Inspection, pm: PassMeasurement, job: PassJob, found: tuple[Stitch, ...]) -> list[Check]:
    program = ins.program
    assert program is not None
    tick_s = program.motion.tick_s
    path = ins.setpoint_path or ins.feedback_path
    crater_s = expected_crater_s(program.crater, job.settings.travel_speed_mm_s, program.motion.accel_mm_s2)
    label = f"pass {pm.pass_number}"
    checks = [Check(f"{label} stitches", "", len(found), len(job.stitches), 0, len(found) == len(job.stitches))]
    for i, (stitch, span) in enumerate(zip(found, job.stitches), start=1):
        end_s = stitch.command_off_s if stitch.command_off_s is not None else stitch.weld_end_s
        extent = seam_extent_mm(path, job.seam, stitch.arc_established_s, end_s) if path is not None else None
        checks.append(_within(f"{label} stitch {i} length", "mm",
                              extent[1] - extent[0] if extent is not None else None, span.length_mm,
                              STITCH_LENGTH_TOL_MM))
        crater = (stitch.command_off_s - stitch.crater_s
                  if stitch.crater_s is not None and stitch.command_off_s is not None else None)
        checks.append(_within(f"{label} stitch {i} crater time", "s", crater, crater_s, CRATER_TOL_TICKS * tick_s))
    return checks


def program_checks(ins: Inspection) -> list[Check]:
    """The measured figures against the program (empty without one)."""
    if ins.program is None:
        return []
    tick_s = ins.program.motion.tick_s
    jobs = ins.jobs
    checks = [Check("passes", "", len(ins.passes), len(jobs), 0, len(ins.passes) == len(jobs))]
    source = "JointSetpoints" if "JointSetpoints" in ins.measured else "DriveFeedback"
    for found, pm in zip(ins.passes, ins.measured.get(source, ())):
        if pm.job is None:
            continue
        checks += _stitch_checks(ins, pm, pm.job, found.stitches)
        for row in compare_pass(pm.job, pm.figures, ins.program.motion):
            if row.expected is None:
                continue
            name, tolerance = FIGURE_TOLERANCES[row.quantity]
            checks.append(_within(f"pass {pm.pass_number} {name}", row.unit, row.measured, row.expected,
                                  tolerance(row.expected) + row.slack))
    return checks


def run_checks(ins: Inspection) -> tuple[Check, ...]:
    """Every verdict of ``--check``: bus and arc, then (with a program) the measured figures."""
    return tuple(bus_checks(ins) + program_checks(ins))
