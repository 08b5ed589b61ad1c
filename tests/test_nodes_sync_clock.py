"""``weldemu nodes --clock sync``: the node server steps once per SYNC, with node time from the SYNC count.

The server runs in the test's thread on a python-can virtual bus pair. Its wall clock is fake and
passes only while the server waits for a frame (``ScriptedBus``), so a controller's frames can arrive
at any wall time, and seconds of a dead controller cost no real time. Expectations come from the
design (docs/hil.md, Determinism): step n is the n-th SYNC, at node time n x period, with the frames
received up to and including that SYNC; a step's DriveFeedback goes out after its other frames; the
nodes' heartbeats follow their 0.1 s grid of node time from the boot-up at node time 0.
"""
from __future__ import annotations

import collections
import itertools
import math
import threading

import can
import pytest
from implementations import DRIVE_BANK, implementations

from canbus import ids
from canbus.bus import open_bus
from canbus.codec import CellCodec
from canbus.ids import ArcMode
from canbus.nodes import bank as bank_module
from canbus.nodes.nmt import NmtCommand, NmtState
from canbus.nodes.runner import build_nodes, serve_on_bus, union_filters
from canbus.nodes.served import SyncClock
from weldemu.cli import main as cli_main

CODEC = CellCodec()
HEARTBEAT_PERIOD_S = 0.1          # the emulated nodes' heartbeat producer time (canbus/nodes/nmt.py)
WATCHDOG_S = 0.020                # WpsConfig.watchdog_timeout_s, the power source's ArcCommand watchdog
POLL_S = 0.01                     # the server's longest wait for a frame
DEAD_MASTER_S = 2.0
SHUTDOWN, SWITCH_ON, ENABLE = 6, 7, 15
GAS_FROM_TICK = 40
FEEDBACK_IDS = frozenset(ids.drive_feedback_id(j) for j in range(1, ids.JOINT_COUNT + 1))
HEARTBEAT_IDS = {ids.heartbeat_id(ids.drive_node_id(j)) for j in range(1, ids.JOINT_COUNT + 1)} | {
    ids.heartbeat_id(ids.WPS_NODE_ID)}
WPS_STATUS_ID = CODEC.frame_id("WpsStatus")
EMCY_IDS = {CODEC.frame_id(f"EMCY_Drive{j}") for j in range(1, ids.JOINT_COUNT + 1)} | {CODEC.frame_id("EMCY_Wps")}
ARC_WATCHDOG, SYNC_TIMEOUT = 0xFF14, 0xFF01      # EMCY error codes (DBC value table)
_channels = itertools.count()


