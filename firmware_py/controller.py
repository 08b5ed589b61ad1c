"""The fixed-step loop of the emulated controller (grbl's main loop, on CAN).

Every tick, in this order:

1. **read** every received frame: drive feedback, power-source status,
   EMCY, heartbeats (counted and dropped when malformed);
2. **monitor**: drive fault bits and EMCY, following error, heartbeats,
   stop requests (SIGINT, E-stop) → :meth:`CellSequencer.abort`;
3. **sequence, motion, weave, IK**: :meth:`CellSequencer.step`;
4. **send** JointSetpoints (counter k) then SYNC (counter k), ArcCommand
   every ``ARC_PERIOD_S`` and on every change, NMT and the controller
   heartbeat when due;
5. **bookkeeping**: compute time, missed feedback.

The loop sees a bus and a clock (:mod:`firmware_py.clock`): ``lockstep``
(emulated time) or ``realtime`` (absolute deadlines). Nodes emulated in this
process answer between ticks, in the clock's hand-off (their runner steps
them there); in lockstep without a hand-off the nodes are elsewhere on the
bus, and tick k+1 starts when every drive has answered SYNC k or
``feedback_timeout_s`` has passed, which counts a miss. Log timestamps are
the loop's clock: emulated seconds in lockstep.
"""
from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import can

from canbus import ids
from canbus.ids import ArcMode
from canbus.codec import CellCodec, FrameRejected, WpsStatusFrame
from canbus.crc import COUNTER_MODULO, AliveCounter, Reject, next_counter
from canbus.io import FrameRecorder
from firmware_py.clock import HandOffError, TickClock
from firmware_py.pattern.stitch import ArcFeedback
from firmware_py.preflight import FlightPlan
from firmware_py.sequencer import CellInputs, CellSequencer, CellState
from firmware_py.stats import LatencyRecorder
from firmware_py.timing import stall_note, timing_section

ARC_PERIOD_S = 0.004
HEARTBEAT_PERIOD_S = 0.1
HEARTBEAT_TIMEOUT_S = 0.35         # 3.5 heartbeat periods (CiA 301 consumer time > producer time)
FEEDBACK_LOSS_TICKS = 10          # consecutive SYNCs a drive may leave unanswered before the cell stops
DEAD_NODE_TIMEOUT_S = 2.0          # lockstep, external nodes: wall time a drive may take to answer a SYNC
FAULT_DRAIN_S = 0.1                # ticks kept running after a fault: OFF and quick stop delivered
WPS_STATUS_PERIOD_S = 0.004        # the power source's status period (canbus.nodes.wps.WpsConfig)
WPS_STATUS_TIMEOUT_S = 0.02        # 5 status periods without WpsStatus: the power source is silent
UNCOMMANDED_ARC_GRACE_S = 0.02     # WELD/CRATER reported this long after the OFF: someone else lit the arc
EMCY_RING = 100                    # EMCY records kept for the report (all are counted)
AWAIT_POLL_S = 0.05                # lockstep, external nodes: how often a wait looks at stop requests
NMT_OPERATIONAL = 5
WPS_FAULT_STATE = "FAULT"
# Speed (docs/run_speed.md): the per-tick code compares plain ints and module-level names, never
# IntFlag arithmetic (Python methods) or an enum member looked up on its class (the enum
# metaclass's attribute hook slows every lookup on the class).
_STATUS_FAULT = int(ids.Status.FAULT)
_STATUS_FOLLOWING_ERROR = int(ids.Status.FOLLOWING_ERROR)
_STATUS_ALARMS = _STATUS_FAULT | _STATUS_FOLLOWING_ERROR
_FEEDBACK_FIRST, _FEEDBACK_LAST = ids.drive_feedback_id(1), ids.drive_feedback_id(ids.JOINT_COUNT)
_EMCY, _HEARTBEAT = "emcy", "heartbeat"
_IDLE, _DONE, _FAULT = CellState.IDLE, CellState.DONE, CellState.FAULT
# The states whose setpoints the enabled drives follow (ENABLE holds them at the drives' positions).
_FOLLOWING_STATES = frozenset((CellState.MOVE_TO_START, CellState.WELD, CellState.MOVE_BETWEEN,
                               CellState.INTERPASS_WAIT, CellState.HOME))
