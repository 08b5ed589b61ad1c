"""Special configurations of the ninh2022 arm shared by the kinematics tests."""
from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from firmware_py.kinematics import DHRobot


def shoulder_singular_q(robot: DHRobot) -> np.ndarray:
    """A joint vector whose wrist centre lies on axis 1 (θ1 undetermined), from q = (0, 2.8, q3, 0.5, 0.8, 0.2).

    q3 is solved (brentq, 1e-15) so that the wrist centre — the origin of
    frame 4, ``p − d6·z`` — has x = 0; θ1 = 0 keeps y = 0.
    """
    q = np.array([0.0, 2.8, 0.0, 0.5, 0.8, 0.2])

    def wrist_centre_x(q3: float) -> float:
        trial = q.copy()
        trial[2] = q3
        t = robot.fk(trial)
        return (t[:3, 3] - robot.d[5] * t[:3, 2])[0]

    q[2] = brentq(wrist_centre_x, 2.0, 3.0, xtol=1e-15)
    return q
