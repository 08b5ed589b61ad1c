"""The C drive bank (canbus.nodes.bank) gives the Python drives' frames, byte for byte.

Two lockstep runners take the same scripted controller frames, one with the
bank and one with the Python drives only (the reference); every frame they
send, and every drive's final state, must be equal. The scripts leave the
steady state in every way the bank hands back to Python (missed, stale,
jumping, corrupt setpoints, control bits leaving OPERATION_ENABLED, the three
drive faults, a fault reset, SYNC and heartbeat timeouts, NMT stop/start), and
the tests check that the bank did run for most ticks, so that both sides of
each hand-over are compared.
"""
from __future__ import annotations

import collections
import itertools
import math
import random
import struct
import sys

import pytest
from implementations import DRIVE_BANK, c_extension

from canbus.bus import open_bus
from canbus.codec import CellCodec, FrameRejected, fd_frame
from canbus.nodes import bank as bank_module
from canbus.nodes.cia402 import OPERATION_ENABLED
from canbus.nodes.drive import DriveConfig
from canbus.nodes.faults import parse_fault
from canbus.nodes.runner import LockstepRunner, build_nodes
from canbus.nodes.servo import ServoLimits

if sys.implementation.name != "cpython":
    pytest.skip("the C bank uses CPython's C API (setup.py builds it on CPython only)", allow_module_level=True)
c_extension(DRIVE_BANK)    # skips where WELDEMU_NO_C turns it off; an extension pip did not build fails

CODEC = CellCodec()
CYCLE_S = 0.001
_channels = itertools.count()

SHUTDOWN, SWITCH_ON, ENABLE, FAULT_RESET = 6, 7, 15, 16


class Twin:
    """The same frames to a runner with the bank and to one without."""

    def __init__(self, config: DriveConfig | None = None, initial_rad=(0.1, -0.4, 0.7, 0.0, 1.2, -2.0),
                 faults=()) -> None:
        self.sides = []
        for bank in (True, False):
            channel = f"drive-bank-{next(_channels)}"
            controller, node_bus = open_bus("virtual", channel), open_bus("virtual", channel)
            nodes = build_nodes(CODEC, faults=faults, drive_config=config, initial_positions_rad=initial_rad)
            self.sides.append((controller, LockstepRunner(node_bus, nodes, bank=bank), nodes))
        assert self.sides[0][1].bank is not None and self.sides[1][1].bank is None
        self.tick = 0
        self.engaged_ticks = 0
        self.releases = 0

    @property
    def bank(self):
        return self.sides[0][1].bank

    def close(self) -> None:
        for controller, runner, _ in self.sides:
            controller.shutdown()
            runner.bus.shutdown()

    def step(self, frames) -> None:
        """Send ``frames`` to both sides, step both, compare what they sent."""
        sent = []
        for controller, runner, _ in self.sides:
            for msg in frames:
                controller.send(msg)
            was_engaged = runner.bank is not None and runner.bank.engaged
            runner.step(self.tick * CYCLE_S)
            if runner.bank is not None:
                self.engaged_ticks += runner.bank.engaged
                self.releases += was_engaged and not runner.bank.engaged
            received = []
            while (msg := controller.recv(timeout=0)) is not None:
                received.append((msg.arbitration_id, bytes(msg.data)))
            sent.append(received)
        assert sent[0] == sent[1], f"tick {self.tick}: bank {sent[0]} != python {sent[1]}"
        self.tick += 1

    def assert_same_drives(self) -> None:
        banked, reference = self.sides[0][2], self.sides[1][2]
        self.sides[0][1].hand_back()
        for a, b in zip(banked, reference):
            assert a.rejected == b.rejected and a.ignored == b.ignored, a.name
            if a.name.startswith("drive"):
                assert (a.state, a.servo.position_rad, a.servo.velocity_rad_s, a.servo.acceleration_rad_s2,
                        a.target_rad, a.missed_setpoints, a.statusword(), a._sp_counter.last,
                        a._sp_counter.lost, a.machine.fault_reset_level) == \
                       (b.state, b.servo.position_rad, b.servo.velocity_rad_s, b.servo.acceleration_rad_s2,
                        b.target_rad, b.missed_setpoints, b.statusword(), b._sp_counter.last,
                        b._sp_counter.lost, b.machine.fault_reset_level), a.name


@pytest.fixture
def make_twin():
    """``make_twin(**kwargs)``: a ``Twin``, closed at the end of the test."""
    twins = []

    def make(**kwargs) -> Twin:
        twins.append(Twin(**kwargs))
        return twins[-1]
    yield make
    for twin in twins:
        twin.close()


