"""The inspection as text for people and as a JSON-ready dict for machines.

Units are in every key and column (``_s``, ``_ms``, ``_mm``, ``_hz``,
``_mm_s``, ``_rad``); ``null`` / ``-`` where a figure cannot be measured.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

from weldemu.inspect.analysis import Inspection, PassMeasurement
from weldemu.inspect.checks import Check
from weldemu.inspect.compare import Comparison, compare_pass
from weldemu.inspect.path import WeaveFigures
from weldemu.inspect.timeline import ArcRun, Stitch

MAX_EVENTS_SHOWN = 60
MAX_ROWS_SHOWN = 20


def _f(value: float | None, fmt: str = ".3f") -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else format(value, fmt)


def _comparisons(ins: Inspection, pm: PassMeasurement) -> tuple[Comparison, ...]:
    if pm.job is None or ins.program is None:
        return ()
    return compare_pass(pm.job, pm.figures, ins.program.motion)


# ---- JSON -------------------------------------------------------------------------------

def _figures_dict(fig: WeaveFigures) -> dict[str, Any]:
    return dataclasses.asdict(fig)


def _pass_dict(ins: Inspection, pm: PassMeasurement) -> dict[str, Any]:
    return {
        "pass": pm.pass_number,
        "planned": pm.job.label if pm.job is not None else None,
        "figures": _figures_dict(pm.figures),
        "stitches": [{"stitch": s.stitch, "start_s": s.start_s, "duration_s": s.duration_s,
                      "weld_length_mm": s.weld_length_mm, "start_mm": s.start_mm, "end_mm": s.end_mm,
                      "travel_speed_mm_s": s.travel_speed_mm_s, "cycles": len(s.cycles),
                      "centre_y_mm": s.centre_y_mm, "centre_z_mm": s.centre_z_mm} for s in pm.stitches],
        "comparison": [{"quantity": c.quantity, "unit": c.unit, "expected": c.expected, "measured": c.measured,
                        "difference": c.difference} for c in _comparisons(ins, pm)],
    }


def _run_dict(run: ArcRun) -> dict[str, Any]:
    return {**dataclasses.asdict(run), "end": run.end.value}


def _stitch_dict(stitch: Stitch) -> dict[str, Any]:
    """The stitch as its last run ends it, with its first run's start and every run."""
    return {"number": stitch.number, "command_on_s": stitch.command_on_s,
            "arc_established_s": stitch.arc_established_s, "crater_s": stitch.crater_s,
            "command_off_s": stitch.command_off_s, "arc_out_s": stitch.arc_out_s, "end": stitch.end.value,
            "weld_end_s": stitch.weld_end_s, "weld_duration_s": stitch.weld_duration_s,
            "restarts": stitch.restarts, "runs": [_run_dict(r) for r in stitch.runs]}


def to_dict(ins: Inspection, checks: tuple[Check, ...] | None = None) -> dict[str, Any]:
    """Everything the text report shows, as plain JSON types; with ``checks``, the verdicts too."""
    bus = ins.bus
    verdicts = {} if checks is None else {
        "passed": all(c.passed for c in checks),
        "checks": [{"name": c.name, "unit": c.unit, "measured": c.measured, "expected": c.expected,
                    "tolerance": c.tolerance, "passed": c.passed} for c in checks]}
    return {
        "log": str(ins.data.path),
        "robot": ins.robot.name,
        "program": ins.program.name if ins.program is not None else None,
        "frames": bus.frame_count,
        "duration_s": bus.duration_s,
        "frames_per_message": bus.counts,
        "rejected": bus.rejected,
        "rejection_examples": list(bus.rejection_examples),
        "error_frames": bus.error_frames,
        "sync": {"count": bus.sync_count, "period_s": bus.sync_period_s, "missing": bus.sync_missing,
                 "gaps": [dataclasses.asdict(g) for g in bus.sync_gaps],
                 "setpoints_unmatched": bus.setpoints_unmatched},
        "drives": [dataclasses.asdict(d) for d in bus.drives],
        "lost_total": bus.lost_total,
        "late_total": bus.late_total,
        "counters": [dataclasses.asdict(c) for c in bus.counters],
        "arc_events": [dataclasses.asdict(e) for e in ins.timeline.events],
        "stitches": [_stitch_dict(s) for s in ins.timeline.stitches],
        "restarts": sum(s.restarts for s in ins.timeline.stitches),
        "failed_ignitions_s": list(ins.timeline.failed_ignitions),
        "arc_on_s": ins.timeline.arc_on_s,
        "passes": [{"pass": p.number, "stitches": [s.number for s in p.stitches], "start_s": p.start_s,
                    "end_s": p.end_s} for p in ins.passes],
        "emcy": [dataclasses.asdict(e) for e in ins.faults.emcy],
        "drive_status_edges": [dataclasses.asdict(e) for e in ins.faults.status_edges],
        "max_following_error_rad": {str(k): v for k, v in ins.faults.max_following_error_rad.items()},
        "heartbeats": [dataclasses.asdict(h) for h in ins.faults.heartbeats],
        "weave": {source: {"overall": _figures_dict(ins.overall[source]),
                           "passes": [_pass_dict(ins, pm) for pm in per_pass]}
                  for source, per_pass in ins.measured.items()},
        **verdicts,
    }


