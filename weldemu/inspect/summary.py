"""Bus health of a log: SYNC timing, answers of the drives, counter continuity.

Conventions
- The SYNC period is the median SYNC inter-arrival time. A *gap* is an
  interval above ``GAP_FACTOR`` periods; ``round(interval / period) - 1``
  SYNC slots are counted missing in it.
- A drive *answers* SYNC j with the first ``DriveFeedback<n>`` after it in
  file order whose ``DF<n>_Counter`` equals ``SYNC_Counter`` of j, provided
  it arrives before the SYNC 128 counters later (half the 8-bit wrap, so
  one frame can never answer two SYNCs). The answer is *late* when it
  arrives after SYNC j + 1 (the next cycle has started); *lost* when there
  is none. The last ``TAIL_SYNCS`` SYNCs of the log may be unanswered
  because the capture stopped: they are counted as pending, not lost.
  SYNCs before a drive's first answer (the drive was still booting) are
  counted as ``before_first_answer``, not lost, unless the drive never
  answers at all.
- File order is the receive order (candump and python-can write frames as
  they arrive); emulated logs stamp a whole tick with one time, so order,
  not timestamps, decides "late". Latencies are reported from timestamps.
- A counter *jump* is an advance other than +1 modulo 256 between
  consecutive frames of one sender (a repeat counts as stale).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from canbus import ids
from weldemu.inspect.frames import LogData, Table

GAP_FACTOR = 1.5
ANSWER_WINDOW = 128
TAIL_SYNCS = 2
COUNTER_MODULO = 256
MAX_LISTED = 20

#: (message, counter signal) of every sender that increments a counter per frame.
COUNTERS = (("SYNC", "SYNC_Counter"), ("JointSetpoints", "SP_Counter"), ("ArcCommand", "ArcCmd_Alive"),
            ("WpsStatus", "Wps_Counter"),
            *((f"DriveFeedback{j}", f"DF{j}_Counter") for j in range(1, ids.JOINT_COUNT + 1)))


@dataclass(frozen=True)
class SyncGap:
    t_s: float            # time of the SYNC that ends the gap
    interval_s: float
    missing: int          # SYNC slots missing in the gap


@dataclass(frozen=True)
class CounterJumps:
    message: str
    stale: int            # repeated counter values
    jumps: int            # advances other than +1 (and not 0)
    examples: tuple[tuple[float, int, int], ...]   # (t_s, previous, value), first few


@dataclass(frozen=True)
class DriveAnswers:
    joint: int
    answered: int
    late: int
    lost: int
    pending_at_end: int
    before_first_answer: int
    latency_median_ms: float | None
    latency_max_ms: float | None
    lost_counters_first: tuple[tuple[float, int], ...]   # (t_s of the SYNC, counter), first few


@dataclass(frozen=True)
class BusSummary:
    frame_count: int
    duration_s: float
    counts: dict[str, int]
    rejected: dict[str, int]
    rejection_examples: tuple[str, ...]
    error_frames: int
    sync_count: int
    sync_period_s: float | None
    sync_intervals_s: NDArray[np.float64]
    sync_gaps: tuple[SyncGap, ...]
    sync_missing: int
    setpoints_unmatched: int       # SYNCs not preceded by JointSetpoints of the same counter
    drives: tuple[DriveAnswers, ...]
    counters: tuple[CounterJumps, ...]

    @property
    def lost_total(self) -> int:
        return sum(d.lost for d in self.drives)

    @property
    def late_total(self) -> int:
        return sum(d.late for d in self.drives)


def match_answers(sync: Table, answer: Table, counter: str) -> NDArray[np.int64]:
    """Row of ``answer`` answering each SYNC row (-1: none); see the module rules.

    Vectorised: rows are keyed ``counter * K + file index`` so one
    ``searchsorted`` finds, for every SYNC, the first later frame of the
    same counter.
    """
    n_sync = len(sync["t_s"])
    out = np.full(n_sync, -1, dtype=np.int64)
    if n_sync == 0 or len(answer["t_s"]) == 0:
        return out
    big = int(max(sync["index"].max(), answer["index"].max())) + 1
    # Temporaries are dropped or reused as soon as possible: on a long log each is n_sync int64s.
    keys = answer[counter].astype(np.int64) * big + answer["index"]
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    del keys
    sync_counter = sync["SYNC_Counter"].astype(np.int64)
    pos = np.searchsorted(sorted_keys, sync_counter * big + sync["index"], side="right")
    ok = pos < len(sorted_keys)
    np.minimum(pos, len(sorted_keys) - 1, out=pos)
    cand = np.where(ok, sorted_keys[pos], -1)
    del sorted_keys
    ok &= cand // big == sync_counter                     # the same counter
    window_end = np.full(n_sync, np.iinfo(np.int64).max)
    window_end[:-ANSWER_WINDOW] = sync["index"][ANSWER_WINDOW:]
    ok &= cand % big < window_end                          # before the SYNC ANSWER_WINDOW later
    out[ok] = order[pos[ok]]
    return out


def _drive_answers(sync: Table, df: Table, joint: int) -> DriveAnswers:
    row = match_answers(sync, df, f"DF{joint}_Counter")
    n = len(row)
    answered = row >= 0
    tail = np.zeros(n, dtype=bool)
    tail[max(n - TAIL_SYNCS, 0):] = True
    booting = np.zeros(n, dtype=bool)
    if answered.any():
        booting[:int(np.argmax(answered))] = True
    lost = ~answered & ~tail & ~booting
    next_sync = np.full(n, np.iinfo(np.int64).max)
    next_sync[:-1] = sync["index"][1:]
    answer_index = np.where(answered, df["index"][np.maximum(row, 0)] if len(df["index"]) else 0, 0)
    late = answered & (answer_index > next_sync)
    latency_ms = (df["t_s"][row[answered]] - sync["t_s"][answered]) * 1e3 if answered.any() else np.zeros(0)
    lost_idx = np.flatnonzero(lost)[:MAX_LISTED]
    return DriveAnswers(
        joint, int(answered.sum()), int(late.sum()), int(lost.sum()), int((~answered & tail).sum()),
        int(booting.sum()),
        float(np.median(latency_ms)) if latency_ms.size else None,
        float(latency_ms.max()) if latency_ms.size else None,
        tuple((float(sync["t_s"][i]), int(sync["SYNC_Counter"][i])) for i in lost_idx))


def counter_jumps(message: str, table: Table, counter: str) -> CounterJumps:
    """Stale repeats and jumps of one sender's 8-bit counter."""
    values = table.get(counter, np.zeros(0)).astype(np.int64)
    step = np.diff(values) % COUNTER_MODULO
    bad = np.flatnonzero(step != 1)
    examples = tuple((float(table["t_s"][i + 1]), int(values[i]), int(values[i + 1])) for i in bad[:MAX_LISTED])
    return CounterJumps(message, int((step == 0).sum()), int((step > 1).sum()), examples)


