"""Kinematics errors; all are user errors (bad pose, bad arm, bad method)."""
from __future__ import annotations

from canbus.errors import UserError


class KinematicsError(UserError):
    """A request the kinematics cannot serve (wrong method for the arm, bad shape)."""


class UnreachablePoseError(UserError):
    """No inverse-kinematics solution (at all, or inside the joint limits).

    Attributes let pre-flight name the seam sample that failed:
    ``pose_index`` (index into the path, ``None`` for a single pose),
    ``joint`` (0-based joint index whose limit excluded the nearest solution,
    ``None`` if the pose has no real solution at all) and ``limit_rad``
    (the violated bound, ``None`` likewise).
    """

    def __init__(
        self,
        message: str,
        *,
        pose_index: int | None = None,
        joint: int | None = None,
        limit_rad: float | None = None,
    ) -> None:
        super().__init__(message)
        self.pose_index = pose_index
        self.joint = joint
        self.limit_rad = limit_rad
