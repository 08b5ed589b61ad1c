"""TCP path by forward kinematics, and the weave measured on it.

Frames and units: base frame, millimetres, seconds; joint angles rad.

Paths
- ``setpoint_path``: FK of every JointSetpoints frame (SP_J1..6), at its
  timestamp.
- ``feedback_path``: FK of the DF<n>_ActualPos answering each SYNC (see
  :func:`weldemu.inspect.summary.match_answers`), for SYNCs answered by all
  six drives, at the SYNC's timestamp.

Reference (the carrier) and lateral offset, per stitch weld interval
- Without a seam: the best-fit straight line of the interval's TCP points
  (principal axis, SVD), T oriented along travel. A weave biases that fit
  (every cycle is left first, then right: the samples correlate lateral
  with s, a tilt of ~ −A·λ/(2π)/(L²/12) rad), so with two or more weave
  cycles the line is fitted again to the cycle centroids (mean TCP over
  each whole cycle, on the carrier for a symmetric weave). With the program's seam:
  each point is projected onto the seam polyline (nearest point), giving
  the arc length s, the carrier point and T there.
- Lateral direction W = (T × A)/|T × A| with A the FK tool z axis of the
  sample (the weave generator's convention: +W = left of travel for a
  torch pointing down). Lateral offset = (p − carrier)·W; normal (height)
  offset = (p − carrier)·(T × W), up along the torch, away from the work.
- With a seam the centre offsets in the groove frame (y across/left, z up
  from the root) of (p − carrier): the median over whole weave cycles of
  each cycle's mid-range (max + min)/2, or the median of the samples
  without weave.

Weave, per cycle (``measure_cycles``)
- Centre line c0 = (p98 + p2)/2 of the lateral signal; cycles run from one
  upward crossing of c0 to the next (a Schmitt trigger with ±25 % of the
  half range rejects noise and centre dwells; the crossing time is
  interpolated linearly).
- Amplitude = (max − min)/2 of the cycle; centre = (max + min)/2; the
  cycle frequency = 1/period. Reported figures are medians over cycles.
- Dwell at the left (max, +W) and right (min) extreme: t(δ) is the time the
  signal stays within δ of the extreme (interpolated band edges). A dwell D
  followed and preceded by smooth (parabolic) turns gives t(δ) = D + k·√δ,
  so D = 2·t(δ) − t(4δ) removes the turn-around time. δ = 0.25 % of the
  cycle's amplitude, at least ``DWELL_BAND_MIN_MM``.
- Travel speed = least-squares slope of the arc length s (along T) against
  time over the weld interval.
"""
from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from canbus import ids
from firmware_py.kinematics import DHRobot
from firmware_py.pattern.seam import Seam
from weldemu.inspect.frames import LogData
from weldemu.inspect.summary import match_answers
from weldemu.inspect.timeline import ArcRun

Array = NDArray[np.float64]

M_TO_MM = 1000.0
MIN_WEAVE_MM = 0.05           # half range below this: no weave
HYSTERESIS = 0.25             # of the half range, for the centre crossings
DWELL_BAND = 0.0025           # δ as a fraction of the cycle amplitude: 4δ within the shortest corner blends
DWELL_BAND_MIN_MM = 0.005     # above the FK noise of 1 µrad joint quantisation
MIN_SAMPLES = 10
FK_CHUNK_SAMPLES = 1 << 13    # rows per fk_batch call


@dataclass(frozen=True)
class TcpPath:
    """TCP positions and tool axes over time."""

    source: str          # "JointSetpoints" or "DriveFeedback"
    t_s: Array           # (N,)
    pos_mm: Array        # (N, 3)
    tool_z: Array        # (N, 3) unit tool z (torch axis), base frame

    def window(self, t0_s: float, t1_s: float) -> slice:
        """Rows with t0 <= t <= t1 (times are non-decreasing)."""
        return slice(int(np.searchsorted(self.t_s, t0_s, "left")), int(np.searchsorted(self.t_s, t1_s, "right")))