def controller_ticks(count: int) -> list[list[can.Message]]:
    """The frames of a lockstep controller's ticks 0 .. count-1, in its send order
    (firmware_py/controller.py): NMT START on tick 0, JointSetpoints k, SYNC k, then ArcCommand every
    4 ticks (OFF, GAS from GAS_FROM_TICK) and its heartbeat every 100; CiA 402 enable over ticks 0-29,
    the axes held at 0."""
    ticks = []
    arc_alive = 0
    for k in range(count):
        frames = [CODEC.encode("NMT", {"NMT_Command": int(NmtCommand.START), "NMT_NodeId": 0})] if k == 0 else []
        ctrl = SHUTDOWN if k < 10 else SWITCH_ON if k < 20 else ENABLE
        frames += [CODEC.encode_joint_setpoints([0.0] * ids.JOINT_COUNT, [ctrl] * ids.JOINT_COUNT, k % 256),
                   CODEC.encode_sync(k % 256)]
        if k % 4 == 0:
            mode = ArcMode.GAS if k >= GAS_FROM_TICK else ArcMode.OFF
            frames.append(CODEC.encode_arc_command(int(mode), arc_alive, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
            arc_alive = (arc_alive + 1) % 256
        if k % 100 == 0:
            frames.append(CODEC.encode("Heartbeat_Controller", {"HB_State": int(NmtState.OPERATIONAL)}))
        ticks.append(frames)
    return ticks


class ScriptedBus:
    """The node server's bus: a python-can virtual bus fed by a controller bus at scripted wall times.

    ``schedule`` lists (wall time, frames); wall time passes only in ``recv``: when nothing is waiting
    it moves to the next scheduled delivery within the timeout, else by the whole timeout. ``sent``
    records every frame the server sends with the wall time and the number of SYNCs it had received
    (its step). ``stop`` is set once wall time reaches ``end_s``.
    """

    def __init__(self, nodes, schedule, end_s: float) -> None:
        channel = f"sync-clock-{next(_channels)}"
        self.controller = open_bus("virtual", channel)
        self.inner = open_bus("virtual", channel, can_filters=union_filters(nodes))
        self.schedule = collections.deque(sorted(schedule, key=lambda item: item[0]))
        self.end_s = end_s
        self.wall_s = 0.0
        self.syncs = 0
        self.sent: list[tuple[float, int, can.Message]] = []
        self.stop = threading.Event()

    def clock(self) -> float:
        return self.wall_s

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg = self.inner.recv(timeout=0)
        if msg is None:
            if self.schedule and self.schedule[0][0] <= self.wall_s + timeout:
                at_s, frames = self.schedule.popleft()
                self.wall_s = max(self.wall_s, at_s)
                for frame in frames:
                    self.controller.send(frame)
                msg = self.inner.recv(timeout=0)
            else:
                self.wall_s += timeout
        if self.wall_s >= self.end_s:
            self.stop.set()
        if msg is not None and msg.arbitration_id == ids.SYNC_ID:
            self.syncs += 1
        return msg

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append((self.wall_s, self.syncs, msg))
        self.inner.send(msg, timeout)

    def shutdown(self) -> None:
        self.inner.shutdown()
        self.controller.shutdown()

    def steps(self) -> dict[int, list[can.Message]]:
        """The frames sent per step (0: the boot-up step before the first SYNC)."""
        out: dict[int, list[can.Message]] = collections.defaultdict(list)
        for _, step, msg in self.sent:
            out[step].append(msg)
        return out


def serve(schedule, end_s: float, *, period_s: float = 0.001, sync_clock: bool = True):
    """Serve all the nodes on a ``ScriptedBus`` until wall time ``end_s``."""
    nodes = build_nodes(CODEC)
    bus = ScriptedBus(nodes, schedule, end_s)
    clock = SyncClock(period_s, DEAD_MASTER_S) if sync_clock else None
    result = serve_on_bus(nodes, bus, bus.stop, poll_period_s=POLL_S, clock=clock, wall_clock=bus.clock)
    assert result.bus_error is None
    return bus


def at_once(ticks, at_s: float = 0.5):
    return [(at_s, [msg for frames in ticks for msg in frames])]


def beat_steps(bus: ScriptedBus, frame_id: int) -> list[int]:
    """The steps in which the node of heartbeat ``frame_id`` sent a heartbeat other than its boot-up."""
    return [step for _, step, msg in bus.sent if msg.arbitration_id == frame_id and msg.data[0] != NmtState.BOOTUP]


@pytest.mark.parametrize("period_ms", [1.0, 4.0])
def test_one_step_per_sync_at_node_time_sync_count_times_period(period_ms):
    ticks = 260
    bus = serve(at_once(controller_ticks(ticks)), end_s=1.0, period_s=period_ms * 1e-3)
    steps = bus.steps()
    # the boot-up (node time 0) before any SYNC, then nothing but what the SYNCs step
    assert sorted(msg.arbitration_id for msg in steps[0]) == sorted(HEARTBEAT_IDS)
    assert all(msg.data[0] == NmtState.BOOTUP for msg in steps[0])
    assert set(steps) <= set(range(ticks + 1))
    # every SYNC is answered by all six drives in its own step, once, with its counter
    for n in range(1, ticks + 1):
        answers = sorted((msg.arbitration_id, CODEC.decode_drive_feedback(msg).counter) for msg in steps[n]
                         if msg.arbitration_id in FEEDBACK_IDS)
        assert answers == [(ids.drive_feedback_id(j), (n - 1) % 256) for j in range(1, ids.JOINT_COUNT + 1)], n
    # heartbeats on the 0.1 s grid of node time = n x period: in the first step at or past each multiple
    expected = [math.ceil(round(m * HEARTBEAT_PERIOD_S / (period_ms * 1e-3), 9))
                for m in range(1, 1 + int(ticks * period_ms * 1e-3 / HEARTBEAT_PERIOD_S))]
    for frame_id in HEARTBEAT_IDS:
        assert beat_steps(bus, frame_id) == expected, hex(frame_id)


def test_frames_after_a_sync_wait_for_the_next_one():
    # ArcCommand GAS goes out after SYNC GAS_FROM_TICK: the power source takes it with the next SYNC,
    # in step GAS_FROM_TICK + 2 (step n is SYNC n - 1), and reports PREFLOW there.
    bus = serve(at_once(controller_ticks(60)), end_s=1.0)
    preflow = [step for _, step, msg in bus.sent if msg.arbitration_id == WPS_STATUS_ID
               and CODEC.decode_wps_status(msg).state == 1]
    assert preflow and preflow[0] == GAS_FROM_TICK + 2


@pytest.mark.parametrize("implementation", implementations(DRIVE_BANK))
def test_feedback_goes_out_last_in_every_step_bank_or_python_drives(implementation, monkeypatch):
    if implementation == "python":      # no C drive bank: the Python drives answer every SYNC
        monkeypatch.setattr(bank_module, "_drive_bank", None)
    direct = []       # steps whose feedback the drive bank handed to the server itself
    real = bank_module.DriveBank.feedback_to_send

    def recording(self, now_s):
        out = real(self, now_s)
        if out:
            direct.append(round(now_s / 0.001))
        return out

    monkeypatch.setattr(bank_module.DriveBank, "feedback_to_send", recording)
    bus = serve(at_once(controller_ticks(400)), end_s=1.0)
    mixed = 0
    for step, frames in bus.steps().items():
        kinds = [msg.arbitration_id in FEEDBACK_IDS for msg in frames]
        assert kinds == sorted(kinds), f"step {step}: {[hex(m.arbitration_id) for m in frames]}"
        mixed += any(kinds) and not all(kinds)
    if implementation == "c":   # both paths met: WpsStatus in bank steps (every 4 ms), heartbeats in the drives' polls
        status_steps = {step for _, step, msg in bus.sent if msg.arbitration_id == WPS_STATUS_ID}
        assert len(status_steps & set(direct)) > 50
    else:
        assert direct == []
    for step in (100, 200, 300):      # every node's heartbeat is due: the drives' poll sends their feedback
        assert step not in direct
        assert [msg.arbitration_id in HEARTBEAT_IDS for msg in bus.steps()[step]][:len(HEARTBEAT_IDS)] == \
            [True] * len(HEARTBEAT_IDS)
    assert mixed > 50


def test_the_wall_clock_between_syncs_changes_no_frame():
    # The same ticks, at once or spread over 300 s with gaps up to 1.9 s (under the dead-master limit):
    # the same frames, byte for byte. On the wall clock they differ (watchdogs, heartbeats).
    ticks = controller_ticks(300)
    gaps_s = [1.9 if k % 7 == 3 else 0.3 if k % 5 == 1 else 0.0 for k in range(len(ticks))]
    spread = [(0.5 + sum(gaps_s[:n]), frames) for n, frames in enumerate(ticks)]

    def frames(bus):
        return [(msg.arbitration_id, bytes(msg.data)) for _, _, msg in bus.sent]

    reference = frames(serve(at_once(ticks), end_s=1.0))
    assert frames(serve(spread, end_s=spread[-1][0] + 1.0)) == reference
    assert frames(serve(spread, end_s=spread[-1][0] + 1.0, sync_clock=False)) != reference


def test_a_dead_controller_is_caught_on_the_wall_clock_after_the_dead_master_limit():
    ticks = controller_ticks(120)
    last_s = 1.0 + DEAD_MASTER_S - 0.5        # the last tick comes late, but within the limit
    resume_s = last_s + DEAD_MASTER_S + 0.55
    resumed = [[CODEC.encode_sync(k % 256)] for k in range(120, 420)]
    bus = serve([(1.0, [m for frames in ticks[:-1] for m in frames]), (last_s, ticks[-1])]
                + [(resume_s, [m for frames in resumed for m in frames])], end_s=resume_s + 1.0)
    last_step = len(ticks)
    # silence from the last SYNC's step until the dead-master limit, then the watchdogs fire at once
    after = [(wall_s, msg) for wall_s, step, msg in bus.sent if step == last_step and wall_s > last_s]
    assert after and after[0][0] >= last_s + DEAD_MASTER_S
    first_s = after[0][0]
    assert first_s <= last_s + DEAD_MASTER_S + POLL_S + 1e-9
    trip = [(wall_s, CODEC.decode_wps_status(msg)) for wall_s, msg in after if msg.arbitration_id == WPS_STATUS_ID]
    assert trip[0][0] == first_s and (trip[0][1].state, trip[0][1].fault) == (7, 5)   # FAULT, WATCHDOG
    emcy = {(CODEC.decode(msg)[0], CODEC.decode(msg, decode_choices=False)[1]["EMCY_ErrorCode"])
            for wall_s, msg in after if wall_s == first_s and msg.arbitration_id in EMCY_IDS}
    assert ("EMCY_Wps", ARC_WATCHDOG) in emcy
    assert all((f"EMCY_Drive{j}", SYNC_TIMEOUT) in emcy for j in range(1, ids.JOINT_COUNT + 1))
    # on the wall clock meanwhile: one heartbeat at once (overdue), then its grid, every 0.1 s of wall time
    wps_beat = ids.heartbeat_id(ids.WPS_NODE_ID)
    fallback_beats = [wall_s for wall_s, msg in after if msg.arbitration_id == wps_beat]
    assert fallback_beats[0] == first_s and len(fallback_beats) >= 5
    on_grid = fallback_beats[1:]
    assert all(0.1 - POLL_S <= b - a <= 0.1 + POLL_S for a, b in zip(on_grid, on_grid[1:]))
    # SYNCs resume: node time goes on from where it stood, one period a SYNC (the grid, not backwards)
    resumed_beats = [step - last_step for step in beat_steps(bus, wps_beat) if step > last_step]
    assert resumed_beats and resumed_beats[0] <= 100
    assert all(b - a == 100 for a, b in zip(resumed_beats, resumed_beats[1:])) and len(resumed_beats) >= 2


def test_no_step_and_no_fallback_before_the_first_sync():
    # Before any SYNC there is no controller to lose: after the boot-up the nodes wait, however long;
    # the NMT START received meanwhile is delivered with the first SYNC, which they answer operational.
    nmt = CODEC.encode("NMT", {"NMT_Command": int(NmtCommand.START), "NMT_NodeId": 0})
    bus = serve([(1.0, [nmt]), (3 * DEAD_MASTER_S, [CODEC.encode_sync(0)])], end_s=3 * DEAD_MASTER_S + 1.0)
    before = [msg for wall_s, _, msg in bus.sent if wall_s < 3 * DEAD_MASTER_S]
    assert sorted(msg.arbitration_id for msg in before) == sorted(HEARTBEAT_IDS)
    first = [msg for _, step, msg in bus.sent if step == 1]
    assert sorted(msg.arbitration_id for msg in first if msg.arbitration_id in FEEDBACK_IDS) == sorted(FEEDBACK_IDS)


@pytest.mark.parametrize("args, message", [
    (["--sync-period-ms", "0"], "--sync-period-ms: must be finite and > 0 ms, got 0"),
    (["--sync-period-ms", "inf"], "--sync-period-ms: must be finite and > 0 ms, got inf"),
    (["--dead-master-ms", "-5"], "--dead-master-ms: must be finite and > 0 ms, got -5"),
    (["--dead-master-ms", "nan"], "--dead-master-ms: must be finite and > 0 ms, got nan"),
])
def test_cli_bad_clock_values_are_one_line_exit_2(capsys, args, message):
    assert cli_main(["nodes", "--interface", "virtual", "--channel", "sync-clock-cli", "--clock", "sync", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"weldemu nodes: error: {message}"]


def test_sync_clock_rejects_bad_periods():
    with pytest.raises(ValueError, match="period_s"):
        SyncClock(0.0)
    with pytest.raises(ValueError, match="dead_master_s"):
        SyncClock(0.001, math.inf)


@pytest.mark.parametrize("args, period_s, dead_s", [
    (["--clock", "sync"], 0.001, 4.0),
    (["--clock", "sync", "--cycle-ms", "4"], 0.004, 4.0),           # the SYNC period defaults to the cycle
    (["--clock", "sync", "--sync-period-ms", "2", "--dead-master-ms", "1500"], 0.002, 1.5),
    (["--clock", "wall"], None, None),
])
def test_cli_builds_the_clock_and_the_power_source_job(monkeypatch, args, period_s, dead_s):
    import weldemu.commands.nodes as nodes_command
    from canbus.nodes.runner import NodeStats, ServeResult

    served = {}

    def fake_serve(nodes, bus, stop, **kwargs):
        served.update(nodes=nodes, clock=kwargs["clock"])
        bus.shutdown()
        return ServeResult({node.name: NodeStats() for node in nodes})

    monkeypatch.setattr(nodes_command, "serve_on_bus", fake_serve)
    assert cli_main(["nodes", "--interface", "virtual", "--channel", "sync-clock-cli", "--only", "wps",
                     "--preflow-ms", "100", "--burnback-ms", "0", "--postflow-ms", "250", *args]) == 0
    clock = served["clock"]
    if period_s is None:
        assert clock is None
    else:
        assert (clock.period_s, clock.dead_master_s) == pytest.approx((period_s, dead_s))
    (wps,) = served["nodes"]
    assert (wps.config.preflow_s, wps.config.burnback_s, wps.config.postflow_s) == pytest.approx((0.1, 0.0, 0.25))
