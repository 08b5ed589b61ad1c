"""The torch path of one pass: carrier point + bead offset + lift + weave → TCP pose.

One :class:`TorchPath` per run along a seam (one bead of a multi-pass weld,
or the single pass). Each tick the cell sequencer

1. steps the stitch sequencer, its carrier feed limited by
   ``weave.robot_stop_feed`` (a ``robot_stop`` dwell: the carrier
   decelerates ahead of the dwell point and stands still through it);
2. calls :meth:`weave_step` with whether the stitch sequencer was in WELD
   and where its carrier now is (the phase of distance mode advances with
   that travel), and passes the command to :meth:`pose`, which returns
   ``T_base_tcp`` in metres for the IK.

Weave envelope (a decision the seed leaves open; docs/controller.md): the
weave offset is multiplied by an envelope that rises from 0 to 1 over
``WEAVE_RAMP_S`` when WELD begins and falls back to 0 over the same time
when it ends (the generator keeps running while it falls), both with a
smoothstep. The torch therefore starts and ends every weld on the centre
line with zero lateral speed and bounded acceleration, instead of jumping
to full lateral speed (a sine starts at its steepest) or freezing mid
stroke — steps the drives' acceleration limits would refuse.

At a stop on the seam (a corner with zone 0, ``Seam.stops_mm``) the weave
direction W = T × A turns with the outgoing segment at once; the offset is
therefore also faded by a smoothstep of the distance to the nearest stop,
to 0 at the vertex over ``STOP_WEAVE_FADE_MM`` either side, so it turns at
zero offset instead of jumping by up to twice the amplitude.
"""
from __future__ import annotations

import bisect

import numpy as np
from numpy.typing import NDArray

from firmware_py.pattern.multipass import BeadPass, bead_pose_rows
from firmware_py.pattern.seam import Seam
from firmware_py.pattern.stitch import StitchCommand
from firmware_py.pattern.weave import WeaveGenerator

Array = NDArray[np.float64]

WEAVE_RAMP_S = 0.2
STOP_WEAVE_FADE_MM = 3.0
_NO_OFFSET_MM = (0.0, 0.0, 0.0)


class TorchPath:
    """Poses along one pass; see the module docstring."""

    def __init__(self, seam: Seam, bead: BeadPass, weave: WeaveGenerator, start_s_mm: float,
                 tick_s: float) -> None:
        self.seam = seam
        self.bead = bead
        self.weave = weave
        self._s_mm = start_s_mm
        self._ramp_step = tick_s / WEAVE_RAMP_S
        self._ramp = 0.0                       # envelope progress u in [0, 1]
        self._offset_mm = _NO_OFFSET_MM          # weave offset (mm, base frame) of this tick

    def weave_step(self, welding: bool, s_mm: float) -> None:
        """Advance the weave for a tick whose carrier has moved to ``s_mm``: in distance mode the phase
        advances with the carrier's travel of the tick."""
        if welding:
            self._ramp = min(1.0, self._ramp + self._ramp_step)
        elif self._ramp > 0.0:
            self._ramp = max(0.0, self._ramp - self._ramp_step)
        else:
            self._offset_mm = _NO_OFFSET_MM
            return
        if not self.weave.weaving:     # a zero offset: no seam frame, no generator step
            self.weave.apply_pending()
            self._offset_mm = _NO_OFFSET_MM
            return
        out = self.weave.step(self.seam.tangent(self._s_mm), self.seam.rotation(self._s_mm)[:, 2],
                              abs(s_mm - self._s_mm))
        u = self._ramp
        envelope = u * u * (3.0 - 2.0 * u)
        stops = self.seam.stops_mm
        if stops:
            k = bisect.bisect_left(stops, self._s_mm)
            gap_mm = min(abs(self._s_mm - stops[j]) for j in (k - 1, k) if 0 <= j < len(stops))
            f = min(1.0, gap_mm / STOP_WEAVE_FADE_MM)
            envelope *= f * f * (3.0 - 2.0 * f)
        self._offset_mm = (out.offset_mm * envelope).tolist()

    def pose(self, cmd: StitchCommand) -> list[list[float]]:
        """T_base_tcp (4 rows of 4 floats, metres) for this tick's stitch command."""
        if cmd.weave_reset_phase:
            self.weave.reset_phase()
        self._s_mm = cmd.s_mm
        return self.pose_rows_at(cmd.s_mm, cmd.lift_mm)

    def pose_at(self, s_mm: float, lift_mm: float) -> Array:
        """T_base_tcp (4, 4, metres) at arc length ``s_mm`` and ``lift_mm`` with the current weave offset."""
        return np.array(self.pose_rows_at(s_mm, lift_mm))

    def pose_rows_at(self, s_mm: float, lift_mm: float) -> list[list[float]]:
        """:meth:`pose_at` as rows of plain floats (the per-tick path)."""
        rows = bead_pose_rows(self.seam, s_mm, self.bead)
        o0, o1, o2 = self._offset_mm
        if lift_mm:
            (_, _, g0), (_, _, g1), (_, _, g2) = self.seam.rotation_and_groove_rows(s_mm)[1]
            o0, o1, o2 = o0 + lift_mm * g0, o1 + lift_mm * g1, o2 + lift_mm * g2
        rows[0][3] += o0 / 1000.0
        rows[1][3] += o1 / 1000.0
        rows[2][3] += o2 / 1000.0
        return rows
