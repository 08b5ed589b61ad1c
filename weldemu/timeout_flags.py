"""The loop's timeout flags, the same for every command that builds a cell (``run``, ``serve``)."""
from __future__ import annotations

import argparse
import math

from canbus.errors import UserError
from firmware_py.controller import DEAD_NODE_TIMEOUT_S, HEARTBEAT_TIMEOUT_S


def add_timeout_arguments(parser: argparse.ArgumentParser) -> None:
    """``--feedback-timeout-ms`` and ``--heartbeat-timeout-ms`` (read them with :func:`timeouts_s`)."""
    parser.add_argument("--feedback-timeout-ms", type=float, default=DEAD_NODE_TIMEOUT_S * 1e3,
                        help="lockstep with external nodes: a drive that has not answered a SYNC after this "
                             "much wall time is dead (default %(default)g; the loop waits for every answer)")
    parser.add_argument("--heartbeat-timeout-ms", type=float, default=HEARTBEAT_TIMEOUT_S * 1e3,
                        help="a node whose heartbeat is older than this stops the cell "
                             "(default %(default)g; raise it for slow emulated hosts)")


def timeouts_s(args: argparse.Namespace) -> tuple[float, float]:
    """(feedback, heartbeat) timeouts in seconds; UserError unless each is a finite number > 0 ms."""
    values = []
    for flag in ("feedback_timeout_ms", "heartbeat_timeout_ms"):
        value = getattr(args, flag)
        if not (value > 0 and math.isfinite(value)):      # nan compares false: refused too
            raise UserError(f"--{flag.replace('_', '-')}: must be a finite number > 0 ms, got {value:g}")
        values.append(value * 1e-3)
    return values[0], values[1]
