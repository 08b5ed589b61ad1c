"""``weldemu fk``: TCP pose (mm, degrees) of a joint vector (degrees)."""
from __future__ import annotations

import argparse
import json

import numpy as np

from firmware_py.kinematics import builtin_robot
from firmware_py.transforms import matrix_to_rpy
from weldemu.commands.ik import add_robot_argument, parse_numbers
from weldemu.numbers import fixed, tidy

HELP = "forward kinematics: pose X Y Z (mm) RX RY RZ (deg, R = Rz·Ry·Rx) of joints Q1..Q6 (deg)"


def configure(parser: argparse.ArgumentParser) -> None:
    add_robot_argument(parser)
    parser.add_argument("--q-deg", nargs="+", required=True, metavar="Q", help="six joint angles in degrees")
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")


def main(args: argparse.Namespace) -> int:
    q_deg = parse_numbers("--q-deg", args.q_deg, 6)
    q = np.radians(q_deg)
    robot = builtin_robot(args.robot)
    t = robot.fk(q)
    pos_mm = t[:3, 3] * 1000.0
    rpy_deg = np.degrees(matrix_to_rpy(t[:3, :3]))
    outside = [i + 1 for i in range(6) if not robot.limits[i, 0] <= q[i] <= robot.limits[i, 1]]
    if args.json:
        print(json.dumps({"robot": robot.name, "q_deg": tidy(q_deg),
                          "pose_mm_deg": tidy(pos_mm) + tidy(rpy_deg),
                          "matrix_m": [tidy(row) for row in t], "joints_outside_limits": outside}, indent=2))
        return 0
    print(f"{robot.name}: X Y Z = " + " ".join(fixed(v) for v in pos_mm) + " mm, RX RY RZ = "
          + " ".join(fixed(v) for v in rpy_deg) + " deg")
    if outside:
        print("warning: outside joint limits: " + ", ".join(f"joint {j}" for j in outside))
    return 0
