"""One PNG of an inspection (matplotlib, Agg backend, no display needed).

Panels: top view (x-y) and 3-D view of the TCP path from the setpoints with
the welded (arc established) parts highlighted; lateral offset against time
with the arc-established intervals shaded; joint setpoints (deg) against
time; the SYNC period histogram (µs); the distance between the TCP of the
drive feedback and of the setpoints (µm) against time.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from canbus.errors import UserError
from weldemu.inspect.analysis import Inspection
from weldemu.inspect.timeline import ArcRun

ARC_COLOUR = "tab:red"
AIR_COLOUR = "0.6"
MAX_PLOT_POINTS = 20000   # decimation keeps the PNG fast to draw for long logs
HIST_MIN_BIN_US = 1.0
HIST_MAX_BINS = 200
ZOOM_MARGIN = 0.08
ZOOM_MIN_MM = 5.0


def _step(n: int) -> int:
    return max(1, n // MAX_PLOT_POINTS)


def _arc_runs(ins: Inspection) -> list[ArcRun]:
    return [run for s in ins.timeline.stitches for run in s.runs]


def _arc_mask(ins: Inspection, t_s: np.ndarray) -> np.ndarray:
    mask = np.zeros(len(t_s), dtype=bool)
    for s in _arc_runs(ins):
        end = s.arc_out_s if s.arc_out_s is not None else s.weld_end_s
        mask |= (t_s >= s.arc_established_s) & (t_s <= end)
    return mask


def _zoom_to(ax, points_mm: np.ndarray) -> None:
    """Equal-aspect x-y limits around ``points_mm`` with a margin."""
    lo, hi = points_mm[:, :2].min(axis=0), points_mm[:, :2].max(axis=0)
    half = max(0.5 * float(np.max(hi - lo)) * (1 + 2 * ZOOM_MARGIN), ZOOM_MIN_MM)
    mid = 0.5 * (lo + hi)
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_aspect("equal")


def _shade_arc(ax, ins: Inspection) -> None:
    for k, s in enumerate(_arc_runs(ins)):
        end = s.arc_out_s if s.arc_out_s is not None else s.weld_end_s
        ax.axvspan(s.arc_established_s, end, color=ARC_COLOUR, alpha=0.12, lw=0,
                   label="arc established" if k == 0 else None)


def plot_inspection(ins: Inspection, out: str | Path) -> None:
    """Write the figure to ``out`` (PNG); ``UserError`` if it cannot be written."""
    fig = plt.figure(figsize=(16, 12), layout="constrained")
    fig.suptitle(f"weldemu inspect: {ins.data.path.name} ({ins.bus.duration_s:.1f} s, "
                 f"{len(ins.timeline.stitches)} stitches, {len(ins.passes)} passes)")
    grid = fig.add_gridspec(3, 2)
    path = ins.setpoint_path or ins.feedback_path
    ax_top = fig.add_subplot(grid[0, 0])
    ax_3d = fig.add_subplot(grid[0, 1], projection="3d")
    if path is not None:
        k = _step(len(path.t_s))
        p, on = path.pos_mm[::k], _arc_mask(ins, path.t_s[::k])
        ax_top.plot(p[:, 0], p[:, 1], color=AIR_COLOUR, lw=0.8, label="TCP (setpoints)")
        ax_top.plot(np.where(on, p[:, 0], np.nan), np.where(on, p[:, 1], np.nan), color=ARC_COLOUR, lw=0.8,
                    label="arc established")
        ax_3d.plot(p[:, 0], p[:, 1], p[:, 2], color=AIR_COLOUR, lw=0.6)
        ax_3d.plot(np.where(on, p[:, 0], np.nan), np.where(on, p[:, 1], np.nan), np.where(on, p[:, 2], np.nan),
                   color=ARC_COLOUR, lw=0.8)
        ax_top.legend(loc="best", fontsize=8)
        _zoom_to(ax_top, p[on] if on.any() else p)
        span = np.ptp(p, axis=0)
        ax_3d.set_box_aspect(np.maximum(span, 1e-3 * span.max() + 1e-9))
    ax_top.set(title="top view of the welded region", xlabel="x (mm)", ylabel="y (mm)")
    ax_3d.set(title="3-D view", xlabel="x (mm)", ylabel="y (mm)", zlabel="z (mm)")

    ax_lat = fig.add_subplot(grid[1, 0])
    _shade_arc(ax_lat, ins)
    for source, per_pass in ins.measured.items():
        colour = "tab:blue" if source == "JointSetpoints" else "tab:green"
        for n, pm in enumerate(per_pass):
            for m, st in enumerate(pm.stitches):
                k = _step(len(st.t_s))
                ax_lat.plot(st.t_s[::k], st.lateral_mm[::k], color=colour, lw=0.6,
                            label=source if n == 0 and m == 0 else None)
    reference = "program seam" if ins.program is not None else "best-fit line per stitch"
    ax_lat.set(title=f"lateral offset from the {reference} (+ = left of travel)", xlabel="t (s)",
               ylabel="lateral (mm)")
    ax_lat.legend(loc="upper right", fontsize=8)

    ax_q = fig.add_subplot(grid[1, 1])
    if path is not None:
        k = _step(len(path.t_s))
        for j in range(path.q_rad.shape[1]):
            ax_q.plot(path.t_s[::k], np.degrees(path.q_rad[::k, j]), lw=0.8, label=f"J{j + 1}")
        ax_q.legend(loc="upper right", fontsize=8, ncol=3)
    _shade_arc(ax_q, ins)
    ax_q.set(title=f"joint angles ({path.source if path is not None else 'none'})", xlabel="t (s)",
             ylabel="angle (deg)")

    ax_h = fig.add_subplot(grid[2, 0])
    intervals_us = ins.bus.sync_intervals_s * 1e6
    if intervals_us.size:
        # emulated logs have float-noise-only jitter: bins no narrower than HIST_MIN_BIN_US
        lo, hi = float(intervals_us.min()), float(intervals_us.max())
        n_bins = int(min(HIST_MAX_BINS, max(1, np.ceil((hi - lo) / HIST_MIN_BIN_US))))
        centre, half = 0.5 * (lo + hi), 0.5 * max(hi - lo, n_bins * HIST_MIN_BIN_US)
        ax_h.hist(intervals_us, bins=n_bins, range=(centre - half, centre + half), color="tab:purple", log=True)
        ax_h.ticklabel_format(axis="x", useOffset=False, style="plain")
    ax_h.set(title=f"SYNC period ({ins.bus.sync_count} SYNCs, {len(ins.bus.sync_gaps)} gaps)",
             xlabel="interval (µs)", ylabel="count")

    ax_d = fig.add_subplot(grid[2, 1])
    sp, fb = ins.setpoint_path, ins.feedback_path
    if sp is not None and fb is not None:
        pos = np.stack([np.interp(fb.t_s, sp.t_s, sp.pos_mm[:, i]) for i in range(3)], axis=1)
        dist_um = np.linalg.norm(fb.pos_mm - pos, axis=1) * 1000.0
        k = _step(len(fb.t_s))
        ax_d.plot(fb.t_s[::k], dist_um[::k], color="tab:orange", lw=0.6)
    _shade_arc(ax_d, ins)
    ax_d.set(title="|TCP(feedback) − TCP(setpoint)| at the SYNC time", xlabel="t (s)", ylabel="distance (µm)")
    try:
        fig.savefig(out, dpi=90)
    except OSError as exc:
        raise UserError(f"--plot: cannot write {out}: {exc.strerror}") from None
    finally:
        plt.close(fig)
