"""Carrier geometry of a seam: teach points, segments, blended corners, and the speed profile.

Conventions
- Positions in mm, base frame; orientations as rotation matrices built from
  the program's RPY in degrees with :func:`firmware_py.transforms.rpy_to_matrix`
  (R = Rz·Ry·Rx). ``s_mm`` is the arc length along the carrier path (the
  blended one) from the first teach point, 0 <= s <= ``length_mm``.
- Between two teach points the position is linear in s, or, when the second
  point carries ``via_mm``, on the circular arc from the first point through
  ``via_mm`` to the second (at constant speed in s); the orientation is the
  geodesic (slerp) between the two teach orientations, in proportion to s.
- Corners (an inner teach point where the direction turns): with a zone z
  (the point's ``zone_mm``, else the seam's ``corner_zone_mm``) the path
  leaves the incoming segment z before the vertex and joins the outgoing one
  z after it along a :class:`Blend` tangent to both, in their plane, whose
  tangent angle turns as a cubic smoothstep of its arc length: curvature is
  continuous (0 where it meets the lines, at most 1.5·turn/length in the
  middle), so the weave frame W = T × A starts and stops turning smoothly.
  A circular fillet would be simpler but its curvature steps from 0 to 1/r:
  the weave offset, rotating with T, would step in velocity by A·v/r at both
  ends (1.5 mm · 7 mm/s / 2 mm = 5 mm/s in one tick), beyond the joints'
  acceleration limits. Every point of the blend lies within z of the vertex.
  z is clipped to ``ZONE_CLIP_FRACTION`` (half) of each neighbouring
  segment, so two zones never overlap. Over the blend the orientation is the
  slerp from the incoming segment's orientation at the blend start to the
  outgoing one's at its end. Zone 0, a corner next to a circular arc, or a
  turn above ``TURN_MAX_RAD`` (a reversal) is not blended: it is a stop
  (``stops_mm``), where the sequencer brings the carrier to rest.
- The path is stored as pieces (straight pieces, arcs, blends) joined end
  to end; ``vertex_s_mm`` gives their boundaries.
- Tangent T at s is the direction of the piece (the arc's tangent) at s; at
  a stop it is the outgoing segment's direction.
- Groove frame at s (columns x, y, z): x = T; z = "up out of the groove" =
  minus the tool z axis (the torch approach direction A points into the
  work), made orthogonal to T; y = z × x. With the torch pointing down and
  travel along +x this is y = +Y = left of travel, identical to the weave
  direction W of the weave frame, and z = +Z. If the tool z axis is (nearly)
  parallel to T, world Z then world X stand in for -A.
- Speed profile: :class:`TrapezoidMove` is an exact trapezoidal (or
  triangular) velocity profile over a distance, evaluated at tick times;
  the stitch sequencer uses one per motion phase.
"""
from __future__ import annotations

import bisect
import functools
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation, Slerp

from canbus.errors import UserError
from firmware_py.transforms import rpy_to_matrix

Array = NDArray[np.float64]
Rows3 = tuple[tuple[float, float, float], ...]     # a 3x3 matrix as rows of plain floats

SEGMENT_MIN_MM = 1e-3       # shorter segments are a teaching mistake, not geometry
ARC_ANGLE_MAX_DEG = 359.0   # nearer a full turn the end almost meets the start: the circle is ill-defined
COLLINEAR_SIN_MIN = 1e-6    # sine of the angle at the via point below this: no circle through the three
PARALLEL_TOL = 1e-6         # |T x A| below this: torch along the travel direction
TANGENT_TOL_RAD = 1e-6      # a junction turning less is no corner (collinear points, an arc continued tangentially)
TURN_MAX_RAD = math.radians(175.0)   # a sharper turn is a reversal: the blend shrinks to a point (length ~ z·cos(turn/2))
ZONE_CLIP_FRACTION = 0.5    # a zone takes at most this share of each neighbouring segment: zones never overlap
PIECE_MIN_MM = 1e-9         # a straight piece left shorter than this by two zones is dropped
BLEND_SAMPLES = 64          # steps of a corner blend's table: Hermite error ~ (length/64)^4 |p''''| / 384, nm
_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(4)        # nodes and weights on [-1, 1] ...
_GAUSS_X, _GAUSS_W = 0.5 * (_GAUSS_X + 1.0), 0.5 * _GAUSS_W      # ... moved to [0, 1]


