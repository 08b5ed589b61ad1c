"""Weave phase and dwell state machine (seed section 4, ABB centre dwell).

The phase advances in MOVE (by 2 pi f dt in time mode or 2 pi ds / pitch in
distance mode). When an advance reaches a dwell point (the phase of a peak
or of a centre crossing) with a non-zero dwell, the phase stops exactly at
that point, the rest of the advance is kept aside, and the machine is in the
dwell state for exactly ``ticks`` ticks (the arrival tick included); the
tick after applies the kept remainder. From then on the phase sequence is
the dwell-free one delayed by exactly ``ticks`` ticks, so the weave period
is 1/f + sum(ticks) * dt.

Dwell times are converted to whole ticks by rounding half up:
``ticks = floor(dwell_s / dt + 0.5)``.

A cycle boundary is the phase wrapping through 0 (the upward centre
crossing for sine, triangle and figure-8; the root for L-type).
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass

TWO_PI = 2.0 * math.pi


class WeaveState(enum.Enum):
    """Named states of the weave (for logs and the carrier hold)."""

    MOVE = "move"
    DWELL_LEFT = "dwell_left"        # +W peak (L-type: wall end)
    DWELL_RIGHT = "dwell_right"      # -W peak (L-type: floor end)
    DWELL_CENTER = "dwell_center"    # centre crossing (L-type: root)
    DWELL_POINT = "dwell_point"      # a custom point's stay


@dataclass(frozen=True)
class DwellPoint:
    """A phase (rad, in [0, 2 pi)) where the weave may dwell for ``ticks`` ticks."""

    phase_rad: float
    state: WeaveState
    ticks: int


def dwell_ticks(dwell_s: float, tick_s: float) -> int:
    """Whole ticks of a dwell, rounded half up (documented rule)."""
    return int(math.floor(dwell_s / tick_s + 0.5))


class PhaseDwellMachine:
    """Phase accumulator (float64, wrapped to [0, 2 pi)) with dwell states.

    A dwell of n ticks reproduces the sampled continuous motion "reach the
    point mid-tick, stand still n * dt, go on": the tick of arrival ends at
    the point and is the first of n ticks in the dwell state (phase held);
    the next tick advances by the remainder kept aside on arrival (only).
    ``moving_fraction`` is the share of the tick spent moving (1 in MOVE, the
    part before the point on arrival, 0 while held, the remainder's share on
    the first tick after): the carrier scale of a robot_stop dwell.
    """

    def __init__(self, points: tuple[DwellPoint, ...]) -> None:
        self.phase_rad = 0.0
        self.state = WeaveState.MOVE
        self.cycles = 0                # completed cycles (phase wraps)
        self.moving_fraction = 1.0
        self._remaining = 0            # dwell ticks still to spend after this one
        self._pending_rad = 0.0        # advance beyond the dwell point, kept aside
        self.set_points(points)

    def reset(self) -> None:
        """Back to phase 0 in MOVE (a new stitch); ``cycles`` keeps counting."""
        self.phase_rad = 0.0
        self.state = WeaveState.MOVE
        self.moving_fraction = 1.0
        self._remaining = 0
        self._pending_rad = 0.0

    def set_points(self, points: tuple[DwellPoint, ...]) -> None:
        """Replace the dwell points (new parameters); zero-tick points are dropped."""
        self._points = tuple(p for p in points if p.ticks > 0)

    def phase_to_next_point_rad(self) -> float:
        """Phase still to advance before the next dwell point is reached (inf without points)."""
        return min(((p.phase_rad - self.phase_rad) % TWO_PI or TWO_PI for p in self._points), default=math.inf)

    def step(self, advance_rad: float) -> bool:
        """One tick with the phase advance of a moving tick. True when the phase wrapped."""
        if self._remaining > 0:
            self._remaining -= 1
            self.moving_fraction = 0.0
            return False
        if self.state is not WeaveState.MOVE:          # the dwell ended inside the last tick
            self.state = WeaveState.MOVE
            pending, self._pending_rad = self._pending_rad, 0.0
            self.moving_fraction = min(pending / advance_rad, 1.0) if advance_rad > 0.0 else 0.0
            return self._advance(pending)
        self.moving_fraction = 1.0
        return self._advance(advance_rad)

    def _advance(self, advance_rad: float) -> bool:
        start = self.phase_rad
        hit: DwellPoint | None = None
        hit_dist = advance_rad
        for p in self._points:
            d = (p.phase_rad - start) % TWO_PI
            if 0.0 < d <= hit_dist:        # d == 0: leaving a point is not reaching it
                hit, hit_dist = p, d
        if hit is not None:
            if advance_rad > 0.0:
                self.moving_fraction *= hit_dist / advance_rad
            self._pending_rad = advance_rad - hit_dist
            self._remaining = hit.ticks - 1
            self.state = hit.state
            advance_rad = hit_dist
        new = start + advance_rad
        wrapped = new >= TWO_PI
        if wrapped:
            new -= TWO_PI
            self.cycles += 1
        self.phase_rad = new
        return wrapped