def _fk_path(source: str, t_s: Array, joints_rad: Callable[[slice], Array], robot: DHRobot) -> TcpPath | None:
    """FK of the rows at ``t_s``; ``joints_rad(rows)`` gives a slice of rows' (n, 6) joint angles (rad).
    A chunk of rows at a time: fk_batch's intermediates are 768 bytes a row, and no (N, 6) copy of the
    joints is made."""
    if len(t_s) == 0:
        return None
    pos_mm, tool_z = np.empty((len(t_s), 3)), np.empty((len(t_s), 3))
    for start in range(0, len(t_s), FK_CHUNK_SAMPLES):
        rows = slice(start, start + FK_CHUNK_SAMPLES)
        poses = robot.fk_batch(joints_rad(rows))
        pos_mm[rows], tool_z[rows] = poses[:, :3, 3] * M_TO_MM, poses[:, :3, 2]
    return TcpPath(source, t_s, pos_mm, tool_z)


def setpoint_path(data: LogData, robot: DHRobot) -> TcpPath | None:
    """FK of every JointSetpoints frame (None if the log has none)."""
    sp = data.table("JointSetpoints")
    return _fk_path("JointSetpoints", sp["t_s"],
                    lambda rows: np.stack([sp[f"SP_J{j}"][rows] for j in range(1, ids.JOINT_COUNT + 1)], axis=1),
                    robot)


def feedback_path(data: LogData, robot: DHRobot) -> TcpPath | None:
    """FK of the actual positions answering each SYNC answered by all six drives."""
    sync = data.table("SYNC")
    if len(sync["t_s"]) == 0:
        return None
    # int32 answer rows halve their memory (a drive's table of 2**31 rows would take ~75 GB of columns)
    answers, ok = [], np.ones(len(sync["t_s"]), dtype=bool)
    for j in range(1, ids.JOINT_COUNT + 1):
        answers.append(match_answers(sync, data.table(f"DriveFeedback{j}"), f"DF{j}_Counter").astype(np.int32))
        ok &= answers[-1] >= 0
    if not ok.any():   # a drive never answered: its table may be empty
        return None
    answers = [row[ok] for row in answers]
    positions = [data.table(f"DriveFeedback{j}")[f"DF{j}_ActualPos"] for j in range(1, ids.JOINT_COUNT + 1)]
    return _fk_path("DriveFeedback", sync["t_s"][ok],
                    lambda rows: np.stack([q[row[rows]] for q, row in zip(positions, answers)], axis=1), robot)


def chord_deviation_mm(path: TcpPath, t0_s: float, t1_s: float) -> float | None:
    """Largest distance (mm) of the path between t0 and t1 from the chord joining its ends."""
    p = path.pos_mm[path.window(t0_s, t1_s)]
    if len(p) < 2:
        return None
    chord = p[-1] - p[0]
    length = float(np.linalg.norm(chord))
    rel = p - p[0]
    if length < 1e-9:
        return float(np.max(np.linalg.norm(rel, axis=1)))
    along = np.clip(rel @ chord / length, 0.0, length)
    return float(np.max(np.linalg.norm(rel - along[:, None] * (chord / length), axis=1)))


# ---- reference line / seam --------------------------------------------------------------

@dataclass(frozen=True)
class Reference:
    """Carrier coordinates of path samples: arc length, lateral, groove offsets."""

    s_mm: Array          # along the carrier
    lateral_mm: Array    # along W = T x A
    normal_mm: Array     # along T x W: up, away from the work
    groove_y_mm: Array | None   # seam only: along the groove frame y (left)
    groove_z_mm: Array | None   # seam only: along the groove frame z (up from the root)


def _lateral_normal_mm(rel_mm: Array, tangent: Array, tool_z: Array) -> tuple[Array, Array]:
    """Offsets of ``rel_mm`` along W = T x A / |T x A| and along T x W (a unit vector: T ⊥ W)."""
    w = np.cross(tangent, tool_z)
    w /= np.linalg.norm(w, axis=-1, keepdims=True)
    return np.sum(rel_mm * w, axis=1), np.sum(rel_mm * np.cross(tangent, w), axis=1)


