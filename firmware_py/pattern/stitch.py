"""Stitch (intermittent) welding layout and the tick-by-tick arc/motion sequencer.

A continuous seam is one stitch of the full length, so the controller runs
every seam through :class:`StitchSequencer` (docs/stitch.md).

Per tick the controller calls ``step(feedback)`` with the power source's
latest status (:class:`ArcFeedback`, i.e. the answer to the commands up to
the previous tick) and receives a :class:`StitchCommand`: the carrier arc
length ``s_mm`` along the seam, a lift along the groove-frame z axis, the
CAN ``ArcCmd_Mode`` and the active setpoints (weld values in ARC_ON,
crater values in CRATER), and flags for the weave generator.

Durations become whole ticks with ceil (never shorter than programmed).
The power source performs burnback and postflow itself when the mode goes
to OFF while an arc burns (dbc ArcCmd_Mode comment); the sequencer holds
the robot still for ``burnback_s`` after the OFF command and until the arc
is reported out, and for ``postflow_s`` after the last stitch.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import NamedTuple, Sequence

from canbus.errors import UserError
from canbus.ids import ArcMode  # the wire contract: the commands this sequencer emits
from firmware_py.pattern.checks import (ACCEL_MIN_MM_S2, AIR_SPEED_MIN_MM_S, BACK_STEP_MIN_MM, CURRENT_MIN_A,
                                        STITCH_GAP_MIN_MM, STITCH_LENGTH_MIN_MM, TRAVEL_SPEED_MIN_MM_S,
                                        VOLTAGE_MIN_V, WIRE_FEED_MIN_M_MIN, at_least, in_range, shown,
                                        signal_max)
from firmware_py.pattern.seam import TrapezoidMove, whole_ticks

CRATER_MODES = ("time", "back_step", "ramp_down")
REMAINDER_MODES = ("weld", "skip", "error")
STITCH_REMAINDER_MIN_MM = STITCH_LENGTH_MIN_MM   # a shorter remainder is no tack: skipped
ARC_LOSS_MODES = ("abort", "restart")
TICK_HZ_RANGE = (250, 4000)
LENGTH_TOL_MM = 1e-6


class StitchState(Enum):
    # Identity hashing, as firmware_py.sequencer.CellState: the per-tick handler lookup.
    __hash__ = object.__hash__

    APPROACH = "approach"                  # descend from the approach lift to the stitch start
    PREFLOW = "preflow"                    # gas only
    ARC_START = "arc_start"                # ARC_ON, waiting for arc established
    IGNITION_RETRACT = "ignition_retract"  # failed try: pull the wire back, then retry
    WELD = "weld"                          # along the stitch at travel speed
    CRATER = "crater"                      # crater fill (time, back step or ramp down)
    ARC_END = "arc_end"                    # OFF sent, waiting for the arc to go out
    BURNBACK = "burnback"                  # robot still until burnback_s after OFF
    AIR_MOVE = "air_move"                  # arc off, to the next stitch start
    ARC_LOST_STOP = "arc_lost_stop"        # arc lost in WELD: decelerate to rest
    RESTART_BACKUP = "restart_backup"      # back by the overlap before re-igniting
    HOLD = "hold"                          # operator feed hold, arc put out: wait for resume()
    POSTFLOW = "postflow"                  # after the last stitch: wait for the gas
    DEPART = "depart"                      # lift back to the approach height
    DONE = "done"
    FAULT = "fault"


# Speed (docs/run_speed.md): the per-tick code compares module-level names, never an enum member
# looked up on its class (the enum metaclass's attribute hook slows every lookup on the class),
# and returns named tuples.
_ARC_START, _WELD, _DONE, _FAULT = StitchState.ARC_START, StitchState.WELD, StitchState.DONE, StitchState.FAULT
_MODE_ARC_ON = ArcMode.ARC_ON


class SequenceFault(Enum):
    NONE = "none"
    IGNITION_FAILED = "ignition_failed"    # no arc after ignition_retries retries
    ARC_LOST = "arc_lost"                  # arc lost in WELD (policy abort, or restarts used up)
    WIRE_STICK = "wire_stick"              # power source reports the wire stuck after burnback
    ARC_NOT_OFF = "arc_not_off"            # arc still reported arc_off_timeout_s after OFF
    POWER_SOURCE = "power_source"          # the power source reports its own fault


@dataclass(frozen=True)
class ArcSettings:
    """``[arc]``: weld setpoints and start/end timing (s, A, V, m/min)."""

    current_a: float = 180.0
    voltage_v: float = 22.0
    wire_feed_m_min: float = 6.5
    preflow_s: float = 0.3
    ignition_timeout_s: float = 1.5
    ignition_retries: int = 2
    retract_s: float = 0.1
    retract_wire_feed_m_min: float = 1.5
    burnback_s: float = 0.08
    postflow_s: float = 0.5
    arc_off_timeout_s: float = 0.5

    def validate(self, prefix: str = "arc") -> None:
        validate_setpoints(prefix, "ArcCmd_", self.current_a, self.voltage_v, self.wire_feed_m_min)
        in_range(prefix, "preflow_s", self.preflow_s, 0.0, 10.0)
        in_range(prefix, "ignition_timeout_s", self.ignition_timeout_s, 0.0, 10.0, lo_open=True)
        in_range(prefix, "ignition_retries", self.ignition_retries, 0, 9)
        in_range(prefix, "retract_s", self.retract_s, 0.0, 2.0)
        in_range(prefix, "retract_wire_feed_m_min", self.retract_wire_feed_m_min, 0.0,
                 signal_max("ArcCommand", "ArcCmd_WireFeed"))
        in_range(prefix, "burnback_s", self.burnback_s, 0.0, 2.0)
        in_range(prefix, "postflow_s", self.postflow_s, 0.0, 10.0)
        in_range(prefix, "arc_off_timeout_s", self.arc_off_timeout_s, 0.0, 5.0, lo_open=True)


@dataclass(frozen=True)
class CraterSettings:
    """``[arc.crater]``: how each stitch ends.

    ``time``: stop, crater setpoints for ``time_s``. ``back_step``: move back
    ``back_step_mm`` into the pool with crater setpoints, then hold ``time_s``
    (may be 0). ``ramp_down``: keep moving while speed falls linearly to 0
    and the setpoints fall linearly from weld to crater values over
    ``time_s``; the ramp lies inside the stitch and ends at its end.
    ``wire_feed_m_min`` None: weld wire feed × crater current / weld current.
    ``back_step_speed_mm_s`` None: the travel speed.
    """

    mode: str = "time"
    time_s: float = 0.4
    current_a: float = 120.0
    voltage_v: float = 18.0
    wire_feed_m_min: float | None = None
    back_step_mm: float = 5.0
    back_step_speed_mm_s: float | None = None

    def validate(self, prefix: str = "arc.crater") -> None:
        if self.mode not in CRATER_MODES:
            raise UserError(f"{prefix}.mode: must be one of {'|'.join(CRATER_MODES)}, got {shown(self.mode)}")
        if self.mode == "back_step":
            in_range(prefix, "time_s", self.time_s, 0.0, 10.0)
        else:
            in_range(prefix, "time_s", self.time_s, 0.0, 10.0, lo_open=True)
        validate_setpoints(prefix, "ArcCmd_Crater", self.current_a, self.voltage_v, self.wire_feed_m_min)
        in_range(prefix, "back_step_mm", self.back_step_mm, 0.0, 50.0, lo_open=self.mode == "back_step")
        if self.mode == "back_step":
            at_least(f"{prefix}.back_step_mm", self.back_step_mm, BACK_STEP_MIN_MM, "mm")
        if self.back_step_speed_mm_s is not None:
            in_range(prefix, "back_step_speed_mm_s", self.back_step_speed_mm_s, 0.0, 100.0, lo_open=True)
            at_least(f"{prefix}.back_step_speed_mm_s", self.back_step_speed_mm_s, TRAVEL_SPEED_MIN_MM_S, "mm/s")

    def crater_wire_feed_m_min(self, arc: ArcSettings) -> float:
        if self.wire_feed_m_min is not None:
            return self.wire_feed_m_min
        return arc.wire_feed_m_min * self.current_a / arc.current_a


@dataclass(frozen=True)
class ArcLossPolicy:
    """``[arc.loss]``: ``abort`` (fault, arc off) or ``restart``.

    ``restart``: stop, back up ``overlap_mm`` along the seam (not before the
    stitch start), preflow, re-ignite with the usual retries, weld on; at
    most ``max_restarts`` times per seam, then fault ARC_LOST.
    """

    mode: str = "abort"
    overlap_mm: float = 5.0
    max_restarts: int = 3

    def validate(self, prefix: str = "arc.loss") -> None:
        if self.mode not in ARC_LOSS_MODES:
            raise UserError(f"{prefix}.mode: must be one of {'|'.join(ARC_LOSS_MODES)}, got {shown(self.mode)}")
        in_range(prefix, "overlap_mm", self.overlap_mm, 0.0, 99.9)
        in_range(prefix, "max_restarts", self.max_restarts, 0, 9)


CORNER_ZONE_MAX_MM = 200.0      # ABB's largest zone (z200); clipped to half a segment anyway


@dataclass(frozen=True)
class MotionSettings:
    """Carrier motion: tick, weld (travel) and air speeds, the acceleration of every move.

    ``approach_lift_mm``: the sequence starts that far above the first
    stitch start along groove z and ends there (0: start on the seam).
    ``corner_zone_mm``: the corner zone of every teach point without its own
    ``zone_mm`` (0: stop at the vertex; :class:`firmware_py.pattern.seam.Seam`).
    """

    tick_hz: int = 1000
    travel_speed_mm_s: float = 7.0
    air_speed_mm_s: float = 150.0
    accel_mm_s2: float = 1000.0
    approach_lift_mm: float = 0.0
    corner_zone_mm: float = 2.0
    # The controller's own following-error monitor (DriveFeedback position vs. the setpoint it answers).
    following_error_limit_deg: float = 1.0

    @property
    def tick_s(self) -> float:
        return 1.0 / self.tick_hz

    def validate(self, prefix: str = "motion") -> None:
        in_range(prefix, "tick_hz", self.tick_hz, *TICK_HZ_RANGE)
        validate_travel_speed(prefix, self.travel_speed_mm_s)
        in_range(prefix, "air_speed_mm_s", self.air_speed_mm_s, 0.0, 1000.0, lo_open=True)
        at_least(f"{prefix}.air_speed_mm_s", self.air_speed_mm_s, AIR_SPEED_MIN_MM_S, "mm/s")
        in_range(prefix, "accel_mm_s2", self.accel_mm_s2, 0.0, 20000.0, lo_open=True)
        at_least(f"{prefix}.accel_mm_s2", self.accel_mm_s2, ACCEL_MIN_MM_S2, "mm/s^2", "0.01 g")
        in_range(prefix, "approach_lift_mm", self.approach_lift_mm, 0.0, 200.0)
        in_range(prefix, "corner_zone_mm", self.corner_zone_mm, 0.0, CORNER_ZONE_MAX_MM)
        in_range(prefix, "following_error_limit_deg", self.following_error_limit_deg, 0.01, 45.0)


def validate_travel_speed(prefix: str, travel_speed_mm_s: float) -> None:
    """A weld travel speed (``prefix.travel_speed_mm_s``): (0, 100] mm/s, at least the sanity minimum."""
    in_range(prefix, "travel_speed_mm_s", travel_speed_mm_s, 0.0, 100.0, lo_open=True)
    at_least(f"{prefix}.travel_speed_mm_s", travel_speed_mm_s, TRAVEL_SPEED_MIN_MM_S, "mm/s",
             "the slowest arc-welding travel")


def validate_setpoints(prefix: str, signal_prefix: str, current_a: float, voltage_v: float,
                       wire_feed_m_min: float | None) -> None:
    """Weld or crater setpoints: within the ArcCommand signals ``signal_prefix`` + Current/Voltage/WireFeed
    of the DBC and at least the sanity minimums (``wire_feed_m_min`` None: derived, checked by the caller)."""
    in_range(prefix, "current_a", current_a, 0.0, signal_max("ArcCommand", signal_prefix + "Current"), lo_open=True)
    at_least(f"{prefix}.current_a", current_a, CURRENT_MIN_A, "A")
    in_range(prefix, "voltage_v", voltage_v, 0.0, signal_max("ArcCommand", signal_prefix + "Voltage"), lo_open=True)
    at_least(f"{prefix}.voltage_v", voltage_v, VOLTAGE_MIN_V, "V")
    if wire_feed_m_min is not None:
        in_range(prefix, "wire_feed_m_min", wire_feed_m_min, 0.0,
                 signal_max("ArcCommand", signal_prefix + "WireFeed"), lo_open=True)
        at_least(f"{prefix}.wire_feed_m_min", wire_feed_m_min, WIRE_FEED_MIN_M_MIN, "m/min")


# ---- layout ---------------------------------------------------------------------------

@dataclass(frozen=True)
class StitchSection:
    """Hyundai-style section: ``count`` stitches of ``length_mm`` every ``pitch_mm``.

    ``count`` None (only for the last section): as many as fill the rest of
    the seam (rule in :func:`layout_stitches`).
    """

    length_mm: float
    pitch_mm: float
    count: int | None = None


@dataclass(frozen=True)
class StitchSpan:
    """One weld segment [start_mm, end_mm] in seam arc length."""

    start_mm: float
    end_mm: float

    @property
    def length_mm(self) -> float:
        return self.end_mm - self.start_mm


def continuous(seam_length_mm: float) -> tuple[StitchSection, ...]:
    """The sections of a continuous seam: one stitch of the full length."""
    return (StitchSection(seam_length_mm, seam_length_mm, None),)


@dataclass(frozen=True)
class StitchLayout:
    """The stitches to weld along a seam and the remainder left unwelded, if any.

    ``skipped``: the span at the seam end that ``stitch.remainder`` (or the
    minimum length of a remainder) leaves unwelded, None when nothing is;
    ``skipped_reason`` says which.
    """

    spans: tuple[StitchSpan, ...]
    skipped: StitchSpan | None = None
    skipped_reason: str = ""


def layout_stitches(seam_length_mm: float, sections: Sequence[StitchSection],
                    prefix: str = "stitch", remainder: str = "weld") -> StitchLayout:
    """Stitch spans along a seam of ``seam_length_mm``; the last ends at the seam end where it can.

    Sections are laid from the seam start; a section with a count occupies
    count·pitch (its last gap leads into the next section). The last section
    fills the remaining length R from its start s0 with stitches of length
    l: if R > 2l, n stitches at pitch p' = (R - l)/(n - 1), the first at s0
    and the last ending exactly at L, with n - 1 = floor or ceil of
    (R - l)/p, whichever gives p' nearer the programmed pitch (ties: the
    denser) and a gap > 0. Otherwise (R < l, or l < R <= 2l where two full
    stitches cannot both fit with a gap) the stitches keep the programmed
    pitch and the last one, shortened to the seam end, is the remainder:
    ``remainder`` "weld" welds it (skipped when shorter than
    ``STITCH_REMAINDER_MIN_MM``), "skip" leaves it, "error" refuses it.
    A last section with an explicit count must end exactly at the seam end.
    """
    spans: list[StitchSpan] = []
    s0 = 0.0
    for k, sec in enumerate(sections):
        path = f"{prefix}.section[{k}]" if len(sections) > 1 else prefix
        last = k == len(sections) - 1
        if sec.count is None and not last:
            raise UserError(f"{path}.count: required for every section but the last")
        if sec.count is not None:
            end = s0 + (sec.count - 1) * sec.pitch_mm + sec.length_mm
            if end > seam_length_mm + LENGTH_TOL_MM or (last and end < seam_length_mm - LENGTH_TOL_MM):
                raise UserError(f"{path}.count: {sec.count} stitches end at {end:g} mm, the seam is "
                                f"{seam_length_mm:g} mm long" + ("; omit count to fill the seam" if last else ""))
            spans.extend(StitchSpan(s0 + i * sec.pitch_mm, s0 + i * sec.pitch_mm + sec.length_mm)
                         for i in range(sec.count))
            s0 += sec.count * sec.pitch_mm
            continue
        remaining = seam_length_mm - s0
        if remaining <= LENGTH_TOL_MM:
            raise UserError(f"{path}: starts at {s0:g} mm, at or beyond the seam end {seam_length_mm:g} mm")
        if abs(remaining - sec.length_mm) <= LENGTH_TOL_MM:
            spans.append(StitchSpan(s0, seam_length_mm))
            continue
        if remaining > 2.0 * sec.length_mm + LENGTH_TOL_MM:
            ratio = (remaining - sec.length_mm) / sec.pitch_mm
            candidates = {max(1, math.floor(ratio)), max(1, math.ceil(ratio))}
            feasible = [m for m in candidates if (remaining - sec.length_mm) / m > sec.length_mm + LENGTH_TOL_MM]
            gaps = min(feasible, key=lambda m: (abs((remaining - sec.length_mm) / m - sec.pitch_mm), -m))
            pitch = (remaining - sec.length_mm) / gaps
            spans.extend(StitchSpan(s0 + i * pitch, s0 + i * pitch + sec.length_mm) for i in range(gaps))
            spans.append(StitchSpan(seam_length_mm - sec.length_mm, seam_length_mm))
            continue
        # No full stitch can end at the seam end: programmed pitch, the last stitch is the remainder.
        if remaining > sec.length_mm:
            spans.append(StitchSpan(s0, s0 + sec.length_mm))
            s0 += sec.pitch_mm
        if seam_length_mm - s0 <= LENGTH_TOL_MM:       # the seam ends inside the last gap
            break
        rest = StitchSpan(s0, seam_length_mm)
        if remainder == "error":
            raise UserError(f"{prefix}.remainder: \"error\", and {path}'s {sec.length_mm:g} mm stitches every "
                            f"{sec.pitch_mm:g} mm leave a {rest.length_mm:g} mm stitch at the seam end "
                            f"({seam_length_mm:g} mm); \"weld\" welds it, \"skip\" leaves it unwelded")
        if remainder == "skip" or rest.length_mm < STITCH_REMAINDER_MIN_MM:
            why = (f"{prefix}.remainder = \"skip\"" if remainder == "skip"
                   else f"shorter than the {STITCH_REMAINDER_MIN_MM:g} mm a remainder must have")
            if not spans:
                raise UserError(f"{prefix}.remainder: the only stitch, {rest.length_mm:g} mm to the seam end, "
                                f"would be skipped ({why}); nothing is left to weld")
            return StitchLayout(tuple(spans), rest, why)
        spans.append(rest)
    return StitchLayout(tuple(spans))


def validate_sections(sections: Sequence[StitchSection], prefix: str = "stitch") -> None:
    for k, sec in enumerate(sections):
        path = f"{prefix}.section[{k}]" if len(sections) > 1 else prefix
        in_range(path, "length_mm", sec.length_mm, 0.0, 10000.0, lo_open=True)
        at_least(f"{path}.length_mm", sec.length_mm, STITCH_LENGTH_MIN_MM, "mm")
        if sec.pitch_mm <= sec.length_mm:
            raise UserError(f"{path}.pitch_mm: must exceed length_mm {sec.length_mm:g} (a gap > 0), got {sec.pitch_mm:g}")
        if sec.pitch_mm - sec.length_mm < STITCH_GAP_MIN_MM:
            raise UserError(f"{path}.pitch_mm: must leave a gap of at least {STITCH_GAP_MIN_MM:g} mm after "
                            f"length_mm {sec.length_mm:g}, got {sec.pitch_mm:g}")
        if sec.count is not None:
            in_range(path, "count", sec.count, 1, 10000)


# ---- sequencer ------------------------------------------------------------------------

class ArcFeedback(NamedTuple):
    """Power-source status seen this tick (WpsStatus signals); a named tuple, built per WpsStatus."""

    arc_established: bool = False
    wire_stick: bool = False
    power_source_fault: bool = False


class StitchCommand(NamedTuple):
    """Output of one tick (a named tuple: built every tick).

    ``s_mm``: carrier arc length on the seam; ``lift_mm``: offset along the
    groove-frame z axis (approach/depart); ``speed_mm_s``: signed carrier
    speed. ``current_a``/``voltage_v``/``wire_feed_m_min``: the setpoints of
    ``mode`` (ARC_ON: weld values; CRATER: crater values, ramping in
    ramp_down; WIRE_RETRACT: wire speed only; else 0). ``weave_active``: the
    weave generator runs (WELD only); ``weave_reset_phase``: restart its
    phase at 0 this tick (first WELD tick of a stitch unless the weave is
    continuous across stitches).
    """

    state: StitchState
    stitch: int
    s_mm: float
    speed_mm_s: float
    lift_mm: float
    mode: ArcMode
    current_a: float
    voltage_v: float
    wire_feed_m_min: float
    weave_active: bool
    weave_reset_phase: bool
    fault: SequenceFault

    @property
    def arc_on(self) -> bool:
        return self.mode in (ArcMode.ARC_ON, ArcMode.CRATER)


class StitchSequencer:
    """Tick-driven APPROACH → PREFLOW → ARC_START → WELD → CRATER → ARC_END →
    BURNBACK → AIR_MOVE → PREFLOW ... → POSTFLOW → DEPART → DONE (or FAULT).

    ``stitches`` from :func:`layout_stitches` (arc lengths along one seam).
    ``weave_enabled`` sets ``weave_active`` in WELD; ``weave_phase_continuous``
    keeps the weave phase across stitches (no reset flag after the first).
    ``stops_mm``: arc lengths where every move along the seam (weld, air
    move, restart back-up) comes to rest, a rest-to-rest trapezoid per leg
    (``Seam.stops_mm``: corners with zone 0); the ramp-down crater's speed
    ramp and the back step run through them.
    """

    def __init__(self, stitches: Sequence[StitchSpan], arc: ArcSettings, crater: CraterSettings,
                 motion: MotionSettings, arc_loss: ArcLossPolicy = ArcLossPolicy(),
                 weave_enabled: bool = False, weave_phase_continuous: bool = False,
                 stops_mm: Sequence[float] = ()) -> None:
        if not stitches:
            raise UserError("stitch: no stitch to weld")
        self.stitches = tuple(stitches)
        self.arc, self.crater, self.motion, self.arc_loss = arc, crater, motion, arc_loss
        self.weave_enabled, self.weave_phase_continuous = weave_enabled, weave_phase_continuous
        self._dt = motion.tick_s
        self._n_preflow = whole_ticks(arc.preflow_s, self._dt)
        self._n_ignition = max(1, whole_ticks(arc.ignition_timeout_s, self._dt))
        self._n_retract = whole_ticks(arc.retract_s, self._dt)
        self._n_burnback = whole_ticks(arc.burnback_s, self._dt)
        self._n_postflow = whole_ticks(arc.postflow_s, self._dt)
        self._n_arc_off = max(1, whole_ticks(arc.arc_off_timeout_s, self._dt))
        self._n_crater_hold = whole_ticks(crater.time_s, self._dt)
        self._crater_wfs = crater.crater_wire_feed_m_min(arc)
        v, a = motion.travel_speed_mm_s, motion.accel_mm_s2
        self._ramp_mm = 0.5 * v * crater.time_s if crater.mode == "ramp_down" else 0.0
        for i, span in enumerate(self.stitches):
            need = self._ramp_mm + (v * v / (2.0 * a) if crater.mode == "ramp_down" else 0.0)
            if span.length_mm < need - LENGTH_TOL_MM:
                raise UserError(f"arc.crater.time_s: ramp-down needs stitches of at least {need:g} mm "
                                f"(speed ramp {self._ramp_mm:g} mm + acceleration), stitch {i} is {span.length_mm:g} mm")
        self._state = StitchState.APPROACH
        self._fault = SequenceFault.NONE
        self._stitch = 0
        self._s = self.stitches[0].start_mm
        self._lift = motion.approach_lift_mm
        self._speed = 0.0
        self._timer = 0
        self._ticks_in_state = 0
        self._move: TrapezoidMove | None = None
        self._move_ticks = 0                   # self._move.ticks(dt), fixed for the move
        self._move_t = 0.0
        self._feed = 1.0
        self._move_origin = 0.0
        self._move_sign = 1.0
        self._move_on_lift = False
        self._stops_mm = tuple(stops_mm)
        self._legs: tuple[tuple[float, ...], float, float, bool] | None = None   # _start_leg's arguments of the next leg
        self._attempt = 0
        self._restarts = 0
        self._restart_s = 0.0
        self._crater_hold = False
        self._reset_pending = True
        self._operator_end: str | None = None  # None, "hold" or "finish" (stop_at_crater)
        self._resume_pending = False
        # DONE and FAULT have no handler: step() answers them before dispatching.
        self._handlers = {state: getattr(self, f"_tick_{state.value}") for state in StitchState
                          if hasattr(self, f"_tick_{state.value}")}
        self._enter_approach()

    # ---- public -----------------------------------------------------------------------
    @property
    def state(self) -> StitchState:
        return self._state

    @property
    def fault(self) -> SequenceFault:
        return self._fault

    @property
    def finished(self) -> bool:
        st = self._state
        return st is _DONE or st is _FAULT

    def stop_at_crater(self, finish: bool) -> None:
        """Operator stop here: crater fill in place, arc off, burnback; then HOLD or the end.

        ``finish`` False (a feed hold with the arc put out): after burnback
        wait in HOLD; :meth:`resume` backs up by ``arc_loss.overlap_mm`` and
        re-ignites through the arc-loss restart path (not counted against
        ``max_restarts``). ``finish`` True (a controlled stop): postflow,
        depart, DONE, skipping the remaining stitches. Called in WELD it
        starts the crater at once, so call it when the carrier has stopped
        (the caller ramps the feed down first). Outside WELD a hold is a
        no-op (travel is held by the feed scale); a finish ends the
        sequence at the next safe point (ignition: arc off; a move: at its
        end; HOLD or preflow: depart now).
        """
        st = self._state
        if self.finished or self._operator_end == "finish":
            return
        if st is StitchState.WELD:
            self._operator_end = "finish" if finish else "hold"
            self._restart_s = max(self.stitches[self._stitch].start_mm, self._s - self.arc_loss.overlap_mm)
            self._goto(StitchState.CRATER)
            self._begin_crater_hold()
            return
        if not finish:
            return
        self._operator_end = "finish"
        if st is StitchState.ARC_START:
            self._enter_arc_end()
        elif st in (StitchState.HOLD, StitchState.PREFLOW, StitchState.IGNITION_RETRACT):
            self._enter_depart()

    def resume(self) -> None:
        """End an operator hold: from HOLD back up by the overlap and re-ignite (else when HOLD is reached)."""
        if self._operator_end != "hold":
            return
        if self._state is StitchState.HOLD:
            self._operator_end = None
            self._enter_restart_backup()
        else:
            self._resume_pending = True

    @property
    def held(self) -> bool:
        """True between a hold's ``stop_at_crater(False)`` and the restart on resume."""
        return self._operator_end == "hold"

    def step(self, feedback: ArcFeedback, feed_scale: float = 1.0) -> StitchCommand:
        """Advance one tick: react to ``feedback``, then emit this tick's command.

        ``feed_scale`` in [0, 1] is the share of a tick the carrier's current
        move advances (0 holds it: a robot-stop weave dwell, a feed hold);
        timers (preflow, crater, burnback...) always run in whole ticks.
        """
        self._feed = feed_scale
        if not self.finished:
            self._react(feedback)
        if self.finished:
            return self._command(ArcMode.OFF)
        return self._handlers[self._state]()

    # ---- reactions to the power source ------------------------------------------------
    def _react(self, fb: ArcFeedback) -> None:
        st = self._state
        if fb.power_source_fault:
            self._set_fault(SequenceFault.POWER_SOURCE)
        elif st is _ARC_START and fb.arc_established:
            self._attempt = 0
            self._enter_weld()
        elif st is _WELD and not fb.arc_established:
            self._on_arc_lost()
        elif st is StitchState.ARC_END and not fb.arc_established:
            self._enter_burnback(self._n_burnback - self._ticks_in_state)
        elif fb.wire_stick and st in (StitchState.BURNBACK, StitchState.AIR_MOVE, StitchState.HOLD,
                                      StitchState.POSTFLOW, StitchState.DEPART):
            self._set_fault(SequenceFault.WIRE_STICK)

    def _on_arc_lost(self) -> None:
        if self.arc_loss.mode == "abort" or self._restarts >= self.arc_loss.max_restarts:
            self._set_fault(SequenceFault.ARC_LOST)
            return
        self._restarts += 1
        self._restart_s = max(self.stitches[self._stitch].start_mm, self._s - self.arc_loss.overlap_mm)
        v, a = self._speed, self.motion.accel_mm_s2
        self._goto(StitchState.ARC_LOST_STOP)
        if v <= 0.0:
            self._enter_restart_backup()
            return
        self._start_move(TrapezoidMove.plan(v * v / (2.0 * a), v, a, v_start_mm_s=v), +1.0)

    # ---- state entries ----------------------------------------------------------------
    def _goto(self, state: StitchState, timer: int = 0) -> None:
        self._state, self._timer, self._ticks_in_state = state, timer, 0

    def _start_seam_move(self, target_mm: float, v_max_mm_s: float, ramp_end: bool = False) -> None:
        """Move along the seam to ``target_mm``, resting at every stop on the way; ``ramp_end``: arrive at
        up to ``v_max_mm_s`` (what the acceleration allows over the last leg) for the ramp-down crater."""
        sign = 1.0 if target_mm >= self._s else -1.0
        stops = sorted((x for x in self._stops_mm
                        if sign * (x - self._s) > LENGTH_TOL_MM and sign * (target_mm - x) > LENGTH_TOL_MM),
                       key=lambda x: sign * x)
        self._start_leg((*stops, target_mm), v_max_mm_s, sign, ramp_end)

    def _start_leg(self, ends_mm: tuple[float, ...], v_max_mm_s: float, sign: float, ramp_end: bool) -> None:
        a = self.motion.accel_mm_s2
        d = abs(ends_mm[0] - self._s)
        last = len(ends_mm) == 1
        v_end = min(v_max_mm_s, math.sqrt(2.0 * a * d)) if ramp_end and last else 0.0
        self._start_move(TrapezoidMove.plan(d, v_max_mm_s, a, v_end_mm_s=v_end), sign)
        self._legs = None if last else (ends_mm[1:], v_max_mm_s, sign, ramp_end)

    def _start_move(self, move: TrapezoidMove, sign: float, on_lift: bool = False) -> None:
        self._legs = None
        self._move, self._move_sign, self._move_on_lift = move, sign, on_lift
        self._move_origin = self._lift if on_lift else self._s
        self._timer = self._move_ticks = move.ticks(self._dt)
        self._move_t = 0.0

    def _enter_approach(self) -> None:
        self._goto(StitchState.APPROACH)
        if self._lift <= 0.0:
            self._enter_preflow()
            return
        self._start_move(TrapezoidMove.plan(self._lift, self.motion.air_speed_mm_s, self.motion.accel_mm_s2),
                         -1.0, on_lift=True)

    def _enter_preflow(self) -> None:
        if self._operator_end == "finish":       # a controlled stop reached the end of a move
            self._enter_depart()
            return
        self._goto(StitchState.PREFLOW, self._n_preflow)
        if self._timer == 0:
            self._enter_arc_start()

    def _enter_arc_start(self) -> None:
        self._attempt += 1
        self._goto(StitchState.ARC_START, self._n_ignition)

    def _enter_weld(self) -> None:
        span = self.stitches[self._stitch]
        target = max(self._s, span.end_mm - self._ramp_mm)
        self._goto(StitchState.WELD)
        self._start_seam_move(target, self.motion.travel_speed_mm_s, ramp_end=self.crater.mode == "ramp_down")

    def _enter_crater(self) -> None:
        self._goto(StitchState.CRATER)
        self._crater_hold = False
        span = self.stitches[self._stitch]
        if self.crater.mode == "back_step":
            speed = self.crater.back_step_speed_mm_s or self.motion.travel_speed_mm_s
            back = min(self.crater.back_step_mm, self._s - span.start_mm)
            self._start_move(TrapezoidMove.plan(back, speed, self.motion.accel_mm_s2), -1.0)
        elif self.crater.mode == "ramp_down" and self._speed > 0.0 and span.end_mm - self._s > 0.0:
            d, v0 = span.end_mm - self._s, self._speed
            self._start_move(TrapezoidMove.plan(d, v0, v0 * v0 / (2.0 * d), v_start_mm_s=v0), +1.0)
        else:
            self._begin_crater_hold()

    def _begin_crater_hold(self) -> None:
        self._move, self._crater_hold = None, True
        self._timer = self._n_crater_hold
        if self._timer == 0:
            self._enter_arc_end()

    def _enter_arc_end(self) -> None:
        self._goto(StitchState.ARC_END, self._n_arc_off)

    def _enter_burnback(self, ticks: int) -> None:
        self._goto(StitchState.BURNBACK, max(0, ticks))
        if self._timer == 0:
            self._after_burnback()

    def _after_burnback(self) -> None:
        if self._operator_end == "hold":
            self._goto(StitchState.HOLD)
            if self._resume_pending:
                self._resume_pending = False
                self.resume()
            return
        if self._stitch + 1 < len(self.stitches) and self._operator_end != "finish":
            self._stitch += 1
            self._goto(StitchState.AIR_MOVE)
            self._start_seam_move(self.stitches[self._stitch].start_mm, self.motion.air_speed_mm_s)
            if not self.weave_phase_continuous:
                self._reset_pending = True
        else:
            self._goto(StitchState.POSTFLOW, self._n_postflow)
            if self._timer == 0:
                self._enter_depart()

    def _enter_restart_backup(self) -> None:
        self._goto(StitchState.RESTART_BACKUP)
        self._start_seam_move(min(self._s, self._restart_s), self.motion.air_speed_mm_s)

    def _enter_depart(self) -> None:
        self._goto(StitchState.DEPART)
        if self.motion.approach_lift_mm <= 0.0:
            self._goto(StitchState.DONE)
            return
        self._start_move(TrapezoidMove.plan(self.motion.approach_lift_mm - self._lift, self.motion.air_speed_mm_s,
                                            self.motion.accel_mm_s2), +1.0, on_lift=True)

    def _set_fault(self, fault: SequenceFault) -> None:
        self._fault, self._speed, self._move = fault, 0.0, None
        self._goto(StitchState.FAULT)

    # ---- per-tick handlers ------------------------------------------------------------
    def _advance_move(self) -> bool:
        """Move one tick along the current move; True when it has arrived."""
        move = self._move
        self._ticks_in_state += 1
        if move is None or self._timer <= 0:
            self._speed = 0.0
            return True
        total_s = self._move_ticks * self._dt      # the last whole tick lands on the target
        self._move_t = min(total_s, self._move_t + self._feed * self._dt)
        pos = self._move_origin + self._move_sign * move.position_mm(self._move_t)
        speed = move.speed_mm_s(self._move_t) * self._feed
        if self._move_on_lift:
            self._lift, self._speed = pos, 0.0
        else:
            self._s, self._speed = pos, self._move_sign * speed
        self._timer = whole_ticks(total_s - self._move_t, self._dt)
        if self._timer == 0 and self._legs is not None:     # at rest on a stop: the next leg starts
            self._start_leg(*self._legs)
            return False
        return self._timer == 0

    def _count_down(self) -> bool:
        self._ticks_in_state += 1
        self._speed = 0.0
        self._timer -= 1
        return self._timer <= 0

    def _tick_approach(self) -> StitchCommand:
        done = self._advance_move()
        cmd = self._command(ArcMode.OFF)
        if done:
            self._enter_preflow()
        return cmd

    def _tick_preflow(self) -> StitchCommand:
        done = self._count_down()
        cmd = self._command(ArcMode.GAS)
        if done:
            self._enter_arc_start()
        return cmd

    def _tick_arc_start(self) -> StitchCommand:
        done = self._count_down()
        cmd = self._weld_command(ArcMode.ARC_ON)
        if done:
            if self._attempt <= self.arc.ignition_retries:
                self._goto(StitchState.IGNITION_RETRACT, self._n_retract)
                if self._timer == 0:
                    self._enter_arc_start()
            else:
                self._set_fault(SequenceFault.IGNITION_FAILED)
        return cmd

    def _tick_ignition_retract(self) -> StitchCommand:
        done = self._count_down()
        cmd = self._command(ArcMode.WIRE_RETRACT, wire_feed_m_min=self.arc.retract_wire_feed_m_min)
        if done:
            self._enter_arc_start()
        return cmd

    def _tick_weld(self) -> StitchCommand:
        reset = self._reset_pending and self._ticks_in_state == 0
        if reset:
            self._reset_pending = False
        done = self._advance_move()
        cmd = self._weld_command(_MODE_ARC_ON, weave=self.weave_enabled, reset=reset)
        if done:
            self._enter_crater()
        return cmd

    def _tick_crater(self) -> StitchCommand:
        if self._crater_hold:
            done = self._count_down()
            cmd = self._crater_command(1.0)
            if done:
                self._enter_arc_end()
            return cmd
        done = self._advance_move()
        n = self._move_ticks if self._move is not None else 1
        fraction = 1.0 if self.crater.mode != "ramp_down" else (n - self._timer) / n
        cmd = self._crater_command(fraction)
        if done:
            if self.crater.mode == "back_step":
                self._begin_crater_hold()
            else:
                self._enter_arc_end()
        return cmd

    def _tick_arc_end(self) -> StitchCommand:
        done = self._count_down()
        cmd = self._command(ArcMode.OFF)
        if done:
            self._set_fault(SequenceFault.ARC_NOT_OFF)
        return cmd

    def _tick_burnback(self) -> StitchCommand:
        done = self._count_down()
        cmd = self._command(ArcMode.OFF)
        if done:
            self._after_burnback()
        return cmd

    def _tick_air_move(self) -> StitchCommand:
        done = self._advance_move()
        cmd = self._command(ArcMode.OFF)
        if done:
            self._enter_preflow()
        return cmd

    def _tick_arc_lost_stop(self) -> StitchCommand:
        done = self._advance_move()
        cmd = self._command(ArcMode.OFF)
        if done:
            self._enter_restart_backup()
        return cmd

    def _tick_restart_backup(self) -> StitchCommand:
        done = self._advance_move()
        cmd = self._command(ArcMode.OFF)
        if done:
            self._enter_preflow()
        return cmd

    def _tick_hold(self) -> StitchCommand:
        self._ticks_in_state += 1
        self._speed = 0.0
        return self._command(ArcMode.OFF)

    def _tick_postflow(self) -> StitchCommand:
        done = self._count_down()
        cmd = self._command(ArcMode.OFF)
        if done:
            self._enter_depart()
        return cmd

    def _tick_depart(self) -> StitchCommand:
        done = self._advance_move()
        cmd = self._command(ArcMode.OFF)
        if done:
            self._goto(StitchState.DONE)
        return cmd

    # ---- command records --------------------------------------------------------------
    def _command(self, mode: ArcMode, current_a: float = 0.0, voltage_v: float = 0.0,
                 wire_feed_m_min: float = 0.0, weave: bool = False, reset: bool = False) -> StitchCommand:
        return StitchCommand(self._state, self._stitch, self._s, self._speed, self._lift, mode,
                             current_a, voltage_v, wire_feed_m_min, weave, reset, self._fault)

    def _weld_command(self, mode: ArcMode, weave: bool = False, reset: bool = False) -> StitchCommand:
        a = self.arc
        return self._command(mode, a.current_a, a.voltage_v, a.wire_feed_m_min, weave, reset)

    def _crater_command(self, fraction: float) -> StitchCommand:
        """CRATER setpoints: weld → crater values linearly in ``fraction`` (1 = crater values)."""
        a, c = self.arc, self.crater
        return self._command(ArcMode.CRATER,
                             a.current_a + fraction * (c.current_a - a.current_a),
                             a.voltage_v + fraction * (c.voltage_v - a.voltage_v),
                             a.wire_feed_m_min + fraction * (self._crater_wfs - a.wire_feed_m_min))