_ARC_MODES = frozenset((int(ArcMode.ARC_ON), int(ArcMode.CRATER)))
_WELDING_STATES = frozenset(("WELD", "CRATER"))     # WpsStatus states with the arc lit by command
                                                    # (BURNBACK's arc is the power source's OFF sequence)
# Power-source faults the weld sequence handles itself (retries, restart policy).
SEQUENCE_HANDLED_WPS_FAULTS = ("IGNITION_FAILED", "ARC_LOST")


@dataclass
class WpsView:
    """The latest WpsStatus, as the controller sees it."""

    state: str = "IDLE"
    fault: str = "NONE"
    arc_established: bool = False
    wire_stick: bool = False
    current_a: float = 0.0
    voltage_v: float = 0.0


@dataclass
class LoopCounters:
    ticks: int = 0
    missed_feedback: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    emcy: deque[dict[str, object]] = field(default_factory=lambda: deque(maxlen=EMCY_RING))
    emcy_total: int = 0
    emcy_counts: dict[str, int] = field(default_factory=dict)     # "<node> <code>" -> frames
    max_following_error_rad: float = 0.0
    drain_errors: int = 0        # stages of drain ticks that failed (counted, passed over)


class TickFailure(Exception):
    """A part of the tick failed (the log writer, a node); ``fault`` is what the report calls it."""

    def __init__(self, fault: str) -> None:
        super().__init__(fault)
        self.fault = fault


def _describe(exc: BaseException) -> str:
    text = str(exc).splitlines()[0] if str(exc) else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _failure_fault(exc: BaseException) -> str:
    """The report's fault for an exception that ended the loop."""
    if isinstance(exc, TickFailure):
        return exc.fault
    if isinstance(exc, HandOffError):       # the in-process nodes, stepped in the clock's hand-off
        return f"node_error: {_describe(exc.__cause__ or exc)}"
    if isinstance(exc, KeyboardInterrupt):
        return "sigint"
    return f"internal_error: {_describe(exc)}"


