"""The timing verdict: limits worked out by hand from the cell's defaults, synthetic lateness series,
and one real-clock run with an injected 30 ms stall (only lower bounds of wall time are asserted)."""
import os
import time
from types import SimpleNamespace

import numpy as np
import pytest

from firmware_py.clock import LockstepClock, RealtimeClock, cpu_steal_ns
from firmware_py.stats import LatencyRecorder
from firmware_py.timing import (node_watchdogs, stall_note, tightest_watchdog, timing_section, timing_summary,
                                verdict)

P = 1_000_000           # 1 kHz, ns
BUDGET = 9_000_000      # the drives' 10 ms SYNC timeout on a frame sent every 1 ms period


def test_stall_budgets_at_1_khz_are_timeout_minus_frame_period():
    budgets = {w.name: w.stall_budget_ns() for w in node_watchdogs(0.001)}
    assert budgets == {
        "drive SYNC timeout": 9_000_000,                       # 10 ms, SYNC every 1 ms
        "drive setpoint timeout": 9_000_000,                   # 10 ms, JointSetpoints every 1 ms
        "power_source watchdog": 16_000_000,                   # 20 ms, ArcCommand every 4 ms
        "drive controller-heartbeat timeout": 150_000_000,     # 250 ms, controller heartbeat every 100 ms
        "controller WpsStatus timeout": 16_000_000,            # 20 ms, WpsStatus every 4 ms
        "controller node-heartbeat timeout": 250_000_000,      # 350 ms, node heartbeats every 100 ms
    }
    assert tightest_watchdog(0.001).name == "drive SYNC timeout"


@pytest.mark.parametrize("tick_hz, budget_ns", [(250, 6_000_000), (4000, 9_750_000)])
def test_the_drives_sync_timeout_is_the_tightest_at_the_tick_rate_limits(tick_hz, budget_ns):
    watchdog = tightest_watchdog(1 / tick_hz)
    assert (watchdog.name, watchdog.stall_budget_ns()) == ("drive SYNC timeout", budget_ns)


@pytest.mark.parametrize("deadlines, missed, max_lateness, stall, expected", [
    (1000, 0, 499_999, 499_999, "met"),          # below half a period late, nothing missed
    (1000, 0, 500_000, 500_000, "degraded"),     # half a period late
    (1000, 1, 10_000, 1_010_000, "degraded"),    # one deadline missed
    (1000, 100, 10_000, 1_010_000, "degraded"),  # 10.0 % missed: at the limit, not beyond
    (1000, 101, 10_000, 1_010_000, "violated"),  # 10.1 % missed
    (1000, 8, 10_000, BUDGET - 1, "degraded"),   # a stall 1 ns short of the drives' SYNC timeout
    (1000, 9, 10_000, BUDGET, "violated"),       # a stall reaching it
])
def test_verdict_boundaries(deadlines, missed, max_lateness, stall, expected):
    assert verdict(deadlines, missed, max_lateness, stall, P, BUDGET) == expected


def _realtime(tick, missed, longest_stall_ns, period_ns=P, steal_ns=None):
    """A clock's counters after a run (what ``timing_section`` reads)."""
    return SimpleNamespace(realtime=True, period_ns=period_ns, tick=tick, missed_deadlines=missed,
                           longest_stall_ns=longest_stall_ns, host_steal_ns=lambda: steal_ns)


def test_section_figures_of_a_synthetic_series_use_nearest_rank_percentiles():
    rng = np.random.default_rng(23)
    lateness_ns = rng.integers(0, 400_000, size=997)
    lateness_ns[500] = 7_400_000                        # one wake-up 7.4 ms late
    recorder = LatencyRecorder(1000)
    recorder.extend(lateness_ns)
    section = timing_section(recorder, _realtime(tick=997 + 12, missed=12, longest_stall_ns=7_400_000))
    expected_us = {name: np.percentile(lateness_ns, p, method="inverted_cdf") / 1000
                   for name, p in (("p50", 50), ("p99", 99), ("p999", 99.9))}
    expected_us["max"] = 7400.0
    assert section["lateness_us"] == pytest.approx(expected_us, abs=1e-9)
    assert (section["deadlines"], section["missed_deadlines"], section["missed_pct"]) == (1009, 12, 1.189)
    assert (section["longest_stall_ms"], section["host_steal_ms"]) == (7.4, None)
    assert section["verdict"] == "degraded"             # missed, but the stall is below 9 ms
    assert section["limits"] == {"met_max_lateness_us": 500.0, "violated_missed_pct": 10.0,
                                 "violated_stall_ms": 9.0, "tightest_watchdog": "drive SYNC timeout"}