def line_reference(pos_mm: Array, tool_z: Array, anchors_mm: Array | None = None) -> Reference:
    """Straight-line carrier fitted (SVD) to ``anchors_mm`` (default: the points themselves).

    T is oriented from the first point to the last.
    """
    fitted = pos_mm if anchors_mm is None else anchors_mm
    centroid = fitted.mean(axis=0)
    _, _, vt = np.linalg.svd(fitted - centroid, full_matrices=False)
    t = vt[0] if (pos_mm[-1] - pos_mm[0]) @ vt[0] >= 0 else -vt[0]
    rel = pos_mm - centroid
    return Reference(rel @ t, *_lateral_normal_mm(rel, np.broadcast_to(t, tool_z.shape), tool_z), None, None)


def cycle_centroids(t_s: Array, pos_mm: Array, cycles: WeaveCycles) -> Array:
    """(K, 3) mean TCP position over each whole weave cycle: on the carrier for a symmetric weave."""
    return np.array([pos_mm[(t_s >= t0) & (t_s < t0 + period)].mean(axis=0)
                     for t0, period in zip(cycles.start_s, cycles.period_s)])


#: Spacing of the seam samples the projection starts from: on a 40 mm radius arc their chords leave the
#: arc by < 1 um, and the step along the tangent that follows is exact on lines and second-order on arcs.
PROJECTION_SPACING_MM = 0.5


def project_on_seam(seam: Seam, pos_mm: Array) -> Array:
    """Arc length (mm) of the nearest seam point of each position, on lines and circular segments alike:
    the nearest of seam samples every ``PROJECTION_SPACING_MM`` (a KD-tree), refined by one step along
    the seam's tangent there (at most one spacing: near a corner it stays on the sample's side)."""
    length_mm = seam.length_mm
    s_grid = np.linspace(0.0, length_mm, max(2, math.ceil(length_mm / PROJECTION_SPACING_MM) + 1))
    _, k = cKDTree(seam.positions_mm(s_grid)).query(pos_mm)
    s0 = s_grid[k]
    step = np.einsum("ij,ij->i", pos_mm - seam.positions_mm(s0), seam.tangents(s0))
    return np.clip(s0 + np.clip(step, -PROJECTION_SPACING_MM, PROJECTION_SPACING_MM), 0.0, length_mm)


def seam_extent_mm(path: TcpPath, seam: Seam, t0_s: float, t1_s: float) -> tuple[float, float] | None:
    """(min, max) seam arc length (mm) of the path between t0 and t1: the stretch of seam it covered."""
    p = path.pos_mm[path.window(t0_s, t1_s)]
    if len(p) == 0:
        return None
    s = project_on_seam(seam, p)
    return float(s.min()), float(s.max())


def seam_reference(seam: Seam, pos_mm: Array, tool_z: Array) -> Reference:
    """Carrier coordinates relative to the program's seam (nearest-point projection)."""
    s = project_on_seam(seam, pos_mm)
    rel = pos_mm - seam.positions_mm(s)
    frames = seam.groove_frames(s)
    return Reference(s, *_lateral_normal_mm(rel, frames[..., :, 0], tool_z), np.sum(rel * frames[..., :, 1], axis=1),
                     np.sum(rel * frames[..., :, 2], axis=1))


# ---- weave cycles ----------------------------------------------------------------------

@dataclass(frozen=True)
class WeaveCycles:
    """Per-cycle figures (arrays of equal length, one entry per full cycle)."""

    start_s: Array
    period_s: Array
    amplitude_mm: Array
    centre_mm: Array
    dwell_left_s: Array
    dwell_right_s: Array

    @classmethod
    def empty(cls) -> WeaveCycles:
        z = np.zeros(0)
        return cls(z, z, z, z, z, z)

    @classmethod
    def concatenate(cls, parts: list[WeaveCycles]) -> WeaveCycles:
        if not parts:
            return cls.empty()
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                     ("start_s", "period_s", "amplitude_mm", "centre_mm", "dwell_left_s", "dwell_right_s")))

    def __len__(self) -> int:
        return len(self.period_s)


