"""Tick clocks for the fixed-step loop: a real-time one and an emulated one.

Both clocks share one interface (:class:`TickClock`): ``start()`` fixes the
origin t0, ``wait_next()`` returns when deadline k = t0 + k·P is reached and
reports how late it woke up, and the counters say how many ticks overran.

Conventions
- Times are integer nanoseconds of CLOCK_MONOTONIC (``time.monotonic_ns``);
  ``period_ns`` is the tick period P. Tick k's deadline is t0 + k·P, always
  computed from t0 and k, never by adding a relative sleep to "now", so the
  schedule cannot drift.
- Lateness = wake-up time − deadline, in ns (>= 0 for the real-time clock,
  exactly 0 for the lockstep clock).
- Compute time = time from the last wake-up to the next ``wait_next()`` call,
  in real ns (also for the lockstep clock: it measures the work, not the
  emulated time).
- Overrun policy (skip-and-count): a tick whose work ends at or past the next
  deadline is an overrun. The clock then skips to the first deadline still in
  the future, counts every skipped deadline in ``missed_deadlines`` and the
  tick in ``overruns``; ``tick`` (the deadline index) jumps accordingly, so a
  caller that derives emulated time from ``tick`` stays on the wall-clock
  schedule. The loop never runs late ticks back to back to "catch up".
- Stall = wake-up time − the deadline that was due (the one after the
  previous tick's), in ns: the lateness counted from the first deadline a
  tick missed, so skipped periods count in full. It equals the lateness when
  no deadline was skipped. ``longest_stall_ns`` is the run's maximum;
  ``recent_stall_ns()`` the longest of the last ``STALL_WINDOW_S``, which is
  what a fault raised now can blame (docs/timing.md).

- Hand-off: ``hand_off(now_s)``, when set, is called by ``wait_next()`` at
  the end of each tick, with the tick's time (``now_ns() * 1e-9``), before
  the clock moves on: whoever emulates the rest of the bus in this process
  (the in-process nodes of ``weldemu run``, stepped by their runner) takes
  the tick's frames there and answers them, so the loop itself sees only a
  bus and a clock. If it raises, the clock still moves on to the next tick
  and ``wait_next()`` then raises :class:`HandOffError` from it.

The real-time process settings (SCHED_FIFO, CPU affinity, gc freeze and
mlockall) are applied by :func:`realtime_section`, a context manager that
restores what it changed; each setting the OS refuses produces one warning
line and the loop runs without it.
"""
from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import os
import sys
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Protocol

NS_PER_S = 1_000_000_000
DEFAULT_SPIN_US = 200  # above the ~50-90 µs oversleep of a stock kernel's nanosleep
# A node watchdog a stall trips is seen by the controller within a few ticks (the node trips at
# its next poll, its status is read the tick after): 100 ms covers that at any tick rate.
STALL_WINDOW_S = 0.1

_CLOCK_MONOTONIC = 1  # linux/time.h; the clock time.monotonic_ns reads
_TIMER_ABSTIME = 1
_MCL_CURRENT = 1  # sys/mman.h
_MCL_FUTURE = 2

WarnFn = Callable[[str], None]


def cpu_steal_ns(stat_text: str, cpus: set[int]) -> int | None:
    """The steal time of ``cpus`` in ``stat_text`` (the text of Linux's /proc/stat), ns.

    Steal is the time a hypervisor ran something else while the guest's CPU
    had work (the eighth value of a ``cpuN`` line, in USER_HZ ticks, so a
    resolution of 10 ms at the usual 100 Hz). None when no line of ``cpus``
    carries it (not Linux, an old kernel, a CPU not listed).
    """
    ns_per_tick = NS_PER_S // os.sysconf("SC_CLK_TCK")
    total, found = 0, False
    for line in stat_text.splitlines():
        name, *values = line.split()
        if name.startswith("cpu") and name[3:].isdigit() and int(name[3:]) in cpus and len(values) >= 8:
            total += int(values[7])
            found = True
    return total * ns_per_tick if found else None


def allowed_cpus() -> set[int] | None:
    """The CPUs this process may run on (None: not knowable here)."""
    try:
        return os.sched_getaffinity(0)
    except AttributeError:     # no sched_getaffinity (not Linux)
        return None


def host_steal_ns(cpus: set[int] | None) -> int | None:
    """The steal time so far of ``cpus`` (:func:`cpu_steal_ns`), or None (no /proc/stat, no CPUs)."""
    if cpus is None:
        return None
    try:
        return cpu_steal_ns(Path("/proc/stat").read_text(), cpus)
    except OSError:
        return None