# ---- text -------------------------------------------------------------------------------

def _bus_lines(ins: Inspection) -> list[str]:
    bus = ins.bus
    lines = [f"log {ins.data.path}: {bus.frame_count} frames over {bus.duration_s:.3f} s",
             "frames per message:"]
    lines += [f"  {name:<22} {n:>8}" for name, n in bus.counts.items()]
    if bus.rejected or bus.error_frames:
        lines.append(f"rejected by a receiver's checks: {bus.rejected or 'none'}; error frames {bus.error_frames}")
        lines += [f"  {e}" for e in bus.rejection_examples]
    period = f"{bus.sync_period_s * 1e3:.3f} ms" if bus.sync_period_s else "-"
    lines.append(f"SYNC: {bus.sync_count} frames, period {period}, {len(bus.sync_gaps)} gaps "
                 f"(> 1.5 periods, {bus.sync_missing} slots missing); "
                 f"SYNCs without JointSetpoints of the same counter: {bus.setpoints_unmatched}")
    for gap in bus.sync_gaps[:MAX_ROWS_SHOWN]:
        lines.append(f"  gap at {gap.t_s:.6f} s: {gap.interval_s * 1e3:.3f} ms ({gap.missing} missing)")
    lines.append(f"drive answers to SYNC: lost {bus.lost_total}, late {bus.late_total}")
    for d in bus.drives:
        lines.append(f"  drive {d.joint}: answered {d.answered}, late {d.late}, lost {d.lost}, "
                     f"pending at end {d.pending_at_end}, before first answer {d.before_first_answer}, "
                     f"latency median {_f(d.latency_median_ms)} ms max {_f(d.latency_max_ms)} ms")
        if d.lost_counters_first:
            lines.append("    first lost (t s, counter): " +
                         ", ".join(f"({t:.3f}, {c})" for t, c in d.lost_counters_first[:8]))
    bad = [c for c in bus.counters if c.stale or c.jumps]
    lines.append("counters: " + ("all +1 per frame" if not bad else
                                  "; ".join(f"{c.message} stale {c.stale} jumps {c.jumps}" for c in bad)))
    return lines


def _arc_lines(ins: Inspection) -> list[str]:
    tl = ins.timeline
    lines = [f"arc timeline ({len(tl.events)} events, arc established {tl.arc_on_s:.3f} s):"]
    shown = tl.events[:MAX_EVENTS_SHOWN]
    lines += [f"  {e.t_s:10.3f} s  {e.source:<10} {e.text}" for e in shown]
    if len(tl.events) > len(shown):
        lines.append(f"  ... {len(tl.events) - len(shown)} more (--json lists all)")
    if tl.failed_ignitions:
        lines.append("failed ignition attempts at: " + ", ".join(f"{t:.3f} s" for t in tl.failed_ignitions))
    restarts = sum(s.restarts for s in tl.stitches)
    lines.append(f"stitches found: {len(tl.stitches)}, arc-loss restarts {restarts}")
    for s in tl.stitches[:MAX_ROWS_SHOWN]:
        lines.append(f"  stitch {s.number}: ARC_ON {s.command_on_s:.3f} s, arc {s.arc_established_s:.3f} s, "
                     f"crater {_f(s.crater_s)} s, off {_f(s.command_off_s)} s, arc out {_f(s.arc_out_s)} s, "
                     f"weld {s.weld_duration_s:.3f} s, {s.end.value}"
                     + "".join(f"; arc lost {_f(r.arc_out_s)} s, restarted {r2.arc_established_s:.3f} s"
                               for r, r2 in zip(s.runs, s.runs[1:])))
    lines.append(f"passes found: {len(ins.passes)}")
    for p in ins.passes:
        lines.append(f"  pass {p.number}: stitches {', '.join(str(s.number) for s in p.stitches)} "
                     f"({p.start_s:.3f}..{p.end_s:.3f} s)")
    return lines