def nmt(command: int):
    return CODEC.encode("NMT", {"NMT_Command": command, "NMT_NodeId": 0})


def heartbeat():
    return CODEC.encode("Heartbeat_Controller", {"HB_State": 5})


def setpoints(targets, ctrl, counter):
    ctrl6 = [ctrl] * 6 if isinstance(ctrl, int) else list(ctrl)
    return CODEC.encode_joint_setpoints(targets, ctrl6, counter % 256)


def sync(counter):
    return CODEC.encode_sync(counter % 256)


class Script:
    """A controller: NMT start, the enable sequence, then targets along ``trajectory(t)`` (``t`` counts
    the ticks that sent it), shifted to start where the axes stand (``anchor``)."""

    def __init__(self, twin: Twin, trajectory) -> None:
        self.twin = twin
        self.trajectory = trajectory
        self.counter = 0
        self.ctrl = SHUTDOWN
        self.t = 0
        self.offset = [0.0] * 6

    def targets(self):
        return [q + o for q, o in zip(self.trajectory(self.t), self.offset)]

    def positions(self):
        return [d.servo.position_rad for d in self.twin.sides[1][2][:6]]

    def anchor(self) -> None:
        """Continue the trajectory from the reference axes' positions."""
        self.offset = [p - q for p, q in zip(self.positions(), self.trajectory(self.t))]

    def tick(self, *, ctrl=None, send_setpoints=True, send_sync=True, counter_step=1, extra=(),
             heartbeat_due=True, targets=None):
        twin = self.twin
        frames = list(extra)
        if heartbeat_due and twin.tick % 100 == 0:
            frames.append(heartbeat())
        self.counter += counter_step
        if send_setpoints:
            if targets is None:
                targets = self.targets()
                self.t += 1
            frames.append(setpoints(targets, self.ctrl if ctrl is None else ctrl, self.counter))
        if send_sync:
            frames.append(sync(self.counter))
        twin.step(frames)

    def start(self) -> None:
        """Boot-up, NMT start, the enable sequence holding the axes where they stand."""
        self.twin.step([])                      # boot-up: pre-operational
        self.twin.step([nmt(1), heartbeat()])
        self.enable()

    def enable(self, first=()) -> None:
        for self.ctrl in (*first, SHUTDOWN, SWITCH_ON, ENABLE):
            for _ in range(3):
                self.tick(targets=self.positions())
        self.anchor()


def wander(seed: int, start, speed_rad_s: float):
    """Smooth random targets from rest: each joint a sum of three ``A (1 - cos(w t))``, at most
    ``speed_rad_s`` fast."""
    rng = random.Random(seed)
    waves = [[rng.uniform(1.0, 6.0) for _ in range(3)] for _ in range(6)]

    def at(t: int):
        seconds = t * CYCLE_S
        return [q0 + sum(speed_rad_s / (3 * w) * (1.0 - math.cos(w * seconds)) for w in joint)
                for q0, joint in zip(start, waves)]
    return at


START = (0.1, -0.4, 0.7, 0.0, 1.2, -2.0)


def assert_steady_wander(twin: Twin, seed: int, speed_rad_s: float, ticks: int) -> None:
    """Wander for ``ticks`` ticks: banked nearly throughout, with the Python drives' state and frames."""
    script = Script(twin, wander(seed, START, speed_rad_s=speed_rad_s))
    script.start()
    for _ in range(ticks):
        script.tick()
    assert twin.engaged_ticks > ticks - 50
    twin.assert_same_drives()


@pytest.mark.parametrize("seed", range(3))
def test_steady_motion_gives_the_python_frames(make_twin, seed):
    assert_steady_wander(make_twin(initial_rad=START), seed, speed_rad_s=2.5, ticks=1500)


def test_drives_left_out_of_the_bank_keep_their_joints(make_twin):
    # drive3 has an injection: the bank takes drives 1, 2, 4, 5, 6 and must read their own joints.
    twin = make_twin(initial_rad=START, faults=[parse_fault("drive3:bias=0.001")])
    assert [d.joint for d in twin.bank.drives] == [1, 2, 4, 5, 6]
    assert_steady_wander(twin, 11, speed_rad_s=2.0, ticks=300)