def warn_stderr(message: str) -> None:
    """Print one warning line on stderr (the default for refused settings)."""
    print(f"weldemu: warning: {message}", file=sys.stderr)


class HandOffError(Exception):
    """The clock's ``hand_off`` raised (the exception is the ``__cause__``); the clock has moved on."""


class TickClock(Protocol):
    """The interface the controller loop uses; both clocks implement it."""

    realtime: bool
    hand_off: Callable[[float], object] | None
    period_ns: int
    tick: int
    overruns: int
    missed_deadlines: int
    last_compute_ns: int
    longest_stall_ns: int

    def start(self) -> None: ...

    def wait_next(self) -> int: ...

    def now_ns(self) -> int: ...

    def recent_stall_ns(self) -> int: ...


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _load_libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        return ctypes.CDLL(name, use_errno=True)
    except OSError:
        return None


_LIBC = _load_libc()


class _AbsoluteSleeper:
    """Sleeps until an absolute CLOCK_MONOTONIC time.

    Uses libc ``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`` through
    ctypes (which releases the GIL) with a preallocated timespec; falls back
    to ``time.sleep`` of the remaining time where libc lacks it.
    """

    def __init__(self) -> None:
        self._ts = _Timespec()
        self._ts_ref = ctypes.byref(self._ts)
        fn = getattr(_LIBC, "clock_nanosleep", None) if _LIBC is not None else None
        if fn is not None:
            fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p]
            fn.restype = ctypes.c_int
        self._fn = fn

    def sleep_until(self, target_ns: int) -> None:
        if self._fn is not None:
            self._ts.tv_sec, self._ts.tv_nsec = divmod(target_ns, NS_PER_S)
            self._fn(_CLOCK_MONOTONIC, _TIMER_ABSTIME, self._ts_ref, None)
            return
        remaining_ns = target_ns - time.monotonic_ns()
        if remaining_ns > 0:
            time.sleep(remaining_ns / NS_PER_S)


def _period_ns(period_s: float) -> int:
    period_ns = round(period_s * NS_PER_S)
    if period_ns <= 0:
        raise ValueError(f"period_s: must be > 0, got {period_s}")
    return period_ns


class _SectionClock:
    """What both clocks share: the counters, the recent stalls, and entering as a context manager.

    Entering applies ``self.settings`` with :func:`realtime_section` (undone
    on exit) and starts the clock.
    """

    settings: "RealtimeSettings"

    def __init__(self, period_s: float, warn: WarnFn, hand_off: Callable[[float], object] | None) -> None:
        self.period_ns = _period_ns(period_s)
        self.hand_off = hand_off
        self._warn = warn
        self._section: contextlib.ExitStack | None = None
        self.applied: list[str] = []
        self.tick = 0
        self.overruns = 0
        self.missed_deadlines = 0
        self.last_compute_ns = 0
        self.longest_stall_ns = 0
        self._wake_ns = 0
        self._stall_window_ns = round(STALL_WINDOW_S * NS_PER_S)
        # (wake-up ns, stall ns) of the stalls of at least one period within the window.
        self._stalls: deque[tuple[int, int]] = deque()

    def start(self) -> None:
        raise NotImplementedError

    def now_ns(self) -> int:
        raise NotImplementedError

    def wait_next(self) -> int:
        """Hand the tick off (``hand_off``), then move on to the next tick; return the wake-up lateness in ns.

        Raises :class:`HandOffError` after moving on when the hand-off raised."""
        failure = None
        if self.hand_off is not None:
            try:
                self.hand_off(self.now_ns() * 1e-9)
            except Exception as exc:          # noqa: BLE001 - the clock moves on; the caller names it
                failure = exc
        lateness_ns = self._next()
        if failure is not None:
            raise HandOffError(str(failure)) from failure
        return lateness_ns

    def _next(self) -> int:
        raise NotImplementedError

    def recent_stall_ns(self) -> int:
        """The longest stall of at least one period among the wake-ups of the last
        ``STALL_WINDOW_S`` up to the last one (0: none)."""
        since = self._wake_ns - self._stall_window_ns
        return max((stall for wake, stall in self._stalls if wake > since), default=0)

    def _note_stall(self, wake_ns: int, stall_ns: int) -> None:
        """Keep a stall of at least one period, dropping those that left the window."""
        stalls = self._stalls
        since = wake_ns - self._stall_window_ns
        while stalls and stalls[0][0] <= since:
            stalls.popleft()
        stalls.append((wake_ns, stall_ns))

    def __enter__(self):
        self._section = contextlib.ExitStack()
        self.applied = self._section.enter_context(realtime_section(self.settings, self._warn))
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        assert self._section is not None
        self._section.close()
        self._section = None


