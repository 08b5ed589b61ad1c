"""The cell's top-level state machine: enable, move, weld every pass, home.

IDLE → ENABLE (NMT start, CiA 402 shutdown → switch on → enable operation,
all six drives reporting *operation enabled*) → MOVE_TO_START (joint move to
the first pass's start) → WELD (the pass's stitch sequencer: preflow, arc
start with retries, weld with weave and dwell, crater, burnback, air moves,
postflow) → MOVE_BETWEEN (joint move to the next pass) / INTERPASS_WAIT →
... → HOME → DONE. Any fault → FAULT: the arc command goes OFF in the same
tick, the drives get quick stop, and the sequencer stays there.

Pure logic, no bus: :meth:`CellSequencer.step` takes this tick's
:class:`CellInputs` and returns the :class:`CellOutputs` the controller
encodes. Passes were proven executable by pre-flight; the live run still
solves IK every tick (``ik_nearest`` from the previous setpoint).
"""
from __future__ import annotations

import copy
import enum
from dataclasses import dataclass, field

from numpy.typing import ArrayLike

from canbus.errors import UserError
from canbus.ids import CTRL_ENABLE_OPERATION, CTRL_QUICK_STOP, CTRL_SHUTDOWN, CTRL_SWITCH_ON, Status
from firmware_py.job import PassRuntime
from firmware_py.kinematics import UnreachablePoseError
from firmware_py.motion import JointMove
from firmware_py.pattern.params import WeaveParams
from firmware_py.pattern.stitch import ArcFeedback, ArcMode, StitchCommand, StitchSequencer, StitchState
from firmware_py.preflight import FlightPlan

ENABLE_TIMEOUT_S = 1.0
BOOT_TIMEOUT_S = 2.0             # > 1 heartbeat period of nodes already running
JOINT_MOVE_SPEED_SCALE = 0.5   # air moves in joint space at half the joints' rated speed


class CellState(enum.Enum):
    # Members compare by identity, so identity hashing agrees with equality; Enum's own
    # hash (of the name) is a Python call per lookup, the per-tick handler dispatch's.
    __hash__ = object.__hash__

    IDLE = "IDLE"
    ENABLE = "ENABLE"
    MOVE_TO_START = "MOVE_TO_START"
    WELD = "WELD"
    MOVE_BETWEEN = "MOVE_BETWEEN"
    INTERPASS_WAIT = "INTERPASS_WAIT"
    HOME = "HOME"
    DONE = "DONE"
    FAULT = "FAULT"


# Speed (docs/run_speed.md): the per-tick code compares module-level names, never an enum member
# looked up on its class (the enum metaclass's attribute hook slows every lookup on the class).
_DONE, _FAULT = CellState.DONE, CellState.FAULT
_STITCH_WELD, _STITCH_CRATER, _STITCH_FAULT = StitchState.WELD, StitchState.CRATER, StitchState.FAULT
_STITCH_ARC_LOST = (StitchState.ARC_LOST_STOP, StitchState.RESTART_BACKUP)
_MODE_ARC_ON, _MODE_CRATER = ArcMode.ARC_ON, ArcMode.CRATER


@dataclass
class CellInputs:
    """What the controller read from the bus this tick."""

    statuswords: list[int] = field(default_factory=lambda: [0] * 6)
    actual_rad: list[float] = field(default_factory=lambda: [0.0] * 6)   # plain floats: set per frame
    arc: ArcFeedback = ArcFeedback()
    feed_hold: bool = False
    nodes_missing: tuple[str, ...] = ()      # nodes not heard from yet (boot-up/heartbeat)


@dataclass
class CellOutputs:
    """What the controller sends this tick (one object, updated in place)."""

    q_rad: list[float] = field(default_factory=lambda: [0.0] * 6)   # plain floats: packed every tick
    ctrl: int = int(CTRL_SHUTDOWN)
    nmt_start: bool = False
    arc_mode: ArcMode = ArcMode.OFF
    current_a: float = 0.0
    voltage_v: float = 0.0
    wire_feed_m_min: float = 0.0
    crater_current_a: float = 0.0
    crater_voltage_v: float = 0.0
    crater_wire_feed_m_min: float = 0.0


