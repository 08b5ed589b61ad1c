"""Weave patterns as functions of the phase (seed section 3, decisions in
docs/pattern.md).

A shape maps the phase phi (rad, [0, 2 pi)) to three coefficients on a basis
the generator supplies each tick:
- ``Basis.WEAVE``: (lateral along W, longitudinal along T, normal along N), mm;
- ``Basis.LEGS`` (L-type with given wall/floor vectors): (along V_wall,
  along V_floor, unused), mm.
It also lists its dwell points (phases where the dwell state machine may
stop). All sines and cosines come from the ``Trig`` backend.

Formulas (A = amplitude_mm):
- sine:      W = A sin phi
- triangle:  0 at 0, +A at pi/2, -A at 3 pi/2, 0 at 2 pi; strokes are
             rest-to-rest moves between the peaks (smoothing.py)
- trapezoid: the triangle; its plateaus at +A / -A (and 0) are the dwells,
             which hold the phase and add to the period (seed section 4)
- circular:  W = R cos phi, T = R sin phi (R = A)
- figure8:   W = A sin phi, T = A_long sin phi cos phi (Gerono)
- l_type:    root -> wall end (pi/2) -> root (pi) -> floor end (3 pi/2) -> root
- custom:    closed polygon through the points, phase shares proportional
             to segment length, point 0 at phi = 0
"""
from __future__ import annotations

import bisect
import enum
import math
from dataclasses import dataclass
from typing import Protocol

from canbus.errors import UserError

from .dwell import DwellPoint, WeaveState, dwell_ticks
from .params import WeaveParams
from .sinlut import Trig
from .smoothing import blend_fraction, min_accel_mm_s2, peak_accel_mm_s2, rest_to_rest

TWO_PI = 2.0 * math.pi
HALF_PI = 0.5 * math.pi
Vec3 = tuple[float, float, float]


class Basis(enum.Enum):
    WEAVE = "weave"      # (W, T, N) of the rotated weave frame
    LEGS = "legs"        # (V_wall, V_floor, -) projected normal to T


class Shape(Protocol):
    basis: Basis
    dwell_points: tuple[DwellPoint, ...]

    def coeffs(self, phase_rad: float) -> Vec3: ...

    def peak_accel_mm_s2(self, omega_rad_s: float) -> float: ...

    def peak_speed_mm_s(self, omega_rad_s: float) -> float: ...


class _Analytic:
    """Shapes given by a formula of the phase."""

    basis = Basis.WEAVE


class SineShape(_Analytic):

    def __init__(self, amplitude_mm: float, trig: Trig, dwell_points: tuple[DwellPoint, ...]) -> None:
        self._a, self._trig, self.dwell_points = amplitude_mm, trig, dwell_points

    def coeffs(self, phase_rad: float) -> Vec3:
        return (self._a * self._trig.sin(phase_rad), 0.0, 0.0)

    def peak_accel_mm_s2(self, omega_rad_s: float) -> float:
        return self._a * omega_rad_s ** 2

    def peak_speed_mm_s(self, omega_rad_s: float) -> float:
        return self._a * omega_rad_s


class CircularShape(_Analytic):
    dwell_points: tuple[DwellPoint, ...] = ()

    def __init__(self, radius_mm: float, trig: Trig) -> None:
        self._r, self._trig = radius_mm, trig

    def coeffs(self, phase_rad: float) -> Vec3:
        return (self._r * self._trig.cos(phase_rad), self._r * self._trig.sin(phase_rad), 0.0)

    def peak_accel_mm_s2(self, omega_rad_s: float) -> float:
        return self._r * omega_rad_s ** 2

    def peak_speed_mm_s(self, omega_rad_s: float) -> float:
        return self._r * omega_rad_s


class Figure8Shape(_Analytic):
    dwell_points: tuple[DwellPoint, ...] = ()

    def __init__(self, amplitude_mm: float, a_long_mm: float, trig: Trig) -> None:
        self._a, self._al, self._trig = amplitude_mm, a_long_mm, trig

    def coeffs(self, phase_rad: float) -> Vec3:
        s = self._trig.sin(phase_rad)
        return (self._a * s, self._al * s * self._trig.cos(phase_rad), 0.0)

    def peak_accel_mm_s2(self, omega_rad_s: float) -> float:
        # |d2/dphi2 (A sin, A_long sin 2phi / 2)| = sqrt(A^2 sin^2 + 4 A_long^2 sin^2 2phi);
        # its maximum over phi in closed form needs a quartic, a 0.1 deg grid is exact enough.
        best = 0.0
        for k in range(900):                       # quarter turn covers all by symmetry
            phi = k * HALF_PI / 899
            best = max(best, math.hypot(self._a * math.sin(phi), 2.0 * self._al * math.sin(2.0 * phi)))
        return best * omega_rad_s ** 2

    def peak_speed_mm_s(self, omega_rad_s: float) -> float:
        # |d/dphi (A sin, A_long sin 2phi / 2)| = sqrt(A^2 cos^2 + A_long^2 cos^2 2phi): largest at phi = 0.
        return math.hypot(self._a, self._al) * omega_rad_s