def test_every_hand_over_gives_the_python_frames(make_twin):
    twin = make_twin(initial_rad=START)
    script = Script(twin, wander(7, START, speed_rad_s=1.0))
    script.start()
    run = script.tick

    def steady(n):
        for _ in range(n):
            run()
    def handed_over(action, *args, **kwargs):
        """``action`` must end a stretch of banked ticks with a hand-over to the Python drives."""
        assert twin.bank.engaged
        releases = twin.releases
        action(*args, **kwargs)
        assert twin.releases == releases + 1
    steady(20)
    handed_over(run, send_setpoints=False)               # missed setpoint: warning bit, held target
    steady(10)
    handed_over(run, counter_step=3)                     # counter jump: rejected, resynchronised
    steady(10)
    handed_over(twin.step, [setpoints(script.targets(), ENABLE, script.counter)])   # stale, no SYNC
    steady(10)
    corrupt = setpoints(script.targets(), ENABLE, script.counter + 1)
    corrupt.data[3] ^= 0x40
    handed_over(run, extra=[corrupt])                    # bad CRC ahead of the good frame
    steady(10)
    run(ctrl=ENABLE | FAULT_RESET)                       # fault-reset level up, still enabled: banked
    assert twin.bank.engaged
    steady(5)
    handed_over(run, ctrl=SWITCH_ON)                     # leaves OPERATION_ENABLED
    script.enable()
    steady(10)
    for _ in range(3):
        run(ctrl=ENABLE | FAULT_RESET)                   # the fault-reset bit held high while banked
    here = script.targets()
    handed_over(run, ctrl=ENABLE | FAULT_RESET, targets=[here[0] + 0.2, *here[1:]])  # VELOCITY_LIMIT, joint 1
    for _ in range(30):                                  # braking to a stop; the bit still high:
        run(ctrl=SHUTDOWN | FAULT_RESET, targets=script.positions())   # no rising edge, no reset
    script.enable(first=(SHUTDOWN, FAULT_RESET))
    steady(10)

    def no_sync(ticks):
        for _ in range(ticks):
            run(send_setpoints=False, send_sync=False)
    handed_over(no_sync, 15)                             # SYNC timeout: quick stop
    script.enable()
    steady(10)
    here = script.targets()
    handed_over(run, targets=[*here[:5], 7.0])           # POSITION_LIMIT fault on joint 6
    for _ in range(30):
        run(ctrl=SHUTDOWN, targets=script.positions())
    script.enable(first=(FAULT_RESET,))
    steady(10)

    def silent_controller(ticks):
        for _ in range(ticks):
            run(heartbeat_due=False)
    handed_over(silent_controller, 300)                  # controller heartbeat lost
    run(extra=[heartbeat()], ctrl=SHUTDOWN, targets=script.positions())     # it returns
    script.enable(first=(FAULT_RESET,))
    steady(10)
    handed_over(twin.step, [nmt(2)])                     # NMT stop, then start again
    twin.step([nmt(1), heartbeat()])
    script.enable()
    steady(10)
    assert twin.engaged_ticks > 300
    twin.assert_same_drives()


def test_frames_the_runner_sends_for_the_bank_keep_the_python_order(make_twin):
    # While banked, the runner sends the bank's DriveFeedback itself unless a drive's own heartbeat
    # is due or two SYNCs came in one step: either must give the Python drives' frames in their order.
    # Controller heartbeats, apart from the drives' heartbeats and on them, move the watchdog deadline
    # the bank keeps: the bank must stay engaged past the first one's deadline.
    twin = make_twin(initial_rad=START)
    script = Script(twin, wander(9, START, speed_rad_s=1.5))
    script.start()
    engaged = []
    for tick in range(450):
        beat = tick % 100 in (37, 0)
        script.tick(heartbeat_due=False, extra=[heartbeat()] if beat else [])
        if tick % 50 == 20:                  # two cycles' frames before one step
            first = setpoints(script.targets(), ENABLE, script.counter + 1)
            script.t += 1
            script.tick(heartbeat_due=False, extra=[first, sync(script.counter + 1)], counter_step=2)
        engaged.append(twin.bank.engaged)
    assert all(engaged[10:])
    twin.assert_same_drives()


def test_fault_reset_level_is_handed_back(make_twin):
    # The level of the fault-reset bit matters at the first control word evaluated in FAULT. Silence
    # (no SYNC, setpoints or heartbeat) leads there with none evaluated: SYNC timeout, quick stop,
    # heartbeat lost, fault; then a control word with the bit still high must not reset the fault.
    twin = make_twin(initial_rad=START)
    script = Script(twin, wander(5, START, speed_rad_s=0.5))
    script.start()
    for _ in range(20):
        script.tick(ctrl=ENABLE | FAULT_RESET)
    assert twin.bank.engaged
    for _ in range(400):
        twin.step([])
    reference = twin.sides[1][2]
    assert all(d.state.name == "FAULT" for d in reference[:6])
    for _ in range(5):
        script.tick(ctrl=ENABLE | FAULT_RESET, extra=[heartbeat()], targets=script.positions())
    assert all(d.state.name == "FAULT" for d in reference[:6])
    twin.assert_same_drives()


