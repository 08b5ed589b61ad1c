"""Clock logic with a scripted time source: no wall-clock timing is asserted."""
import errno
import gc
import os

import pytest

from firmware_py import clock as clock_mod
from firmware_py.clock import HandOffError, LockstepClock, RealtimeClock, RealtimeSettings, realtime_section

P = 1_000_000  # 1 ms in ns


class FakeTime:
    """monotonic_ns advances by `step_ns` per read; sleeping wakes `oversleep_ns` late."""

    def __init__(self, step_ns=10, oversleep_ns=0):
        self.t = 0
        self.step_ns = step_ns
        self.oversleep_ns = oversleep_ns
        self.sleeps = []

    def monotonic_ns(self):
        self.t += self.step_ns
        return self.t

    def sleep_until(self, target_ns):
        self.sleeps.append(target_ns)
        self.t = max(self.t, target_ns + self.oversleep_ns)

    def work(self, duration_ns):
        self.t += duration_ns


@pytest.fixture
def fake(monkeypatch):
    def make(**kw):
        ft = FakeTime(**kw)
        monkeypatch.setattr(clock_mod.time, "monotonic_ns", ft.monotonic_ns)
        return ft
    return make


def make_clock(ft, spin_us):
    c = RealtimeClock(period_s=P / 1e9, spin_us=spin_us, gc_freeze=False)
    c._sleeper.sleep_until = ft.sleep_until
    c.start()
    return c


def test_deadlines_are_absolute_t0_plus_k_periods(fake):
    ft = fake(step_ns=10, oversleep_ns=0)
    c = make_clock(ft, spin_us=0)
    t0 = c.t0_ns
    for k in range(1, 6):
        ft.work(123_456)  # work of any length below one period does not shift the schedule
        c.wait_next()
        assert ft.sleeps[-1] == t0 + k * P
    assert c.tick == 5 and c.overruns == 0


def test_spin_margin_sleeps_short_then_spins_to_the_deadline(fake):
    ft = fake(step_ns=10, oversleep_ns=80_000)  # the kernel wakes us 80 µs late
    c = make_clock(ft, spin_us=200)
    lateness = c.wait_next()
    assert ft.sleeps == [c.t0_ns + P - 200_000]
    # woke 120 µs before the deadline, spun: late by less than one clock read
    assert 0 <= lateness <= ft.step_ns


def test_sleep_only_shows_the_oversleep_as_lateness(fake):
    ft = fake(step_ns=10, oversleep_ns=80_000)
    c = make_clock(ft, spin_us=0)
    lateness = c.wait_next()
    assert 80_000 <= lateness <= 80_000 + 2 * ft.step_ns


def test_overrun_skips_to_next_future_deadline_and_counts_missed(fake):
    ft = fake(step_ns=10)
    c = make_clock(ft, spin_us=0)
    t0 = c.t0_ns
    ft.work(2_500_000)  # work ends 1.5 periods past deadline 1: deadlines 1 and 2 are missed
    c.wait_next()
    assert (c.overruns, c.missed_deadlines, c.tick) == (1, 2, 3)
    assert ft.sleeps[-1] == t0 + 3 * P
    ft.work(100_000)  # a normal tick afterwards
    c.wait_next()
    assert (c.overruns, c.missed_deadlines, c.tick) == (1, 2, 4)


def test_work_ending_exactly_on_the_deadline_is_an_overrun(fake):
    ft = fake(step_ns=0)
    c = make_clock(ft, spin_us=0)
    ft.t = c.t0_ns + P
    c.wait_next()
    assert (c.overruns, c.missed_deadlines, c.tick) == (1, 1, 2)


def test_compute_time_is_wake_to_next_call(fake):
    ft = fake(step_ns=0)
    c = make_clock(ft, spin_us=0)
    c.wait_next()
    ft.work(300_000)
    c.wait_next()
    assert c.last_compute_ns == 300_000


def test_stall_counts_the_skipped_periods_from_the_deadline_that_was_due(fake):
    ft = fake(step_ns=0)
    c = make_clock(ft, spin_us=0)
    c.wait_next()                 # on time at P: stall 0
    assert (c.longest_stall_ns, c.recent_stall_ns()) == (0, 0)
    ft.work(11_300_000)           # tick 1's work ends at 12.3 ms: deadlines 2..12 are skipped
    lateness = c.wait_next()
    # woke at 13 ms on deadline 13: 0 late for it, 11 ms late for deadline 2, the one due
    assert (lateness, c.missed_deadlines, c.tick) == (0, 11, 13)
    assert (c.longest_stall_ns, c.recent_stall_ns()) == (11_000_000, 11_000_000)


def test_recent_stall_leaves_the_window_after_100_ms(fake):
    ft = fake(step_ns=0)
    c = make_clock(ft, spin_us=0)
    c.wait_next()
    ft.work(11_300_000)
    c.wait_next()                 # the 11 ms stall wakes at 13 ms
    for _ in range(99):
        c.wait_next()             # last wake-up at 112 ms: 13 ms is inside (12, 112]
    assert c.recent_stall_ns() == 11_000_000
    c.wait_next()                 # at 113 ms the window is (13, 113]
    assert c.recent_stall_ns() == 0
    assert c.longest_stall_ns == 11_000_000


def test_oversleep_is_a_stall_without_skipped_deadline_and_the_window_keeps_the_longest(fake):
    ft = fake(step_ns=0)
    c = make_clock(ft, spin_us=0)
    ft.oversleep_ns = 2_500_000
    assert c.wait_next() == 2_500_000      # deadline 1 (1 ms) served at 3.5 ms
    ft.oversleep_ns = 0
    c.wait_next()                          # due at 2 ms, ready at 3.5 ms: served at 4 ms, a 2 ms stall
    assert (c.missed_deadlines, c.tick) == (2, 4)
    assert (c.longest_stall_ns, c.recent_stall_ns()) == (2_500_000, 2_500_000)