def _fault_lines(ins: Inspection) -> list[str]:
    f = ins.faults
    lines = [f"EMCY frames: {len(f.emcy)}"]
    lines += [f"  {e.t_s:10.3f} s  {e.node:<10} {e.code_name} (0x{e.code:04X}) register 0x{e.register:02X} "
              f"info {e.info}" for e in f.emcy[:MAX_ROWS_SHOWN]]
    lines.append(f"drive status faults/warnings: {len(f.status_edges)} edges")
    lines += [f"  {e.t_s:10.3f} s  drive {e.joint} {e.bit} {'set' if e.set else 'cleared'}"
              for e in f.status_edges[:MAX_ROWS_SHOWN]]
    if f.max_following_error_rad:
        lines.append("max |following error| mrad: " + ", ".join(
            f"J{j} {v * 1e3:.2f}" for j, v in f.max_following_error_rad.items()))
    silent = [h for h in f.heartbeats if h.silent_from_s is not None]
    lines.append(f"heartbeats: {len(f.heartbeats)} nodes" +
                 ("".join(f"; {h.node} silent after {h.silent_from_s:.3f} s" for h in silent) if silent else
                  ", none fell silent"))
    return lines


def _figures_line(label: str, fig: WeaveFigures) -> str:
    return (f"{label}: {fig.stitches} stitches, {fig.cycles} cycles, amplitude {_f(fig.amplitude_mm)} mm, "
            f"cycle frequency {_f(fig.frequency_hz, '.4f')} Hz, dwell left {_f(fig.dwell_left_s)} s "
            f"right {_f(fig.dwell_right_s)} s, travel {_f(fig.travel_speed_mm_s)} mm/s")


def _path_lines(ins: Inspection) -> list[str]:
    lines = []
    reference = "the program's seam" if ins.program is not None else "the best-fit line of each stitch"
    for source, per_pass in ins.measured.items():
        lines.append(f"TCP path from {source} (robot {ins.robot.name}), lateral offsets from {reference}:")
        lines.append("  " + _figures_line("all", ins.overall[source]))
        for pm in per_pass:
            planned = f" = {pm.job.label}" if pm.job is not None else ""
            lines.append("  " + _figures_line(f"pass {pm.pass_number}{planned}", pm.figures))
            comps = _comparisons(ins, pm)
            if comps and source == "JointSetpoints":
                lines.append(f"    {'quantity':<30}{'expected':>12}{'measured':>12}{'difference':>12}")
                lines += [f"    {c.quantity + ' (' + c.unit + ')':<30}{_f(c.expected, '.4f'):>12}"
                          f"{_f(c.measured, '.4f'):>12}{_f(c.difference, '+.4f'):>12}" for c in comps]
    if not ins.measured:
        lines.append("TCP path: no JointSetpoints or complete drive feedback in the log")
    return lines


def check_lines(checks: tuple[Check, ...]) -> list[str]:
    """The verdict line, then one line per failed check with measured against expected."""
    failed = [c for c in checks if not c.passed]
    lines = [f"checks: {len(checks) - len(failed)} of {len(checks)} passed" + (f", {len(failed)} FAILED" if failed
                                                                           else "")]
    return lines + [f"  FAIL {c.line()}" for c in failed]


def format_text(ins: Inspection) -> str:
    """The human summary printed by ``weldemu inspect``."""
    return "\n".join(_bus_lines(ins) + _arc_lines(ins) + _fault_lines(ins) + _path_lines(ins))