def test_section_of_the_issues_run_is_violated_by_the_missed_share():
    recorder = LatencyRecorder(13_277)
    recorder.extend(np.full(13_277 - 9_594, 20_000))
    section = timing_section(recorder, _realtime(tick=13_277, missed=9_594, longest_stall_ns=8_000_000))
    assert (section["verdict"], section["missed_pct"]) == ("violated", 72.26)
    assert timing_summary(section) == ("timing violated: 9594 of 13277 deadlines missed, lateness p99 20 us, "
                                       "longest stall 8.0 ms")


def test_host_steal_is_reported_beside_the_verdict_not_in_it():
    recorder = LatencyRecorder(1000)
    recorder.extend(np.full(997, 20_000))
    section = timing_section(recorder, _realtime(tick=1000, missed=3, longest_stall_ns=2_500_000,
                                                 steal_ns=40_000_000))
    assert (section["verdict"], section["host_steal_ms"]) == ("degraded", 40.0)
    assert timing_summary(section).endswith("longest stall 2.5 ms, host steal 40 ms")


STAT = """cpu  7485 0 468 42788 499 0 18 8 0 0
cpu0 3700 0 230 21000 250 0 9 3 0 0
cpu1 3785 0 238 21788 249 0 9 5 0 0
intr 123 0 0
"""


def test_cpu_steal_sums_the_eighth_column_of_the_given_cpus_in_user_hz_ticks():
    ns_per_tick = 1_000_000_000 // os.sysconf("SC_CLK_TCK")
    assert cpu_steal_ns(STAT, {1}) == 5 * ns_per_tick
    assert cpu_steal_ns(STAT, {0, 1}) == 8 * ns_per_tick      # not the aggregate "cpu" line again
    assert cpu_steal_ns(STAT, {2}) is None
    assert cpu_steal_ns("cpu0 1 2 3 4\n", {0}) is None          # a kernel without the steal column


def test_steal_is_read_on_the_loop_cpus_after_the_affinity_is_undone(monkeypatch):
    # The timing section is written after the clock's settings are undone: the steal must still be
    # that of the CPU the loop ran on, not of every CPU the process may use again.
    import firmware_py.clock as clock_module
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        pytest.skip("needs two CPUs to tell the loop's from the process's")
    asked, steal_ns = [], iter([100, 350])

    def fake_cpu_steal_ns(_stat_text, cpus):
        asked.append(set(cpus))
        return next(steal_ns)

    monkeypatch.setattr(clock_module, "cpu_steal_ns", fake_cpu_steal_ns)
    clock = RealtimeClock(0.001, cpu=cpus[-1], gc_freeze=False, warn=lambda _message: None)
    with clock:
        assert os.sched_getaffinity(0) == {cpus[-1]}
    assert os.sched_getaffinity(0) == set(cpus)
    assert clock.host_steal_ns() == 250 and asked == [{cpus[-1]}, {cpus[-1]}]


def test_section_of_an_on_time_run_is_met():
    recorder = LatencyRecorder(100)
    recorder.extend(np.arange(0, 100_000, 1000))
    section = timing_section(recorder, _realtime(tick=100, missed=0, longest_stall_ns=99_000))
    assert section["verdict"] == "met"
    assert timing_summary(section).startswith("timing met: 0 of 100 deadlines missed")


def test_lockstep_section_is_only_the_verdict():
    clock = LockstepClock(0.001)
    clock.start()
    recorder = LatencyRecorder(10)
    for _ in range(10):
        recorder.add(clock.wait_next())
    section = timing_section(recorder, clock)
    assert section == {"clock": "lockstep", "verdict": "lockstep"}
    assert timing_summary(section) == "timing lockstep"


@pytest.mark.parametrize("stall_ns, note", [
    (BUDGET - 1, ""),
    (BUDGET, " after a 9.0 ms loop stall"),
    (11_300_000, " after a 11.3 ms loop stall"),
])
def test_stall_note_names_stalls_that_can_have_tripped_a_watchdog(stall_ns, note):
    assert stall_note(stall_ns, 0.001) == note


def test_real_clock_run_with_a_30_ms_stall_is_violated():
    clock = RealtimeClock(0.001, gc_freeze=False)
    recorder = LatencyRecorder(1000)
    clock.start()
    for tick in range(300):
        if tick == 150:
            time.sleep(0.03)      # the next deadline served is at least 30 periods after the one due
        recorder.add(clock.wait_next())
        if tick == 150:
            assert clock.recent_stall_ns() >= 30_000_000
    section = timing_section(recorder, clock)
    assert section["verdict"] == "violated"
    assert section["longest_stall_ms"] >= 30.0
    assert section["missed_deadlines"] >= 30
    assert section["deadlines"] == len(recorder) + section["missed_deadlines"]    # each served or missed
