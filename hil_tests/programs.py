"""Short weld programs for the HIL runs, written into the test's tmp dir.

Under emulation a lockstep tick costs tens of ms of wall time, so the seams
are a few mm long, at 10 mm/s, with 0.1 s preflow/crater/postflow. Every
program starts at ``procs.HOME_DEG``, where the drives power up
(``weldemu nodes --initial-deg``), and the seam lies under the torch at that
home, so the moves to and from it are a few mm (from x = 450, z = 100 they
were ~40 % of a run's ticks).
The tests compute their expectations from the numbers given here.
"""
from __future__ import annotations

from pathlib import Path

from procs import BURNBACK_S, HOME_DEG, POSTFLOW_S, PREFLOW_S

TICK_HZ = 1000
CRATER_S = 0.1
IGNITION_RETRIES = 2
# The TCP at HOME_DEG is (493.614, 0, 107.535) mm, torch down (weldemu fk); with the 3 mm approach
# lift the seam line at (SEAM_X_MM, y, SEAM_Z_MM) starts right below it.
SEAM_X_MM = 493.6
SEAM_Z_MM = 104.5


def write_program(path: Path, *, seam_mm: float = 10.0, travel_mm_s: float = 10.0, extra: str = "",
                  ignition_timeout_s: float = 0.1, name: str = "hil") -> Path:
    """A straight seam along +y at x = SEAM_X_MM, z = SEAM_Z_MM, torch down, centred on y = 0."""
    half = seam_mm / 2
    path.write_text(f"""\
name = "{name}"
[robot]
builtin = "ninh2022"
home_deg = [{", ".join(f"{q:g}" for q in HOME_DEG)}]
[motion]
tick_hz = {TICK_HZ}
travel_speed_mm_s = {travel_mm_s:g}
air_speed_mm_s = 150.0
accel_mm_s2 = 1000.0
approach_lift_mm = 3.0
[[seam]]
name = "line"
points = [
  {{ pos_mm = [{SEAM_X_MM:g}, {-half:g}, {SEAM_Z_MM:g}], rpy_deg = [180, 0, 0] }},
  {{ pos_mm = [{SEAM_X_MM:g}, {half:g}, {SEAM_Z_MM:g}], rpy_deg = [180, 0, 0] }},
]
[weave]
pattern = "none"
{extra}
[arc]
current_a = 180
voltage_v = 22
wire_feed_m_min = 6.5
preflow_s = {PREFLOW_S:g}
ignition_timeout_s = {ignition_timeout_s:g}
ignition_retries = {IGNITION_RETRIES}
retract_s = 0.05
burnback_s = {BURNBACK_S:g}
postflow_s = {POSTFLOW_S:g}
[arc.crater]
mode = "time"
time_s = {CRATER_S:g}
current_a = 120
voltage_v = 18
""")
    return path
