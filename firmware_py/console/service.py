"""The console service: binds the line protocol to a port and to the controller.

:meth:`ConsoleService.poll` is called between two ticks (the controller's
``run(progress)`` hook, or the idle loop of ``weldemu serve``). One call
reads at most ``max_bytes_per_tick`` bytes (64: more than a 115200-baud
line delivers in 1 ms, so a burst is never lost, and a flood costs at most
that much work per tick), acts on every complete event, and writes at most
``MAX_WRITE_PER_POLL`` bytes of what waits; the rest of the reply waits in a
bounded buffer (``MAX_PENDING_BYTES``, beyond which replies are dropped and
counted). The loop never waits on the console, and a real-time character
costs a bounded amount: every ``?`` of one poll is answered with the same
status line, computed once; repeated ``!``, ``~`` and Ctrl-X are logged once.

Real-time characters act on the controller for the *next* tick:
Ctrl-X → :meth:`Controller.request_stop` ("estop": ArcCommand OFF and quick
stop in that tick), ``!``/``~`` → :meth:`Controller.set_feed_hold`. Line
commands are in :mod:`firmware_py.console.protocol`; ``$LOAD`` and pre-flight
run only while no weld runs (they are refused otherwise), so their cost
never lands in a welding tick. Any exception of a command becomes its error
line (the console keeps serving).

``$WEAVE`` is answered once the change is proven for the rest of the pass
(:mod:`firmware_py.console.weave_check`): at once on emulated time with
in-process nodes (nothing in the cell sees the wall clock, so the loop may
wait), else by a worker thread on a copy of the pass while the loop goes
on; lines after it wait for its answer (real-time characters do not).

Disconnects (pty slave closed, socket client gone, serial adapter lost)
change nothing in the weld: it continues; the event goes to stderr and to
:meth:`report` (``console.events``).
"""
from __future__ import annotations

import sys
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path, PurePosixPath
from typing import TextIO

from canbus.errors import Interrupted, UserError
from firmware_py.console.port import ConsolePort
from firmware_py.console.protocol import (COMMANDS, REALTIME_HELP, BadLine, Command, ConsoleError, ErrorCode,
                                          Line, LineAssembler, Realtime, error_line, info_line, ok_line,
                                          parse_command, parse_weave_arguments, status_line)
from firmware_py.console.weave_check import ChangeTooLate, check_rest_of_pass
from firmware_py.controller import Controller
from firmware_py.job import PassRuntime
from firmware_py.kinematics import DHRobot
from firmware_py.pattern.params import WeaveParams
from firmware_py.pattern.stitch import ArcMode
from firmware_py.pattern.weave import CHANGE_RAMP_S
from firmware_py.preflight import FlightPlan, preflight
from firmware_py.program import load_program
from firmware_py.sequencer import CellState

MAX_BYTES_PER_TICK = 64
MAX_PENDING_BYTES = 65536
MAX_WRITE_PER_POLL = 4096        # 4 MB/s: more than any serial line takes, a bounded copy per tick
MAX_QUEUED_LINES = 256           # lines waiting for a $WEAVE check's answer; beyond, refused (busy)
MAX_QUEUED_LINES_PER_POLL = 8    # waiting lines answered a poll once the check is done
MAX_EVENTS = 1000                # the newest events kept for the report (all are counted)
# A worker check holds the GIL in slices this long (the default 5 ms would delay a tick by as
# much): the loop waits at most about this for it when it wakes.
CHECK_SWITCH_INTERVAL_S = 1e-4
MAX_CHECK_ATTEMPTS = 3           # a worker check that missed its cycle boundary is redone, with more lead
_REPLY_LATER = object()          # a command's answer comes when its work is done
# The constant replies, made once (a flood of real-time characters costs appends, not formatting).
_HELP_LINES = b"".join(info_line("HELP", text) for text in (*COMMANDS.values(), *REALTIME_HELP))
_ESTOP_LINE = info_line("MSG", "emergency stop")
_RESUME_LINE = info_line("MSG", "resume")
_IGNORED_LINES = {rt: info_line("MSG", f"{rt.name.lower()} ignored: no weld running") for rt in Realtime}