@dataclass(frozen=True)
class TeachPoint:
    """One taught pose: position (mm, base frame) and RPY (deg, Rz·Ry·Rx).

    ``via_mm``: a point on the circular arc from the previous teach point to
    this one (no orientation of its own); None for a straight segment.
    ``zone_mm``: the corner zone at this point (0: stop here); None: the seam's.
    """

    pos_mm: tuple[float, float, float]
    rpy_deg: tuple[float, float, float]
    via_mm: tuple[float, float, float] | None = None
    zone_mm: float | None = None


@dataclass(frozen=True)
class Arc:
    """A circle's arc: position c + r (cos(u θ) e1 + sin(u θ) e2) at the segment fraction u."""

    centre_mm: tuple[float, float, float]
    radius_mm: float
    e1: tuple[float, float, float]          # centre -> start, unit
    e2: tuple[float, float, float]          # the start's direction of travel, unit
    angle_rad: float

    @staticmethod
    def through(start_mm: Array, via_mm: Array, end_mm: Array, where: str) -> "Arc":
        """The arc from ``start_mm`` through ``via_mm`` to ``end_mm``; UserError naming ``where`` if none."""
        for other, name in ((start_mm, "the previous point"), (end_mm, "pos_mm")):
            gap = float(np.linalg.norm(via_mm - other))
            if gap < SEGMENT_MIN_MM:
                raise UserError(f"{where}: coincides with {name} ({gap:g} mm apart, minimum {SEGMENT_MIN_MM:g} mm)")
        u, w = via_mm - start_mm, end_mm - via_mm
        normal = np.cross(u, w)
        sine = float(np.linalg.norm(normal)) / (float(np.linalg.norm(u)) * float(np.linalg.norm(w)))
        if sine < COLLINEAR_SIN_MIN:
            raise UserError(f"{where}: {_shown(via_mm)} is in line with the previous point and pos_mm: "
                            f"no circle passes through the three")
        # Circumcentre of (start, via, end) from the start, with chord c = end - start and n = u x w = u x c:
        # (|c|^2 n x u + |u|^2 c x n) / (2 |n|^2).
        chord = end_mm - start_mm
        centre = start_mm + ((float(chord @ chord) * np.cross(normal, u) + float(u @ u) * np.cross(chord, normal))
                             / (2.0 * float(normal @ normal)))
        radius = float(np.linalg.norm(start_mm - centre))
        k = normal / np.linalg.norm(normal)            # start -> via -> end turns positively about k
        e1 = (start_mm - centre) / radius
        e2 = np.cross(k, e1)
        rel = end_mm - centre
        angle = math.atan2(float(rel @ e2), float(rel @ e1)) % (2.0 * math.pi)
        if math.degrees(angle) > ARC_ANGLE_MAX_DEG:
            raise UserError(f"{where}: the arc through it turns {math.degrees(angle):.1f} deg, above the "
                            f"{ARC_ANGLE_MAX_DEG:g} deg an arc may turn; split the circle into two arcs")
        return Arc(tuple(centre.tolist()), radius, tuple(e1.tolist()), tuple(e2.tolist()), angle)

    @property
    def length_mm(self) -> float:
        return self.radius_mm * self.angle_rad

    def position_floats_mm(self, u: float) -> tuple[float, float, float]:
        phi = u * self.angle_rad
        rc, rs = self.radius_mm * math.cos(phi), self.radius_mm * math.sin(phi)
        (c0, c1, c2), (a0, a1, a2), (b0, b1, b2) = self.centre_mm, self.e1, self.e2
        return c0 + rc * a0 + rs * b0, c1 + rc * a1 + rs * b1, c2 + rc * a2 + rs * b2

    def tangent_floats(self, u: float) -> tuple[float, float, float]:
        phi = u * self.angle_rad
        c, s = math.cos(phi), math.sin(phi)
        (a0, a1, a2), (b0, b1, b2) = self.e1, self.e2
        return c * b0 - s * a0, c * b1 - s * a1, c * b2 - s * a2

    def positions_mm(self, u: Array) -> Array:
        phi = (u * self.angle_rad)[..., None]
        return (np.array(self.centre_mm) + self.radius_mm * (np.cos(phi) * np.array(self.e1)
                                                             + np.sin(phi) * np.array(self.e2)))

    def tangents(self, u: Array) -> Array:
        phi = (u * self.angle_rad)[..., None]
        return np.cos(phi) * np.array(self.e2) - np.sin(phi) * np.array(self.e1)


