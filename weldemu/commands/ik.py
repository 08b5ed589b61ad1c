"""``weldemu ik``: every inverse-kinematics solution of a TCP pose (mm, degrees)."""
from __future__ import annotations

import argparse
import json

import numpy as np

from canbus.errors import UserError
from firmware_py.kinematics import BUILTIN_ROBOTS, builtin_robot
from firmware_py.kinematics.dh import IK_METHODS
from firmware_py.kinematics.errors import UnreachablePoseError
from firmware_py.kinematics.nearest import in_limit_representatives
from firmware_py.transforms import pose_error, pose_mm_deg
from weldemu.numbers import fixed, tidy

HELP = "inverse kinematics: all joint solutions (deg) of a pose X Y Z (mm) RX RY RZ (deg, R = Rz·Ry·Rx)"


def parse_numbers(flag: str, values: list[str], count: int) -> np.ndarray:
    """``count`` finite floats from command-line strings, or a UserError naming the flag."""
    if len(values) != count:
        raise UserError(f"{flag}: need {count} numbers, got {len(values)}")
    out = []
    for i, text in enumerate(values, start=1):
        try:
            value = float(text)
        except ValueError:
            raise UserError(f"{flag}: value {i} {text!r} is not a number") from None
        if not np.isfinite(value):
            raise UserError(f"{flag}: value {i} must be finite, got {text!r}")
        out.append(value)
    return np.array(out)


def add_robot_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", default="ninh2022", choices=sorted(BUILTIN_ROBOTS),
                        help="built-in arm (default ninh2022)")


def configure(parser: argparse.ArgumentParser) -> None:
    add_robot_argument(parser)
    parser.add_argument("--pose-mm-deg", nargs="+", required=True, metavar="V",
                        help="X Y Z in mm, RX RY RZ in degrees (fixed-axis roll-pitch-yaw)")
    parser.add_argument("--method", default="auto", choices=IK_METHODS, help="solver (default auto)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def main(args: argparse.Namespace) -> int:
    values = parse_numbers("--pose-mm-deg", args.pose_mm_deg, 6)
    robot = builtin_robot(args.robot)
    target = pose_mm_deg(values[:3], values[3:])
    solutions = robot.ik(target, method=args.method)
    if len(solutions) == 0:
        raise UnreachablePoseError(f"--pose-mm-deg: no IK solution for {values.tolist()} on {robot.name} "
                                   "(out of reach)")
    q_rep, inside = in_limit_representatives(solutions, robot.limits)
    shown = np.where(inside[:, None], q_rep, solutions)
    pos_err, rot_err = pose_error(robot.fk_batch(shown), target)
    if args.json:
        print(json.dumps({
            "robot": robot.name,
            "method": args.method,
            "pose_mm_deg": values.tolist(),
            "solutions": [
                {"q_deg": tidy(np.degrees(q)), "within_limits": bool(ok),
                 "fk_error_m": float(ep), "fk_error_rad": float(er)}
                for q, ok, ep, er in zip(shown, inside, pos_err, rot_err, strict=True)
            ],
        }, indent=2))
        return 0
    print(f"{robot.name}: {len(shown)} solutions (deg) for pose {values.tolist()} (mm, deg)")
    print("  #       q1       q2       q3       q4       q5       q6  limits")
    for k, (q, ok) in enumerate(zip(np.degrees(shown), inside, strict=True), start=1):
        print(f"{k:3d} " + " ".join(f"{fixed(v):>8}" for v in q) + ("  ok" if ok else "  OUTSIDE"))
    return 0