@dataclass
class _WeaveCheck:
    """A ``$WEAVE`` change being proven on a copy of the pass (see :meth:`ConsoleService._cmd_weave`)."""

    text: str                          # the changes as the operator gave them ("bias_mm=1")
    changes: dict[str, float | None]
    pass_index: int                    # the pass it is for
    holds: int                         # feed holds of the run when it started
    attempt: int
    snapshot: PassRuntime              # the copy, with the change requested on it for ``at_cycle``
    params: WeaveParams
    at_cycle: int
    snapshot_cycles: int               # the live weave's completed cycles at the copy
    # What the dry run starts from: the live values of the copy's tick (the loop changes them).
    q_rad: list[float]
    arc_mode: ArcMode
    arc_established: bool
    robot: DHRobot
    tick_s: float
    cancel: threading.Event = field(default_factory=threading.Event)
    thread: threading.Thread | None = None
    error: Exception | None = None

    def run(self) -> None:
        """The dry run (in the worker thread or inline); its outcome lands in ``error``."""
        try:
            check_rest_of_pass(self.snapshot, self.q_rad, self.arc_mode, self.arc_established, self.robot,
                               self.tick_s, self.cancel)
        except Interrupted:          # serve's stop signal (inline only: signals reach the main thread)
            raise
        except Exception as exc:     # noqa: BLE001 - reported by the console in the main thread
            self.error = exc


def resolve_program_path(program_dir: Path, text: str) -> Path:
    """The program file ``text`` names inside ``program_dir``; ConsoleError PATH_REFUSED otherwise.

    Refused: absolute paths, any ``..`` component, names not ending in
    ``.toml``, and paths whose resolution (symlinks followed) leaves the
    directory or is not a regular file.
    """
    rel = PurePosixPath(text)
    if rel.is_absolute() or ".." in rel.parts:
        raise ConsoleError(ErrorCode.PATH_REFUSED, f"{text}: give a path relative to the program directory, "
                                                   f"without '..'")
    if rel.suffix != ".toml":
        raise ConsoleError(ErrorCode.PATH_REFUSED, f"{text}: a program file ends in .toml")
    root = program_dir.resolve()
    full = (root / rel).resolve()
    if not full.is_relative_to(root):
        raise ConsoleError(ErrorCode.PATH_REFUSED, f"{text}: resolves outside the program directory")
    if not full.is_file():
        raise ConsoleError(ErrorCode.PATH_REFUSED, f"{text}: no such program file in the program directory")
    return full