def _setpoints_unmatched(sync: Table, sp: Table) -> int:
    """SYNCs whose latest preceding JointSetpoints carries a different counter (or none)."""
    if len(sync["t_s"]) == 0:
        return 0
    if len(sp["t_s"]) == 0:
        return len(sync["t_s"])
    prev = np.searchsorted(sp["index"], sync["index"]) - 1
    have = prev >= 0
    same = np.zeros(len(prev), dtype=bool)
    same[have] = sp["SP_Counter"][prev[have]] == sync["SYNC_Counter"][have]
    return int((~same).sum())


def summarize(data: LogData) -> BusSummary:
    """The bus summary of a decoded log."""
    sync = data.table("SYNC")
    intervals = np.diff(sync["t_s"])
    period = float(np.median(intervals)) if intervals.size else None
    gaps: list[SyncGap] = []
    missing = 0
    if period:
        for i in np.flatnonzero(intervals > GAP_FACTOR * period):
            slots = int(round(intervals[i] / period)) - 1
            missing += slots
            gaps.append(SyncGap(float(sync["t_s"][i + 1]), float(intervals[i]), slots))
    drives = tuple(_drive_answers(sync, data.table(f"DriveFeedback{j}"), j)
                   for j in range(1, ids.JOINT_COUNT + 1)) if len(sync["t_s"]) else ()
    counters = tuple(counter_jumps(name, data.tables[name], sig) for name, sig in COUNTERS if name in data.tables)
    return BusSummary(
        data.frame_count, data.duration_s, dict(sorted(data.counts.items())), dict(data.rejected),
        tuple(data.rejection_examples), data.error_frames, len(sync["t_s"]), period, intervals,
        tuple(gaps), missing, _setpoints_unmatched(sync, data.table("JointSetpoints")), drives, counters)