def _crossing_time(t: Array, x: Array, k: int, level: float) -> float:
    """Time where x crosses ``level`` between samples k and k + 1 (linear)."""
    x0, x1 = x[k], x[k + 1]
    if x1 == x0:
        return float(t[k])
    return float(t[k] + (level - x0) / (x1 - x0) * (t[k + 1] - t[k]))


def up_crossings(t: Array, x: Array, centre: float, hysteresis: float) -> Array:
    """Interpolated times of upward crossings of ``centre`` (Schmitt trigger ±hysteresis)."""
    state = np.where(x > centre + hysteresis, 1, np.where(x < centre - hysteresis, -1, 0))
    nz = np.flatnonzero(state)
    ev = state[nz]
    ups = nz[1:][(ev[1:] == 1) & (ev[:-1] == -1)]
    below = np.where(x <= centre, np.arange(len(x)), -1)
    last_below = np.maximum.accumulate(below)
    return np.array([_crossing_time(t, x, int(last_below[u]), centre) for u in ups])


def band_time(t: Array, x: Array, peak: int, level: float) -> float:
    """Time the signal stays >= ``level`` around sample ``peak`` (interpolated edges)."""
    left = np.flatnonzero(x[:peak] < level)
    right = np.flatnonzero(x[peak:] < level)
    t_in = _crossing_time(t, x, int(left[-1]), level) if left.size else float(t[0])
    t_out = _crossing_time(t, x, peak + int(right[0]) - 1, level) if right.size else float(t[-1])
    return t_out - t_in


def _dwell(t: Array, x: Array, peak: int, band_mm: float) -> float:
    extreme = x[peak]
    near = band_time(t, x, peak, extreme - band_mm)
    far = band_time(t, x, peak, extreme - 4.0 * band_mm)
    return max(2.0 * near - far, 0.0)


def measure_cycles(t_s: Array, lateral_mm: Array) -> WeaveCycles:
    """Per-cycle amplitude, centre, period and dwells of a lateral signal (module rules)."""
    if len(t_s) < MIN_SAMPLES:
        return WeaveCycles.empty()
    lo, hi = np.percentile(lateral_mm, [2.0, 98.0])
    half = 0.5 * (hi - lo)
    if half < MIN_WEAVE_MM:
        return WeaveCycles.empty()
    centre = 0.5 * (hi + lo)
    ups = up_crossings(t_s, lateral_mm, centre, HYSTERESIS * half)
    rows = []
    for t0, t1 in itertools.pairwise(ups):
        sl = slice(int(np.searchsorted(t_s, t0)), int(np.searchsorted(t_s, t1)) + 1)
        t, x = t_s[sl], lateral_mm[sl]
        i_max, i_min = int(np.argmax(x)), int(np.argmin(x))
        amp = 0.5 * (x[i_max] - x[i_min])
        band = max(DWELL_BAND * amp, DWELL_BAND_MIN_MM)
        rows.append((t0, t1 - t0, amp, 0.5 * (x[i_max] + x[i_min]),
                     _dwell(t, x, i_max, band), _dwell(t, -x, i_min, band)))
    if not rows:
        return WeaveCycles.empty()
    return WeaveCycles(*(np.array(col, dtype=float) for col in zip(*rows)))


# ---- per stitch ------------------------------------------------------------------------

@dataclass(frozen=True)
class StitchMeasurement:
    stitch: int                    # Stitch.number (one measurement per arc run: restarts add more)
    start_s: float
    duration_s: float
    weld_length_mm: float          # carrier arc length covered in the weld interval
    start_mm: float | None         # seam arc length at the start (seam reference only)
    end_mm: float | None
    travel_speed_mm_s: float | None
    cycles: WeaveCycles
    centre_y_mm: float | None      # groove frame offsets (seam reference only)
    centre_z_mm: float | None
    t_s: Array                     # the samples, for plots
    lateral_mm: Array
    normal_mm: Array


