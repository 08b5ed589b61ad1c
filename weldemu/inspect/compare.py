"""Expected weave and travel figures of a planned pass, against the measured ones.

Expectations from the program (docs/pattern.md conventions):
- Amplitude along W: A·cos(tilt)·cos(travel angle) for sine, triangle,
  trapezoid, circular and figure-8 (tilt turns W towards N, the travel angle
  towards T); custom: half the lateral extent of its points; L-type: not
  compared (its lateral extent depends on the legs and the wall side).
- Cycle period: 1/f (or pitch/v in distance mode) plus every dwell of the
  cycle (left + right + 2·centre + custom stays), each a whole number of
  ticks (``floor(d/dt + 0.5)``); a trapezoid's plateaus are its dwells.
- Dwells at the +W (left) and −W (right) extremes: ``dwell_left_s``,
  ``dwell_right_s`` rounded to ticks (0 without); L-type: the wall end's
  dwell on the wall's side; custom: the ``stay_s`` of the point at that
  extreme (not compared when two points share it: a plateau).
- Travel speed: the pass's ``travel_speed_mm_s``; with ``robot_stop`` dwells
  the carrier stands during them and stops and restarts at the motion
  acceleration a around each (≈ v/a of travel time lost per dwell,
  docs/pattern.md), so the mean is v·(period − Σ(dwell + v/a))/period; in
  distance mode the period grows by the same v/a per dwell (the phase
  follows the carrier).
- Centre in the groove frame: (bead y + weave bias, bead z), plus for the
  polygonal weaves whose extremes are vertices (custom, L-type with legs
  from the tool) the mid-range of the vertices: W to y, −N to z (N points
  along the torch). The L-type's root, wall end and floor end are not
  centred on the seam (docs/pattern.md). Exact when the work angle is 0;
  L-type with given leg vectors: the centre is not compared.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_py.job import PassJob
from firmware_py.pattern.params import WeaveParams
from firmware_py.pattern.stitch import MotionSettings
from weldemu.inspect.path import WeaveFigures

AMPLITUDE_PATTERNS = ("sine", "triangle", "trapezoid", "circular", "figure8")


@dataclass(frozen=True)
class Comparison:
    quantity: str
    unit: str
    expected: float | None
    measured: float | None
    slack: float = 0.0      # what the measurement cannot tell from the expected value (unit), beyond the check's tolerance

    @property
    def difference(self) -> float | None:
        if self.expected is None or self.measured is None:
            return None
        return self.measured - self.expected


def _ticks_s(duration_s: float, tick_s: float) -> float:
    return math.floor(duration_s / tick_s + 0.5) * tick_s


def expected_amplitude_mm(weave: WeaveParams) -> float | None:
    if weave.pattern in AMPLITUDE_PATTERNS:
        return weave.amplitude_mm * math.cos(math.radians(weave.tilt_deg)) * math.cos(math.radians(weave.travel_angle_deg))
    vertices = shape_vertices_wtn_mm(weave)
    if vertices is not None:
        lateral = [v[0] for v in vertices]
        return 0.5 * (max(lateral) - min(lateral))
    return None


def shape_vertices_wtn_mm(weave: WeaveParams) -> list[tuple[float, float, float]] | None:
    """Vertices (W, T, N mm) of a custom or tool-derived L-type weave; None for the others.

    The L-type legs as docs/pattern.md: V_wall = s·sin(θ/2)·W − cos(θ/2)·N,
    V_floor = −s·sin(θ/2)·W − cos(θ/2)·N, the root moved by l_wall_bias_mm along V_wall.
    """
    if weave.pattern == "custom" and weave.points:
        return [(p.lateral_mm, p.longitudinal_mm, p.normal_mm) for p in weave.points]
    if weave.pattern == "l_type" and weave.l_wall_vector is None:
        half = math.radians(weave.l_angle_deg) / 2.0
        side = 1.0 if weave.l_wall_side == "left" else -1.0
        wall = (side * math.sin(half), 0.0, -math.cos(half))
        floor = (-side * math.sin(half), 0.0, -math.cos(half))
        root = tuple(weave.l_wall_bias_mm * w for w in wall)
        return [root, tuple(r + weave.wall_leg_mm * w for r, w in zip(root, wall)),
                tuple(r + weave.floor_leg_mm * f for r, f in zip(root, floor))]
    return None


def _mid_range(values: list[float]) -> float:
    return 0.5 * (max(values) + min(values))


def expected_centre_offset_mm(weave: WeaveParams) -> tuple[float, float] | None:
    """(y, z) of the weave's mid-range in the groove frame, relative to the bead (None: not known)."""
    if not weave.enabled:
        return 0.0, 0.0
    if weave.pattern == "l_type" and weave.l_wall_vector is not None:
        return None
    vertices = shape_vertices_wtn_mm(weave)
    if vertices is None:
        return weave.bias_mm, 0.0
    return (weave.bias_mm + _mid_range([v[0] for v in vertices]), -_mid_range([v[2] for v in vertices]))