class ConsoleService:
    """See the module docstring.

    ``program_dir``: where ``$LOAD`` may read (None: ``$LOAD`` not offered).
    ``can_run``: ``$RUN`` starts runs (``weldemu serve``); False when the
    console rides along one ``weldemu run``. ``idle_clock``: the clock of
    the event log while no controller is attached. ``weave_check_thread``:
    run ``$WEAVE`` checks in a worker thread (None: unless the controller
    runs on emulated time with in-process nodes).
    """

    def __init__(self, port: ConsolePort, program_dir: Path | None = None, *, can_run: bool = True,
                 max_bytes_per_tick: int = MAX_BYTES_PER_TICK, log: TextIO | None = None,
                 idle_clock: Callable[[], float] | None = None, weave_check_thread: bool | None = None) -> None:
        self.port = port
        self.program_dir = program_dir
        self.can_run = can_run
        self.max_bytes_per_tick = max_bytes_per_tick
        self.assembler = LineAssembler()
        self.controller: Controller | None = None
        self.last_controller: Controller | None = None
        self.plan: FlightPlan | None = None
        self.plan_name: str | None = None
        self.latched_fault: str | None = None
        self.run_requested = False
        self.events: deque[dict[str, object]] = deque(maxlen=MAX_EVENTS)
        self.events_total = 0
        self.dropped_output_bytes = 0
        self.bytes_in = 0
        self.weave_check_thread = weave_check_thread
        self._log_stream = log          # None: sys.stderr at the time of writing
        self._idle_clock = idle_clock or (lambda: 0.0)
        self._pending = bytearray()
        self._connected = False
        self._sessions = 0
        self._lines: deque[Line | BadLine] = deque()     # lines waiting for a $WEAVE check's answer
        self._check: _WeaveCheck | None = None
        self._switch_interval_s = sys.getswitchinterval()
        self._status_cache: bytes | None = None    # this poll's status line (every `?` of it gets it)
        self._estop_requested = False   # this run's E-stop went to the controller (repeats only answer)
        self._holds = 0                 # feed holds of this run (a check spanning one is void)
        self._hold_line = b""           # the `!` reply of this run's feed-hold policy

    # ---- binding -----------------------------------------------------------------------
    def attach(self, controller: Controller) -> None:
        """A run starts: commands now act on ``controller``."""
        self.controller = controller
        self.run_requested = False
        self._estop_requested = False
        self._holds = 0
        self._hold_line = info_line("MSG", f"feed hold ({self.plan_policy(controller)})")

    def detach(self) -> None:
        """The run has ended: latch its fault (``$RUN`` refused until ``$CLEAR``)."""
        ctrl = self.controller
        if ctrl is None:
            return
        if self._check is not None:
            self._abandon_check("the run ended during the check")
        seq = ctrl.sequencer
        if seq.state is CellState.FAULT:
            self.latched_fault = seq.fault
            self._event("fault", f"run ended in FAULT: {seq.fault}")
            self._send(info_line("MSG", f"alarm: {seq.fault}; $CLEAR to run again"))
        else:
            self._event("done", f"run ended {seq.state.value}")
            self._send(info_line("MSG", f"run ended: {seq.state.value}"))
        self.last_controller, self.controller = ctrl, None
        self._run_queued_lines()
        self._flush()

    def run_failed(self, exc: BaseException) -> None:
        """A run could not start, or failed around the controller's loop (serve's guard): its fault, latched."""
        self.latched_fault = f"run_failed: {_describe(exc)}"
        self._event("fault", self.latched_fault)
        self._send(info_line("MSG", f"alarm: {self.latched_fault}; $CLEAR to run again"))
        self._flush()

    def close(self) -> None:
        """The console goes away: a check under way is abandoned (its thread ends at its next tick)."""
        if self._check is not None:
            self._abandon_check("the console closed")

    def take_run_request(self) -> FlightPlan | None:
        """The plan ``$RUN`` asked for (once), or None."""
        if not self.run_requested:
            return None
        self.run_requested = False
        return self.plan

    @property
    def check_thread(self) -> threading.Thread | None:
        """The worker thread of the ``$WEAVE`` check under way, if any."""
        return self._check.thread if self._check is not None else None

    @property
    def running(self) -> bool:
        return self.controller is not None and not self.controller.sequencer.finished

    # ---- the per-tick call -------------------------------------------------------------
    def poll(self, controller: Controller | None = None) -> None:
        """Between two ticks: read at most ``max_bytes_per_tick`` bytes, act, write.

        ``controller`` is ignored (it lets ``poll`` be the controller's ``run`` progress hook).
        """
        port = self.port
        data = port.read(self.max_bytes_per_tick)
        if port.connected != self._connected or port.sessions != self._sessions:
            self._on_connection(port.connected, port.sessions)
        self._status_cache = None
        if data:
            self.bytes_in += len(data)
            for event in self.assembler.feed(data):
                if isinstance(event, Realtime):
                    self._realtime(event)
                elif self._check is None and not self._lines:
                    self._line(event)
                elif len(self._lines) < MAX_QUEUED_LINES:
                    self._lines.append(event)
                else:                    # a flood behind a check: refused rather than stored
                    self._send(error_line(ConsoleError(ErrorCode.BUSY, "too many lines wait for a $WEAVE check")))
        check = self._check
        if check is not None and check.thread is not None and not check.thread.is_alive():
            self._conclude_thread()
        self._run_queued_lines()
        self._flush()

    def _on_connection(self, connected: bool, sessions: int) -> None:
        """A peer came or went (a new session while connected: the old one went, the new one came).
        Each peer starts with an empty line and no replies meant for another."""
        if self._connected and (not connected or sessions != self._sessions):
            self._pending.clear()
            self.assembler = LineAssembler()
            what = "the weld continues" if self.running else "no weld running"
            self._event("disconnected", f"{self.port.description}: {what}", echo=True)
        if connected and (not self._connected or sessions != self._sessions):
            self._event("connected", self.port.description)
        self._connected, self._sessions = connected, sessions

    # ---- output ------------------------------------------------------------------------
    def _send(self, line: bytes) -> None:
        if not self._connected:
            return
        if len(self._pending) + len(line) > MAX_PENDING_BYTES:
            self.dropped_output_bytes += len(line)
            return
        self._pending += line

    def _flush(self) -> None:
        if self._pending:
            written = self.port.write(bytes(self._pending[:MAX_WRITE_PER_POLL]))
            del self._pending[:written]

    def _event(self, kind: str, detail: str, echo: bool = False) -> None:
        ctrl = self.controller
        t_s = ctrl.now_s() if ctrl is not None else self._idle_clock()
        tick = ctrl.counters.ticks if ctrl is not None else None
        self.events.append({"t_s": round(t_s, 6), "tick": tick, "event": kind, "detail": detail})
        self.events_total += 1
        if echo or kind in ("estop", "fault", "disconnected"):
            stream = self._log_stream or sys.stderr
            stream.write(f"console: {kind} at tick {tick}: {detail}\n")
            stream.flush()

    def report(self) -> dict[str, object]:
        """The console's part of the run report."""
        return {"port": self.port.description, "bytes_in": self.bytes_in,
                "dropped_output_bytes": self.dropped_output_bytes, "events_total": self.events_total,
                "events": list(self.events)}

    # ---- dispatch ----------------------------------------------------------------------
    def _line(self, event: Line | BadLine) -> None:
        """Answer one line: its information lines, then ``ok`` or one error line (never a traceback)."""
        if isinstance(event, BadLine):
            self._send(error_line(event.error))
            return
        command: Command | None = None
        try:
            command = parse_command(event.text)
            answer = getattr(self, f"_cmd_{command.name.lower()}")(command)
        except ConsoleError as exc:
            self._send(error_line(exc))
        except Interrupted:              # serve's stop signal: it ends the command and serve
            raise
        except Exception as exc:         # noqa: BLE001 - a bug must cost one line, not the console
            self._internal_error(f"${command.name}" if command else "line", exc)
        else:
            if answer is not _REPLY_LATER:
                self._send(ok_line())
        self._status_cache = None

    def _run_queued_lines(self) -> None:
        """Lines that waited for a check, at most ``MAX_QUEUED_LINES_PER_POLL`` a call (a bounded tick)."""
        for _ in range(MAX_QUEUED_LINES_PER_POLL):
            if not self._lines or self._check is not None:
                return
            self._line(self._lines.popleft())

    def _internal_error(self, what: str, exc: BaseException) -> None:
        message = f"{what}: unexpected {_describe(exc)}"
        self._event("internal_error", message, echo=True)
        self._send(error_line(ConsoleError(ErrorCode.INTERNAL, message)))

    def _realtime(self, rt: Realtime) -> None:
        if rt is Realtime.STATUS:
            if self._status_cache is None:
                self._status_cache = self.status()
            self._send(self._status_cache)
            return
        self._status_cache = None
        ctrl = self.controller
        if not self.running or ctrl is None:
            self._send(_IGNORED_LINES[rt])
            return
        if rt is Realtime.ESTOP:
            if not self._estop_requested:
                ctrl.request_stop("estop")
                self._estop_requested = True
                self._event("estop", "Ctrl-X: emergency stop requested")
            self._send(_ESTOP_LINE)
        elif rt is Realtime.FEED_HOLD:
            if not ctrl.inputs.feed_hold:
                ctrl.set_feed_hold(True)
                self._holds += 1
                self._event("feed_hold", self.plan_policy(ctrl))
            self._send(self._hold_line)
        else:
            if ctrl.inputs.feed_hold:
                ctrl.set_feed_hold(False)
                self._event("resume", "")
            self._send(_RESUME_LINE)

    @staticmethod
    def plan_policy(ctrl: Controller) -> str:
        console = ctrl.plan.program.console
        if console.feed_hold == "hold_arc":
            return f"hold_arc, at most {console.feed_hold_max_s:g} s"
        return "arc_off"

    # ---- status ------------------------------------------------------------------------
    def state_name(self) -> str:
        ctrl = self.controller
        if ctrl is None or not self.running:
            return "ALARM" if self.latched_fault else "IDLE"
        if ctrl.sequencer.stopping:
            return "STOP"
        if ctrl.inputs.feed_hold:
            return "HOLD"
        return ctrl.sequencer.state.value

    def status(self) -> bytes:
        """The ``?`` report. Pos: FK of the last commanded joints (the TCP, base frame, mm)."""
        ctrl = self.controller or self.last_controller
        if ctrl is None:
            return status_line(self.state_name(), 0, 0, len(self.plan.passes) if self.plan else 0,
                               (0.0, 0.0, 0.0), "IDLE", 0.0, 0.0, 0)
        seq = ctrl.sequencer
        pos_mm = seq.robot.fk(seq.out.q_rad)[:3, 3] * 1000.0
        passes = len(seq.plan.passes)
        return status_line(self.state_name(), seq.seam_number, min(seq.pass_index + 1, passes), passes,
                           pos_mm, ctrl.wps.state, ctrl.wps.current_a, ctrl.wps.voltage_v, ctrl.counters.ticks)

    # ---- commands ($NAME → _cmd_name) --------------------------------------------------
    def _cmd_help(self, command: Command) -> None:
        self._send(_HELP_LINES)

    def _cmd_load(self, command: Command) -> None:
        if self.program_dir is None:
            raise ConsoleError(ErrorCode.NOT_SUPPORTED, "$LOAD: this console has no program directory")
        if self.running:
            raise ConsoleError(ErrorCode.BUSY, "$LOAD: a program is running")
        path = resolve_program_path(self.program_dir, command.argument)
        # Whatever a file makes the loader or pre-flight raise is that file's error line.
        try:
            program = load_program(path)
        except UserError as exc:
            raise ConsoleError(ErrorCode.PROGRAM_INVALID, _relative(str(exc), self.program_dir)) from None
        except Interrupted:
            raise
        except Exception as exc:        # noqa: BLE001 - a loader gap must not end the console
            raise ConsoleError(ErrorCode.PROGRAM_INVALID,
                               f"{command.argument}: cannot be read ({_describe(exc)})") from None
        try:
            plan = preflight(program)
        except UserError as exc:
            raise ConsoleError(ErrorCode.PREFLIGHT_FAILED, str(exc)) from None
        except Interrupted:
            raise
        except Exception as exc:        # noqa: BLE001
            raise ConsoleError(ErrorCode.PREFLIGHT_FAILED,
                               f"{command.argument}: pre-flight failed ({_describe(exc)})") from None
        self.plan, self.plan_name = plan, command.argument
        self._event("load", f"{command.argument}: {len(plan.passes)} passes")
        self._send(info_line("MSG", f"loaded {program.name}: {len(plan.passes)} passes, "
                                    f"{plan.weld_ticks * program.motion.tick_s:.1f} s of pass motion"))

    def _cmd_run(self, command: Command) -> None:
        if not self.can_run:
            raise ConsoleError(ErrorCode.NOT_SUPPORTED, "$RUN: this console rides along weldemu run; "
                                                        "use weldemu serve to start programs")
        if self.running or self.run_requested:
            raise ConsoleError(ErrorCode.BUSY, "$RUN: a program is running")
        if self.latched_fault:
            raise ConsoleError(ErrorCode.FAULT_LATCHED, f"$RUN: fault latched ({self.latched_fault}); $CLEAR first")
        if self.plan is None:
            raise ConsoleError(ErrorCode.NO_PROGRAM, "$RUN: no program loaded ($LOAD <program.toml>)")
        self.run_requested = True
        self._event("run", self.plan_name or "")

    def _controller_running(self, name: str) -> Controller:
        if not self.running or self.controller is None:
            raise ConsoleError(ErrorCode.NOT_RUNNING, f"${name}: no weld running")
        return self.controller

    def _cmd_stop(self, command: Command) -> None:
        ctrl = self._controller_running("STOP")
        ctrl.set_feed_hold(False)          # the stop's own moves (crater, depart, home) must advance
        ctrl.request_controlled_stop()
        self._event("stop", "controlled stop requested")

    def _cmd_weave(self, command: Command) -> object:
        """Prove the change for the rest of the pass on a copy, then request it for a cycle boundary.

        Nothing changes unless the whole rest of the pass, the change's blend included, stays
        within the joint limits (:func:`check_rest_of_pass`). On emulated time with in-process
        nodes the check runs here and applies from the next boundary; otherwise a worker thread
        runs it while the loop goes on, for a boundary far enough ahead that the answer comes
        before it (a check that misses its boundary is redone with more lead), and the answer
        comes then.
        """
        changes: dict[str, float | None] = dict(parse_weave_arguments(command.argument))
        ctrl = self._controller_running("WEAVE")
        seq = ctrl.sequencer
        current = seq.weave_params
        if current is None:
            raise ConsoleError(ErrorCode.NOT_RUNNING, f"$WEAVE: no pass is being welded (state {seq.state.value})")
        if not current.enabled:
            raise ConsoleError(ErrorCode.NOT_WEAVING, "$WEAVE: this pass does not weave (pattern none)")
        if ctrl.inputs.feed_hold or seq.stopping:
            # The check runs the pass as it will run; a hold's length is not known in advance.
            raise ConsoleError(ErrorCode.NOT_RUNNING, "$WEAVE: not during a feed hold or a stop")
        text = " ".join(f"{key}={value:g}" for key, value in changes.items())
        if "frequency_hz" in changes:          # time and distance mode exclude each other
            changes.setdefault("pitch_mm", None)
        elif "pitch_mm" in changes:
            changes.setdefault("frequency_hz", None)
        threaded = self.weave_check_thread
        if threaded is None:
            threaded = not (ctrl.lockstep and not ctrl.awaits_nodes)
        check = self._prepare_check(ctrl, text, changes, previous=None, threaded=threaded)
        if not threaded:
            check.run()
            self._apply_check(check, reply=False)
            return None
        self._start_thread(check)
        return _REPLY_LATER

    def _prepare_check(self, ctrl: Controller, text: str, changes: dict[str, float | None],
                       previous: _WeaveCheck | None, threaded: bool) -> _WeaveCheck:
        """A copy of the pass with the change requested on it for a cycle boundary: the next one
        inline; threaded, the one after (a whole cycle for the check), or for a redo twice as many
        cycles ahead as the ``previous`` attempt took."""
        seq = ctrl.sequencer
        snapshot = seq.pass_snapshot()
        assert snapshot is not None
        weave = snapshot.torch.weave
        cycles = weave.cycles
        lead = 0 if not threaded else 1 if previous is None else 2 * (cycles - previous.snapshot_cycles) + 1
        params = replace(weave.requested_params, **changes)
        try:
            weave.request_params(params, cycles + 1 + lead)
        except UserError as exc:
            raise ConsoleError(ErrorCode.OUT_OF_RANGE, str(exc)) from None
        return _WeaveCheck(text, changes, seq.pass_index, self._holds, 1 if previous is None else previous.attempt + 1,
                           snapshot, params, cycles + 1 + lead, cycles, list(seq.out.q_rad), seq.out.arc_mode,
                           ctrl.inputs.arc.arc_established, seq.robot, seq.tick_s)

    def _start_thread(self, check: _WeaveCheck) -> None:
        check.thread = threading.Thread(target=check.run, name="weave-check", daemon=True)
        self._check = check
        sys.setswitchinterval(CHECK_SWITCH_INTERVAL_S)
        check.thread.start()

    def _end_thread(self) -> _WeaveCheck:
        check, self._check = self._check, None
        assert check is not None
        sys.setswitchinterval(self._switch_interval_s)
        return check

    def _abandon_check(self, why: str) -> None:
        check = self._end_thread()
        check.cancel.set()               # the thread stops at its next dry-run tick
        self._send(error_line(ConsoleError(ErrorCode.NOT_RUNNING, f"$WEAVE {check.text}: {why}; nothing changed")))

    def _conclude_thread(self) -> None:
        """The worker's check is done: its answer (the lines that waited for it follow)."""
        check = self._end_thread()
        try:
            self._apply_check(check, reply=True)
        except ConsoleError as exc:
            self._send(error_line(exc))

    def _apply_check(self, check: _WeaveCheck, reply: bool) -> None:
        """Request the proven change (MSG, and ``ok`` with ``reply``), redo a late check, or raise
        ConsoleError (nothing changes)."""
        what = f"$WEAVE {check.text}"
        error = check.error
        if isinstance(error, ChangeTooLate):
            raise ConsoleError(ErrorCode.NOT_RUNNING, f"{what}: {_without_label(error, check)}; nothing changed")
        if isinstance(error, UserError):
            raise ConsoleError(ErrorCode.OUT_OF_RANGE, f"{what}: {_without_label(error, check)}")
        if error is not None:
            message = f"{what}: unexpected {_describe(error)} in the check; nothing changed"
            self._event("internal_error", message, echo=True)
            raise ConsoleError(ErrorCode.INTERNAL, message)
        ctrl = self.controller
        if ctrl is None or not self.running or ctrl.sequencer.pass_index != check.pass_index \
                or ctrl.sequencer.weave_params is None:
            raise ConsoleError(ErrorCode.NOT_RUNNING, f"{what}: the pass ended during the check; nothing changed")
        seq = ctrl.sequencer
        if ctrl.inputs.feed_hold or seq.stopping or self._holds != check.holds:
            raise ConsoleError(ErrorCode.NOT_RUNNING, f"{what}: a feed hold or a stop came during the check; "
                                                      f"nothing changed")
        if not seq.request_weave(check.params, check.at_cycle):
            if check.attempt >= MAX_CHECK_ATTEMPTS:
                raise ConsoleError(ErrorCode.BUSY, f"{what}: the check could not finish before the weave cycle "
                                                   f"it was made for ({check.attempt} tries); nothing changed")
            self._start_thread(self._prepare_check(ctrl, check.text, check.changes, previous=check, threaded=True))
            return
        self._event("weave", f"{check.text} from weave cycle {check.at_cycle}")
        self._send(info_line("MSG", f"weave change checked for the rest of the pass: {check.text}, "
                                    f"blended in over {CHANGE_RAMP_S:g} s from weave cycle {check.at_cycle}"))
        if reply:
            self._send(ok_line())

    def _cmd_status(self, command: Command) -> None:
        ctrl = self.controller or self.last_controller
        rows: list[tuple[str, object]] = [("state", self.state_name()), ("program", self.plan_name),
                                          ("console", self.port.description), ("fault_latched", self.latched_fault)]
        if ctrl is not None:
            seq = ctrl.sequencer
            rows += [("cell_state", seq.state.value),
                     ("stitch_state", seq.stitch_state.value if seq.stitch_state else None),
                     ("pass", f"{min(seq.pass_index + 1, len(seq.plan.passes))}/{len(seq.plan.passes)}"),
                     ("passes_done", seq.passes_done), ("stitches_done", seq.stitches_done),
                     ("feed_hold", ctrl.inputs.feed_hold), ("stopping", seq.stopping),
                     ("ticks", ctrl.counters.ticks), ("arc_on_s", round(seq.arc_on_s, 3)),
                     ("wps", f"{ctrl.wps.state} fault={ctrl.wps.fault} {ctrl.wps.current_a:.1f}A "
                             f"{ctrl.wps.voltage_v:.2f}V"),
                     ("missed_feedback", ctrl.counters.missed_feedback)]
        for key, value in rows:
            self._send(info_line("STATUS", f"{key}={value}"))

    def _cmd_param(self, command: Command) -> None:
        ctrl = self.controller or self.last_controller
        plan = ctrl.plan if ctrl is not None and self.running else self.plan
        if plan is None:
            self._send(info_line("PARAM", "no program loaded"))
            return
        program = plan.program
        rows: list[tuple[str, object]] = [("program", program.name), ("tick_hz", program.motion.tick_hz),
                                          ("console.feed_hold", program.console.feed_hold),
                                          ("console.feed_hold_max_s", program.console.feed_hold_max_s),
                                          ("arc.loss.overlap_mm", program.arc_loss.overlap_mm)]
        for name in ("current_a", "voltage_v", "wire_feed_m_min"):
            rows.append((f"arc.{name}", getattr(program.arc, name)))
        weave = ctrl.sequencer.weave_params if ctrl is not None and self.running else None
        source = "weave" if weave is not None else "seam[0].weave"
        weave = weave or program.seams[0].weave
        for name in ("pattern",) + tuple(k for k in ("amplitude_mm", "frequency_hz", "pitch_mm", "dwell_left_s",
                                                      "dwell_right_s", "dwell_center_s", "bias_mm")):
            rows.append((f"{source}.{name}", getattr(weave, name)))
        for key, value in rows:
            self._send(info_line("PARAM", f"{key}={value}"))

    def _cmd_faults(self, command: Command) -> None:
        ctrl = self.controller or self.last_controller
        self._send(info_line("FAULT", f"latched={self.latched_fault}"))
        if ctrl is not None:
            self._send(info_line("FAULT", f"sequencer={ctrl.sequencer.fault}"))
            for emcy in ctrl.counters.emcy:
                self._send(info_line("FAULT", f"emcy t={emcy['t_s']} {emcy['node']} {emcy['code']}"))
            for reason, count in ctrl.counters.rejected.items():
                self._send(info_line("FAULT", f"rejected_frames {reason}={count}"))
        for event in self.events:
            if event["event"] in ("estop", "fault", "disconnected"):
                self._send(info_line("FAULT", f"console t={event['t_s']} {event['event']}: {event['detail']}"))

    def _cmd_clear(self, command: Command) -> None:
        if self.running:
            raise ConsoleError(ErrorCode.BUSY, "$CLEAR: a program is running ($STOP or Ctrl-X first)")
        if self.latched_fault:
            self._event("clear", self.latched_fault)
        self.latched_fault = None


def _describe(exc: BaseException) -> str:
    """``Type: first line of the message`` (one reply line)."""
    text = str(exc).splitlines()[0] if str(exc) else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _without_label(error: BaseException, check: _WeaveCheck) -> str:
    """A pre-flight message without its pass label (the operator is welding that pass)."""
    label = f"{check.snapshot.job.label}: "
    text = str(error)
    return text[len(label):] if text.startswith(label) else text


def _relative(message: str, program_dir: Path) -> str:
    """A loader message with the program directory's absolute path cut (the operator gave a relative one)."""
    return message.replace(str(program_dir.resolve()) + "/", "")
