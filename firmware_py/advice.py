"""Warnings about a valid program that is probably a slip: a unit or a digit off.

Validation (``firmware_py.program``) refuses what cannot run; these settings
can run, but not as their author meant, so the run prints one line per
warning naming the key and says it again in the report's ``warnings``:

* the carrier's acceleration too low for a seam to reach its travel speed
  (a short, fast seam, or ``accel_mm_s2`` a digit short): accelerating to
  ``v`` and back to rest at ``a`` takes ``v^2 / a`` of path, more than the
  seam has;
* a crater current or voltage above the weld's: crater fill steps the
  setpoints down to fill the end crater, never up.
"""
from __future__ import annotations

from firmware_py.program import Program


def program_warnings(program: Program) -> list[str]:
    """The warnings of ``program``, one line each, in seam and pass order, each once."""
    found: dict[str, None] = {}
    accel_mm_s2 = program.motion.accel_mm_s2
    crater = program.crater
    for i, seam in enumerate(program.seams):
        length_mm = seam.geometry().length_mm
        for run in program.passes(i):
            speed_mm_s = run.travel_speed_mm_s
            if speed_mm_s * speed_mm_s / accel_mm_s2 > length_mm:
                peak_mm_s = (accel_mm_s2 * length_mm) ** 0.5
                found[(f"motion.accel_mm_s2 = {accel_mm_s2:g} mm/s^2: {seam.name} ({length_mm:g} mm) never reaches "
                       f"its travel speed {speed_mm_s:g} mm/s (peaks at {peak_mm_s:.3g} mm/s); it would at "
                       f"{speed_mm_s * speed_mm_s / length_mm:.3g} mm/s^2 or more")] = None
            for key, unit, crater_value, weld_value in (
                    ("current_a", "A", crater.current_a, run.arc.current_a),
                    ("voltage_v", "V", crater.voltage_v, run.arc.voltage_v)):
                if crater_value > weld_value:
                    found[(f"arc.crater.{key} = {crater_value:g} {unit} is above the weld's {weld_value:g} {unit}"
                           f" ({seam.name}): crater fill steps down from the weld setpoints")] = None
    return list(found)