@dataclass(frozen=True)
class Blend:
    """A corner blend in the plane of the two directions: the tangent turns from ``d_in`` by ``turn_rad``
    towards ``across`` with the angle turn · (3σ² − 2σ³) at the fraction σ of its length.

    Its curvature 6·turn·σ(1 − σ)/length is 0 at both ends (continuous with the straight pieces, so the
    weave frame starts and stops turning smoothly) and peaks at 1.5·turn/length in the middle. The shape
    is symmetric about the corner's bisector, so with the length chosen below it leaves the incoming line
    ``zone_mm`` before the vertex and joins the outgoing one ``zone_mm`` after it; being convex and tangent
    to both lines at those points it stays inside their triangle, within ``zone_mm`` of the vertex.
    Positions come from a table of ``BLEND_SAMPLES`` + 1 points (the tangent integrated exactly enough,
    see :meth:`corner`), interpolated with cubic Hermite on the exact tangents.
    """

    start_mm: tuple[float, float, float]
    d_in: tuple[float, float, float]
    across: tuple[float, float, float]     # unit, in the plane of the turn, perpendicular to d_in
    turn_rad: float
    length_mm: float
    table_mm: tuple[tuple[float, float, float], ...]     # position at σ = k / BLEND_SAMPLES

    @staticmethod
    def corner(vertex_mm: Array, d_in: Array, d_out: Array, zone_mm: float) -> "Blend":
        """The blend of the corner at ``vertex_mm`` from unit ``d_in`` to unit ``d_out`` (0 < turn < 180 deg)."""
        cos_turn = float(d_in @ d_out)
        across = d_out - cos_turn * d_in
        sin_turn = float(np.linalg.norm(across))
        across /= sin_turn
        turn = math.atan2(sin_turn, cos_turn)
        # Unit-length curve: the tangent integrated over each table step by 4-point Gauss-Legendre
        # (error ~ step^8 of the length, far below the interpolation's).
        sigma = (np.arange(BLEND_SAMPLES)[:, None] + _GAUSS_X) / BLEND_SAMPLES
        angle = turn * sigma * sigma * (3.0 - 2.0 * sigma)
        steps = np.stack([np.cos(angle) @ _GAUSS_W, np.sin(angle) @ _GAUSS_W], axis=-1) / BLEND_SAMPLES
        unit = np.concatenate([[[0.0, 0.0]], np.cumsum(steps, axis=0)])
        # Chord of the unit curve vs the chord the zone asks for: from vertex - z d_in to vertex + z d_out.
        length = zone_mm * float(np.linalg.norm(d_in + d_out)) / float(np.linalg.norm(unit[-1]))
        start = vertex_mm - zone_mm * d_in
        table = start + length * (unit[:, :1] * d_in + unit[:, 1:] * across)
        return Blend(tuple(start.tolist()), tuple(d_in.tolist()), tuple(across.tolist()), turn, length,
                     tuple(map(tuple, table.tolist())))

    @property
    def min_radius_mm(self) -> float:
        """The smallest radius of curvature (middle of the blend): length / (1.5 turn)."""
        return self.length_mm / (1.5 * self.turn_rad)

    def tangent_floats(self, u: float) -> tuple[float, float, float]:
        a = self.turn_rad * u * u * (3.0 - 2.0 * u)
        c, s = math.cos(a), math.sin(a)
        (a0, a1, a2), (b0, b1, b2) = self.d_in, self.across
        return c * a0 + s * b0, c * a1 + s * b1, c * a2 + s * b2

    def position_floats_mm(self, u: float) -> tuple[float, float, float]:
        x = min(max(u, 0.0), 1.0) * BLEND_SAMPLES
        k = min(int(x), BLEND_SAMPLES - 1)
        f = x - k
        h = self.length_mm / BLEND_SAMPLES
        # Cubic Hermite between samples k and k + 1 with the exact tangents (scaled by the step h).
        f2, f3 = f * f, f * f * f
        w0, w1 = 1.0 - 3.0 * f2 + 2.0 * f3, 3.0 * f2 - 2.0 * f3
        v0, v1 = h * (f3 - 2.0 * f2 + f), h * (f3 - f2)
        p, q = self.table_mm[k], self.table_mm[k + 1]
        t, r = self.tangent_floats(k / BLEND_SAMPLES), self.tangent_floats((k + 1) / BLEND_SAMPLES)
        return (w0 * p[0] + w1 * q[0] + v0 * t[0] + v1 * r[0],
                w0 * p[1] + w1 * q[1] + v0 * t[1] + v1 * r[1],
                w0 * p[2] + w1 * q[2] + v0 * t[2] + v1 * r[2])

    def tangents(self, u: Array) -> Array:
        a = (self.turn_rad * u * u * (3.0 - 2.0 * u))[..., None]
        return np.cos(a) * np.array(self.d_in) + np.sin(a) * np.array(self.across)

    def positions_mm(self, u: Array) -> Array:
        x = np.clip(u, 0.0, 1.0) * BLEND_SAMPLES
        k = np.minimum(x.astype(int), BLEND_SAMPLES - 1)
        f = (x - k)[..., None]
        h = self.length_mm / BLEND_SAMPLES
        table = np.array(self.table_mm)
        t, r = self.tangents(k / BLEND_SAMPLES), self.tangents((k + 1) / BLEND_SAMPLES)
        return ((1.0 - 3.0 * f**2 + 2.0 * f**3) * table[k] + (3.0 * f**2 - 2.0 * f**3) * table[k + 1]
                + h * (f**3 - 2.0 * f**2 + f) * t + h * (f**3 - f**2) * r)