def measure_stitch(path: TcpPath, stitch: int, run: ArcRun, seam: Seam | None = None) -> StitchMeasurement | None:
    """Weave and travel of the weld interval of one arc run of stitch number ``stitch``
    (None if the path has too few samples there)."""
    sl = path.window(run.arc_established_s, run.weld_end_s)
    t, p, a = path.t_s[sl], path.pos_mm[sl], path.tool_z[sl]
    if len(t) < MIN_SAMPLES:
        return None
    if seam is not None:
        ref = seam_reference(seam, p, a)
        cycles = measure_cycles(t, ref.lateral_mm)
    else:
        ref = line_reference(p, a)
        cycles = measure_cycles(t, ref.lateral_mm)
        if len(cycles) >= 2:  # the weave tilts a line fitted to the samples: refit to cycle centroids
            ref = line_reference(p, a, cycle_centroids(t, p, cycles))
            cycles = measure_cycles(t, ref.lateral_mm)
    speed = float(np.polyfit(t - t[0], ref.s_mm, 1)[0]) if t[-1] > t[0] else None
    on_seam = seam is not None
    return StitchMeasurement(
        stitch, float(t[0]), float(t[-1] - t[0]), float(ref.s_mm[-1] - ref.s_mm[0]),
        float(ref.s_mm[0]) if on_seam else None, float(ref.s_mm[-1]) if on_seam else None, speed, cycles,
        _centre(t, ref.groove_y_mm, cycles) if on_seam else None,
        _centre(t, ref.groove_z_mm, cycles) if on_seam else None, t, ref.lateral_mm, ref.normal_mm)


def _centre(t_s: Array, offset_mm: Array, cycles: WeaveCycles) -> float:
    """Median of the per-cycle mid-range (max + min)/2 over whole weave cycles; the median of
    the samples without weave (a partial last cycle would bias a plain median)."""
    if not len(cycles):
        return float(np.median(offset_mm))
    mids = []
    for t0, period in zip(cycles.start_s, cycles.period_s):
        x = offset_mm[(t_s >= t0) & (t_s <= t0 + period)]
        mids.append(0.5 * (x.max() + x.min()))
    return float(np.median(mids))


@dataclass(frozen=True)
class WeaveFigures:
    """Medians over every cycle of a set of stitches, and their time-weighted travel speed."""

    stitches: int
    cycles: int
    amplitude_mm: float | None
    frequency_hz: float | None
    dwell_left_s: float | None
    dwell_right_s: float | None
    centre_mm: float | None
    travel_speed_mm_s: float | None
    centre_y_mm: float | None
    centre_z_mm: float | None


def _median(values: Array) -> float | None:
    return float(np.median(values)) if len(values) else None


def _duration_weighted(measurements: list[StitchMeasurement], attr: str) -> float | None:
    """Mean of ``attr`` over the stitches that have it, weighted by weld duration."""
    pairs = [(getattr(m, attr), m.duration_s) for m in measurements if getattr(m, attr) is not None]
    total_s = sum(w for _, w in pairs)
    return sum(v * w for v, w in pairs) / total_s if total_s > 0 else None


def weave_figures(measurements: list[StitchMeasurement]) -> WeaveFigures:
    """Combine the measurements of several stitches (one pass, or the whole log)."""
    cycles = WeaveCycles.concatenate([m.cycles for m in measurements])
    period = _median(cycles.period_s)
    return WeaveFigures(len(measurements), len(cycles), _median(cycles.amplitude_mm),
                        1.0 / period if period else None, _median(cycles.dwell_left_s),
                        _median(cycles.dwell_right_s), _median(cycles.centre_mm),
                        _duration_weighted(measurements, "travel_speed_mm_s"),
                        _duration_weighted(measurements, "centre_y_mm"),
                        _duration_weighted(measurements, "centre_z_mm"))
