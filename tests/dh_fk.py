"""Forward kinematics of the ninh2022 arm written from the paper, independent of firmware_py.kinematics.

Table 1 of Ninh et al. 2022 (standard DH, metres): θ = (q1, π/2 − q2, q3, q4, q5, q6),
d = (0.150, 0, 0, 0.238, 0, 0.339), a = (0.120, 0.270, 0.205, 0, 0, 0),
α = (−π/2, 0, −π/2, −π/2, α5, 0). α5 is missing from the table; +π/2 is the value
docs/kinematics.md documents (the wrist is spherical either way). No tool offset.
"""
from __future__ import annotations

import numpy as np

D_M = (0.150, 0.0, 0.0, 0.238, 0.0, 0.339)
A_M = (0.120, 0.270, 0.205, 0.0, 0.0, 0.0)
ALPHA_RAD = (-np.pi / 2, 0.0, -np.pi / 2, -np.pi / 2, np.pi / 2, 0.0)


def poses(q_rad: np.ndarray) -> np.ndarray:
    """(N, 4, 4) TCP (= flange, no tool) poses, metres, for (N, 6) joint angles: the six DH link transforms."""
    q = np.atleast_2d(np.asarray(q_rad, dtype=float))
    theta = q.copy()
    theta[:, 1] = np.pi / 2 - q[:, 1]
    out = np.empty((len(q), 4, 4))
    for row, th in enumerate(theta):
        t = np.eye(4)
        for i in range(6):
            ct, st = np.cos(th[i]), np.sin(th[i])
            ca, sa = np.cos(ALPHA_RAD[i]), np.sin(ALPHA_RAD[i])
            t = t @ np.array([[ct, -st * ca, st * sa, A_M[i] * ct],
                              [st, ct * ca, -ct * sa, A_M[i] * st],
                              [0.0, sa, ca, D_M[i]],
                              [0.0, 0.0, 0.0, 1.0]])
        out[row] = t
    return out


def tcp_mm(q_rad: np.ndarray) -> np.ndarray:
    """(N, 3) TCP (= flange, no tool) positions in mm for (N, 6) joint angles."""
    return poses(q_rad)[:, :3, 3] * 1000.0
