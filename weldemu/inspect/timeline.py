"""Arc timeline, stitches and passes found in a log.

Rules (docs/inspect.md):
- *Events*: every change of ``ArcCmd_Mode`` and every change of
  (``Wps_State``, ``Wps_Fault``, ``Wps_ArcEstablished``), with the time of
  the first frame that shows it (the first frame of each is an event too).
- *Arc run*: a maximal run of ArcCommand frames with mode ARC_ON or CRATER
  (the arc commanded on) during which the power source reports
  ``Wps_ArcEstablished`` = 1. Its *weld interval* (travel at weld speed) is
  from the first arc-established report to the first of: CRATER commanded,
  the command leaving ARC_ON/CRATER, the arc reported out. A run without an
  established arc is a failed ignition attempt. Its end, in file order (the
  emulated logs stamp a tick's frames with one time): *commanded off* when
  CRATER was commanded before the arc went out; *arc lost* when the arc went
  out while ARC_ON was still commanded and the source reports no fault other
  than ARC_LOST; *fault* when the command left ARC_ON for OFF before the arc
  went out (the controller aborted) or the source reports another fault;
  *log end* when the arc still burns at the end of the capture.
- *Stitch*: an arc run and the runs that restart it: a run ending *arc
  lost* followed by another run is an arc-loss restart of the same stitch
  (the controller backs up by the overlap and re-ignites). The stitch ends
  as its last run; ``restarts`` counts the runs after the first. The run
  report counts the same stitches (those that reach their crater) and
  restarts.
- *Pass*: consecutive stitches belong to one pass unless, between them, the
  TCP leaves the straight chord from the end of one to the start of the
  next by more than ``PASS_BREAK_MM`` (the depart lift, a joint-space move
  to another bead), or, without a path, the arc is off longer than
  ``PASS_GAP_S``. Moves along the seam (stitch gaps, back-step, an arc-loss
  restart) stay on the chord.
"""
from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from canbus.nodes.wps import ArcMode, WpsFault, WpsState
from weldemu.inspect.frames import LogData

PASS_BREAK_MM = 5.0
PASS_GAP_S = 10.0


class StitchEnd(enum.Enum):
    """How a stitch's arc ended."""

    COMMANDED = "commanded off"       # CRATER commanded, then arc out
    ARC_LOST = "arc lost"             # arc out while ARC_ON was still commanded
    FAULT = "fault"                   # OFF commanded without a crater, or a power source fault
    LOG_END = "log end"               # still burning when the capture stopped


def _enum_name(cls: type[enum.IntEnum], value: int) -> str:
    try:
        return cls(value).name
    except ValueError:
        return f"?{value}"


@dataclass(frozen=True)
class ArcEvent:
    t_s: float
    source: str        # "ArcCommand" or "WpsStatus"
    text: str          # "ARC_ON", "WELD arc=1", "FAULT (ARC_LOST) arc=0"


@dataclass(frozen=True)
class ArcRun:
    """One arc-on run of ArcCommand frames with an established arc (module rules)."""

    command_on_s: float         # first ARC_ON/CRATER frame of the run
    arc_established_s: float
    crater_s: float | None
    command_off_s: float | None  # first frame after the run (None: log ended)
    arc_out_s: float | None
    end: StitchEnd
    weld_end_s: float           # end of the weld interval (see module rules)

    @property
    def weld_duration_s(self) -> float:
        return self.weld_end_s - self.arc_established_s


