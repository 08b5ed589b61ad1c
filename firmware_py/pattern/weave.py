"""Per-tick weave generator for the real-time loop.

Each tick the controller calls ``step(tangent, tool_z, ds_mm)`` with the
carrier's travel direction, the tool z axis (both base frame) and the arc
length the carrier intends to advance this tick. The generator advances the
phase (and the dwell state machine), evaluates the pattern and returns the
torch offset from the carrier point in mm, base frame, plus the share of
``ds_mm`` the carrier may travel this tick (``travel_scale``: 1, except in a
``robot_stop`` dwell where it is 0 while the TCP stands still and the
fraction of the tick spent moving on the ticks of arrival and departure:
the rampless carrier of ``preview``). The pass runtime instead limits its
carrier's feed by ``robot_stop_feed`` so the carrier, decelerating at the
motion acceleration, is at rest through every robot-stop dwell, and passes
the carrier's actual travel of the tick as ``ds_mm``.

Parameter changes requested with ``request_params`` are validated at once
(UserError) and take effect at the next cycle boundary (phase wrap through
0), or at the boundary that completes a given cycle, and not while an
earlier change still blends in; the new shape is built
at request time, so the swap in the tick is O(1). From the boundary on the
offset blends from the old weave into the new one over ``CHANGE_RAMP_S``
(smoothstep weight, both evaluated at the same phase, the phase rate blended
alike), so no change (bias, amplitude, radius, angles, frequency) is a step
of the torch: a step of 1 mm in one tick is 1 m/s, beyond any joint.
Changes to or from pattern ``none`` switch without a blend (the torch path's
envelope covers those). The returned ``WeaveOutput`` is one object updated
in place every tick.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .dwell import PhaseDwellMachine, WeaveState
from .frame import WeaveFrameTracker
from .params import WeaveParams
from .sinlut import SineLUT, Trig
from .waveforms import Basis, Shape, build_shape

TWO_PI = 2.0 * math.pi
CHANGE_RAMP_S = 0.2      # a live change blends in over this time (as the torch path's weave envelope)


@dataclass
class WeaveOutput:
    """Result of one tick (the same object is reused)."""

    offset_mm: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    travel_scale: float = 1.0      # share of this tick's ds the carrier may travel
    state: WeaveState = WeaveState.MOVE
    phase_rad: float = 0.0
    cycles: int = 0


@dataclass(frozen=True)
class _Config:
    """Everything derived from one parameter set, built outside the tick."""

    params: WeaveParams
    shape: Shape | None
    phase_per_tick_rad: float      # time mode
    phase_per_mm_rad: float        # distance mode
    frame: WeaveFrameTracker
    robot_stop: bool
    legs: tuple[tuple[float, float, float], tuple[float, float, float]] | None


class WeaveGenerator:
    """Weave offsets tick by tick; see the module docstring.

    ``travel_speed_mm_s`` is the nominal carrier speed: it fixes the phase
    rate of distance mode used for the smoothing and the validation.
    ``trig`` defaults to a :class:`SineLUT` of the default size; pass
    :class:`MathTrig` for the float64 reference path.
    """

    def __init__(self, params: WeaveParams, tick_s: float, travel_speed_mm_s: float,
                 trig: Trig | None = None, prefix: str = "weave") -> None:
        self.tick_s = tick_s
        self.travel_speed_mm_s = travel_speed_mm_s
        self.trig: Trig = trig if trig is not None else SineLUT()
        self._prefix = prefix
        self._cfg = self._configure(params)
        self._pending: _Config | None = None
        self._pending_cycle = 0          # the pending change waits for the wrap that completes this cycle
        self._ramp_from: _Config | None = None     # the weave being blended out (None: no blend)
        self._ramp_ticks = max(1, round(CHANGE_RAMP_S / tick_s))
        self._ramp_k = 0                 # ticks of the blend done
        self._ramp_w = 0.0               # the blend's weight of the new weave at the last tick
        self._ramp_offset = np.zeros(3)  # scratch: the old weave's offset
        self._machine = PhaseDwellMachine(self._cfg.shape.dwell_points if self._cfg.shape else ())
        self.out = WeaveOutput()

    @property
    def params(self) -> WeaveParams:
        return self._cfg.params

    @property
    def weaving(self) -> bool:
        """Whether the current settings weave; if not, ``step`` ignores its seam frame (may be None)."""
        return self._cfg.shape is not None

    def _configure(self, params: WeaveParams) -> _Config:
        params.validate(self.tick_s, self.travel_speed_mm_s, self._prefix)
        trig = self.trig
        tilt, travel = math.radians(params.tilt_deg), math.radians(params.travel_angle_deg)
        frame = WeaveFrameTracker(trig.cos(tilt), trig.sin(tilt), trig.cos(travel), trig.sin(travel))
        if not params.enabled:
            return _Config(params, None, 0.0, 0.0, frame, False, None)
        omega = TWO_PI * params.nominal_frequency_hz(self.travel_speed_mm_s)
        shape = build_shape(params, trig, omega, self.tick_s, self._prefix)
        per_tick = omega * self.tick_s if not params.distance_mode else 0.0
        per_mm = TWO_PI / params.pitch_mm if params.distance_mode else 0.0
        legs = None
        if shape.basis is Basis.LEGS:
            legs = (params.l_wall_vector, params.l_floor_vector)
        return _Config(params, shape, per_tick, per_mm, frame, params.dwell_mode == "robot_stop", legs)

    @property
    def requested_params(self) -> WeaveParams:
        """The parameters last requested (the pending change's, else the current ones)."""
        return (self._pending or self._cfg).params

    @property
    def change_pending(self) -> bool:
        """A requested change has not applied yet."""
        return self._pending is not None

    @property
    def cycles(self) -> int:
        """Completed weave cycles (phase wraps) since the start of the pass."""
        return self._machine.cycles

    def request_params(self, params: WeaveParams, at_cycle: int | None = None) -> bool:
        """Validate now (UserError); apply at the next cycle boundary, or with ``at_cycle`` at the
        boundary that completes cycle ``at_cycle`` (not before), blending in over ``CHANGE_RAMP_S``.
        A later request replaces a pending one. False (nothing requested) when cycle ``at_cycle``
        has completed already."""
        config = self._configure(params)
        if at_cycle is not None and at_cycle <= self._machine.cycles:
            return False
        self._pending, self._pending_cycle = config, 0 if at_cycle is None else at_cycle
        return True

    def reset_phase(self) -> None:
        """Restart at phase 0 (a stitch that does not continue the last one's phase).

        Outside a cycle anyway, so a pending parameter change applies now, and a blend ends.
        """
        if self._pending is not None:
            self._switch()
        self._ramp_from = None
        self._machine.reset()

    def apply_pending(self) -> None:
        """With weaving off there is no cycle to wait for: a requested change applies now (``step``
        does this itself; for a caller that skips ``step`` while not weaving)."""
        if self._pending is not None and self._cfg.shape is None:
            self._switch()

    def step(self, tangent: ArrayLike, tool_z: ArrayLike, ds_mm: float = 0.0) -> WeaveOutput:
        """Advance one tick; returns the (reused) :class:`WeaveOutput`."""
        cfg, out, machine = self._cfg, self.out, self._machine
        if cfg.shape is None:
            self.apply_pending()
            out.offset_mm[:] = 0.0
            out.travel_scale, out.state = 1.0, WeaveState.MOVE
            return out
        advance = cfg.phase_per_tick_rad + cfg.phase_per_mm_rad * ds_mm
        old = self._ramp_from
        if old is not None:
            old_advance = old.phase_per_tick_rad + old.phase_per_mm_rad * ds_mm
            advance = old_advance + self._ramp_w * (advance - old_advance)
        wrapped = machine.step(advance)
        if (wrapped and self._pending is not None and machine.cycles >= self._pending_cycle
                and self._ramp_from is None):      # a change waits for the blend before it
            cfg = self._switch()
        self._offset(cfg, tangent, tool_z, out.offset_mm)
        if self._ramp_from is not None:
            self._blend(tangent, tool_z, out.offset_mm)
        out.state = machine.state
        out.travel_scale = machine.moving_fraction if cfg.robot_stop else 1.0
        out.phase_rad, out.cycles = machine.phase_rad, machine.cycles
        return out

    def robot_stop_feed(self, travel_speed_mm_s: float, accel_mm_s2: float) -> float:
        """The largest carrier feed (share of ``travel_speed_mm_s``) for the next tick that still brings
        the carrier to rest, decelerating at ``accel_mm_s2``, when the phase reaches the next robot-stop
        dwell point, and 0 in the dwell (its departure tick too, which applies the advance beyond the
        point kept on arrival): the carrier stands still for the whole dwell (seed 4.2).
        1 without robot-stop dwells. Time mode: the point is reached in t = dphi / omega, so feed <=
        a (t - dt) / v (0 on the tick of arrival); distance mode: it lies d = dphi / (2 pi / pitch)
        ahead, and a speed of x steps of a dt, slowing by one step a tick, stops within d when
        x (x + 1) / 2 * a dt^2 <= d (about sqrt(2 a d)): either way the speed falls by exactly a dt a
        tick and the carrier is at rest on the point (within a dt^2 / 8)."""
        cfg, machine = self._cfg, self._machine
        if not cfg.robot_stop or cfg.shape is None:
            return 1.0
        if machine.state is not WeaveState.MOVE:    # held, or leaving with the rest kept on arrival
            return 0.0
        phase_rad = machine.phase_to_next_point_rad()
        if cfg.phase_per_mm_rad > 0.0:       # whole-tick steps of a*dt down to rest: x (x + 1) / 2 steps fill d
            step_mm_s = accel_mm_s2 * self.tick_s
            steps = math.sqrt(0.25 + 2.0 * phase_rad / cfg.phase_per_mm_rad / (step_mm_s * self.tick_s)) - 0.5
            speed_mm_s = step_mm_s * steps
        else:
            speed_mm_s = accel_mm_s2 * (phase_rad / cfg.phase_per_tick_rad - 1.0) * self.tick_s
        return min(1.0, max(0.0, speed_mm_s / travel_speed_mm_s))

    def peek(self, tangent: ArrayLike, tool_z: ArrayLike) -> NDArray[np.float64]:
        """Offset (mm, base frame) at the current phase, without advancing.

        Before the first ``step`` this is where the weave starts (non-zero for
        circular, biased or custom shapes): the sequencer approaches
        carrier + ``peek(...)`` so that weaving begins without a step.
        """
        offset = np.zeros(3)
        if self._cfg.shape is not None:
            self._offset(self._cfg, tangent, tool_z, offset)
        return offset

    def _offset(self, cfg: _Config, tangent: ArrayLike, tool_z: ArrayLike, o: NDArray[np.float64]) -> None:
        w, t, n = cfg.frame.update(tangent, tool_z)
        c0, c1, c2 = cfg.shape.coeffs(self._machine.phase_rad)
        bias = cfg.params.bias_mm
        if cfg.legs is None:
            e0, e1, e2 = w, t, n
        else:
            e0, e1 = (_unit_normal_to(v, cfg.frame.tangent) for v in cfg.legs)
            e2 = t
        for i in range(3):
            o[i] = c0 * e0[i] + c1 * e1[i] + c2 * e2[i] + bias * w[i]

    def _blend(self, tangent: ArrayLike, tool_z: ArrayLike, o: NDArray[np.float64]) -> None:
        """Mix the old weave's offset into ``o`` (the new one's) with the smoothstep weight of this tick."""
        old = self._ramp_from
        assert old is not None
        self._offset(old, tangent, tool_z, self._ramp_offset)
        u = self._ramp_k / self._ramp_ticks
        w = self._ramp_w = u * u * (3.0 - 2.0 * u)
        p = self._ramp_offset
        for i in range(3):
            o[i] = p[i] + w * (o[i] - p[i])
        self._ramp_k += 1
        if self._ramp_k > self._ramp_ticks:
            self._ramp_from = None

    def _switch(self) -> _Config:
        new, old = self._pending, self._cfg
        assert new is not None
        self._pending = None
        new.frame.inherit(old.frame)       # keep W continuous across the change
        self._cfg = new
        self._machine.set_points(new.shape.dwell_points if new.shape else ())
        blend = new.shape is not None and old.shape is not None
        self._ramp_from, self._ramp_k, self._ramp_w = (old if blend else None), 0, 0.0
        return new


def _unit_normal_to(v: tuple[float, float, float], t: tuple[float, float, float]) -> tuple[float, float, float]:
    """``v`` projected onto the plane normal to unit ``t``, normalised."""
    d = v[0] * t[0] + v[1] * t[1] + v[2] * t[2]
    p = (v[0] - d * t[0], v[1] - d * t[1], v[2] - d * t[2])
    k = 1.0 / max(math.sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]), 1e-12)
    return (p[0] * k, p[1] * k, p[2] * k)
