"""The series the inspection plots draw, computed from an inspection (pure numpy, no drawing).

Units: mm, s, A, V, m/min as the names say. Paths: the setpoint path (what
the controller commanded) when the log has one, else the drive feedback.

- Seam plane: the plane of the welded samples (arc established). Its first
  axis is their principal direction, oriented along travel; the second is
  the lateral W = T × A of the mean torch axis A (+ = left of travel) when
  the welded samples lie on a line (second singular value below
  ``CURVED_SEAM_RATIO`` of the first; a woven straight seam too), else the
  second principal direction (a curved seam's own plane).
- Offsets: lateral (along W) and normal (along T × W, up away from the
  work) offsets of the weld samples from the carrier (docs/inspect.md,
  "Path and weave") against the pass's seam position (below).
- Folded weave: every whole cycle's samples at their phase
  (t − cycle start)/period in [0, 1).
- Process: commanded current, voltage and wire feed are the ArcCommand
  fields of its mode (ARC_ON: weld fields; CRATER: crater fields; else 0);
  measured: WpsStatus. Each holds until the next frame.
- Seam position: the carrier arc length of every sample from a pass's first
  ARC_ON to its last arc out (the program's seam with ``--program``, else
  the line fitted to the pass's welded samples, 0 at the first of them);
  its speed by a centred difference over a window (FK noise of ~1 µm per
  1 ms sample would be ~1 mm/s point to point).
- Timing: lockstep when every SYNC interval is a whole number of periods
  (the median interval) within ``LOCKSTEP_SPREAD_S``: an emulated log stamps
  every tick on the grid; a missing SYNC is a gap of two periods, not jitter.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from canbus import ids
from canbus.ids import ArcMode
from firmware_py.pattern.multipass import Fillet, VGroove, fillet_face_angle_deg, fillet_to_groove_yz, v_groove_width_mm
from weldemu.inspect.analysis import Inspection
from weldemu.inspect.frames import LogData
from weldemu.inspect.path import StitchMeasurement, TcpPath, line_reference, project_on_seam
from weldemu.inspect.summary import GAP_FACTOR, match_answers
from weldemu.inspect.timeline import ArcRun, StitchEnd

Array = NDArray[np.float64]

CURVED_SEAM_RATIO = 0.05
OUTLINE_HEIGHT = 1.25         # the groove outline reaches a quarter beyond the planned layers or legs
LOCKSTEP_SPREAD_S = 1e-6      # real captures jitter by µs and more; float noise of tick stamps is ~1e-12 s


def plot_path(ins: Inspection) -> TcpPath | None:
    """The path the figures use: what the controller commanded, else what the drives reported."""
    return ins.setpoint_path or ins.feedback_path


def arc_runs(ins: Inspection) -> list[ArcRun]:
    return [run for s in ins.timeline.stitches for run in s.runs]


def _run_end_s(run: ArcRun) -> float:
    return run.arc_out_s if run.arc_out_s is not None else run.weld_end_s


def arc_mask(ins: Inspection, t_s: Array) -> NDArray[np.bool_]:
    """True where the arc is established (first report to arc out)."""
    mask = np.zeros(len(t_s), dtype=bool)
    for run in arc_runs(ins):
        mask |= (t_s >= run.arc_established_s) & (t_s <= _run_end_s(run))
    return mask


# ---- path in the seam plane --------------------------------------------------------------

@dataclass(frozen=True)
class Label:
    u_mm: float
    v_mm: float
    text: str


@dataclass(frozen=True)
class PlaneView:
    """Every path sample in seam-plane coordinates, which pass welds it (0: arc off), labels."""

    u_mm: Array                  # along the seam's principal direction, 0 at the first welded sample
    v_mm: Array                  # across it, in the plane
    off_plane_mm: Array          # distance from the plane (approach lifts and air moves leave it)
    in_pass: NDArray[np.bool_]   # from a pass's first ARC_ON to its last arc out (stitch gaps, back-ups)
    pass_number: NDArray[np.int64]
    stitch_labels: tuple[Label, ...]   # at the start of each arc run: "S2", a restart "S2 r1"


def plane_view(ins: Inspection) -> PlaneView | None:
    path = plot_path(ins)
    if path is None:
        return None
    pass_number = np.zeros(len(path.t_s), dtype=np.int64)
    in_pass = np.zeros(len(path.t_s), dtype=bool)
    for p in ins.passes:
        in_pass[path.window(p.stitches[0].command_on_s, _run_end_s(p.stitches[-1].runs[-1]))] = True
        for s in p.stitches:
            for run in s.runs:
                pass_number[path.window(run.arc_established_s, _run_end_s(run))] = p.number
    welded = pass_number > 0
    pts = path.pos_mm[welded] if welded.sum() >= 2 else path.pos_mm
    origin = pts.mean(axis=0)
    _, sv, vt = np.linalg.svd(pts - origin, full_matrices=False)
    e1 = vt[0] if (pts[-1] - pts[0]) @ vt[0] >= 0 else -vt[0]
    w = np.cross(e1, path.tool_z[welded].mean(axis=0) if welded.any() else path.tool_z.mean(axis=0))
    w /= np.linalg.norm(w)
    # a curved seam's own plane, its second axis on the left of travel like W
    e2 = w if sv[1] < CURVED_SEAM_RATIO * sv[0] else (vt[1] if vt[1] @ w >= 0 else -vt[1])
    rel = path.pos_mm - origin
    u, v = rel @ e1, rel @ e2
    u = u - (u[np.argmax(welded)] if welded.any() else u[0])
    labels = []
    for s in ins.timeline.stitches:
        for k, run in enumerate(s.runs):
            i = min(int(np.searchsorted(path.t_s, run.arc_established_s)), len(u) - 1)
            labels.append(Label(float(u[i]), float(v[i]), f"S{s.number}" + (f" r{k}" if k else "")))
    return PlaneView(u, v, rel @ np.cross(e1, e2), in_pass, pass_number, tuple(labels))


# ---- torch offsets and the folded weave ------------------------------------------------------

@dataclass(frozen=True)
class OffsetTrace:
    pass_number: int
    s_mm: Array
    lateral_mm: Array
    normal_mm: Array


def offset_traces(ins: Inspection) -> list[OffsetTrace]:
    """One trace per measured arc run, from the plotted path, against its pass's seam position
    (:func:`seam_positions`: one axis for all stitches of a pass, with or without the program's seam)."""
    path = plot_path(ins)
    if path is None:
        return []
    positions = {sp.pass_number: sp for sp in seam_positions(ins)}
    out = []
    for pm in ins.measured[path.source]:
        sp = positions.get(pm.pass_number)
        if sp is not None:
            out += [OffsetTrace(pm.pass_number, np.interp(m.t_s, sp.t_s, sp.s_mm), m.lateral_mm, m.normal_mm)
                    for m in pm.stitches]
    return out


def axis_limits(values: Array, min_span: float) -> tuple[float, float]:
    """Limits around ``values`` spanning at least ``min_span`` (centred), 5 % margin beyond the data."""
    lo, hi = float(np.min(values)), float(np.max(values))
    half = max(0.5 * (hi - lo) * 1.1, 0.5 * min_span)
    mid = 0.5 * (lo + hi)
    return mid - half, mid + half


@dataclass(frozen=True)
class FoldedWeave:
    pass_number: int
    cycles: int
    phase: Array          # (t − cycle start)/period in [0, 1), cycle after cycle
    lateral_mm: Array
    normal_mm: Array


def binned_median(phase: Array, values: Array, bins: int) -> tuple[Array, Array]:
    """(bin centres, median of ``values`` per phase bin); NaN in an empty bin."""
    k = np.minimum((phase * bins).astype(np.int64), bins - 1)
    med = np.array([np.median(values[k == b]) if np.any(k == b) else np.nan for b in range(bins)])
    return (np.arange(bins) + 0.5) / bins, med


def fold_cycles(m: StitchMeasurement) -> tuple[Array, Array, Array]:
    """(phase, lateral, normal) of the samples of every whole weave cycle of one measurement."""
    parts = []
    for t0, period in zip(m.cycles.start_s, m.cycles.period_s):
        inside = (m.t_s >= t0) & (m.t_s < t0 + period)
        parts.append(((m.t_s[inside] - t0) / period, m.lateral_mm[inside], m.normal_mm[inside]))
    if not parts:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    return tuple(np.concatenate(col) for col in zip(*parts))  # type: ignore[return-value]


def folded_weave(ins: Inspection) -> list[FoldedWeave]:
    """The folded cycles of each pass that weaves."""
    path = plot_path(ins)
    out = []
    for pm in ins.measured.get(path.source, ()) if path is not None else ():
        folds = [fold_cycles(m) for m in pm.stitches]
        phase = np.concatenate([f[0] for f in folds]) if folds else np.zeros(0)
        if phase.size:
            out.append(FoldedWeave(pm.pass_number, pm.figures.cycles, phase,
                                   np.concatenate([f[1] for f in folds]), np.concatenate([f[2] for f in folds])))
    return out


# ---- process: arc command against the power source ---------------------------------------------

@dataclass(frozen=True)
class ProcessSeries:
    command_t_s: Array
    command_mode: NDArray[np.int64]
    current_cmd_a: Array
    voltage_cmd_v: Array
    wire_feed_cmd_m_min: Array
    status_t_s: Array
    wps_state: NDArray[np.int64]
    current_a: Array
    voltage_v: Array
    wire_feed_m_min: Array


def process_series(data: LogData) -> ProcessSeries:
    arc, wps = data.table("ArcCommand"), data.table("WpsStatus")
    mode = arc["ArcCmd_Mode"].astype(np.int64) if len(arc["t_s"]) else np.zeros(0, dtype=np.int64)

    def commanded(weld: str, crater: str) -> Array:
        if not len(mode):
            return np.zeros(0)
        return np.where(mode == ArcMode.ARC_ON, arc[weld], np.where(mode == ArcMode.CRATER, arc[crater], 0.0))

    def measured(name: str) -> Array:
        return wps[name].astype(float) if len(wps["t_s"]) else np.zeros(0)

    return ProcessSeries(
        arc["t_s"], mode, commanded("ArcCmd_Current", "ArcCmd_CraterCurrent"),
        commanded("ArcCmd_Voltage", "ArcCmd_CraterVoltage"), commanded("ArcCmd_WireFeed", "ArcCmd_CraterWireFeed"),
        wps["t_s"], wps["Wps_State"].astype(np.int64) if len(wps["t_s"]) else np.zeros(0, dtype=np.int64),
        measured("Wps_Current"), measured("Wps_Voltage"), measured("Wps_WireFeed"))


def state_spans(t_s: Array, state: NDArray[np.int64], end_s: float) -> list[tuple[float, float, int]]:
    """(start, duration, state) of each run of equal states; each state holds until the next frame, the last
    until ``end_s``."""
    if not len(t_s):
        return []
    starts = np.concatenate([[0], np.flatnonzero(np.diff(state) != 0) + 1])
    bounds = np.append(t_s[starts], end_s)
    return [(float(bounds[k]), float(bounds[k + 1] - bounds[k]), int(state[i])) for k, i in enumerate(starts)]


@dataclass(frozen=True)
class Marker:
    t_s: float
    kind: str          # "EMCY", "arc lost", "fault", "drive FAULT"
    text: str


def markers(ins: Inspection) -> list[Marker]:
    """EMCY frames (not NO_ERROR), arc losses and fault ends of arc runs, drive FAULT edges, by time."""
    out = [Marker(e.t_s, "EMCY", f"EMCY {e.node} {e.code_name}") for e in ins.faults.emcy if e.code != 0]
    for s in ins.timeline.stitches:
        for run in s.runs:
            if run.end in (StitchEnd.ARC_LOST, StitchEnd.FAULT):
                out.append(Marker(_run_end_s(run), run.end.value, f"S{s.number} {run.end.value}"))
    out += [Marker(e.t_s, "drive FAULT", f"drive {e.joint} FAULT") for e in ins.faults.status_edges
            if e.bit == "FAULT" and e.set]
    return sorted(out, key=lambda m: m.t_s)


# ---- seam position against time -----------------------------------------------------------------

@dataclass(frozen=True)
class SeamPosition:
    pass_number: int
    on_program_seam: bool
    t_s: Array
    s_mm: Array
    welding: NDArray[np.bool_]


def seam_positions(ins: Inspection) -> list[SeamPosition]:
    """Per found pass, the carrier arc length from its first ARC_ON to its last arc out (module rules)."""
    path = plot_path(ins)
    if path is None:
        return []
    out = []
    for k, p in enumerate(ins.passes):
        last = p.stitches[-1].runs[-1]
        sl = path.window(p.stitches[0].command_on_s, _run_end_s(last))
        t, pos = path.t_s[sl], path.pos_mm[sl]
        welding = arc_mask(ins, t)
        if len(t) < 2 or not welding.any():
            continue
        job = ins.jobs[k] if k < len(ins.jobs) else None
        if job is not None:
            s = project_on_seam(job.seam, pos)
        else:
            s = line_reference(pos, path.tool_z[sl], pos[welding]).s_mm
            s = s - s[np.argmax(welding)]
        out.append(SeamPosition(p.number, job is not None, t, s, welding))
    return out


def seam_speed_mm_s(t_s: Array, s_mm: Array, window_s: float) -> Array:
    """ds/dt (mm/s) by the difference over ``window_s`` centred on each sample (shorter at the ends)."""
    lo = np.searchsorted(t_s, t_s - 0.5 * window_s)
    hi = np.minimum(np.searchsorted(t_s, t_s + 0.5 * window_s, "right") - 1, len(t_s) - 1)
    dt = t_s[hi] - t_s[lo]
    return np.where(dt > 0, (s_mm[hi] - s_mm[lo]) / np.where(dt > 0, dt, 1.0), 0.0)


# ---- SYNC and answer timing ----------------------------------------------------------------------

@dataclass(frozen=True)
class Timing:
    sync_t_s: Array                 # time of the SYNC ending each interval
    sync_interval_s: Array
    period_s: float | None          # the median interval
    lockstep: bool
    answer_latency_s: dict[int, Array]   # joint -> answer time − SYNC time, answered SYNCs
    tracking_t_s: Array             # |TCP(feedback) − TCP(setpoint)| at the SYNC times
    tracking_error_mm: Array


def timing(ins: Inspection) -> Timing:
    sync = ins.data.table("SYNC")
    intervals = np.diff(sync["t_s"])
    latency = {}
    for j in range(1, ids.JOINT_COUNT + 1):
        df = ins.data.table(f"DriveFeedback{j}")
        row = match_answers(sync, df, f"DF{j}_Counter")
        ok = row >= 0
        latency[j] = df["t_s"][row[ok]] - sync["t_s"][ok] if ok.any() else np.zeros(0)
    lockstep, period_s = False, float(np.median(intervals)) if intervals.size else None
    if period_s:
        lockstep = float(np.max(np.abs(intervals - period_s * np.round(intervals / period_s)))) < LOCKSTEP_SPREAD_S
    sp, fb = ins.setpoint_path, ins.feedback_path
    if sp is not None and fb is not None:
        on_sp = np.stack([np.interp(fb.t_s, sp.t_s, sp.pos_mm[:, i]) for i in range(3)], axis=1)
        track_t, track = fb.t_s, np.linalg.norm(fb.pos_mm - on_sp, axis=1)
    else:
        track_t, track = np.zeros(0), np.zeros(0)
    return Timing(sync["t_s"][1:], intervals, period_s, lockstep, latency, track_t, track)


def without_gaps(tm: Timing) -> Array:
    """The SYNC intervals that are not gaps (above ``GAP_FACTOR`` periods): the jitter distribution."""
    return tm.sync_interval_s[tm.sync_interval_s <= GAP_FACTOR * tm.period_s] if tm.period_s else np.zeros(0)


# ---- multipass cross-section ----------------------------------------------------------------------

@dataclass(frozen=True)
class BeadPoint:
    pass_number: int
    label: str                        # "L2 B1"
    planned_y_mm: float
    planned_z_mm: float
    measured_y_mm: float | None       # groove frame centre offsets measured on the plotted path
    measured_z_mm: float | None
    weave_half_width_mm: float | None


def cross_section(ins: Inspection) -> list[BeadPoint]:
    """Planned and measured bead positions in the groove frame; empty unless the program has several passes."""
    path = plot_path(ins)
    if len(ins.jobs) < 2:
        return []
    measured = {pm.job.number: pm.figures for pm in ins.measured.get(path.source, ()) if pm.job is not None} \
        if path is not None else {}
    out = []
    for job in ins.jobs:
        bead, fig = job.settings.bead, measured.get(job.number)
        out.append(BeadPoint(job.number, f"L{bead.layer} B{bead.index}", bead.y_mm, bead.z_mm,
                             fig.centre_y_mm if fig else None, fig.centre_z_mm if fig else None,
                             fig.amplitude_mm if fig else None))
    return out


def groove_outline(ins: Inspection) -> tuple[tuple[float, float], ...]:
    """(y, z) mm corners of the first multipass seam's groove (empty without one): a V-groove's walls from
    the root gap to ``OUTLINE_HEIGHT`` × its planned layers; a fillet's floor and wall from the root to
    ``OUTLINE_HEIGHT`` × their legs (docs/multipass.md: the groove frame, z up from the root)."""
    specs = [seam.multipass.groove for seam in ins.program.seams if seam.multipass] if ins.program else []
    if not specs:
        return ()
    groove = specs[0]
    if isinstance(groove, VGroove):
        top_mm = OUTLINE_HEIGHT * groove.layers * groove.layer_height_mm
        half_top_mm = 0.5 * v_groove_width_mm(top_mm, groove.angle_deg, groove.root_gap_mm)
        half_gap_mm = 0.5 * groove.root_gap_mm
        return ((-half_top_mm, top_mm), (-half_gap_mm, 0.0), (half_gap_mm, 0.0), (half_top_mm, top_mm))
    assert isinstance(groove, Fillet)
    face = fillet_face_angle_deg(groove.floor_leg_mm, groove.wall_leg_mm)
    return (fillet_to_groove_yz(OUTLINE_HEIGHT * groove.floor_leg_mm, 0.0, face, groove.wall_side),
            (0.0, 0.0), fillet_to_groove_yz(0.0, OUTLINE_HEIGHT * groove.wall_leg_mm, face, groove.wall_side))