class Controller:
    """See the module docstring."""

    def __init__(self, plan: FlightPlan, bus: can.BusABC, clock: TickClock, *, codec: CellCodec | None = None,
                 recorder: FrameRecorder | None = None, lockstep: bool = True,
                 feedback_timeout_s: float = DEAD_NODE_TIMEOUT_S,
                 channel_name: str | None = None, heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S) -> None:
        self.plan = plan
        self.bus = bus
        self.clock = clock
        self.codec = codec or CellCodec()
        self.recorder = recorder
        self.lockstep = lockstep
        self.feedback_timeout_s = feedback_timeout_s
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.sequencer = CellSequencer(plan)
        self.inputs = CellInputs(actual_rad=plan.q_home_rad.tolist())
        self.wps = WpsView()
        self.counters = LoopCounters()
        tick_s = plan.program.motion.tick_s
        self.tick_s = tick_s
        self._arc_period_ticks = max(1, round(ARC_PERIOD_S / tick_s))
        self._heartbeat_ticks = max(1, round(HEARTBEAT_PERIOD_S / tick_s))
        self._sync_counter = COUNTER_MODULO - 1    # of the last SYNC sent (the drives answer it); the first is 0
        self._arc_alive = 0
        self._last_arc: tuple | None = None
        self._arc_raw: tuple | None = None
        self._arc_fields: tuple = ()
        self._arc_age = 0
        self._feedback_counter = [-1] * ids.JOINT_COUNT
        self._missed_in_row = [0] * ids.JOINT_COUNT
        self._expect_feedback = False
        self._heartbeat_seen: dict[int, float] = {}
        self._wps_alive = AliveCounter()
        self._wps_seen_s = math.inf       # when the last WpsStatus was read (inf: none yet)
        self._arc_off_since_s = 0.0       # when the arc command last left ARC_ON/CRATER
        self._arc_commanded = False       # the last ArcCommand sent was ARC_ON or CRATER
        self.following_error_limit_rad = math.radians(plan.program.motion.following_error_limit_deg)
        self._sent_q_rad: list[float] = self.inputs.actual_rad[:]   # the setpoints of the last SYNC
        self._stop_request: str | None = None
        self._drain_ticks = 0
        self.log_error: str | None = None
        self.fault_at_s: float | None = None     # emulated time of the fault tick
        self._nodes_dead = False
        self._all_answered = False       # every drive answered the last SYNC (read this tick)
        capacity = 1 << 22
        self.compute = LatencyRecorder(capacity)
        self.lateness = LatencyRecorder(capacity)
        self.wall_s = 0.0
        self._node_ids = tuple((f"Drive{j}", ids.heartbeat_id(ids.drive_node_id(j))) for j in range(1, 7)) + (
            ("Wps", ids.heartbeat_id(ids.WPS_NODE_ID)),)
        self.inputs.nodes_missing = tuple(name for name, _ in self._node_ids)
        self._channel = channel_name
        # What the controller does with a decoded frame of the other nodes, by message name.
        self._wps_status_id = self.codec.frame_id("WpsStatus")
        self._frame_kinds = {}
        for message in self.codec.db.messages:
            if message.name.startswith("EMCY_") and message.name != "EMCY_Controller":
                self._frame_kinds[message.name] = _EMCY
            elif message.name.startswith("Heartbeat_") and message.name != "Heartbeat_Controller":
                self._frame_kinds[message.name] = _HEARTBEAT
        self._choice_names: dict[tuple[str, str], dict[int, str]] = {}
        # DriveFeedback frame id -> (joint index 0..5, typed decoder).
        self._feedback_decoders = {frame_id: (joint - 1, decode)
                                   for frame_id, (joint, decode) in self.codec.drive_feedback_decoders().items()}

    # ---- public ----------------------------------------------------------------------
    def now_s(self) -> float:
        return self.clock.now_ns() * 1e-9

    @property
    def awaits_nodes(self) -> bool:
        """Lockstep with nodes elsewhere on the bus (no clock hand-off steps them): the loop resets their
        communication at the start and waits for their answers to every SYNC."""
        return self.lockstep and self.clock.hand_off is None

    def request_stop(self, reason: str) -> None:
        """Ask for a fault stop at the next tick (signal handlers, E-stop, console)."""
        self._stop_request = reason

    def set_feed_hold(self, on: bool) -> None:
        """Operator feed hold (console ``!``/``~``), seen by the sequencer from the next tick."""
        self.inputs.feed_hold = on

    def request_controlled_stop(self) -> None:
        """Operator ``$STOP``: crater, arc off, home (:meth:`CellSequencer.request_stop`), from the next tick."""
        self.sequencer.request_stop()

    def run(self, progress: Callable[["Controller"], None] | None = None) -> None:
        """Tick until DONE, or through the fail-safe drain after a fault (docs/controller.md).

        Every way out of the loop but DONE goes through :meth:`_drain`: a
        fault seen by the monitor or the sequencer, a stop request (signal,
        E-stop), and any exception raised in a tick or in ``progress`` (it
        becomes the fault, named). The drain sends ArcCommand OFF and quick
        stop at once and keeps the cell ticking ``FAULT_DRAIN_S`` with every
        stage guarded, so one failing part (a node, the log, the bus) cannot
        keep the OFF from the others. ``run`` itself raises nothing.
        """
        start = time.perf_counter()
        try:
            failed = False
            try:
                if self.awaits_nodes:
                    # External nodes restart with the run (CiA 301 reset communication: boot-up, node
                    # clocks from zero), so their frames fall on the same ticks on any host.
                    self._transmit(self.codec.encode("NMT", {"NMT_Command": "RESET_COMMUNICATION",
                                                             "NMT_NodeId": 0}))
                self._loop(progress)
            except (Exception, KeyboardInterrupt) as exc:     # a bug or a dead part: the fault, named
                self.sequencer.abort(_failure_fault(exc))
                self.fault_at_s = self.now_s()
                failed = True
            if self.sequencer.state is _FAULT:
                # A fault right after a host stall (realtime) says so: the stall is the likely cause.
                self.sequencer.fault += stall_note(self.clock.recent_stall_ns(), self.tick_s)
                self._drain(progress, first_at_once=failed)
        finally:
            self.wall_s = time.perf_counter() - start

    def _loop(self, progress: Callable[["Controller"], None] | None) -> None:
        """The normal ticks, up to DONE or the first FAULT tick."""
        while True:
            self.tick()
            if progress is not None:
                progress(self)
            state = self.sequencer.state
            if state is _DONE:
                return
            if state is _FAULT:
                self._drain_ticks = 1
                self.fault_at_s = self.now_s()
                return
            self.lateness.add(self.clock.wait_next())

    def _drain(self, progress: Callable[["Controller"], None] | None, first_at_once: bool) -> None:
        """The FAULT ticks after the fault: each stage of :meth:`tick` guarded (:meth:`_guarded_tick`).

        ``first_at_once``: the fault tick broke off half done, so the first
        drain tick goes out in the same period, without waiting."""
        drain = max(1, round(FAULT_DRAIN_S / self.tick_s))
        wait = not first_at_once
        while self._drain_ticks < drain:
            if wait:
                try:
                    self.lateness.add(self.clock.wait_next())
                except Exception:               # noqa: BLE001 - the hand-off (a node) failed: counted,
                    self.counters.drain_errors += 1     # and the clock has moved on
            wait = True
            self._guarded_tick()
            if progress is not None:
                try:
                    progress(self)
                except Exception:               # noqa: BLE001 - the console must not stop the drain
                    pass
            self._drain_ticks += 1

    def tick(self) -> None:
        """One cycle of the loop (see the module docstring).

        Compute time is the controller's own work (read to send). An
        exception of the log writer leaves as :class:`TickFailure` with the
        fault it means. In lockstep with nodes elsewhere (:attr:`awaits_nodes`)
        the tick ends when they have answered.
        """
        started = time.perf_counter_ns()
        self._read_frames()
        self._monitor()
        out = self.sequencer.step(self.inputs)
        self._send(out)
        self.compute.add(time.perf_counter_ns() - started)
        self.counters.ticks += 1
        if self.recorder is not None:     # the frame log is written after the tick's work
            try:
                self.recorder.write_pending()
            except OSError as exc:
                raise TickFailure(self._drop_log(exc)) from exc
        if self.awaits_nodes:
            if self._expect_feedback:
                self._await_feedback()
            elif self.counters.ticks == 1:
                self._await_boot()

    def _await_boot(self) -> None:
        """Lockstep with external nodes, after tick 0 (which reset their communication): wait (wall
        clock, at most ``feedback_timeout_s``) for every node's boot-up, so the ticks they are seen in
        do not depend on how fast the host is; a node still missing is the IDLE state's business."""
        deadline = time.monotonic() + self.feedback_timeout_s
        while self.inputs.nodes_missing:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or self._stop_request is not None:
                return
            self._take(self.bus.recv(timeout=min(remaining, AWAIT_POLL_S)))

    def _guarded_tick(self) -> None:
        """A drain tick: the stages of :meth:`tick`, each of whose failures is counted and passed over;
        when the normal frames cannot be sent, ArcCommand OFF goes out on its own."""
        stages = (self._read_frames, self._step_sequencer, self._send_or_arc_off, self._write_log,
                  self._await_answers)
        for stage in stages:
            try:
                stage()
            except (Exception, KeyboardInterrupt):     # noqa: BLE001 - the fault is named already
                self.counters.drain_errors += 1
        self.counters.ticks += 1

    def _step_sequencer(self) -> None:
        self.sequencer.step(self.inputs)

    def _send_or_arc_off(self) -> None:
        try:
            self._send(self.sequencer.out)
        except Exception:                       # noqa: BLE001 - counted by the caller after the OFF
            self._transmit(self.codec.encode_arc_command(int(ArcMode.OFF), self._arc_alive, 0, 0, 0, 0, 0, 0))
            self._arc_alive = next_counter(self._arc_alive)
            raise

    def _write_log(self) -> None:
        if self.recorder is not None:
            try:
                self.recorder.write_pending()
            except OSError as exc:
                self._drop_log(exc)
                raise

    def _await_answers(self) -> None:
        if self.awaits_nodes and self._expect_feedback and not self._nodes_dead:
            self._await_feedback()

    def _drop_log(self, exc: OSError) -> str:
        """The log writer failed (a full disk): stop logging, keep what reached the file; the fault."""
        recorder, self.recorder = self.recorder, None
        self.log_error = f"{recorder.path}: {exc.strerror or exc}"
        recorder.abandon(self.log_error)
        return f"log_write_failed: {self.log_error}"

    # ---- 1. read -----------------------------------------------------------------------
    def _read_frames(self) -> None:
        self._take(self.bus.recv(timeout=0))
        if self._expect_feedback:
            expected = self._sync_counter
            counters, missed = self._feedback_counter, self._missed_in_row
            if counters.count(expected) == len(counters):      # every drive answered: the usual tick
                self._all_answered = True
                if any(missed):
                    missed[:] = [0] * len(missed)
                return
            self._all_answered = False
            for j, counter in enumerate(counters):
                if counter == expected:
                    missed[j] = 0
                else:
                    self.counters.missed_feedback += 1
                    missed[j] += 1

    def _await_feedback(self) -> None:
        """Lockstep with external drives: tick k + 1 starts when all six have answered SYNC k.

        No per-tick deadline, so a busy host changes nothing the run does;
        only a drive silent for ``feedback_timeout_s`` of wall time (dead,
        or its process stopped) ends the wait, as the fault ``feedback_lost``.
        A stop request (a signal) is honoured while waiting."""
        expected = self._sync_counter
        deadline = time.monotonic() + self.feedback_timeout_s
        while any(c != expected for c in self._feedback_counter):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self._nodes_dead = True
                silent = [f"Drive{j + 1}" for j, c in enumerate(self._feedback_counter) if c != expected]
                self.sequencer.abort(f"feedback_lost: {', '.join(silent)} no answer to SYNC {expected} "
                                     f"within {self.feedback_timeout_s * 1e3:g} ms (wall clock)")
                return
            if self._stop_request is not None:
                return
            self._take(self.bus.recv(timeout=min(remaining, AWAIT_POLL_S)))

    def _reject(self, reason: Reject) -> None:
        key = reason.name.lower()
        self.counters.rejected[key] = self.counters.rejected.get(key, 0) + 1

    def _take(self, msg: can.Message | None) -> None:
        """``msg`` (``None``: nothing) and every frame waiting behind it: DriveFeedback through its
        typed decoder, anything else (or a refused DriveFeedback, whose rejection is then named)
        through :meth:`_on_frame`."""
        recv, recorder, decoders = self.bus.recv, self.recorder, self._feedback_decoders
        on_feedback, on_frame = self._on_feedback, self._on_frame
        while msg is not None:
            if recorder is not None:
                recorder.on_message_received(msg)
            typed = decoders.get(msg.arbitration_id)
            if typed is not None and (fields := typed[1](msg)) is not None:
                on_feedback(typed[0], fields)
            else:
                on_frame(msg)
            msg = recv(timeout=0)

    def _on_frame(self, msg: can.Message) -> None:
        frame_id = msg.arbitration_id
        try:
            if _FEEDBACK_FIRST <= frame_id <= _FEEDBACK_LAST and not msg.is_extended_id:
                joint, *fields = self.codec.drive_feedback_fields(msg)
                self._on_feedback(joint - 1, fields)
                return
            if frame_id == self._wps_status_id and not msg.is_extended_id:
                self._on_wps(self.codec.decode_wps_status(msg))
                return
            name, signals = self.codec.decode(msg, decode_choices=False)
        except FrameRejected as exc:
            self._reject(exc.rejection.reason)
            return
        kind = self._frame_kinds.get(name)
        if kind is _EMCY:
            self._on_emcy(name[5:], signals)
        elif kind is _HEARTBEAT:
            seen = self._heartbeat_seen
            seen[frame_id] = self.now_s()
            if self.inputs.nodes_missing:
                self.inputs.nodes_missing = tuple(n for n, i in self._node_ids if i not in seen)

    def _on_feedback(self, j: int, fields: Sequence[float]) -> None:
        """DriveFeedback of joint ``j + 1``: (actual position rad, statusword, counter, following error rad)."""
        actual_pos_rad, statusword, counter, following_error_rad = fields
        if counter != self._sync_counter and self._expect_feedback:
            self._reject(Reject.COUNTER_STALE)   # not the answer to the last SYNC: late or replayed
            return
        self._feedback_counter[j] = counter
        inputs = self.inputs
        inputs.statuswords[j] = statusword
        inputs.actual_rad[j] = actual_pos_rad
        fe = abs(following_error_rad)
        if fe > self.counters.max_following_error_rad:
            self.counters.max_following_error_rad = fe

    def _on_wps(self, status: WpsStatusFrame) -> None:
        rejection = self._wps_alive.check(status.counter)
        if rejection is not None:
            self._reject(rejection.reason)
            return
        w = self.wps
        w.state = self._choice("WpsStatus", "Wps_State", status.state)
        w.fault = self._choice("WpsStatus", "Wps_Fault", status.fault)
        w.arc_established = status.arc_established == 1
        w.wire_stick = status.wire_stick == 1
        w.current_a, w.voltage_v = float(status.current_a), float(status.voltage_v)
        now_s = self._wps_seen_s = self.now_s()
        power_fault = w.state == WPS_FAULT_STATE and w.fault not in SEQUENCE_HANDLED_WPS_FAULTS
        self.inputs.arc = ArcFeedback(arc_established=w.arc_established, wire_stick=w.wire_stick,
                                      power_source_fault=power_fault)
        seq = self.sequencer
        if seq.finished:
            return
        if power_fault:
            seq.abort(f"power_source: {w.fault}")
        elif (w.state in _WELDING_STATES and not self._arc_commanded
              and now_s - self._arc_off_since_s > UNCOMMANDED_ARC_GRACE_S):
            seq.abort(f"arc_uncommanded: the power source reports an arc ({w.state}) "
                      f"{(now_s - self._arc_off_since_s) * 1e3:.0f} ms after the arc command went OFF")

    def _choice(self, message: str, signal: str, raw: int) -> str:
        """The value-table name of raw value ``raw`` of a signal (the DBC's VAL_ entry), else the number as text."""
        raw = int(raw)
        names = self._choice_names.get((message, signal))
        if names is None:
            choices = self.codec.message(message).get_signal_by_name(signal).choices or {}
            names = self._choice_names[(message, signal)] = {value: str(name) for value, name in choices.items()}
        name = names.get(raw)
        return str(raw) if name is None else name

    def _on_emcy(self, node: str, signals: dict) -> None:
        code = self._choice(f"EMCY_{node}", "EMCY_ErrorCode", signals["EMCY_ErrorCode"])
        counters = self.counters
        counters.emcy.append({"t_s": round(self.now_s(), 6), "node": node, "code": code,
                              "register": int(signals["EMCY_ErrorRegister"])})
        counters.emcy_total += 1
        key = f"{node} {code}"
        counters.emcy_counts[key] = counters.emcy_counts.get(key, 0) + 1
        if node.startswith("Drive") and code != "NO_ERROR":
            self.sequencer.abort(f"drive_fault: {node} {code}")

    # ---- 2. monitor --------------------------------------------------------------------
    def _monitor(self) -> None:
        seq = self.sequencer
        if self._stop_request is not None:
            seq.abort(self._stop_request)
            self._stop_request = None
        if not self._expect_feedback or seq.finished:
            return
        # Each check looks at all nodes at once and names the first culprit only when there is one.
        if max(self._missed_in_row) >= FEEDBACK_LOSS_TICKS:
            for j, missed in enumerate(self._missed_in_row):
                if missed >= FEEDBACK_LOSS_TICKS:
                    seq.abort(f"feedback_lost: Drive{j + 1} silent for {missed} ticks")
                    return
        inputs = self.inputs
        w1, w2, w3, w4, w5, w6 = inputs.statuswords
        if (w1 | w2 | w3 | w4 | w5 | w6) & _STATUS_ALARMS:
            for j, word in enumerate(inputs.statuswords):
                if word & _STATUS_FAULT:
                    seq.abort(f"drive_fault: Drive{j + 1} statusword 0x{word:04X}")
                    return
                if word & _STATUS_FOLLOWING_ERROR:
                    seq.abort(f"following_error: joint {j + 1}")
                    return
        if self._all_answered and seq.state in _FOLLOWING_STATES:
            # The controller's own check: each drive's position against the setpoint of the SYNC it
            # answered (``out.q_rad`` until this tick's step), whatever the drive thinks of itself.
            a1, a2, a3, a4, a5, a6 = inputs.actual_rad
            q1, q2, q3, q4, q5, q6 = seq.out.q_rad
            limit = self.following_error_limit_rad
            if (abs(a1 - q1) > limit or abs(a2 - q2) > limit or abs(a3 - q3) > limit
                    or abs(a4 - q4) > limit or abs(a5 - q5) > limit or abs(a6 - q6) > limit):
                self._following_fault(seq)
                return
        now = self.now_s()
        if now - self._wps_seen_s > WPS_STATUS_TIMEOUT_S:
            seq.abort(f"power_source_silent: no WpsStatus for {(now - self._wps_seen_s) * 1e3:.0f} ms "
                      f"(sent every {WPS_STATUS_PERIOD_S * 1e3:g} ms)")
            return
        seen = self._heartbeat_seen
        if not seen:
            return
        if now - min(seen.values()) > self.heartbeat_timeout_s:
            for name, frame_id in self._node_ids:
                last = seen.get(frame_id)
                if last is not None and now - last > self.heartbeat_timeout_s:
                    seq.abort(f"heartbeat_lost: {name}")
                    return

    def _following_fault(self, seq: CellSequencer) -> None:
        limit_deg = math.degrees(self.following_error_limit_rad)
        for j, (actual, setpoint) in enumerate(zip(self.inputs.actual_rad, seq.out.q_rad)):
            error_deg = math.degrees(abs(actual - setpoint))
            if error_deg > limit_deg:
                seq.abort(f"following_error: joint {j + 1} is {error_deg:.3f} deg from its setpoint "
                          f"(motion.following_error_limit_deg = {limit_deg:g})")
                return

    # ---- 4. send -----------------------------------------------------------------------
    def _transmit(self, msg: can.Message) -> None:
        msg.timestamp = self.clock.now_ns() * 1e-9
        msg.channel = self._channel
        self.bus.send(msg)
        if self.recorder is not None:
            self.recorder.record_sent(msg)

    def _send(self, out) -> None:
        codec = self.codec
        k = next_counter(self._sync_counter)
        if out.nmt_start:
            self._transmit(codec.encode("NMT", {"NMT_Command": "START", "NMT_NodeId": 0}))
        self._transmit(codec.encode_joint_setpoints(out.q_rad, (out.ctrl,) * ids.JOINT_COUNT, k))
        self._transmit(codec.encode_sync(k))
        self._sync_counter = k
        if self.sequencer.state is not _IDLE:
            # From the NMT start on: the drives handle NMT before this SYNC (frames keep their
            # order on the bus) and answer it as operational nodes.
            self._expect_feedback = True
        raw = (out.arc_mode, out.current_a, out.voltage_v, out.wire_feed_m_min, out.crater_current_a,
               out.crater_voltage_v, out.crater_wire_feed_m_min)
        if raw != self._arc_raw:      # the setpoints at the DBC's resolution, recomputed when they change
            self._arc_raw = raw
            self._arc_fields = (int(out.arc_mode), round(out.current_a, 1), round(out.voltage_v, 2),
                                round(out.wire_feed_m_min, 2), round(out.crater_current_a, 1),
                                round(out.crater_voltage_v, 2), round(out.crater_wire_feed_m_min, 2))
        arc = self._arc_fields
        self._arc_age += 1
        if arc != self._last_arc or self._arc_age >= self._arc_period_ticks:
            self._transmit(codec.encode_arc_command(arc[0], self._arc_alive, *arc[1:]))
            self._arc_alive = next_counter(self._arc_alive)
            if self._last_arc is None or arc[0] != self._last_arc[0]:
                commanded = arc[0] in _ARC_MODES
                if self._arc_commanded and not commanded:
                    self._arc_off_since_s = self.now_s()
                self._arc_commanded = commanded
            self._last_arc = arc
            self._arc_age = 0
        if self.counters.ticks % self._heartbeat_ticks == 0:
            self._transmit(codec.encode("Heartbeat_Controller", {"HB_State": NMT_OPERATIONAL}))

    # ---- report ------------------------------------------------------------------------
    def report(self) -> dict[str, object]:
        seq = self.sequencer
        compute = self.compute.summary()
        lateness = self.lateness.summary()
        return {
            "result": "ok" if seq.state is CellState.DONE else "aborted",
            "fault": seq.fault,
            "fault_at_s": None if self.fault_at_s is None else round(self.fault_at_s, 6),
            "ticks": self.counters.ticks,
            "tick_hz": self.plan.program.motion.tick_hz,
            "overruns": self.clock.overruns,
            "missed_deadlines": self.clock.missed_deadlines,
            "missed_feedback": self.counters.missed_feedback,
            "tick_compute_us": {"p50": compute.p50_us, "p99": compute.p99_us, "p999": compute.p999_us,
                                "max": compute.max_us},
            "tick_lateness_us": {"p50": lateness.p50_us, "p99": lateness.p99_us, "p999": lateness.p999_us,
                                 "max": lateness.max_us},
            "timing": timing_section(self.lateness, self.clock),
            "arc_on_s": round(seq.arc_on_s, 6),
            "stitches": seq.stitches_done,
            "restarts": seq.arc_restarts,
            "passes": seq.passes_done,
            "max_following_error_rad": self.counters.max_following_error_rad,
            "rejected_frames": dict(self.counters.rejected),
            "emcy": list(self.counters.emcy),
            "emcy_total": self.counters.emcy_total,
            "emcy_counts": dict(self.counters.emcy_counts),
            "log_error": self.log_error,
            "emulated_s": round(self.counters.ticks * self.tick_s, 6),
            "wall_s": round(self.wall_s, 3),
            "final_state": seq.state.value,
        }