@dataclass(frozen=True)
class Piece:
    """A rest-to-rest move over a phase interval."""

    start_rad: float
    length_rad: float
    p0: Vec3
    p1: Vec3
    beta: float


class PiecewiseShape:
    """Strokes one after the other; ``origin_rad`` is the phase of the first piece."""

    def __init__(self, pieces: tuple[Piece, ...], origin_rad: float,
                 dwell_points: tuple[DwellPoint, ...], basis: Basis = Basis.WEAVE) -> None:
        self.pieces, self.origin_rad, self.dwell_points, self.basis = pieces, origin_rad, dwell_points, basis
        self._starts = [p.start_rad for p in pieces]

    def _piece(self, phase_rad: float) -> tuple[Piece, float]:
        psi = (phase_rad - self.origin_rad) % TWO_PI
        return self.pieces[max(bisect.bisect_right(self._starts, psi) - 1, 0)], psi

    def coeffs(self, phase_rad: float) -> Vec3:
        piece, psi = self._piece(phase_rad)
        u = rest_to_rest(min((psi - piece.start_rad) / piece.length_rad, 1.0), piece.beta)
        a, b = piece.p0, piece.p1
        return (a[0] + (b[0] - a[0]) * u, a[1] + (b[1] - a[1]) * u, a[2] + (b[2] - a[2]) * u)

    def peak_accel_mm_s2(self, omega_rad_s: float) -> float:
        return max(peak_accel_mm_s2(math.dist(p.p0, p.p1), p.length_rad / omega_rad_s, p.beta)
                   for p in self.pieces)

    def peak_speed_mm_s(self, omega_rad_s: float) -> float:
        # The cruise speed of a rest-to-rest move: D / (tau (1 - beta)).
        return max(math.dist(p.p0, p.p1) * omega_rad_s / (p.length_rad * (1.0 - p.beta)) for p in self.pieces)


class _PieceBuilder:
    """Lays out pieces one after the other, choosing each blend for the limit."""

    def __init__(self, omega_rad_s: float, max_accel_mm_s2: float, rate_field: str, rate_value: float,
                 prefix: str) -> None:
        self._omega, self._amax = omega_rad_s, max_accel_mm_s2
        self._rate_field, self._rate_value, self._prefix = rate_field, rate_value, prefix
        self.pieces: list[Piece] = []
        self.at_rad = 0.0

    def move(self, p0: Vec3, p1: Vec3, length_rad: float) -> None:
        distance = math.dist(p0, p1)
        duration = length_rad / self._omega
        beta = blend_fraction(distance, duration, self._amax)
        if beta is None:
            raise UserError(
                f"{self._prefix}.{self._rate_field}: {self._rate_value:g} needs a lateral acceleration of at least "
                f"{min_accel_mm_s2(distance, duration):.0f} mm/s^2 for a {distance:g} mm stroke, "
                f"limit max_lateral_accel_mm_s2 = {self._amax:g}")
        self.pieces.append(Piece(self.at_rad, length_rad, p0, p1, beta))
        self.at_rad += length_rad


