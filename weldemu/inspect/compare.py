"""Expected weave and travel figures of a planned pass, against the measured ones.

Expectations from the program (docs/pattern.md conventions):
- Amplitude along W: A·cos(tilt)·cos(travel angle) for sine, triangle,
  trapezoid, circular and figure-8 (tilt turns W towards N, the travel angle
  towards T); custom: half the lateral extent of its points; L-type: not
  compared (its lateral extent depends on the legs and the wall side).
- Cycle period: 1/f (or pitch/v in distance mode) plus every dwell of the
  cycle (left + right + 2·centre + custom stays), each a whole number of
  ticks (``floor(d/dt + 0.5)``); a trapezoid's plateaus are its dwells.
- Dwells: ``dwell_left_s``, ``dwell_right_s`` rounded to ticks (0 without).
- Travel speed: the pass's ``travel_speed_mm_s``; with ``robot_stop`` dwells
  the carrier stands during them, so the mean is v·(period − dwells)/period.
- Centre in the groove frame: (bead y + weave bias, bead z). The bias is
  along W; it is added to y, exact when the work angle is 0.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_py.job import PassJob
from firmware_py.pattern.params import WeaveParams
from weldemu.inspect.path import WeaveFigures

AMPLITUDE_PATTERNS = ("sine", "triangle", "trapezoid", "circular", "figure8")


@dataclass(frozen=True)
class Comparison:
    quantity: str
    unit: str
    expected: float | None
    measured: float | None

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
    if weave.pattern == "custom" and weave.points:
        lateral = [p.lateral_mm for p in weave.points]
        return 0.5 * (max(lateral) - min(lateral))
    return None


def _dwell_total_s(weave: WeaveParams, tick_s: float) -> float:
    stays = sum(_ticks_s(p.stay_s, tick_s) for p in weave.points)
    return (_ticks_s(weave.dwell_left_s, tick_s) + _ticks_s(weave.dwell_right_s, tick_s)
            + 2.0 * _ticks_s(weave.dwell_center_s, tick_s) + stays)


def expected_period_s(weave: WeaveParams, travel_speed_mm_s: float, tick_s: float) -> float | None:
    """One weave cycle in seconds, dwells included (None without weave)."""
    if not weave.enabled:
        return None
    base_s = 1.0 / weave.nominal_frequency_hz(travel_speed_mm_s)
    return base_s + _dwell_total_s(weave, tick_s)


def expected_speed_mm_s(weave: WeaveParams, travel_speed_mm_s: float, tick_s: float) -> float:
    period = expected_period_s(weave, travel_speed_mm_s, tick_s)
    if period is None or weave.dwell_mode != "robot_stop":
        return travel_speed_mm_s
    return travel_speed_mm_s * (period - _dwell_total_s(weave, tick_s)) / period


def compare_pass(job: PassJob, figures: WeaveFigures, tick_s: float) -> tuple[Comparison, ...]:
    """Expected against measured figures of one pass."""
    weave, v = job.settings.weave, job.settings.travel_speed_mm_s
    bead = job.settings.bead
    rows = [Comparison("travel speed", "mm/s", expected_speed_mm_s(weave, v, tick_s), figures.travel_speed_mm_s),
            Comparison("centre y (groove, left)", "mm", bead.y_mm + (weave.bias_mm if weave.enabled else 0.0),
                       figures.centre_y_mm),
            Comparison("centre z (groove, up)", "mm", bead.z_mm, figures.centre_z_mm)]
    if weave.enabled:
        period = expected_period_s(weave, v, tick_s)
        rows += [Comparison("weave amplitude", "mm", expected_amplitude_mm(weave), figures.amplitude_mm),
                 Comparison("weave cycle frequency", "Hz", 1.0 / period if period else None, figures.frequency_hz),
                 Comparison("dwell left", "s", _ticks_s(weave.dwell_left_s, tick_s), figures.dwell_left_s),
                 Comparison("dwell right", "s", _ticks_s(weave.dwell_right_s, tick_s), figures.dwell_right_s)]
    return tuple(rows)