class CellSequencer:
    """See the module docstring. ``step`` once per tick."""

    def __init__(self, plan: FlightPlan) -> None:
        self.plan = plan
        self.robot = plan.robot
        self.tick_s = plan.program.motion.tick_s
        self.state = CellState.IDLE
        self.fault: str | None = None
        self.out = CellOutputs()
        self.pass_index = 0
        self.stitches_done = 0
        self.arc_restarts = 0               # arc losses in WELD answered by a restart
        self.passes_done = 0
        self.arc_on_ticks = 0
        self.stitch_state: StitchState | None = None
        self._runtime: PassRuntime | None = None
        self._crater_setpoints = (0.0, 0.0, 0.0)    # (A, V, m/min) of the pass being welded
        self._move: JointMove | None = None
        self._timer = 0
        self._ticks_in_state = 0
        self.stopping = False          # a controlled stop ($STOP) is under way
        self._stop_issued = False      # ... and the pass's stitch sequencer has been told
        self._hold_ticks = 0           # ticks of the current feed hold spent in WELD
        self._handlers = {state: getattr(self, f"_tick_{state.value.lower()}") for state in CellState}

    # ---- public ----------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        state = self.state
        return state is _DONE or state is _FAULT

    def abort(self, reason: str) -> None:
        """Fault now (E-stop, lost drive, SIGINT...): arc OFF and quick stop this very tick."""
        if self.state is CellState.FAULT:
            return
        self.fault = reason
        self.state = CellState.FAULT
        out = self.out
        out.ctrl = int(CTRL_QUICK_STOP)
        out.nmt_start = False
        self._arc_off()

    def request_stop(self) -> None:
        """Controlled end (console ``$STOP``): crater, arc off, depart, home; remaining passes skipped.

        Welding: the carrier decelerates, then crater fill in place. A
        joint move finishes first and then goes home; before motion
        (IDLE, ENABLE) the cell is DONE at once.
        """
        if self.finished or self.state is CellState.HOME:
            return
        self.stopping = True
        if self.state in (CellState.IDLE, CellState.ENABLE):
            self._arc_off()
            self._goto(CellState.DONE)
        elif self.state is CellState.INTERPASS_WAIT:
            self._start_move(self.out.q_rad, self.plan.q_home_rad, CellState.HOME)

    @property
    def weave_params(self) -> WeaveParams | None:
        """The weave parameters of the pass being welded (None outside WELD)."""
        return self._runtime.torch.weave.params if self._runtime is not None else None

    def request_weave(self, params: WeaveParams, at_cycle: int | None = None) -> bool:
        """Change the current pass's weave: validated now (UserError), applied at the next cycle
        boundary or the one completing cycle ``at_cycle``, blended in; False when that cycle has
        completed already (``WeaveGenerator.request_params``)."""
        if self._runtime is None:
            raise UserError("weave: no pass is being welded")
        return self._runtime.torch.weave.request_params(params, at_cycle)

    def pass_snapshot(self) -> PassRuntime | None:
        """A copy of the pass being welded (None outside WELD), to dry-run a weave change on.

        The seam geometry, the job and the sine table are read-only and shared: copying the
        seam's interpolants would cost milliseconds, the rest copies in about 0.3 ms.
        """
        runtime = self._runtime
        if runtime is None:
            return None
        shared = (runtime.job, runtime.job.seam, runtime.torch.seam, runtime.torch.weave.trig)
        return copy.deepcopy(runtime, {id(obj): obj for obj in shared})

    def step(self, inputs: CellInputs) -> CellOutputs:
        """Advance one tick."""
        self._ticks_in_state += 1
        self._handlers[self.state](inputs)
        mode = self.out.arc_mode
        if (mode is _MODE_ARC_ON or mode is _MODE_CRATER) and inputs.arc.arc_established:
            self.arc_on_ticks += 1      # arc time is burning time: ignition attempts are not in it
        return self.out

    # ---- states -----------------------------------------------------------------------
    def _goto(self, state: CellState) -> None:
        self.state = state
        self._ticks_in_state = 0

    def _tick_idle(self, inputs: CellInputs) -> None:
        """Wait for every node's boot-up or heartbeat (CANopen NMT master), then start them."""
        self.out.ctrl = int(CTRL_SHUTDOWN)
        self.out.q_rad = list(inputs.actual_rad)
        if not inputs.nodes_missing:
            self.out.nmt_start = True
            self._goto(CellState.ENABLE)
        elif self._ticks_in_state * self.tick_s > BOOT_TIMEOUT_S:
            self.abort(f"nodes_missing: no heartbeat from {', '.join(inputs.nodes_missing)} "
                       f"within {BOOT_TIMEOUT_S:g} s")

    def _tick_enable(self, inputs: CellInputs) -> None:
        out = self.out
        out.nmt_start = False
        out.q_rad = list(inputs.actual_rad)     # hold where the drives are: no jump on enable
        words = inputs.statuswords
        if all(w & Status.OPERATION_ENABLED for w in words):
            self._start_move(inputs.actual_rad, self.plan.passes[0].q_start, CellState.MOVE_TO_START)
            return
        if all(w & Status.SWITCHED_ON for w in words):
            out.ctrl = int(CTRL_ENABLE_OPERATION)
        elif all(w & Status.READY_TO_SWITCH_ON for w in words):
            out.ctrl = int(CTRL_SWITCH_ON)
        else:
            out.ctrl = int(CTRL_SHUTDOWN)
        if self._ticks_in_state * self.tick_s > ENABLE_TIMEOUT_S:
            slow = [j + 1 for j, w in enumerate(words) if not w & Status.OPERATION_ENABLED]
            self.abort(f"enable_timeout: drives {slow} not in operation enabled after {ENABLE_TIMEOUT_S:g} s")

    def _start_move(self, q_from: ArrayLike, q_to: ArrayLike, state: CellState) -> None:
        robot = self.robot
        self._move = JointMove.plan(q_from, q_to, robot.max_velocity_rad_s, robot.max_accel_rad_s2,
                                    speed_scale=JOINT_MOVE_SPEED_SCALE)
        self._goto(state)

    def _joint_move(self) -> bool:
        """One tick of the current joint move; True on its last tick."""
        assert self._move is not None
        t = self._ticks_in_state * self.tick_s
        self.out.q_rad = self._move.position(t).tolist()
        return t >= self._move.duration_s

    def _tick_move_to_start(self, inputs: CellInputs) -> None:
        if self._joint_move():
            self._at_pass_start(inputs)

    def _tick_move_between(self, inputs: CellInputs) -> None:
        if self._joint_move():
            self._at_pass_start(inputs)

    def _at_pass_start(self, inputs: CellInputs) -> None:
        """The joint move has arrived: weld, go home (controlled stop) or wait out a feed hold."""
        if self.stopping:
            self._start_move(self.out.q_rad, self.plan.q_home_rad, CellState.HOME)
        elif not inputs.feed_hold:
            self._begin_pass()

    def _tick_interpass_wait(self, inputs: CellInputs) -> None:
        if self._ticks_in_state * self.tick_s >= self.plan.passes[self.pass_index - 1].job.interpass_wait_s:
            self._start_move(self.out.q_rad, self.plan.passes[self.pass_index].q_start, CellState.MOVE_BETWEEN)

    def _tick_home(self, inputs: CellInputs) -> None:
        if self._joint_move():
            self._goto(CellState.DONE)

    def _tick_done(self, inputs: CellInputs) -> None:
        self._arc_off()

    def _tick_fault(self, inputs: CellInputs) -> None:
        self._arc_off()

    def _begin_pass(self) -> None:
        job = self.plan.passes[self.pass_index].job
        self._runtime = job.runtime(self.plan.program)
        crater = self.plan.program.crater
        self._crater_setpoints = (crater.current_a, crater.voltage_v, crater.crater_wire_feed_m_min(job.settings.arc))
        self._goto(CellState.WELD)

    def _tick_weld(self, inputs: CellInputs) -> None:
        runtime = self._runtime
        assert runtime is not None
        before = runtime.sequencer.state
        held = inputs.feed_hold or (self.stopping and not self._stop_issued)
        cmd, pose = runtime.step(inputs.arc, 0.0 if held else 1.0)
        self._operator_hold(runtime.sequencer, cmd, inputs.feed_hold)
        self.stitch_state = cmd.state
        after = runtime.sequencer.state
        if before is _STITCH_WELD and after is not _STITCH_WELD:
            if after is _STITCH_CRATER:                              # a stitch ends in its crater
                self.stitches_done += 1
            elif after in _STITCH_ARC_LOST:                          # arc lost, restart policy
                self.arc_restarts += 1
        out = self.out
        out.arc_mode = cmd.mode
        out.current_a, out.voltage_v, out.wire_feed_m_min = cmd.current_a, cmd.voltage_v, cmd.wire_feed_m_min
        out.crater_current_a, out.crater_voltage_v, out.crater_wire_feed_m_min = self._crater_setpoints
        try:
            out.q_rad = self.robot.ik_nearest_scalar(pose, out.q_rad)
        except UnreachablePoseError as exc:
            self.abort(f"ik_failed: {runtime.job.label} at {cmd.s_mm:.1f} mm: {exc}")
            return
        if runtime.sequencer.state is _STITCH_FAULT:
            self.abort(f"{runtime.sequencer.fault.value}: {runtime.job.label}")
            return
        if runtime.finished:
            self.passes_done += 1
            self.pass_index += 1
            self._runtime = None
            if self.pass_index >= len(self.plan.passes) or self.stopping:
                self._start_move(out.q_rad, self.plan.q_home_rad, CellState.HOME)
            elif runtime.job.interpass_wait_s > 0.0:
                self._goto(CellState.INTERPASS_WAIT)
            else:
                self._start_move(out.q_rad, self.plan.passes[self.pass_index].q_start, CellState.MOVE_BETWEEN)

    def _operator_hold(self, seq: StitchSequencer, cmd: StitchCommand, feed_hold: bool) -> None:
        """Feed hold and controlled stop in WELD, after this tick's step (docs/console.md).

        The carrier is first decelerated by the zero feed scale; once it
        stands still the crater is started: at once for a controlled stop
        and the ``arc_off`` policy, after ``feed_hold_max_s`` for
        ``hold_arc``. Releasing the hold resumes (re-ignition by overlap).
        """
        stopped_in_weld = seq.state is _STITCH_WELD and cmd.speed_mm_s == 0.0
        if self.stopping:
            if not self._stop_issued and (stopped_in_weld or seq.state is not StitchState.WELD):
                seq.stop_at_crater(finish=True)
                self._stop_issued = True
            return
        if not feed_hold:
            self._hold_ticks = 0
            seq.resume()
            return
        if seq.state is StitchState.WELD:
            self._hold_ticks += 1
            console = self.plan.program.console
            due = console.feed_hold == "arc_off" or self._hold_ticks * self.tick_s >= console.feed_hold_max_s
            if due and stopped_in_weld:
                seq.stop_at_crater(finish=False)

    def _arc_off(self) -> None:
        out = self.out
        out.arc_mode = ArcMode.OFF
        out.current_a = out.voltage_v = out.wire_feed_m_min = 0.0

    # ---- status ----------------------------------------------------------------------
    @property
    def seam_number(self) -> int:
        passes = self.plan.passes
        return passes[min(self.pass_index, len(passes) - 1)].job.seam_index + 1

    @property
    def arc_on_s(self) -> float:
        return self.arc_on_ticks * self.tick_s