def expected_dwells_s(weave: WeaveParams, tick_s: float) -> tuple[float | None, float | None]:
    """Dwell (s) at the +W and at the −W extreme of the lateral signal."""
    if weave.pattern == "custom":
        def stay_at(extreme: float) -> float | None:
            at = [p for p in weave.points if p.lateral_mm == extreme]
            return _ticks_s(at[0].stay_s, tick_s) if len(at) == 1 else None
        lateral = [p.lateral_mm for p in weave.points]
        return stay_at(max(lateral)), stay_at(min(lateral))
    left, right = _ticks_s(weave.dwell_left_s, tick_s), _ticks_s(weave.dwell_right_s, tick_s)
    if weave.pattern == "l_type" and weave.l_wall_side != "left":   # the wall end (dwell_left_s) is at −W
        return right, left
    return left, right


def _dwell_total_s(weave: WeaveParams, tick_s: float) -> float:
    stays = sum(_ticks_s(p.stay_s, tick_s) for p in weave.points)
    return (_ticks_s(weave.dwell_left_s, tick_s) + _ticks_s(weave.dwell_right_s, tick_s)
            + 2.0 * _ticks_s(weave.dwell_center_s, tick_s) + stays)


def _stop_restart_s(weave: WeaveParams, travel_speed_mm_s: float, tick_s: float, accel_mm_s2: float) -> float:
    """Carrier travel time a cycle's robot-stop dwells cost besides themselves: v/a each."""
    if weave.dwell_mode != "robot_stop":
        return 0.0
    ticks = (weave.dwell_left_s, weave.dwell_right_s, weave.dwell_center_s, weave.dwell_center_s,
             *(p.stay_s for p in weave.points))
    return sum(1 for d in ticks if _ticks_s(d, tick_s) > 0.0) * travel_speed_mm_s / accel_mm_s2


def expected_period_s(weave: WeaveParams, travel_speed_mm_s: float, tick_s: float,
                      accel_mm_s2: float) -> float | None:
    """One weave cycle in seconds, dwells included (None without weave); ``accel_mm_s2``: the carrier's."""
    if not weave.enabled:
        return None
    base_s = 1.0 / weave.nominal_frequency_hz(travel_speed_mm_s) + _dwell_total_s(weave, tick_s)
    if weave.distance_mode:
        base_s += _stop_restart_s(weave, travel_speed_mm_s, tick_s, accel_mm_s2)
    return base_s


def expected_speed_mm_s(weave: WeaveParams, travel_speed_mm_s: float, tick_s: float, accel_mm_s2: float) -> float:
    period = expected_period_s(weave, travel_speed_mm_s, tick_s, accel_mm_s2)
    if period is None or weave.dwell_mode != "robot_stop":
        return travel_speed_mm_s
    standing_s = _dwell_total_s(weave, tick_s) + _stop_restart_s(weave, travel_speed_mm_s, tick_s, accel_mm_s2)
    return travel_speed_mm_s * (period - standing_s) / period


def compare_pass(job: PassJob, figures: WeaveFigures, motion: MotionSettings) -> tuple[Comparison, ...]:
    """Expected against measured figures of one pass (``motion``: the program's tick and acceleration)."""
    weave, v = job.settings.weave, job.settings.travel_speed_mm_s
    tick_s, accel = motion.tick_s, motion.accel_mm_s2
    bead = job.settings.bead
    centre = expected_centre_offset_mm(weave)
    rows = [Comparison("travel speed", "mm/s", expected_speed_mm_s(weave, v, tick_s, accel), figures.travel_speed_mm_s),
            Comparison("centre y (groove, left)", "mm", bead.y_mm + centre[0] if centre else None,
                       figures.centre_y_mm),
            Comparison("centre z (groove, up)", "mm", bead.z_mm + centre[1] if centre else None,
                       figures.centre_z_mm)]
    if weave.enabled:
        period = expected_period_s(weave, v, tick_s, accel)
        dwell_left, dwell_right = expected_dwells_s(weave, tick_s)
        # Robot-stop in distance mode: the carrier brakes into the dwell and out of it (v/a each way), and the
        # phase, following the carrier, brings the torch to the extreme as slowly: the measured dwell holds
        # up to v/a of that approach besides the hold. Expected: the hold plus half of it, either way.
        braking_s = v / accel if weave.dwell_mode == "robot_stop" and weave.distance_mode else 0.0
        rows += [Comparison("weave amplitude", "mm", expected_amplitude_mm(weave), figures.amplitude_mm),
                 Comparison("weave cycle frequency", "Hz", 1.0 / period if period else None, figures.frequency_hz),
                 *(Comparison(name, "s", None if dwell is None else dwell + braking_s / 2, measured,
                              braking_s / 2)
                   for name, dwell, measured in (("dwell left", dwell_left, figures.dwell_left_s),
                                                 ("dwell right", dwell_right, figures.dwell_right_s)))]
    return tuple(rows)