def _shown(v_mm: Array) -> str:
    return "[" + ", ".join(f"{x:g}" for x in v_mm) + "]"


@dataclass(frozen=True)
class Corner:
    """A blended corner: teach point ``point``, the zone used, and where its blend lies on the seam."""

    point: int                  # index of the teach point (the vertex)
    zone_mm: float              # after clipping; the blend leaves the segments zone_mm from the vertex
    turn_deg: float             # angle between the incoming and the outgoing direction
    min_radius_mm: float        # the blend's smallest radius of curvature (its middle)
    start_s_mm: float           # blend from here ...
    end_s_mm: float             # ... to here (arc length of the blended path)


class Seam:
    """Carrier path through two or more teach points: segments, arcs and corner blends.

    ``corner_zone_mm`` is the zone of every inner teach point whose
    ``zone_mm`` is None; see the module docstring for the blend.
    """

    def __init__(self, points: Sequence[TeachPoint], prefix: str = "seam", corner_zone_mm: float = 0.0) -> None:
        if len(points) < 2:
            raise UserError(f"{prefix}.points: a seam needs at least 2 teach points, got {len(points)}")
        self.points = tuple(points)
        teach_pos = np.array([p.pos_mm for p in points], dtype=float)
        teach_rot = rpy_to_matrix(np.radians(np.array([p.rpy_deg for p in points], dtype=float)))
        chord = np.diff(teach_pos, axis=0)
        chord_len = np.linalg.norm(chord, axis=1)
        for i, length in enumerate(chord_len):
            if length < SEGMENT_MIN_MM:
                raise UserError(f"{prefix}.points[{i + 1}]: coincides with the previous point "
                                f"(segment {length:g} mm, minimum {SEGMENT_MIN_MM:g} mm)")
        if points[0].via_mm is not None:
            raise UserError(f"{prefix}.points[0].via_mm: the first point starts the seam; via_mm belongs to "
                            f"the point that ends an arc")
        teach_arcs = [None if p.via_mm is None else
                      Arc.through(teach_pos[i], np.array(p.via_mm, dtype=float), teach_pos[i + 1],
                                  f"{prefix}.points[{i + 1}].via_mm")
                      for i, p in enumerate(points[1:])]
        teach_len = [length if arc is None else arc.length_mm for length, arc in zip(chord_len.tolist(), teach_arcs)]
        chord_dir = chord / chord_len[:, None]
        dir_in = [d if arc is None else np.array(arc.tangent_floats(1.0)) for d, arc in zip(chord_dir, teach_arcs)]
        dir_out = [d if arc is None else np.array(arc.tangent_floats(0.0)) for d, arc in zip(chord_dir, teach_arcs)]
        teach_rotvec = Rotation.from_matrix(np.einsum("nji,njk->nik", teach_rot[:-1], teach_rot[1:])).as_rotvec()

        def taught_rotation(i: int, u: float) -> Array:      # the slerp of teach segment i at fraction u
            return teach_rot[i] @ Rotation.from_rotvec(u * teach_rotvec[i]).as_matrix()

        # Zone of each teach point after clipping (0: none); points where the carrier must stop.
        zones = [0.0] * len(points)
        turns = [0.0] * len(points)
        stops = []
        for k in range(1, len(points) - 1):
            cos_turn = float(dir_in[k - 1] @ dir_out[k])
            turn = math.atan2(float(np.linalg.norm(dir_out[k] - cos_turn * dir_in[k - 1])), cos_turn)
            if turn < TANGENT_TOL_RAD:
                continue                # collinear, or an arc continuing tangentially: no corner
            zone = corner_zone_mm if points[k].zone_mm is None else points[k].zone_mm
            if zone <= 0.0 or teach_arcs[k - 1] is not None or teach_arcs[k] is not None or turn > TURN_MAX_RAD:
                stops.append(k)
                continue
            zones[k] = min(zone, ZONE_CLIP_FRACTION * teach_len[k - 1], ZONE_CLIP_FRACTION * teach_len[k])
            turns[k] = turn
        # The blended path as pieces: each teach segment keeps what its zones leave, a blend replaces
        # the 2 zones around each blended vertex. Piece j runs from pos[j] to pos[j + 1].
        pos, rot, arcs, lengths = [teach_pos[0]], [teach_rot[0]], [], []
        corner_rows, stop_s = [], []
        for i, length in enumerate(teach_len):
            a, b = zones[i], zones[i + 1]
            if a > 0.0:
                blend = Blend.corner(teach_pos[i], dir_in[i - 1], dir_out[i], a)
                start_s = sum(lengths)
                pos.append(teach_pos[i] + a * dir_out[i])
                rot.append(taught_rotation(i, a / length))
                arcs.append(blend)
                lengths.append(blend.length_mm)
                corner_rows.append((i, a, math.degrees(turns[i]), blend.min_radius_mm, start_s, sum(lengths)))
            if i in stops:
                stop_s.append(sum(lengths))
            if length - a - b > PIECE_MIN_MM:
                pos.append(teach_pos[i + 1] - b * dir_in[i])
                rot.append(taught_rotation(i, 1.0 - b / length))
                arcs.append(teach_arcs[i])
                lengths.append(length - a - b)
        self.corners = tuple(Corner(*row) for row in corner_rows)
        self.stops_mm = tuple(stop_s)
        self._pos = np.array(pos)
        self._rot = np.array(rot)
        self._arcs = arcs           # per piece: an Arc, a Blend, or None for a straight piece
        seg = np.diff(self._pos, axis=0)
        self._seg_dir = seg / np.linalg.norm(seg, axis=1)[:, None]       # chords; an arc's tangent varies
        self._cum_mm = np.concatenate([[0.0], np.cumsum(lengths)])
        self._cum_list = self._cum_mm.tolist()
        # The same numbers as plain floats for the per-tick path, which calls no numpy: on a handful of
        # numbers a numpy call costs more than the arithmetic (docs/run_speed.md).
        self._pos_rows = [tuple(p) for p in self._pos.tolist()]
        self._dir_rows = [tuple(d) for d in self._seg_dir.tolist()]
        self._rot_rows = [tuple(map(tuple, r)) for r in self._rot.tolist()]
        # Relative rotation of each piece as a rotation vector (axis*angle,
        # in the frame of the piece's first point) for the slerp.
        rel = np.einsum("nji,njk->nik", self._rot[:-1], self._rot[1:])
        self._seg_rotvec = Rotation.from_matrix(rel).as_rotvec()
        # Pieces whose two end orientations are equal: rotation() is the constant matrix.
        self._seg_turns = [bool(np.any(w)) for w in self._seg_rotvec]
        # (rotation, groove frame) rows of each straight piece that does not turn: constant along it.
        self._straight_rows = [None if turns or arc is not None else (rot, self._groove_rows(self._dir_rows[i], rot))
                               for i, (rot, turns, arc) in enumerate(zip(self._rot_rows, self._seg_turns,
                                                                         self._arcs))]
        self._slerp = Slerp(self._cum_mm, Rotation.from_matrix(self._rot))
        # _locate of the last arc length: a tick asks for the same s several times.
        self._located_s_mm = math.nan
        self._located = (0, 0.0)

    @property
    def length_mm(self) -> float:
        return float(self._cum_mm[-1])

    @property
    def vertex_s_mm(self) -> Array:
        """Arc length of every piece boundary: the teach points, or the ends of the blend that replaces one."""
        return self._cum_mm.copy()

    def _locate(self, s_mm: float) -> tuple[int, float]:
        """(segment index, fraction in [0, 1]) for ``s_mm`` clamped to the seam."""
        # Reuse only for the very same float (zeros excluded: -0.0 == 0.0 but may give u = -0.0).
        if s_mm == self._located_s_mm and s_mm != 0.0:
            return self._located
        s = min(max(s_mm, 0.0), self._cum_list[-1])
        i = min(bisect.bisect_right(self._cum_list, s) - 1, len(self._cum_list) - 2)
        length = self._cum_list[i + 1] - self._cum_list[i]
        located = i, (s - self._cum_list[i]) / length
        self._located_s_mm, self._located = s_mm, located
        return located

    def position_mm(self, s_mm: float) -> Array:
        """Carrier position (mm, base frame) at arc length ``s_mm``."""
        return np.array(self.position_floats_mm(s_mm))

    def position_floats_mm(self, s_mm: float) -> tuple[float, float, float]:
        """:meth:`position_mm` as plain floats: p_i + u (p_i+1 − p_i) per component."""
        i, u = self._locate(s_mm)
        arc = self._arcs[i]
        if arc is not None:
            return arc.position_floats_mm(u)
        (a0, a1, a2), (b0, b1, b2) = self._pos_rows[i], self._pos_rows[i + 1]
        return a0 + u * (b0 - a0), a1 + u * (b1 - a1), a2 + u * (b2 - a2)

    def positions_mm(self, s_mm: ArrayLike) -> Array:
        """Vectorised :meth:`position_mm` for an array of arc lengths, (..., 3)."""
        s = np.clip(np.asarray(s_mm, dtype=float), 0.0, self.length_mm)
        out = np.stack([np.interp(s, self._cum_mm, self._pos[:, k]) for k in range(3)], axis=-1)
        return self._on_arcs(s, out, "positions_mm")

    def _on_arcs(self, s: Array, out: Array, method: str) -> Array:
        """``out`` with the rows of ``s`` on curved pieces (arcs, blends) replaced by the piece's ``method(fraction)``."""
        flat_s, flat = s.reshape(-1), out.reshape(-1, 3)
        for i, arc in enumerate(self._arcs):
            if arc is not None:
                start, end = self._cum_list[i], self._cum_list[i + 1]
                on = (flat_s >= start) & ((flat_s < end) | (i == len(self._arcs) - 1))
                flat[on] = getattr(arc, method)((flat_s[on] - start) / (end - start))
        return flat.reshape(out.shape)

    def tangent(self, s_mm: float) -> Array:
        """Unit travel direction T at ``s_mm`` (outgoing segment at a corner)."""
        i, u = self._locate(s_mm)
        arc = self._arcs[i]
        return self._seg_dir[i].copy() if arc is None else np.array(arc.tangent_floats(u))

    def rotation(self, s_mm: float) -> Array:
        """Tool orientation (3, 3) at ``s_mm``: slerp between the teach points."""
        i, u = self._locate(s_mm)
        if not self._seg_turns[i]:      # w = u * 0 = 0: the angle test below would take this branch
            return self._rot[i].copy()
        w = u * self._seg_rotvec[i]
        angle = math.sqrt(float(w @ w))
        if angle < 1e-12:
            return self._rot[i].copy()
        k = w / angle
        kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
        delta = np.eye(3) + math.sin(angle) * kx + (1.0 - math.cos(angle)) * (kx @ kx)
        return self._rot[i] @ delta

    def rotations(self, s_mm: ArrayLike) -> Array:
        """Vectorised :meth:`rotation`, (..., 3, 3), via scipy's piecewise ``Slerp``."""
        s = np.clip(np.asarray(s_mm, dtype=float), 0.0, self.length_mm)
        return self._slerp(s.reshape(-1)).as_matrix().reshape(s.shape + (3, 3))

    def tangents(self, s_mm: ArrayLike) -> Array:
        """Vectorised :meth:`tangent`, (..., 3)."""
        s = np.clip(np.asarray(s_mm, dtype=float), 0.0, self.length_mm)
        i = np.clip(np.searchsorted(self._cum_mm, s, side="right") - 1, 0, len(self._seg_dir) - 1)
        return self._on_arcs(s, self._seg_dir[i], "tangents")

    def groove_frames(self, s_mm: ArrayLike) -> Array:
        """Vectorised :meth:`groove_frame`, (..., 3, 3)."""
        x = self.tangents(s_mm)
        z = -self.rotations(s_mm)[..., :, 2]
        for fallback in (np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])):
            z = z - np.sum(z * x, axis=-1, keepdims=True) * x
            weak = np.linalg.norm(z, axis=-1) <= PARALLEL_TOL
            z = np.where(weak[..., None], fallback, z)
        z = z - np.sum(z * x, axis=-1, keepdims=True) * x
        z /= np.linalg.norm(z, axis=-1, keepdims=True)
        return np.stack([x, np.cross(z, x), z], axis=-1)

    def groove_frame(self, s_mm: float) -> Array:
        """Groove frame (3, 3), columns x = T, y (across, left of travel), z (up from the root)."""
        return np.array(self.rotation_and_groove_rows(s_mm)[1])

    def rotation_and_groove_frame(self, s_mm: float) -> tuple[Array, Array]:
        """(:meth:`rotation`, :meth:`groove_frame`) at ``s_mm``, computed together."""
        rot, frame = self.rotation_and_groove_rows(s_mm)
        return np.array(rot), np.array(frame)

    def rotation_and_groove_rows(self, s_mm: float) -> tuple[Rows3, Rows3]:
        """:meth:`rotation_and_groove_frame` as rows of plain floats (the per-tick path)."""
        i, u = self._locate(s_mm)
        straight = self._straight_rows[i]
        if straight is not None:
            return straight
        rot = self.rotation(s_mm).tolist()
        arc = self._arcs[i]
        return rot, self._groove_rows(self._dir_rows[i] if arc is None else arc.tangent_floats(u), rot)

    @staticmethod
    def _groove_rows(tangent: tuple[float, float, float], rot: Rows3) -> Rows3:
        """The groove frame at travel direction ``tangent`` for tool orientation ``rot`` (see :meth:`rotation_and_groove_frame`)."""
        x0, x1, x2 = tangent
        (_, _, a0), (_, _, a1), (_, _, a2) = rot
        for c0, c1, c2 in ((-a0, -a1, -a2), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0)):
            d = c0 * x0 + c1 * x1 + c2 * x2
            z0, z1, z2 = c0 - d * x0, c1 - d * x1, c2 - d * x2
            norm = math.sqrt(z0 * z0 + z1 * z1 + z2 * z2)
            if norm > PARALLEL_TOL:
                z0, z1, z2 = z0 / norm, z1 / norm, z2 / norm
                break
        # y = z x x
        return ((x0, z1 * x2 - z2 * x1, z0),
                (x1, z2 * x0 - z0 * x2, z1),
                (x2, z0 * x1 - z1 * x0, z2))


