"""The inspection's figures: named PNG files in one directory (matplotlib, Agg backend).

``path.png``      the seam(s) in the seam plane, equal aspect; welded parts per pass, air moves faint
``offsets.png``   lateral and normal (height) torch offsets against seam distance; one folded weave cycle
``process.png``   current, voltage, wire feed commanded vs measured; ArcCommand / WPS state timeline
``seam_position.png``  carrier arc length and its speed against time (back-step, restart, ramp-down)
``timing.png``    SYNC intervals and drive answer latencies (or the lockstep statement); TCP tracking error
``cross_section.png``  planned and measured beads in the groove frame (programs with several passes only)

The series come from :mod:`weldemu.inspect.series`; this module only draws.
Faults (EMCY, arc lost, fault ends, drive FAULT) are vertical lines on every
time axis, one colour per kind.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from canbus.errors import UserError
from canbus.ids import ArcMode
from canbus.nodes.wps import WpsState
from weldemu.inspect import series
from weldemu.inspect.analysis import Inspection

DPI = 100
MAX_PLOT_POINTS = 200_000        # decimation keeps long logs quick to draw; 1 ms samples below this are kept
OFFSET_MIN_SPAN_MM = 0.1         # the 1 µrad joint quantisation is < 1 µm of TCP: never shown as an oscillation
SPEED_WINDOW_S = 0.02
PLANE_BAND_MM = 1.0              # approach lifts and air moves leave the seam plane by far more
FOLD_BINS = 100
PASS_COLOURS = plt.get_cmap("tab10").colors
AIR_COLOUR = "0.75"
MARKER_COLOURS = {"EMCY": "tab:red", "arc lost": "tab:orange", "fault": "tab:purple", "drive FAULT": "black"}
MODE_COLOURS = {ArcMode.OFF: "0.9", ArcMode.GAS: "tab:cyan", ArcMode.ARC_ON: "tab:red", ArcMode.CRATER: "tab:orange",
                ArcMode.WIRE_INCH: "tab:olive", ArcMode.WIRE_RETRACT: "tab:brown"}
STATE_COLOURS = {WpsState.IDLE: "0.9", WpsState.PREFLOW: "tab:cyan", WpsState.IGNITION: "gold",
                 WpsState.WELD: "tab:red", WpsState.CRATER: "tab:orange", WpsState.BURNBACK: "tab:pink",
                 WpsState.POSTFLOW: "tab:blue", WpsState.FAULT: "black"}


def _step(n: int) -> int:
    return max(1, -(-n // MAX_PLOT_POINTS))


def _colour(pass_number: int) -> tuple[float, float, float]:
    return PASS_COLOURS[(pass_number - 1) % len(PASS_COLOURS)]


def _pass_label(ins: Inspection, pass_number: int) -> str:
    k = pass_number - 1
    if k < len(ins.jobs) and len(ins.jobs) > 1:
        bead = ins.jobs[k].settings.bead
        return f"pass {pass_number} (L{bead.layer} B{bead.index})"
    return f"pass {pass_number}"


def _mark_faults(axes: list[Axes], ins: Inspection) -> None:
    """Vertical lines at every fault marker; one legend entry per kind on the first axes."""
    seen: set[str] = set()
    for m in series.markers(ins):
        for k, ax in enumerate(axes):
            first = k == 0 and m.kind not in seen
            ax.axvline(m.t_s, color=MARKER_COLOURS[m.kind], lw=0.9, ls="--", label=m.kind if first else None)
        seen.add(m.kind)


def _label_welds(ax: Axes, ins: Inspection) -> None:
    """``P<n>`` at each pass's start on a time axis (several passes), else ``S<n>`` at each stitch's arc start;
    the axis gets 15 % headroom for them."""
    marks = ([(p.start_s, f"P{p.number}") for p in ins.passes] if len(ins.passes) > 1 else
             [(s.arc_established_s, f"S{s.number}") for s in ins.timeline.stitches])
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi + 0.15 * (hi - lo))
    for t_s, text in marks:
        ax.text(t_s, 0.98, text, transform=ax.get_xaxis_transform(), va="top", fontsize=8, color="0.25")


def _no_data(ax: Axes, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.4")


# ---- figures -----------------------------------------------------------------------------------

def _path_figure(ins: Inspection) -> Figure:
    view = series.plane_view(ins)
    if view is None:
        fig, ax = plt.subplots(figsize=(13, 4), layout="constrained")
        _no_data(ax, "no TCP path in the log")
        return fig
    welded = view.pass_number > 0
    u_span, v_span = (float(np.ptp(x[welded] if welded.any() else x)) for x in (view.u_mm, view.v_mm))
    # equal aspect: the figure's height follows the seam's across/along extent, within readable bounds
    fig, ax = plt.subplots(figsize=(13, float(np.clip(2.0 + 11.0 * v_span / max(u_span, 1e-9), 3.5, 9.0))),
                           layout="constrained")
    k = _step(len(view.u_mm))
    u, v, passes = view.u_mm[::k], view.v_mm[::k], view.pass_number[::k]
    # without a weld there is no seam plane: the plane of the whole path, every sample
    on_plane = ((np.abs(view.off_plane_mm[::k]) <= PLANE_BAND_MM) & view.in_pass[::k] if welded.any()
                else np.ones(len(u), dtype=bool))
    ax.plot(np.where(on_plane, u, np.nan), np.where(on_plane, v, np.nan), color=AIR_COLOUR, lw=0.6,
            label="arc off in the seam plane (gaps, back-ups)" if welded.any() else "TCP, arc off")
    for p in ins.passes:
        on = passes == p.number
        ax.plot(np.where(on, u, np.nan), np.where(on, v, np.nan), color=_colour(p.number), lw=1.0,
                label=_pass_label(ins, p.number))
    ax.set_aspect("equal", adjustable="datalim")
    # one stitch per pass (multipass): the legend names the passes, labels would pile up at the start
    labels = view.stitch_labels if len(view.stitch_labels) > len(ins.passes) else ()
    for n, lab in enumerate(labels):
        # alternate above and below so neighbouring stitch labels do not collide
        ax.annotate(lab.text, (lab.u_mm, lab.v_mm), xytext=(0, 14 if n % 2 == 0 else -18),
                    textcoords="offset points", ha="center", fontsize=8,
                    arrowprops={"arrowstyle": "-", "color": "0.5", "lw": 0.5})
    source = "setpoints" if ins.setpoint_path is not None else "drive feedback"
    title = (f"TCP path in the seam plane ({source}; arc off: only moves along the seam within a pass"
             + ("; S = arc start, r = arc-loss restart)" if labels else ")") if welded.any() else
             f"no weld in the log: the TCP path ({source}) in the plane of its principal directions")
    ax.set(title=title,
           xlabel="along the seam (mm)", ylabel="across, + = left of travel (mm)")
    fig.legend(loc="outside lower center", fontsize=8, ncol=4)
    return fig


def _offsets_figure(ins: Inspection) -> Figure:
    fig, axes = plt.subplots(2, 2, figsize=(14, 7), layout="constrained", width_ratios=(3, 1),
                             sharex="col", squeeze=False)
    (ax_lat, ax_fl), (ax_nor, ax_fn) = axes
    traces = series.offset_traces(ins)
    reference = "the program's seam" if ins.program is not None else "the best-fit line of each stitch"
    for ax, attr, what in ((ax_lat, "lateral_mm", "lateral, + = left (mm)"),
                           (ax_nor, "normal_mm", "normal, + = up from the work (mm)")):
        seen: set[int] = set()
        for tr in traces:
            k = _step(len(tr.s_mm))
            ax.plot(tr.s_mm[::k], getattr(tr, attr)[::k], color=_colour(tr.pass_number), lw=0.6,
                    label=_pass_label(ins, tr.pass_number) if tr.pass_number not in seen else None)
            seen.add(tr.pass_number)
        if traces:
            ax.set_ylim(*series.axis_limits(np.concatenate([getattr(t, attr) for t in traces]), OFFSET_MIN_SPAN_MM))
        else:
            _no_data(ax, "no weld interval measured")
        if traces:
            ptp_mm = max(float(np.ptp(getattr(t, attr))) for t in traces)
            what += f"\npeak-to-peak {ptp_mm * 1000:.1f} µm" if ptp_mm < 0.1 else f"\npeak-to-peak {ptp_mm:.3f} mm"
        ax.set_ylabel(what)
    ax_lat.set_title(f"torch offset from {reference} over the weld intervals "
                     f"(axis span ≥ {OFFSET_MIN_SPAN_MM * 1000:.0f} µm)")
    several = len(ins.passes) > 1
    if several:
        fig.legend(*ax_lat.get_legend_handles_labels(), loc="outside lower center", fontsize=8, ncol=6)
    ax_nor.set_xlabel("seam distance (mm)" if ins.program is not None else
                      "distance along the pass's fitted line (mm)")

    folds = series.folded_weave(ins)
    for ax, attr in ((ax_fl, "lateral_mm"), (ax_fn, "normal_mm")):
        for f in folds:
            values = getattr(f, attr)
            k = _step(len(f.phase))
            ax.plot(f.phase[::k], values[::k], ",", color=_colour(f.pass_number), alpha=0.3)
            centres, med = series.binned_median(f.phase, values, FOLD_BINS)
            ax.plot(centres, med, color=_colour(f.pass_number), lw=1.5,
                    label=f"{_pass_label(ins, f.pass_number)}: {f.cycles} cycles")
        if folds:
            ax.set_ylim(*series.axis_limits(np.concatenate([getattr(f, attr) for f in folds]), OFFSET_MIN_SPAN_MM))
        else:
            _no_data(ax, "no weave cycles")
        ax.set_xlim(0.0, 1.0)
    ax_fl.set_title(f"one cycle: {sum(f.cycles for f in folds)} folded, line = median" if folds
                    else "one weave cycle")
    ax_fn.set_xlabel("cycle phase (from the upward centre crossing)")
    if folds and several:
        ax_fl.legend(loc="lower left", fontsize=7)
    return fig


def _process_figure(ins: Inspection) -> Figure:
    fig, axes = plt.subplots(4, 1, figsize=(14, 9), layout="constrained", sharex=True,
                             height_ratios=(3, 3, 3, 1.4))
    ps = series.process_series(ins.data)
    rows = ((ps.current_cmd_a, ps.current_a, "current (A)"), (ps.voltage_cmd_v, ps.voltage_v, "voltage (V)"),
            (ps.wire_feed_cmd_m_min, ps.wire_feed_m_min, "wire feed (m/min)"))
    for ax, (cmd, meas, unit), colour in zip(axes, rows, ("tab:red", "tab:blue", "tab:green")):
        ax.plot(ps.status_t_s, meas, drawstyle="steps-post", color=colour, lw=0.8, label="measured (WpsStatus)")
        ax.plot(ps.command_t_s, cmd, drawstyle="steps-post", color="black", lw=0.8, ls="--",
                label="commanded (ArcCommand)")
        ax.set_ylabel(unit)
    end_s = ins.data.last_t_s
    ax_state = axes[3]
    for y, (t, values, colours) in enumerate(((ps.status_t_s, ps.wps_state, STATE_COLOURS),
                                              (ps.command_t_s, ps.command_mode, MODE_COLOURS))):
        for start, width, value in series.state_spans(t, values, end_s):
            ax_state.broken_barh([(start, width)], (y + 0.1, 0.8), color=colours.get(value, "white"), lw=0)
    ax_state.set_yticks([0.5, 1.5], ["WPS state", "ArcCommand"])
    ax_state.set_ylim(0, 2)
    modes, states = set(ps.command_mode.tolist()), set(ps.wps_state.tolist())
    legend = [(c, f"ArcCommand {e.name}") for e, c in MODE_COLOURS.items() if e in modes] + \
             [(c, f"WPS {e.name}") for e, c in STATE_COLOURS.items() if e in states]
    if legend:
        ax_state.legend([plt.Rectangle((0, 0), 1, 1, color=c) for c, _ in legend], [n for _, n in legend],
                        loc="upper left", bbox_to_anchor=(1.0, 1.6), fontsize=7, ncol=2)
    _mark_faults(list(axes), ins)
    _label_welds(axes[0], ins)
    axes[0].legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    axes[0].set_title("arc process: commanded (dashed) against measured by the power source")
    ax_state.set_xlabel("t (s)")
    return fig


def _seam_position_figure(ins: Inspection) -> Figure:
    fig, (ax_s, ax_v) = plt.subplots(2, 1, figsize=(14, 7), layout="constrained", sharex=True)
    positions = series.seam_positions(ins)
    speeds = [series.seam_speed_mm_s(sp.t_s, sp.s_mm, SPEED_WINDOW_S) for sp in positions]
    for sp, speed in zip(positions, speeds):
        k = _step(len(sp.t_s))
        t, s, v, on = sp.t_s[::k], sp.s_mm[::k], speed[::k], sp.welding[::k]
        ax_s.plot(t, s, color=AIR_COLOUR, lw=0.8)
        ax_s.plot(t, np.where(on, s, np.nan), color=_colour(sp.pass_number), lw=1.4,
                  label=f"{_pass_label(ins, sp.pass_number)}, arc established")
        ax_v.plot(t, v, color=AIR_COLOUR, lw=0.6)
        ax_v.plot(t, np.where(on, v, np.nan), color=_colour(sp.pass_number), lw=0.9)
    if positions:
        # air moves (150 mm/s) would squash the weld speed and its ramps: scale to the welding samples
        top = 1.3 * max(max(float(np.abs(v[sp.welding]).max()) for v, sp in zip(speeds, positions)), 0.1)
        backwards = min(float(v.min()) for v in speeds) < -0.05 * top   # a back-step or restart back-up
        ax_v.set_ylim(-top if backwards else -0.1 * top, top)
    else:
        _no_data(ax_s, "no weld in the log")
    _mark_faults([ax_s, ax_v], ins)
    _label_welds(ax_s, ins)
    on_seam = any(sp.on_program_seam for sp in positions)
    ax_s.set(title="seam position of the TCP from each pass's first ARC_ON to its last arc out (grey: arc off)",
             ylabel="seam distance (mm)" if on_seam else "distance along the pass's fitted line (mm)")
    ax_v.set(title=f"travel speed along the seam ({SPEED_WINDOW_S * 1000:.0f} ms difference; faster air moves "
                   f"off scale)",
             ylabel="speed (mm/s)", xlabel="t (s)")
    if positions:
        fig.legend(*ax_s.get_legend_handles_labels(), loc="outside lower center", fontsize=8, ncol=6)
    return fig


def _timing_figure(ins: Inspection) -> Figure:
    tm = series.timing(ins)
    bus = ins.bus
    fig = plt.figure(figsize=(14, 7), layout="constrained")
    grid = fig.add_gridspec(2, 2, height_ratios=(1, 2) if tm.lockstep else (1, 1))
    counts = (f"answers lost {bus.lost_total}, late {bus.late_total}; SYNC gaps {len(bus.sync_gaps)}, "
              f"slots missing {bus.sync_missing}")
    if tm.lockstep or tm.period_s is None:
        ax_track = fig.add_subplot(grid[1, :])
        ax = fig.add_subplot(grid[0, :])
        ax.axis("off")
        if tm.period_s is not None:
            latencies = np.concatenate(list(tm.answer_latency_s.values()))
            answers = (f"drive answers {latencies.min() * 1e3:.3f} to {latencies.max() * 1e3:.3f} ms after their "
                       f"SYNC" if latencies.size else "no drive answers")
            text = (f"lockstep: every SYNC interval is a whole number of {tm.period_s * 1e3:.3f} ms periods "
                    f"(within {series.LOCKSTEP_SPREAD_S * 1e6:g} µs): an emulated log on the tick grid, no jitter "
                    f"to show\n{answers}; {counts}")
        else:
            text = "no SYNC frames in the log"
        ax.text(0.5, 0.5, text, ha="center", va="center", fontsize=11, transform=ax.transAxes)
    else:
        ax_t, ax_h = fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[0, 1])
        ax_l, ax_track = fig.add_subplot(grid[1, 0]), fig.add_subplot(grid[1, 1])
        k = _step(len(tm.sync_t_s))
        ax_t.plot(tm.sync_t_s[::k], tm.sync_interval_s[::k] * 1e6, ".", ms=1.5, color="tab:purple")
        ax_t.set(title=f"SYNC interval ({counts})", xlabel="t (s)", ylabel="interval (µs)")
        core = series.without_gaps(tm)
        ax_h.hist(core * 1e6, bins=100, log=True, color="tab:purple")
        ax_h.set(title=f"SYNC interval histogram ({tm.sync_interval_s.size - core.size} gaps left out)",
                 xlabel="interval (µs)", ylabel="count")
        for joint, lat in tm.answer_latency_s.items():
            if lat.size:
                ax_l.hist(lat * 1e6, bins=100, histtype="step", log=True, lw=0.8, label=f"drive {joint}")
        ax_l.set(title="drive answer latency (answer − SYNC time)", xlabel="latency (µs)", ylabel="count")
        ax_l.legend(fontsize=7, ncol=2)
    if tm.tracking_t_s.size:
        k = _step(len(tm.tracking_t_s))
        ax_track.plot(tm.tracking_t_s[::k], tm.tracking_error_mm[::k] * 1000.0, color="tab:orange", lw=0.6)
        ax_track.set_ylim(-0.05, max(1.0, 1.1 * float(tm.tracking_error_mm.max()) * 1000.0))
    else:
        _no_data(ax_track, "needs JointSetpoints and complete drive feedback")
    _mark_faults([ax_track], ins)
    ax_track.set(title="|TCP(drive feedback) − TCP(setpoint)| at the SYNC time", xlabel="t (s)",
                 ylabel="distance (µm)")
    return fig


def _cross_section_figure(ins: Inspection) -> Figure | None:
    beads = series.cross_section(ins)
    if not beads:
        return None
    fig, ax = plt.subplots(figsize=(8, 7), layout="constrained")
    for b in beads:
        colour = _colour(b.pass_number)
        ax.plot(b.planned_y_mm, b.planned_z_mm, "o", mfc="none", mec=colour, ms=10)
        if b.measured_y_mm is not None and b.measured_z_mm is not None:
            ax.errorbar(b.measured_y_mm, b.measured_z_mm, xerr=b.weave_half_width_mm, fmt="x", color=colour,
                        ms=8, capsize=3)
        ax.annotate(f"P{b.pass_number} {b.label}", (b.planned_y_mm, b.planned_z_mm), xytext=(8, 8),
                    textcoords="offset points", fontsize=8, color=colour)
    outline = series.groove_outline(ins)
    if outline:
        ax.plot(*zip(*outline), color="0.3", lw=1.2, label="groove (planned geometry)")
    else:
        ax.axhline(0.0, color="0.6", lw=0.6)
    ax.plot([], [], "o", mfc="none", mec="0.3", label="planned bead offset")
    ax.plot([], [], "x", color="0.3", label="measured centre (bar: weave amplitude)")
    ax.margins(0.15)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set(title="multipass cross-section (groove frame, seen along travel)",
           xlabel="y, + = left of travel (mm)", ylabel="z, up from the root (mm)")
    fig.legend(loc="outside lower center", fontsize=8, ncol=3)
    return fig


FIGURES = {"path": _path_figure, "offsets": _offsets_figure, "process": _process_figure,
           "seam_position": _seam_position_figure, "timing": _timing_figure, "cross_section": _cross_section_figure}


def prepare_plot_dir(directory: Path) -> None:
    """Create ``directory`` (parents too); ``UserError`` naming it if that fails or it is not writable."""
    if directory.suffix.lower() == ".png":
        raise UserError(f"--plot: takes a directory for {', '.join(n + '.png' for n in FIGURES)}; "
                        f"got the file name {directory}")
    try:
        directory.mkdir(parents=True, exist_ok=True)
        probe = directory / ".weldemu-write-test"
        probe.touch()
        probe.unlink()
    except OSError as exc:
        raise UserError(f"--plot: cannot write to {directory}: {exc.strerror or exc}") from None


def write_plots(ins: Inspection, directory: Path) -> list[Path]:
    """Write the figures of ``ins`` as ``<name>.png`` into ``directory``; the paths written, in order."""
    prepare_plot_dir(directory)
    written = []
    for name, build in FIGURES.items():
        fig = build(ins)
        if fig is None:
            continue
        fig.suptitle(f"{ins.data.path.name}: {name.replace('_', ' ')}", fontsize=10, x=0.01, ha="left")
        out = directory / f"{name}.png"
        try:
            fig.savefig(out, dpi=DPI)
        except OSError as exc:
            raise UserError(f"--plot: cannot write {out}: {exc.strerror or exc}") from None
        finally:
            plt.close(fig)
        written.append(out)
    return written