class RealtimeClock(_SectionClock):
    """Wall-clock ticks at absolute deadlines t0 + k·P with a sleep-then-spin wait.

    ``wait_next()`` sleeps until ``deadline − spin_us`` and busy-waits the
    rest, which removes the kernel's wake-up latency from the lateness at the
    price of up to ``spin_us`` of CPU per tick (``spin_us=0``: sleep only).
    Use it as a context manager to apply the process settings given here
    (see :func:`realtime_section`) and start it in one go.
    """

    realtime = True

    def __init__(
        self,
        period_s: float,
        spin_us: float = DEFAULT_SPIN_US,
        priority: int | None = None,
        cpu: int | None = None,
        lock_memory: bool = False,
        gc_freeze: bool = True,
        warn: WarnFn = warn_stderr,
        hand_off: Callable[[float], object] | None = None,
    ) -> None:
        if spin_us < 0:
            raise ValueError(f"spin_us: must be >= 0, got {spin_us}")
        super().__init__(period_s, warn, hand_off)
        self.spin_ns = round(spin_us * 1000)
        self.settings = RealtimeSettings(priority=priority, cpu=cpu, lock_memory=lock_memory, gc_freeze=gc_freeze)
        self._sleeper = _AbsoluteSleeper()
        self.t0_ns = 0
        self._steal_cpus: set[int] | None = None
        self._steal_at_start_ns: int | None = None

    def start(self) -> None:
        """Set t0 to now: tick 0 is now, the first ``wait_next()`` targets t0 + P."""
        # The loop's CPUs, read again at the end: by then the settings (affinity) may be undone.
        self._steal_cpus = allowed_cpus()
        self._steal_at_start_ns = host_steal_ns(self._steal_cpus)
        self.t0_ns = time.monotonic_ns()
        self._wake_ns = self.t0_ns
        self.tick = 0
        self.overruns = 0
        self.missed_deadlines = 0
        self.last_compute_ns = 0
        self.longest_stall_ns = 0
        self._stalls.clear()

    def now_ns(self) -> int:
        """Current CLOCK_MONOTONIC time in ns."""
        return time.monotonic_ns()

    def host_steal_ns(self) -> int | None:
        """The hypervisor's steal time on this process's CPUs since ``start()`` (None: unknown).

        On a virtual machine the host can stop a CPU for milliseconds while the
        guest's loop has work, whatever its scheduling priority: this is the
        share of the lateness no setting inside the guest can remove."""
        now = host_steal_ns(self._steal_cpus)
        if now is None or self._steal_at_start_ns is None:
            return None
        return now - self._steal_at_start_ns

    def _next(self) -> int:
        """Wait for the next deadline; return the wake-up lateness in ns.

        If the work has already reached the next deadline, the tick is an
        overrun: the clock skips to the first future deadline (see the module
        docstring) and waits for that one. Updates the stall figures.
        """
        now = time.monotonic_ns()
        self.last_compute_ns = now - self._wake_ns
        period = self.period_ns
        k = self.tick + 1
        due = deadline = self.t0_ns + k * period
        if now >= deadline:
            skipped = (now - deadline) // period + 1
            self.overruns += 1
            self.missed_deadlines += skipped
            k += skipped
            deadline += skipped * period
        if self.spin_ns < period:
            self._sleeper.sleep_until(deadline - self.spin_ns)
        now = time.monotonic_ns()
        while now < deadline:
            now = time.monotonic_ns()
        stall = now - due
        if stall > self.longest_stall_ns:
            self.longest_stall_ns = stall
        if stall >= period:
            self._note_stall(now, stall)
        self.tick = k
        self._wake_ns = now
        return now - deadline


