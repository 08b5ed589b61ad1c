"""Joint angles wrapped to (−π, π]: one formula, for numpy arrays and for plain floats."""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

TWO_PI = 2.0 * math.pi
HALF_INV_PI = 0.5 / math.pi


def wrap_to_pi(angle_rad: ArrayLike) -> NDArray[np.float64]:
    """Angles wrapped to (−π, π] (rint-based: np.mod is slower)."""
    x = np.asarray(angle_rad, dtype=float)
    y = x - TWO_PI * np.rint(x * HALF_INV_PI)
    return np.where(y <= -np.pi, y + TWO_PI, y)


def wrap_float(angle_rad: float) -> float:
    """:func:`wrap_to_pi` of one float (the per-tick path), the same value bit for bit:
    Python's round and np.rint both round half to even. (Only the sign of a zero
    result may differ: −0 here, +0 there, for an input of −0.)"""
    if -math.pi < angle_rad <= math.pi:  # round(x / 2π) = 0 here: the common case, no arithmetic
        return angle_rad
    y = angle_rad - TWO_PI * round(angle_rad * HALF_INV_PI)
    return y + TWO_PI if y <= -math.pi else y