@dataclass(frozen=True)
class Stitch:
    """A weld stitch: its first arc run and the arc-loss restarts after it."""

    number: int                 # 1-based in the log
    runs: tuple[ArcRun, ...]

    @property
    def restarts(self) -> int:
        return len(self.runs) - 1

    @property
    def command_on_s(self) -> float:
        return self.runs[0].command_on_s

    @property
    def arc_established_s(self) -> float:
        return self.runs[0].arc_established_s

    @property
    def crater_s(self) -> float | None:
        return self.runs[-1].crater_s

    @property
    def command_off_s(self) -> float | None:
        return self.runs[-1].command_off_s

    @property
    def arc_out_s(self) -> float | None:
        return self.runs[-1].arc_out_s

    @property
    def end(self) -> StitchEnd:
        return self.runs[-1].end

    @property
    def weld_end_s(self) -> float:
        return self.runs[-1].weld_end_s

    @property
    def weld_duration_s(self) -> float:
        return sum(r.weld_duration_s for r in self.runs)


@dataclass(frozen=True)
class Pass:
    number: int
    stitches: tuple[Stitch, ...]

    @property
    def start_s(self) -> float:
        return self.stitches[0].arc_established_s

    @property
    def end_s(self) -> float:
        return self.stitches[-1].weld_end_s


@dataclass(frozen=True)
class ArcTimeline:
    events: tuple[ArcEvent, ...]
    stitches: tuple[Stitch, ...]
    failed_ignitions: tuple[float, ...]    # command-on times of runs without an arc
    arc_on_s: float                        # total time with the arc established


def _change_rows(values: np.ndarray) -> np.ndarray:
    """Rows where a (rows, k) value differs from the previous row (row 0 included)."""
    if len(values) == 0:
        return np.zeros(0, dtype=np.int64)
    changed = np.any(values[1:] != values[:-1], axis=1)
    return np.concatenate([[0], np.flatnonzero(changed) + 1])


def _events(data: LogData) -> list[ArcEvent]:
    events = []
    arc = data.table("ArcCommand")
    if len(arc["t_s"]):
        mode = arc["ArcCmd_Mode"].astype(int)
        for i in _change_rows(mode[:, None]):
            events.append(ArcEvent(float(arc["t_s"][i]), "ArcCommand", _enum_name(ArcMode, mode[i])))
    wps = data.table("WpsStatus")
    if len(wps["t_s"]):
        cols = np.stack([wps["Wps_State"], wps["Wps_Fault"], wps["Wps_ArcEstablished"]], axis=1).astype(int)
        for i in _change_rows(cols):
            state, fault, est = cols[i]
            text = _enum_name(WpsState, state)
            if fault:
                text += f" ({_enum_name(WpsFault, fault)})"
            events.append(ArcEvent(float(wps["t_s"][i]), "WpsStatus", f"{text} arc={est}"))
    events.sort(key=lambda e: e.t_s)
    return events