class LockstepClock(_SectionClock):
    """Emulated ticks: time advances by exactly one period per ``wait_next()``.

    No sleeping; lateness is always 0 and there are no overruns (the work
    takes no emulated time). ``now_ns()`` is the emulated time t0 + tick·P.
    ``last_compute_ns`` still measures the real time of the work between
    calls, for the compute-time statistics. With ``gc_freeze`` entering it
    freezes and disables the collector, as the real-time clock does.
    Stalls are always 0.
    """

    realtime = False

    def __init__(self, period_s: float, t0_ns: int = 0, gc_freeze: bool = False,
                 warn: WarnFn = warn_stderr, hand_off: Callable[[float], object] | None = None) -> None:
        super().__init__(period_s, warn, hand_off)
        self.t0_ns = t0_ns
        self.settings = RealtimeSettings(gc_freeze=gc_freeze)

    def start(self) -> None:
        """Reset to tick 0 at the emulated time t0."""
        self.tick = 0
        self.last_compute_ns = 0
        self._wake_ns = time.monotonic_ns()

    def now_ns(self) -> int:
        """Emulated time t0 + tick·P in ns."""
        return self.t0_ns + self.tick * self.period_ns

    def _next(self) -> int:
        """Advance one period; return the lateness (always 0)."""
        now = time.monotonic_ns()
        self.last_compute_ns = now - self._wake_ns
        self._wake_ns = now
        self.tick += 1
        return 0


@dataclass(frozen=True)
class RealtimeSettings:
    """Process settings for a real-time loop.

    ``priority``: SCHED_FIFO priority 1..99 (None: leave the scheduler);
    ``cpu``: pin the process to this CPU (None: leave the affinity);
    ``lock_memory``: mlockall(MCL_CURRENT | MCL_FUTURE);
    ``gc_freeze``: collect, ``gc.freeze()`` and disable the collector.
    """

    priority: int | None = None
    cpu: int | None = None
    lock_memory: bool = False
    gc_freeze: bool = True


@contextlib.contextmanager
def realtime_section(settings: RealtimeSettings, warn: WarnFn = warn_stderr) -> Iterator[list[str]]:
    """Apply ``settings`` for the duration of the block, then restore them.

    Yields the list of settings actually applied (e.g. ``["SCHED_FIFO 90",
    "cpu 1", "gc frozen", "mlockall"]``). A setting the OS refuses (no
    privilege, no such CPU, RLIMIT_MEMLOCK) is reported through ``warn`` as
    one line and skipped.
    """
    applied: list[str] = []
    with contextlib.ExitStack() as undo:
        if settings.priority is not None:
            _apply_fifo(settings.priority, applied, undo, warn)
        if settings.cpu is not None:
            _apply_affinity(settings.cpu, applied, undo, warn)
        if settings.lock_memory:
            _apply_mlockall(applied, undo, warn)
        if settings.gc_freeze:
            _apply_gc_freeze(applied, undo)
        yield applied


def _apply_fifo(priority: int, applied: list[str], undo: contextlib.ExitStack, warn: WarnFn) -> None:
    lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
    if not lo <= priority <= hi:
        raise ValueError(f"priority: must be in [{lo}, {hi}], got {priority}")
    old_policy, old_param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        warn(f"SCHED_FIFO priority {priority} not permitted ({exc.strerror}); running with the normal scheduler")
        return
    undo.callback(os.sched_setscheduler, 0, old_policy, old_param)
    applied.append(f"SCHED_FIFO {priority}")


def _apply_affinity(cpu: int, applied: list[str], undo: contextlib.ExitStack, warn: WarnFn) -> None:
    old = os.sched_getaffinity(0)
    try:
        os.sched_setaffinity(0, {cpu})
    except OSError as exc:
        warn(f"cannot pin to CPU {cpu} ({exc.strerror}); allowed CPUs are {sorted(old)}")
        return
    undo.callback(os.sched_setaffinity, 0, old)
    applied.append(f"cpu {cpu}")


def _apply_mlockall(applied: list[str], undo: contextlib.ExitStack, warn: WarnFn) -> None:
    fn = getattr(_LIBC, "mlockall", None) if _LIBC is not None else None
    if fn is None:
        warn("mlockall not available on this OS; memory not locked")
        return
    if fn(_MCL_CURRENT | _MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        warn(f"mlockall not permitted ({os.strerror(err)}; raise RLIMIT_MEMLOCK or run as root); memory not locked")
        return
    undo.callback(_LIBC.munlockall)
    applied.append("mlockall")


def _apply_gc_freeze(applied: list[str], undo: contextlib.ExitStack) -> None:
    was_enabled = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()

    def restore() -> None:
        gc.unfreeze()
        if was_enabled:
            gc.enable()

    undo.callback(restore)
    applied.append("gc frozen")