def build_shape(params: WeaveParams, trig: Trig, omega_rad_s: float, tick_s: float,
                prefix: str = "weave") -> Shape:
    """The shape for ``params`` at the nominal phase rate ``omega_rad_s``.

    Raises ``UserError`` when a stroke cannot meet ``max_lateral_accel_mm_s2``
    or a dwell is set on a pattern that never rests there.
    """
    p = params
    rate_field = "pitch_mm" if p.distance_mode else "frequency_hz"
    rate_value = p.pitch_mm if p.distance_mode else p.frequency_hz
    builder = _PieceBuilder(omega_rad_s, p.accel_limit_mm_s2, rate_field, float(rate_value or 0.0), prefix)
    a = p.amplitude_mm
    left, right, zero = (a, 0.0, 0.0), (-a, 0.0, 0.0), (0.0, 0.0, 0.0)

    def points(*entries: tuple[float, WeaveState, float]) -> tuple[DwellPoint, ...]:
        return tuple(DwellPoint(phase % TWO_PI, state, dwell_ticks(sec, tick_s)) for phase, state, sec in entries)

    def refuse_dwell(names: tuple[str, ...], why: str) -> None:
        for name in names:
            if getattr(p, name) > 0.0:
                raise UserError(f"{prefix}.{name}: must be 0 for {p.pattern} ({why}), got {getattr(p, name):g}")

    side_dwells = (
        (HALF_PI, WeaveState.DWELL_LEFT, p.dwell_left_s),
        (3.0 * HALF_PI, WeaveState.DWELL_RIGHT, p.dwell_right_s),
        (0.0, WeaveState.DWELL_CENTER, p.dwell_center_s),
        (math.pi, WeaveState.DWELL_CENTER, p.dwell_center_s),
    )
    if p.pattern == "sine":
        refuse_dwell(("dwell_center_s",), "it crosses the centre at full speed")
        return SineShape(a, trig, points(*side_dwells[:2]))
    if p.pattern == "circular":
        refuse_dwell(("dwell_left_s", "dwell_right_s", "dwell_center_s"), "the torch never rests on a circle")
        return CircularShape(a, trig)
    if p.pattern == "figure8":
        refuse_dwell(("dwell_left_s", "dwell_right_s", "dwell_center_s"),
                     "it moves along travel at the lateral peaks")
        return Figure8Shape(a, p.a_long_mm, trig)
    if p.pattern in ("triangle", "trapezoid"):     # a trapezoid's plateaus are its dwells (seed 3.2.3, 4)
        if p.dwell_center_s > 0.0:         # rest at the centre too: four strokes
            for p0, p1 in ((left, zero), (zero, right), (right, zero), (zero, left)):
                builder.move(p0, p1, HALF_PI)
        else:
            builder.move(left, right, math.pi)
            builder.move(right, left, math.pi)
        return PiecewiseShape(tuple(builder.pieces), HALF_PI, points(*side_dwells))
    if p.pattern == "l_type":
        return _l_type(p, builder, trig, points(*side_dwells))
    if p.pattern == "custom":
        refuse_dwell(("dwell_left_s", "dwell_right_s", "dwell_center_s"), "use the points' stay_s")
        return _custom(p, builder, tick_s)
    raise UserError(f"{prefix}.pattern: no shape for {p.pattern!r}")


def _l_type(p: WeaveParams, builder: _PieceBuilder, trig: Trig,
            dwell_points: tuple[DwellPoint, ...]) -> PiecewiseShape:
    if p.l_wall_vector is not None:
        wall, floor, basis = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), Basis.LEGS
    else:
        half = math.radians(p.l_angle_deg) / 2.0
        side = 1.0 if p.l_wall_side == "left" else -1.0
        s, c = trig.sin(half), trig.cos(half)
        wall, floor, basis = (side * s, 0.0, -c), (-side * s, 0.0, -c), Basis.WEAVE
    b, lw, lf = p.l_wall_bias_mm, p.wall_leg_mm, p.floor_leg_mm
    root = (b * wall[0], b * wall[1], b * wall[2])
    wall_end = tuple(r + lw * w for r, w in zip(root, wall))
    floor_end = tuple(r + lf * f for r, f in zip(root, floor))
    for p0, p1 in ((root, wall_end), (wall_end, root), (root, floor_end), (floor_end, root)):
        builder.move(p0, p1, HALF_PI)
    return PiecewiseShape(tuple(builder.pieces), 0.0, dwell_points, basis)


def _custom(p: WeaveParams, builder: _PieceBuilder, tick_s: float) -> PiecewiseShape:
    pts = [(q.lateral_mm, q.longitudinal_mm, q.normal_mm) for q in p.points]
    n = len(pts)
    lengths = [math.dist(pts[i], pts[(i + 1) % n]) for i in range(n)]
    total = sum(lengths)
    dwell_points = []
    for i in range(n):
        if p.points[i].stay_s > 0.0:
            dwell_points.append(DwellPoint(builder.at_rad, WeaveState.DWELL_POINT,
                                           dwell_ticks(p.points[i].stay_s, tick_s)))
        builder.move(pts[i], pts[(i + 1) % n], TWO_PI * lengths[i] / total)
    return PiecewiseShape(tuple(builder.pieces), 0.0, tuple(dwell_points))