def test_stalls_below_one_period_count_in_the_longest_only(fake):
    ft = fake(step_ns=0)
    c = make_clock(ft, spin_us=0)
    ft.oversleep_ns = 999_999
    c.wait_next()
    assert (c.longest_stall_ns, c.recent_stall_ns()) == (999_999, 0)


def test_start_resets_the_stall_figures(fake):
    ft = fake(step_ns=0)
    c = make_clock(ft, spin_us=0)
    ft.work(5_000_000)            # due at 1 ms, served at 6 ms
    c.wait_next()
    assert c.longest_stall_ns == 5_000_000
    c.start()
    assert (c.longest_stall_ns, c.recent_stall_ns()) == (0, 0)


def test_lockstep_advances_exactly_one_period_per_tick():
    c = LockstepClock(period_s=0.004, t0_ns=7)
    c.start()
    lateness = [c.wait_next() for _ in range(250)]
    assert lateness == [0] * 250
    assert c.now_ns() == 7 + 250 * 4_000_000
    assert (c.tick, c.overruns, c.missed_deadlines) == (250, 0, 0)
    assert (c.longest_stall_ns, c.recent_stall_ns(), c.realtime) == (0, 0, False)


def test_the_hand_off_gets_each_tick_at_its_time_before_the_clock_moves_on():
    seen = []
    c = LockstepClock(period_s=0.004, t0_ns=1_000_000, hand_off=lambda now_s: seen.append((now_s, c.tick)))
    c.start()
    for _ in range(3):
        c.wait_next()
    assert seen == [(pytest.approx(t_s, rel=1e-12), k) for k, t_s in enumerate((0.001, 0.005, 0.009))]


def test_a_failing_hand_off_is_raised_after_the_clock_moved_on():
    def failing(now_s):
        raise ZeroDivisionError("node")
    c = LockstepClock(period_s=0.001, hand_off=failing)
    c.start()
    with pytest.raises(HandOffError) as info:
        c.wait_next()
    assert isinstance(info.value.__cause__, ZeroDivisionError) and c.tick == 1


def test_bad_period_and_spin_rejected():
    with pytest.raises(ValueError):
        RealtimeClock(period_s=0)
    with pytest.raises(ValueError):
        RealtimeClock(period_s=0.001, spin_us=-1)
    with pytest.raises(ValueError):
        LockstepClock(period_s=-0.001)


def test_gc_freeze_section_disables_and_restores_gc():
    assert gc.isenabled()
    with realtime_section(RealtimeSettings(gc_freeze=True)) as applied:
        assert not gc.isenabled()
        assert gc.get_freeze_count() > 0
        assert applied == ["gc frozen"]
    assert gc.isenabled()
    assert gc.get_freeze_count() == 0


def test_affinity_is_applied_and_restored():
    before = os.sched_getaffinity(0)
    cpu = min(before)
    with realtime_section(RealtimeSettings(cpu=cpu, gc_freeze=False)) as applied:
        assert os.sched_getaffinity(0) == {cpu}
        assert applied == [f"cpu {cpu}"]
    assert os.sched_getaffinity(0) == before


def test_refused_fifo_gives_one_warning_line_and_is_skipped(monkeypatch):
    def refuse(*a):
        raise PermissionError(errno.EPERM, "Operation not permitted")
    monkeypatch.setattr(clock_mod.os, "sched_setscheduler", refuse)
    warnings = []
    with realtime_section(RealtimeSettings(priority=90, gc_freeze=False), warnings.append) as applied:
        assert applied == []
    assert len(warnings) == 1 and "SCHED_FIFO" in warnings[0] and "\n" not in warnings[0]


def test_fifo_priority_out_of_range_is_an_error():
    with pytest.raises(ValueError):
        with realtime_section(RealtimeSettings(priority=1000, gc_freeze=False)):
            pass


def test_refused_mlockall_gives_one_warning_line(monkeypatch):
    class FakeLibc:
        def mlockall(self, flags):
            assert flags == 3  # MCL_CURRENT | MCL_FUTURE
            return -1
    monkeypatch.setattr(clock_mod, "_LIBC", FakeLibc())
    monkeypatch.setattr(clock_mod.ctypes, "get_errno", lambda: errno.ENOMEM)
    warnings = []
    with realtime_section(RealtimeSettings(lock_memory=True, gc_freeze=False), warnings.append) as applied:
        assert applied == []
    assert len(warnings) == 1 and "mlockall" in warnings[0] and "RLIMIT_MEMLOCK" in warnings[0]


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs root or CAP_SYS_NICE")
def test_fifo_is_applied_and_restored_as_root():
    policy = os.sched_getscheduler(0)
    with realtime_section(RealtimeSettings(priority=10, gc_freeze=False)) as applied:
        assert os.sched_getscheduler(0) == os.SCHED_FIFO
        assert os.sched_getparam(0).sched_priority == 10
        assert applied == ["SCHED_FIFO 10"]
    assert os.sched_getscheduler(0) == policy


def test_realtime_clock_context_applies_settings_and_starts():
    with RealtimeClock(period_s=0.001, gc_freeze=True) as c:
        assert c.applied == ["gc frozen"] and not gc.isenabled()
        assert c.tick == 0 and c.t0_ns > 0
        assert c.wait_next() >= 0 and c.tick >= 1  # the spin ends at or after the deadline
    assert gc.isenabled()