def test_following_error_fault_gives_the_python_frames(make_twin):
    # A slow servo: each cycle's step is within the jump limit, but the axis lags beyond the window.
    config = DriveConfig(servo=ServoLimits(velocity_max_rad_s=3.0, acceleration_max_rad_s2=2.0))
    twin = make_twin(config=config, initial_rad=START)
    script = Script(twin, wander(3, START, speed_rad_s=2.8))
    script.start()
    for _ in range(400):
        script.tick()
    reference = twin.sides[1][2]
    assert any(d.state is not OPERATION_ENABLED for d in reference[:6])    # the fault did happen
    assert twin.engaged_ticks > 20
    twin.assert_same_drives()


def test_bank_is_not_used_where_it_does_not_apply():
    jerk = DriveConfig(servo=ServoLimits(jerk_max_rad_s3=1000.0))
    assert bank_module.DriveBank.for_nodes(build_nodes(CODEC, drive_config=jerk)) is None
    unfiltered = open_bus("virtual", "drive-bank-unfiltered")
    try:
        assert LockstepRunner(unfiltered, build_nodes(CODEC), filtered=False).bank is None
    finally:
        unfiltered.shutdown()


def _setpoints_payload(rng: random.Random, counter: int) -> bytes:
    """A JointSetpoints payload with the right CRC, positions up to just past the field's range (the
    DBC's ±12.566371 rad is raw ±12,566,371), random control bits, pad byte and counter."""
    limit = 12_566_371
    def raw() -> int:
        if rng.random() < 0.9:
            return rng.randint(-limit, limit)
        return rng.choice((rng.randint(-limit - 2, -limit + 2), rng.randint(limit - 2, limit + 2),
                           rng.randint(-2**31, 2**31 - 1)))
    raws = [raw() for _ in range(6)]
    ctrl_word = rng.getrandbits(32)                  # SP_Ctrl1..6 in bits 0..29, two spare bits
    body = struct.pack("<6iIBB", *raws, ctrl_word, counter % 256, rng.getrandbits(8))
    return body + CODEC.crc_of("JointSetpoints", body + b"\0\0").to_bytes(2, "little")


def test_the_core_decodes_setpoints_as_the_codec_does():
    # setpoints_payload against the codec's path (decode_joint_setpoints, then setpoints): the same
    # verdict on every payload and the same drive state after it; valid frames, positions at and
    # beyond the range, corrupted bytes (CRC), wrong lengths, and alive counters out of step.
    drives = [n for n in build_nodes(CODEC) if n.name.startswith("drive")]
    cores = [bank_module.DriveBank(drives).core for _ in range(2)]
    for core in cores:
        for j in range(6):
            core.load(j, (0.1 * j, 0.0, 0.0, 0.1 * j, 0.1 * j, 0, 0, False))
    rng = random.Random(4)
    last = 0            # the counter of the last frame the drives took
    verdicts = collections.Counter()
    for _ in range(4000):
        counter = last + rng.choice((1, 1, 1, 2, 3, 0))
        data = bytearray(_setpoints_payload(rng, counter))
        kind = rng.random()
        if kind < 0.1:
            data[rng.randrange(32)] ^= 1 << rng.randrange(8)
        elif kind < 0.15:
            data = data[:rng.choice((0, 31))] if rng.random() < 0.5 else data + b"\0"
        taken = cores[0].setpoints_payload(bytes(data))
        try:
            decoded = CODEC.decode_joint_setpoints(fd_frame(CODEC.frame_id("JointSetpoints"), data, 0.0))
        except FrameRejected as exc:
            verdicts[exc.rejection.reason.name] += 1
            assert not taken
        else:
            assert taken == cores[1].setpoints(decoded.counter, decoded.positions_rad, decoded.ctrl)
            verdicts["taken" if taken else "counter"] += 1
            last = counter if taken else last
        assert [cores[0].state(j) for j in range(6)] == [cores[1].state(j) for j in range(6)]
    # every verdict was met often
    assert min(verdicts[name] for name in ("taken", "counter", "CRC", "LENGTH", "DECODE")) > 50, verdicts


def test_the_cells_dbc_setpoints_are_decoded_by_the_core():
    bus = open_bus("virtual", "drive-bank-payload")
    try:
        assert LockstepRunner(bus, build_nodes(CODEC)).bank.decodes_setpoints
    finally:
        bus.shutdown()
