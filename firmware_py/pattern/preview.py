"""Executability check and preview of a weave on one straight segment.

``check_executable`` is the part of ``WeaveParams.validate`` that needs the
shapes: stroke accelerations against ``max_lateral_accel_mm_s2`` and dwells
on patterns that never rest.

``preview`` runs the real per-tick generator along a straight carrier
segment at constant speed (holding the carrier when the generator says so)
and reports the sampled torch path with the figures a welding engineer
checks before arc-on: peak lateral speed and acceleration (finite
differences of the weave offset at the tick rate), the effective dwell
durations, the cycle time and the cycle length along the seam.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from canbus.errors import UserError

from .dwell import WeaveState
from .frame import SINGULAR_SIN
from .params import WeaveParams
from .sinlut import MathTrig, Trig
from .waveforms import build_shape
from .weave import WeaveGenerator

ACCEL_TOLERANCE = 1e-6          # relative, for float rounding of the analytic peaks


def check_executable(params: WeaveParams, tick_s: float, travel_speed_mm_s: float, prefix: str = "weave") -> None:
    """Raise ``UserError`` if the shape cannot run within the limits."""
    omega = 2.0 * math.pi * params.nominal_frequency_hz(travel_speed_mm_s)
    shape = build_shape(params, MathTrig(), omega, tick_s, prefix)
    peak = shape.peak_accel_mm_s2(omega)
    limit = params.accel_limit_mm_s2
    if peak > limit * (1.0 + ACCEL_TOLERANCE):
        ratio = math.sqrt(limit / peak)
        if params.distance_mode:
            raise UserError(f"{prefix}.pitch_mm: {params.pitch_mm:g} needs a peak lateral acceleration of "
                            f"{peak:.0f} mm/s^2 > max_lateral_accel_mm_s2 = {limit:g}; "
                            f"minimum pitch_mm here {params.pitch_mm / ratio:.3g}")
        raise UserError(f"{prefix}.frequency_hz: {params.frequency_hz:g} needs a peak lateral acceleration of "
                        f"{peak:.0f} mm/s^2 > max_lateral_accel_mm_s2 = {limit:g}; "
                        f"maximum frequency_hz here {params.frequency_hz * ratio:.3g}")


@dataclass(frozen=True)
class WeavePreview:
    """Sampled torch path (one row per tick) and its figures.

    Arrays: ``time_s`` (n,), ``carrier_mm``/``offset_mm``/``torch_mm`` (n, 3)
    base frame, ``states`` (n,) of WeaveState, ``travel_scale`` (n,) carrier share per tick.
    ``dwell_s`` maps a dwell state's value to the duration of its runs
    (ticks * tick_s; every run of a state has the same whole-tick length).
    ``cycle_s`` / ``cycle_length_mm``: mean time and carrier travel between
    phase wraps (NaN if fewer than two wraps on the segment).
    """

    time_s: NDArray[np.float64]
    carrier_mm: NDArray[np.float64]
    offset_mm: NDArray[np.float64]
    torch_mm: NDArray[np.float64]
    states: tuple[WeaveState, ...]
    travel_scale: NDArray[np.float64]
    peak_lateral_speed_mm_s: float
    peak_lateral_accel_mm_s2: float
    dwell_s: dict[str, float]
    cycle_s: float
    cycle_length_mm: float
    start_offset_mm: float          # |offset| on the first tick: a step if the shape does not start at 0


def preview(params: WeaveParams, start_mm: ArrayLike, end_mm: ArrayLike, tool_z: ArrayLike,
            travel_speed_mm_s: float, tick_s: float, trig: Trig | None = None,
            max_lateral_speed_mm_s: float | None = None, prefix: str = "weave") -> WeavePreview:
    """Run the weave along the straight segment ``start_mm -> end_mm``.

    The carrier moves at constant ``travel_speed_mm_s`` in whole ticks (it
    stops within one tick's travel of the end; no ramps) and holds when the
    generator asks (robot_stop dwell).
    ``tool_z`` is the (constant) tool z axis in the base frame. Raises
    ``UserError`` for parameter sets that cannot be executed, including a
    sampled lateral acceleration above ``max_lateral_accel_mm_s2`` or a
    lateral speed above ``max_lateral_speed_mm_s`` (if given).
    """
    start, end = np.asarray(start_mm, dtype=float), np.asarray(end_mm, dtype=float)
    length_mm = float(np.linalg.norm(end - start))
    if length_mm <= 0.0:
        raise UserError(f"seam: segment length must be > 0, got {length_mm:g} mm")
    direction = (end - start) / length_mm
    gen = WeaveGenerator(params, tick_s, travel_speed_mm_s, trig=trig, prefix=prefix)
    _check_legs(params, direction, prefix)
    ds_nominal = travel_speed_mm_s * tick_s
    carrier_rows: list[NDArray[np.float64]] = []
    offset_rows: list[NDArray[np.float64]] = []
    advance_rows: list[float] = []
    states: list[WeaveState] = []
    wraps: list[tuple[int, float]] = []
    s_mm, k, last_cycles = 0.0, 0, 0
    # Whole ticks at constant speed: a shorter last tick would be an artificial
    # speed step (the planner's deceleration is not part of the weave).
    while s_mm + ds_nominal <= length_mm * (1.0 + 1e-12):
        out = gen.step(direction, tool_z, ds_nominal)
        s_mm += out.travel_scale * ds_nominal
        if out.cycles != last_cycles:
            wraps.append((k, s_mm))
            last_cycles = out.cycles
        carrier_rows.append(start + s_mm * direction)
        offset_rows.append(out.offset_mm.copy())
        advance_rows.append(out.travel_scale)
        states.append(out.state)
        k += 1
    carrier, offset = np.array(carrier_rows), np.array(offset_rows)
    advance = np.array(advance_rows)
    velocity = np.diff(offset, axis=0) / tick_s
    accel = np.diff(offset, n=2, axis=0) / (tick_s * tick_s)
    peak_v = float(np.max(np.linalg.norm(velocity, axis=1))) if len(velocity) else 0.0
    peak_a = float(np.max(np.linalg.norm(accel, axis=1))) if len(accel) else 0.0
    limit = params.accel_limit_mm_s2
    # Second differences of the sampled path also see the trig backend's error
    # (up to 4 * |offset| * error / dt^2: a few % of the limit with the table).
    trig_noise = 4.0 * float(np.max(np.linalg.norm(offset, axis=1))) * gen.trig.error_bound / tick_s ** 2
    if params.enabled and peak_a > limit * (1.0 + 1e-6) + trig_noise:
        raise UserError(f"{prefix}.max_lateral_accel_mm_s2: the sampled path reaches {peak_a:.0f} mm/s^2, "
                        f"limit {limit:g}")
    if max_lateral_speed_mm_s is not None and peak_v > max_lateral_speed_mm_s:
        raise UserError(f"{prefix}.amplitude_mm: peak lateral speed {peak_v:.1f} mm/s exceeds "
                        f"the limit {max_lateral_speed_mm_s:g} mm/s")
    if len(wraps) >= 2:
        cycle_s = (wraps[-1][0] - wraps[0][0]) * tick_s / (len(wraps) - 1)
        cycle_mm = (wraps[-1][1] - wraps[0][1]) / (len(wraps) - 1)
    else:
        cycle_s = cycle_mm = math.nan
    return WeavePreview(
        time_s=np.arange(1, k + 1) * tick_s, carrier_mm=carrier, offset_mm=offset, torch_mm=carrier + offset,
        states=tuple(states), travel_scale=advance, peak_lateral_speed_mm_s=peak_v,
        peak_lateral_accel_mm_s2=peak_a, dwell_s=_dwell_runs(states, tick_s), cycle_s=cycle_s,
        cycle_length_mm=cycle_mm, start_offset_mm=float(np.linalg.norm(offset[0])) if k else 0.0)


def _check_legs(params: WeaveParams, direction: NDArray[np.float64], prefix: str) -> None:
    if params.pattern != "l_type" or params.l_wall_vector is None:
        return
    for name in ("l_wall_vector", "l_floor_vector"):
        v = np.asarray(getattr(params, name), dtype=float)
        sin_angle = np.linalg.norm(np.cross(v / np.linalg.norm(v), direction))
        if sin_angle < SINGULAR_SIN:
            raise UserError(f"{prefix}.{name}: {v.tolist()} is parallel to the travel direction "
                            f"{np.round(direction, 6).tolist()} (angle must be >= 1 deg)")


def _dwell_runs(states: list[WeaveState], tick_s: float) -> dict[str, float]:
    runs: dict[str, float] = {}
    k = 0
    while k < len(states):
        j = k
        while j < len(states) and states[j] is states[k]:
            j += 1
        if states[k] is not WeaveState.MOVE:
            runs.setdefault(states[k].value, (j - k) * tick_s)
        k = j
    return runs