def _runs(on: np.ndarray) -> list[tuple[int, int]]:
    """(first row, row after the last) of every run of True."""
    edges = np.diff(np.concatenate([[0], on.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()))


def _first_row(mask: np.ndarray) -> int | None:
    hit = np.flatnonzero(mask)
    return int(hit[0]) if hit.size else None


def _run_end(crater_index: float, off_index: float, out_index: float, fault_at_out: int) -> StitchEnd:
    """How a run ended, from file positions of its first CRATER, the frame ending it, and arc out."""
    if out_index == np.inf:
        return StitchEnd.LOG_END
    if crater_index < out_index:
        return StitchEnd.COMMANDED
    if out_index < off_index and fault_at_out in (WpsFault.NONE, WpsFault.ARC_LOST):
        return StitchEnd.ARC_LOST
    return StitchEnd.FAULT


def _arc_runs(data: LogData) -> tuple[list[ArcRun], list[float]]:
    """Arc runs and the command-on times of failed ignition attempts (module rules)."""
    arc, wps = data.table("ArcCommand"), data.table("WpsStatus")
    runs: list[ArcRun] = []
    failed: list[float] = []
    if not len(arc["t_s"]):
        return runs, failed
    t_arc, i_arc, mode = arc["t_s"], arc["index"], arc["ArcCmd_Mode"].astype(int)
    t_w, i_w = wps["t_s"], wps["index"]
    est = wps["Wps_ArcEstablished"].astype(bool) if len(t_w) else np.zeros(0, dtype=bool)
    fault = wps["Wps_Fault"].astype(int) if len(t_w) else np.zeros(0, dtype=int)
    for first, stop in _runs((mode == ArcMode.ARC_ON) | (mode == ArcMode.CRATER)):
        on_s = float(t_arc[first])
        off_s = float(t_arc[stop]) if stop < len(t_arc) else None
        off_index = float(i_arc[stop]) if stop < len(t_arc) else np.inf
        row_est = _first_row(est & (i_w > i_arc[first]) & (i_w < off_index))
        if row_est is None:
            failed.append(on_s)
            continue
        crater_rows = np.flatnonzero(mode[first:stop] == ArcMode.CRATER)
        crater_s = float(t_arc[first + crater_rows[0]]) if crater_rows.size else None
        crater_index = float(i_arc[first + crater_rows[0]]) if crater_rows.size else np.inf
        row_out = _first_row(~est & (i_w > i_w[row_est]))
        out_s = float(t_w[row_out]) if row_out is not None else None
        out_index = float(i_w[row_out]) if row_out is not None else np.inf
        end = _run_end(crater_index, off_index, out_index, int(fault[row_out]) if row_out is not None else 0)
        ends = [x for x in (crater_s, off_s, out_s) if x is not None]
        runs.append(ArcRun(on_s, float(t_w[row_est]), crater_s, off_s, out_s, end,
                           min(ends) if ends else data.last_t_s))
    return runs, failed


def group_restarts(runs: list[ArcRun]) -> tuple[Stitch, ...]:
    """Stitches of consecutive runs: a run after one that ended by arc loss restarts that stitch."""
    groups: list[list[ArcRun]] = []
    for run in runs:
        if groups and groups[-1][-1].end is StitchEnd.ARC_LOST:
            groups[-1].append(run)
        else:
            groups.append([run])
    return tuple(Stitch(k + 1, tuple(g)) for k, g in enumerate(groups))


def arc_timeline(data: LogData) -> ArcTimeline:
    """Events, stitches and failed ignitions of a decoded log (module rules)."""
    runs, failed = _arc_runs(data)
    arc_on = _established_time(data.table("WpsStatus"), data.last_t_s)
    return ArcTimeline(tuple(_events(data)), group_restarts(runs), tuple(failed), arc_on)


def _established_time(wps: dict[str, np.ndarray], last_t_s: float) -> float:
    """Seconds with Wps_ArcEstablished = 1 (each report holds until the next)."""
    if len(wps["t_s"]) == 0:
        return 0.0
    t = np.append(wps["t_s"], last_t_s)
    return float(np.sum(np.diff(t) * wps["Wps_ArcEstablished"].astype(bool)))


def group_passes(stitches: tuple[Stitch, ...],
                 chord_deviation_mm: Callable[[float, float], float | None] | None) -> tuple[Pass, ...]:
    """Stitches grouped into passes (module rules).

    ``chord_deviation_mm(t0, t1)`` gives the largest distance (mm) of the TCP
    between times t0 and t1 from the chord joining its positions at t0 and
    t1, or None where the log has no path there.
    """
    groups: list[list[Stitch]] = []
    for stitch in stitches:
        if groups:
            prev = groups[-1][-1]
            gap_from = prev.arc_out_s if prev.arc_out_s is not None else prev.weld_end_s
            deviation = chord_deviation_mm(gap_from, stitch.arc_established_s) if chord_deviation_mm else None
            if deviation is None:
                new_pass = stitch.arc_established_s - gap_from > PASS_GAP_S
            else:
                new_pass = deviation > PASS_BREAK_MM
            if not new_pass:
                groups[-1].append(stitch)
                continue
        groups.append([stitch])
    return tuple(Pass(i + 1, tuple(g)) for i, g in enumerate(groups))
