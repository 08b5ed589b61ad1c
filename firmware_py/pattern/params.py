"""Weave settings of the program file's ``[weave]`` table, in program units.

Field names are exactly the program-file keys (units in the names: mm, s,
Hz, deg, mm/s^2). Frames: *lateral* is the weave direction W (+W = left of
travel), *longitudinal* the travel direction T, *normal* N = W x T (along
the torch approach, i.e. +N points into the work); see docs/pattern.md.

``WeaveParams.from_mapping`` turns a parsed TOML table into a frozen
``WeaveParams`` (unknown keys and wrong types are ``UserError``s naming the
key path); ``WeaveParams.validate`` checks ranges and executability for a
given tick and travel speed. Messages follow
``weave.amplitude_mm: must be in (0, 20], got -3``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Mapping

from canbus.errors import UserError
from firmware_py.pattern.checks import at_least, as_float, as_str, as_vector, in_range, shown, shown_key

PATTERNS = ("none", "sine", "triangle", "trapezoid", "circular", "figure8", "l_type", "custom")
DWELL_MODES = ("weave_stop", "robot_stop")
WALL_SIDES = ("left", "right")

# Industrial ranges (docs/pattern.md, shared/notes/welding.md).
AMPLITUDE_MAX_MM = 20.0          # seed target: 1 um TCP error "at 20 mm"
AMPLITUDE_MIN_MM = 0.1           # a narrower weave is no weave (and the shapes divide by it)
FREQUENCY_MAX_HZ = 5.0           # Yaskawa 0.1-5.0 Hz; FANUC examples 0.5-3 Hz
FREQUENCY_MIN_HZ = 0.1           # the bottom of Yaskawa's range
PITCH_MAX_MM = 100.0
DWELL_MAX_S = 2.0                # Hyundai dwell timer 0-2 s
OFFSET_MAX_MM = 20.0             # bias, longitudinal amplitude, custom points
LEG_MAX_MM = 25.0                # Hyundai L-type wall / other side 1-25 mm
L_LEG_MIN_MM = AMPLITUDE_MIN_MM
L_ANGLE_MIN_DEG = 10.0           # the L legs' included angle: nearer 0 or 180 deg they fold onto a line
ANGLE_MAX_DEG = 90.0             # Yaskawa travel angle +-90 deg; tilt likewise
ACCEL_MAX_MM_S2 = 50_000.0       # ~5 g: above any arc-welding wrist rating
ACCEL_MIN_MM_S2 = 100.0          # 0.01 g, as the carrier's minimum
POINTS_MAX = 32                  # fixed-size table on the target
SAMPLES_PER_CYCLE_MIN = 20       # below this the tick sampling distorts the shape


@dataclass(frozen=True)
class WeavePoint:
    """One point of a ``custom`` pattern, offsets in the weave frame (mm)."""

    lateral_mm: float = 0.0
    longitudinal_mm: float = 0.0
    normal_mm: float = 0.0
    stay_s: float = 0.0


@dataclass(frozen=True)
class WeaveParams:
    """Every weave setting; defaults are those of an omitted key.

    Exactly one of ``frequency_hz`` (time mode) and ``pitch_mm`` (distance
    mode: one weave cycle per ``pitch_mm`` of carrier arc length) must be set
    unless ``pattern == "none"``. ``None`` for ``longitudinal_amplitude_mm``
    means ``amplitude_mm / 2`` (the seed's figure-8); for ``l_wall_mm`` /
    ``l_floor_mm`` it means ``amplitude_mm``. ``l_wall_vector`` /
    ``l_floor_vector`` are base-frame directions (both or neither); without
    them the L legs are derived from the tool (bisector rule, docs).
    """

    pattern: str = "none"
    amplitude_mm: float = 2.0
    frequency_hz: float | None = None
    pitch_mm: float | None = None
    dwell_left_s: float = 0.0
    dwell_right_s: float = 0.0
    dwell_center_s: float = 0.0
    dwell_mode: str = "weave_stop"
    longitudinal_amplitude_mm: float | None = None
    tilt_deg: float = 0.0
    travel_angle_deg: float = 0.0
    bias_mm: float = 0.0
    max_lateral_accel_mm_s2: float | None = None     # None: derived from the arm (firmware_py.weave_limits)
    l_wall_mm: float | None = None
    l_floor_mm: float | None = None
    l_angle_deg: float = 90.0
    l_wall_side: str = "left"
    l_wall_vector: tuple[float, float, float] | None = None
    l_floor_vector: tuple[float, float, float] | None = None
    l_wall_bias_mm: float = 0.0
    points: tuple[WeavePoint, ...] = field(default_factory=tuple)

    # ---- derived values -------------------------------------------------
    @property
    def enabled(self) -> bool:
        return self.pattern != "none"

    @property
    def distance_mode(self) -> bool:
        return self.pitch_mm is not None

    @property
    def a_long_mm(self) -> float:
        """Figure-8 longitudinal amplitude A_long (default A/2, as the seed)."""
        if self.longitudinal_amplitude_mm is None:
            return 0.5 * self.amplitude_mm
        return self.longitudinal_amplitude_mm

    @property
    def wall_leg_mm(self) -> float:
        return self.amplitude_mm if self.l_wall_mm is None else self.l_wall_mm

    @property
    def floor_leg_mm(self) -> float:
        return self.amplitude_mm if self.l_floor_mm is None else self.l_floor_mm

    @property
    def accel_limit_mm_s2(self) -> float:
        """The lateral acceleration the shape is smoothed for: the program's or the arm's
        (``firmware_py.weave_limits.with_limits``); unresolved, the loosest (loading, before the arm)."""
        return ACCEL_MAX_MM_S2 if self.max_lateral_accel_mm_s2 is None else self.max_lateral_accel_mm_s2

    def nominal_frequency_hz(self, travel_speed_mm_s: float) -> float:
        """Cycle rate of the phase: f, or v / pitch in distance mode."""
        if self.pitch_mm is not None:
            return travel_speed_mm_s / self.pitch_mm
        return float(self.frequency_hz or 0.0)

    # ---- construction ---------------------------------------------------
    @classmethod
    def from_mapping(cls, table: Mapping[str, Any], prefix: str = "weave") -> "WeaveParams":
        """Build from a parsed ``[weave]`` table; checks keys and types only.

        Ranges are checked by :meth:`validate` (it needs tick and speed).
        """
        if not isinstance(table, Mapping):
            raise UserError(f"{prefix}: must be a table, got {type(table).__name__}")
        known = {f.name for f in fields(cls)}
        for key in table:
            if key not in known:
                raise UserError(f"{prefix}.{shown_key(key)}: unknown key (known: {', '.join(sorted(known))})")
        kwargs: dict[str, Any] = {}
        for key, value in table.items():
            path = f"{prefix}.{key}"
            if key in ("pattern", "dwell_mode", "l_wall_side"):
                kwargs[key] = as_str(path, value)
            elif key in ("l_wall_vector", "l_floor_vector"):
                kwargs[key] = as_vector(path, value)
            elif key == "points":
                kwargs[key] = _as_points(path, value)
            else:
                kwargs[key] = as_float(path, value)
        return cls(**kwargs)

    # ---- validation -----------------------------------------------------
    def validate(self, tick_s: float, travel_speed_mm_s: float, prefix: str = "weave") -> None:
        """Raise ``UserError`` naming field, value and limit if not executable.

        ``tick_s`` is the control period, ``travel_speed_mm_s`` the carrier
        (weld) speed the weave runs at. Checks ranges, then that the shape
        can be run within ``max_lateral_accel_mm_s2`` and the dwells fit
        (:func:`firmware_py.pattern.preview.check_executable`). Use
        ``dataclasses.replace`` for modified copies.
        """
        p = prefix
        if self.pattern not in PATTERNS:
            raise UserError(f"{p}.pattern: must be one of {'|'.join(PATTERNS)}, got {shown(self.pattern)}")
        if self.dwell_mode not in DWELL_MODES:
            raise UserError(f"{p}.dwell_mode: must be one of {'|'.join(DWELL_MODES)}, got {shown(self.dwell_mode)}")
        if self.l_wall_side not in WALL_SIDES:
            raise UserError(f"{p}.l_wall_side: must be one of {'|'.join(WALL_SIDES)}, got {shown(self.l_wall_side)}")
        if not self.enabled:
            return
        if not (tick_s > 0.0):
            raise UserError(f"motion.tick_hz: tick must be positive, got tick_s={tick_s:g}")
        if not (travel_speed_mm_s > 0.0):
            raise UserError(f"motion.travel_speed_mm_s: must be > 0 for weaving, got {travel_speed_mm_s:g}")
        in_range(p, "amplitude_mm", self.amplitude_mm, 0.0, AMPLITUDE_MAX_MM, lo_open=True)
        at_least(f"{p}.amplitude_mm", self.amplitude_mm, AMPLITUDE_MIN_MM, "mm")
        if (self.frequency_hz is None) == (self.pitch_mm is None):
            raise UserError(f"{p}: give exactly one of frequency_hz and pitch_mm, "
                            f"got frequency_hz={self.frequency_hz}, pitch_mm={self.pitch_mm}")
        f_max_hz = min(FREQUENCY_MAX_HZ, 1.0 / (SAMPLES_PER_CYCLE_MIN * tick_s))
        if self.frequency_hz is not None:
            in_range(p, "frequency_hz", self.frequency_hz, 0.0, f_max_hz, lo_open=True)
            at_least(f"{p}.frequency_hz", self.frequency_hz, FREQUENCY_MIN_HZ, "Hz")
        else:
            pitch_min_mm = travel_speed_mm_s / f_max_hz
            in_range(p, "pitch_mm", self.pitch_mm, pitch_min_mm, PITCH_MAX_MM,
                      note=f" (pitch >= travel_speed / {f_max_hz:g} Hz)")
        for name in ("dwell_left_s", "dwell_right_s", "dwell_center_s"):
            value = getattr(self, name)
            in_range(p, name, value, 0.0, DWELL_MAX_S)
            if 0.0 < value < 0.5 * tick_s:
                raise UserError(f"{p}.{name}: must be 0 or at least half a tick "
                                f"({0.5 * tick_s:g} s; dwells are whole ticks), got {value:g}")
        if self.longitudinal_amplitude_mm is not None:
            in_range(p, "longitudinal_amplitude_mm", self.longitudinal_amplitude_mm, 0.0, OFFSET_MAX_MM)
        in_range(p, "tilt_deg", self.tilt_deg, -ANGLE_MAX_DEG, ANGLE_MAX_DEG)
        in_range(p, "travel_angle_deg", self.travel_angle_deg, -ANGLE_MAX_DEG, ANGLE_MAX_DEG)
        in_range(p, "bias_mm", self.bias_mm, -OFFSET_MAX_MM, OFFSET_MAX_MM)
        if self.max_lateral_accel_mm_s2 is not None:
            in_range(p, "max_lateral_accel_mm_s2", self.max_lateral_accel_mm_s2, 0.0, ACCEL_MAX_MM_S2, lo_open=True)
            at_least(f"{p}.max_lateral_accel_mm_s2", self.max_lateral_accel_mm_s2, ACCEL_MIN_MM_S2, "mm/s^2", "0.01 g")
        if self.pattern == "l_type":
            self._validate_l_type(p)
        if self.pattern == "custom":
            self._validate_points(p, tick_s)
        from firmware_py.pattern.preview import check_executable  # preview builds on params

        check_executable(self, tick_s, travel_speed_mm_s, prefix)

    def _validate_l_type(self, p: str) -> None:
        for name in ("l_wall_mm", "l_floor_mm"):
            value = getattr(self, name)
            if value is not None:
                in_range(p, name, value, 0.0, LEG_MAX_MM, lo_open=True)
                at_least(f"{p}.{name}", value, L_LEG_MIN_MM, "mm")
        in_range(p, "l_angle_deg", self.l_angle_deg, 0.0, 180.0, lo_open=True, hi_open=True)
        if not L_ANGLE_MIN_DEG <= self.l_angle_deg <= 180.0 - L_ANGLE_MIN_DEG:
            raise UserError(f"{p}.l_angle_deg: must be at least {L_ANGLE_MIN_DEG:g} deg from 0 and 180 "
                            f"(the legs fold onto one line), got {self.l_angle_deg:g}")
        in_range(p, "l_wall_bias_mm", self.l_wall_bias_mm, -OFFSET_MAX_MM, OFFSET_MAX_MM)
        if (self.l_wall_vector is None) != (self.l_floor_vector is None):
            raise UserError(f"{p}.l_floor_vector: give both l_wall_vector and l_floor_vector or neither")
        for name in ("l_wall_vector", "l_floor_vector"):
            vec = getattr(self, name)
            if vec is not None and math.hypot(*vec) < 1e-9:
                raise UserError(f"{p}.{name}: must be a non-zero direction, got {list(vec)}")

    def _validate_points(self, p: str, tick_s: float) -> None:
        n = len(self.points)
        if not (2 <= n <= POINTS_MAX):
            raise UserError(f"{p}.points: must hold 2 to {POINTS_MAX} points, got {n}")
        for i, pt in enumerate(self.points):
            q = f"{p}.points[{i}]"
            for name in ("lateral_mm", "longitudinal_mm", "normal_mm"):
                in_range(q, name, getattr(pt, name), -OFFSET_MAX_MM, OFFSET_MAX_MM)
            in_range(q, "stay_s", pt.stay_s, 0.0, DWELL_MAX_S)
            if 0.0 < pt.stay_s < 0.5 * tick_s:
                raise UserError(f"{q}.stay_s: must be 0 or at least half a tick ({0.5 * tick_s:g} s), got {pt.stay_s:g}")
            nxt = self.points[(i + 1) % n]
            gap = math.dist((pt.lateral_mm, pt.longitudinal_mm, pt.normal_mm),
                            (nxt.lateral_mm, nxt.longitudinal_mm, nxt.normal_mm))
            if gap < 1e-3:
                raise UserError(f"{q}: coincides with the next point (distance {gap:g} mm, minimum 0.001 mm)")


def _as_points(path: str, value: Any) -> tuple[WeavePoint, ...]:
    if not isinstance(value, (list, tuple)):
        raise UserError(f"{path}: must be an array of tables, got {type(value).__name__}")
    known = {f.name for f in fields(WeavePoint)}
    out = []
    for i, item in enumerate(value):
        q = f"{path}[{i}]"
        if not isinstance(item, Mapping):
            raise UserError(f"{q}: must be a table, got {type(item).__name__}")
        for key in item:
            if key not in known:
                raise UserError(f"{q}.{shown_key(key)}: unknown key (known: {', '.join(sorted(known))})")
        out.append(WeavePoint(**{k: as_float(f"{q}.{k}", v) for k, v in item.items()}))
    return tuple(out)
