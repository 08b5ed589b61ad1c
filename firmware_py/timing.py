"""The real-time verdict of a run: did the loop keep the schedule the cell's nodes rely on?

A ``--realtime`` run's report gets a ``timing`` section (:func:`timing_section`):
deadlines missed, lateness percentiles, the longest stall (see
:mod:`firmware_py.clock` for lateness and stall) and a verdict, judged
against limits derived from the cell (docs/timing.md, "Timing verdict"):

- ``violated``: a stall reached the stall budget of the tightest node
  watchdog (:func:`tightest_watchdog`), or more than
  ``VIOLATED_MISSED_PCT`` % of the deadlines were missed;
- ``met``: no deadline missed and every wake-up less than
  ``MET_MAX_LATENESS_PERIOD_FRACTION`` of a period late;
- ``degraded``: anything between.

A lockstep run's section is ``{"clock": "lockstep", "verdict": "lockstep"}``:
its time is emulated, there is nothing to judge. :func:`stall_note` is the
suffix a fault raised right after a large stall carries.
"""
from __future__ import annotations

from typing import NamedTuple

from canbus.nodes.drive import DriveConfig
from canbus.nodes.wps import WpsConfig
from firmware_py.clock import NS_PER_S, TickClock
from firmware_py.stats import LatencyRecorder

MET, DEGRADED, VIOLATED, LOCKSTEP = "met", "degraded", "violated", "lockstep"
# A wake-up later than half a period leaves the tick less than half its time and puts the SYNC
# nearer to the next slot than to its own.
MET_MAX_LATENESS_PERIOD_FRACTION = 0.5
# Motion advances one tick per tick served: with more than 10 % of the deadlines missed the torch
# travels more than 10 % slower in wall time than programmed (and the heat input per mm rises).
VIOLATED_MISSED_PCT = 10.0
NS_PER_US = 1_000
NS_PER_MS = 1_000_000


class NodeWatchdog(NamedTuple):
    """A watchdog a loop stall can trip, and the period of the frame that feeds it (s)."""

    name: str
    timeout_s: float
    frame_period_s: float

    def stall_budget_ns(self) -> int:
        """The stall that trips it: after a frame sent every T, a stall S leaves a gap of T + S."""
        return round((self.timeout_s - self.frame_period_s) * NS_PER_S)


def node_watchdogs(period_s: float) -> tuple[NodeWatchdog, ...]:
    """The cell's watchdogs a loop stall can trip, at their defaults, for a loop of ``period_s``."""
    # Imported here: the controller imports this module.
    from firmware_py.controller import ARC_PERIOD_S, HEARTBEAT_PERIOD_S, HEARTBEAT_TIMEOUT_S, WPS_STATUS_TIMEOUT_S

    node_heartbeat_s = max(DriveConfig.heartbeat_period_s, WpsConfig.heartbeat_period_s)
    return (
        NodeWatchdog("drive SYNC timeout", DriveConfig.sync_timeout_s, period_s),
        NodeWatchdog("drive setpoint timeout", DriveConfig.setpoint_timeout_s, period_s),
        NodeWatchdog("power_source watchdog", WpsConfig.watchdog_timeout_s, max(ARC_PERIOD_S, period_s)),
        NodeWatchdog("drive controller-heartbeat timeout", DriveConfig.heartbeat_timeout_s, HEARTBEAT_PERIOD_S),
        # The controller's own limits on the nodes' frames: in-process nodes are stepped by the
        # loop, so their frames stall with it.
        NodeWatchdog("controller WpsStatus timeout", WPS_STATUS_TIMEOUT_S, WpsConfig.status_period_s),
        NodeWatchdog("controller node-heartbeat timeout", HEARTBEAT_TIMEOUT_S, node_heartbeat_s),
    )


def tightest_watchdog(period_s: float) -> NodeWatchdog:
    """The watchdog with the smallest stall budget (the first of equals)."""
    return min(node_watchdogs(period_s), key=NodeWatchdog.stall_budget_ns)


def verdict(deadlines: int, missed_deadlines: int, max_lateness_ns: int, longest_stall_ns: int,
            period_ns: int, stall_budget_ns: int) -> str:
    """``met``, ``degraded`` or ``violated`` (module docstring); all times in ns."""
    if longest_stall_ns >= stall_budget_ns or missed_deadlines * 100 > VIOLATED_MISSED_PCT * deadlines:
        return VIOLATED
    if missed_deadlines == 0 and max_lateness_ns < MET_MAX_LATENESS_PERIOD_FRACTION * period_ns:
        return MET
    return DEGRADED


def timing_section(lateness: LatencyRecorder, clock: TickClock) -> dict[str, object]:
    """The report's ``timing`` section of a run on ``clock`` with the wake-up lateness ``lateness``.

    Deadlines are the clock's ``tick`` (each one served or missed: the
    ticks served are the lateness samples). ``host_steal_ms`` is the time a
    hypervisor took from the loop's CPUs meanwhile (None: not known); it
    does not enter the verdict, which judges what the cell's nodes see, but
    says how much of the lateness came from outside the machine. Raises ``ValueError`` when a
    real-time run recorded no lateness.
    """
    if not clock.realtime:
        return {"clock": "lockstep", "verdict": LOCKSTEP}
    summary = lateness.summary()
    period_ns = clock.period_ns
    watchdog = tightest_watchdog(period_ns / NS_PER_S)
    budget_ns = watchdog.stall_budget_ns()
    deadlines, missed = clock.tick, clock.missed_deadlines
    steal_ns = clock.host_steal_ns()
    return {
        "clock": "realtime",
        "verdict": verdict(deadlines, missed, int(lateness.samples_ns.max()), clock.longest_stall_ns,
                           period_ns, budget_ns),
        "deadlines": deadlines,
        "missed_deadlines": missed,
        "missed_pct": round(100.0 * missed / deadlines, 3),
        "lateness_us": {"p50": summary.p50_us, "p99": summary.p99_us, "p999": summary.p999_us,
                        "max": summary.max_us},
        "longest_stall_ms": clock.longest_stall_ns / NS_PER_MS,
        "host_steal_ms": None if steal_ns is None else steal_ns / NS_PER_MS,
        "limits": {
            "met_max_lateness_us": MET_MAX_LATENESS_PERIOD_FRACTION * period_ns / NS_PER_US,
            "violated_missed_pct": VIOLATED_MISSED_PCT,
            "violated_stall_ms": budget_ns / NS_PER_MS,
            "tightest_watchdog": watchdog.name,
        },
    }


def timing_summary(section: dict[str, object]) -> str:
    """The run summary line's part: ``timing met: 0 of 13277 deadlines missed, ...``."""
    if section["verdict"] == LOCKSTEP:
        return "timing lockstep"
    lateness, steal_ms = section["lateness_us"], section["host_steal_ms"]
    return (f"timing {section['verdict']}: {section['missed_deadlines']} of {section['deadlines']} deadlines "
            f"missed, lateness p99 {lateness['p99']:.0f} us, longest stall {section['longest_stall_ms']:.1f} ms"
            + (f", host steal {steal_ms:.0f} ms" if steal_ms else ""))


def stall_note(stall_ns: int, period_s: float) -> str:
    """`` after a 11.3 ms loop stall`` when ``stall_ns`` reaches the tightest watchdog's budget
    (a stall that can have tripped a node), else ``""``: the suffix of a fault raised now."""
    if stall_ns < tightest_watchdog(period_s).stall_budget_ns():
        return ""
    return f" after a {stall_ns / NS_PER_MS:.1f} ms loop stall"