@dataclass(frozen=True)
class TrapezoidMove:
    """Trapezoidal speed profile over ``distance_mm`` (>= 0), evaluated exactly in time.

    Accelerate from ``v_start`` to the peak speed at ``a``, cruise, then
    decelerate to ``v_end``; the peak is ``v_max`` or lower when the distance
    is too short (triangular profile). ``position_mm(t)`` is exact at any t
    and equals ``distance_mm`` for t >= ``duration_s``.
    """

    distance_mm: float
    v_start_mm_s: float
    v_peak_mm_s: float
    v_end_mm_s: float
    accel_mm_s2: float

    @classmethod
    def plan(cls, distance_mm: float, v_max_mm_s: float, accel_mm_s2: float,
             v_start_mm_s: float = 0.0, v_end_mm_s: float = 0.0) -> "TrapezoidMove":
        if distance_mm < 0.0 or v_max_mm_s <= 0.0 or accel_mm_s2 <= 0.0:
            raise ValueError(f"bad move: d={distance_mm}, v={v_max_mm_s}, a={accel_mm_s2}")
        v0, v1, a = v_start_mm_s, v_end_mm_s, accel_mm_s2
        v_peak = min(v_max_mm_s, math.sqrt(a * distance_mm + 0.5 * (v0 * v0 + v1 * v1)))
        if v_peak < max(v0, v1) - 1e-9:
            raise ValueError(f"distance {distance_mm:g} mm too short to change speed "
                             f"from {v0:g} to {v1:g} mm/s at {a:g} mm/s^2")
        return cls(distance_mm, v0, max(v_peak, v0, v1), v1, a)

    @functools.cached_property
    def _phases(self) -> tuple[float, float, float]:
        a, v0, vp, v1 = self.accel_mm_s2, self.v_start_mm_s, self.v_peak_mm_s, self.v_end_mm_s
        d_acc = (vp * vp - v0 * v0) / (2.0 * a)
        d_dec = (vp * vp - v1 * v1) / (2.0 * a)
        d_cruise = max(0.0, self.distance_mm - d_acc - d_dec)
        return (vp - v0) / a, (d_cruise / vp if vp > 0.0 else 0.0), (vp - v1) / a

    @property
    def duration_s(self) -> float:
        return sum(self._phases)

    def position_mm(self, t_s: float) -> float:
        """Distance covered at time ``t_s`` after the start."""
        t_acc, t_cruise, t_dec = self._phases
        a, v0, vp = self.accel_mm_s2, self.v_start_mm_s, self.v_peak_mm_s
        if t_s <= 0.0:
            return 0.0
        if t_s >= t_acc + t_cruise + t_dec:
            return self.distance_mm
        if t_s < t_acc:
            return v0 * t_s + 0.5 * a * t_s * t_s
        d = v0 * t_acc + 0.5 * a * t_acc * t_acc
        if t_s < t_acc + t_cruise:
            return d + vp * (t_s - t_acc)
        t = t_s - t_acc - t_cruise
        return min(self.distance_mm, d + vp * t_cruise + vp * t - 0.5 * a * t * t)

    def speed_mm_s(self, t_s: float) -> float:
        """Speed at time ``t_s`` (0 after the end unless ``v_end`` > 0)."""
        t_acc, t_cruise, t_dec = self._phases
        if t_s <= 0.0:
            return self.v_start_mm_s
        if t_s < t_acc:
            return self.v_start_mm_s + self.accel_mm_s2 * t_s
        if t_s < t_acc + t_cruise:
            return self.v_peak_mm_s
        if t_s < t_acc + t_cruise + t_dec:
            return self.v_peak_mm_s - self.accel_mm_s2 * (t_s - t_acc - t_cruise)
        return self.v_end_mm_s

    def ticks(self, tick_s: float) -> int:
        """Whole ticks to complete the move (>= 1 if it moves); the last tick lands on the target."""
        return max(int(self.distance_mm > 0.0), whole_ticks(self.duration_s, tick_s))


def whole_ticks(duration_s: float, tick_s: float) -> int:
    """Ticks covering ``duration_s``: ceil, never shorter than asked (1e-9 slack for float noise)."""
    return max(0, math.ceil(duration_s / tick_s - 1e-9))
