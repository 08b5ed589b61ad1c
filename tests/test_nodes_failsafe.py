"""Fail-safe behaviour of the emulated nodes (issue 20, node side).

* No injection the parser accepts makes a node raise: a reported position
  that DF<n>_ActualPos cannot carry is sent as the range's limit and is a
  drive fault (statusword FAULT, EMCY POSITION_LIMIT), in the Python drive
  and through the C drive bank alike; a bias that leaves the range at every
  position within the drive's limits is refused when the drive is built.
* The power source obeys an OFF whatever its alive counter, and one foreign
  ArcCommand costs the controller at most its next frame.
* Every numeric part of an injection spec is checked, with one line naming it.
* End to end through ``weldemu run``: no traceback, exit 2 or 3, the arc
  commanded OFF last.

Expectations come from the DBC (read with cantools), the injected values and
the CiA 301/402 codes, not from the nodes' code.
"""
from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

import can
import cantools
import pytest
from implementations import DRIVE_BANK, requires_c

from canbus import ids
from canbus.bus import open_bus
from canbus.codec import CellCodec
from canbus.crc import next_counter
from canbus.errors import UserError
from canbus.nodes.bench import LockstepBench
from canbus.nodes.drive import DriveConfig, DriveNode
from canbus.nodes.faults import parse_fault, parse_faults
from canbus.nodes.nmt import NmtCommand
from canbus.nodes.runner import LockstepRunner, build_nodes
from canbus.nodes.wps import WpsConfig, WpsNode

ROOT = Path(__file__).resolve().parent.parent
DB = cantools.database.load_file(str(ROOT / "dbc" / "weld_cell.dbc"))
CODEC = CellCodec()
POS_MAX_RAD = DB.get_message_by_name("DriveFeedback1").get_signal_by_name("DF1_ActualPos").maximum
POS_MAX_URAD = round(POS_MAX_RAD * 1e6)
assert (POS_MAX_RAD, POS_MAX_URAD) == (12.566371, 12566371)     # the DBC's +-720 deg at 1 urad

# CiA 402 controlwords, statusword fault bit; CiA 301 EMCY of a device-profile error.
SHUTDOWN, SWITCH_ON, ENABLE = 6, 7, 15
STATUS_FAULT = 0x0008
EMCY_POSITION_LIMIT, REGISTER_DEVICE_PROFILE = 0x8612, 0x01 | 0x20
DF1_ID, EMCY_DRIVE1_ID = 0x182, 0x082


def decode(msg: can.Message) -> dict:
    return DB.decode_message(msg.arbitration_id, msg.data, decode_choices=False)


def info_value_urad(info: int) -> int:
    """EMCY_Info bits 0..31 of a drive: a signed value in urad."""
    low = info & 0xFFFFFFFF
    return low - (1 << 32) if low & 0x80000000 else low


# -- A. drives: positions the feedback field cannot carry ------------------------------------------
class Drive1:
    """Drive 1 alone on a bench (Python path: the bench's runner is unfiltered, so no bank)."""

    def __init__(self, inject: tuple[str, ...]) -> None:
        self.bench = LockstepBench(CODEC, [DriveNode(1, CODEC, None, parse_faults(inject))])
        self.bench.step()
        self.bench.nmt(NmtCommand.START)
        self.bench.step()

    def tick(self, ctrl: int = SHUTDOWN) -> tuple[dict, list[dict]]:
        """One setpoints + SYNC cycle: (DriveFeedback1 signals, EMCY_Drive1 signals) it answers."""
        self.bench.setpoints([0.0] * 6, ctrl)
        self.bench.sync()
        frames = self.bench.step()
        feedback = [decode(f) for f in frames if f.arbitration_id == DF1_ID]
        assert len(feedback) == 1
        return feedback[0], [decode(f) for f in frames if f.arbitration_id == EMCY_DRIVE1_ID]

    def close(self) -> None:
        self.bench.close()


@pytest.mark.parametrize("bias_rad", [15.0, -15.0])
def test_a_bias_beyond_the_field_is_reported_at_its_limit_as_a_fault(bias_rad):
    drive = Drive1((f"drive1:bias={bias_rad}",))
    try:
        counter = drive.bench.tick % 256
        feedback, emcy = drive.tick()
        assert feedback["DF1_ActualPos"] == pytest.approx(POS_MAX_RAD * (1 if bias_rad > 0 else -1), abs=1e-9)
        assert feedback["DF1_Statusword"] & STATUS_FAULT
        assert len(emcy) == 1
        assert (emcy[0]["EMCY_ErrorCode"], emcy[0]["EMCY_ErrorRegister"]) == (EMCY_POSITION_LIMIT,
                                                                               REGISTER_DEVICE_PROFILE)
        assert info_value_urad(emcy[0]["EMCY_Info"]) == round(bias_rad * 1e6)      # the unsaturated value
        assert emcy[0]["EMCY_Info"] >> 32 == counter
        for _ in range(20):                     # still out of range: saturated, faulted, announced once
            feedback, emcy = drive.tick()
            assert abs(feedback["DF1_ActualPos"]) == pytest.approx(POS_MAX_RAD, abs=1e-9)
            assert feedback["DF1_Statusword"] & STATUS_FAULT and emcy == []
    finally:
        drive.close()


def test_noise_that_leaves_the_field_faults_from_its_first_such_sample():
    drive = Drive1(("drive1:noise=10@0.05s",))
    try:
        rows = [drive.tick() for _ in range(200)]
    finally:
        drive.close()
    saturated = [k for k, (fb, _) in enumerate(rows) if abs(fb["DF1_ActualPos"]) == pytest.approx(POS_MAX_RAD)]
    assert saturated, "10 rad of noise leaves +-12.57 rad about one sample in five"
    first = saturated[0]
    for fb, emcy in rows[:first]:               # in range (exact 0 before the noise starts): no fault
        assert abs(fb["DF1_ActualPos"]) < POS_MAX_RAD and not fb["DF1_Statusword"] & STATUS_FAULT and not emcy
    assert all(fb["DF1_Statusword"] & STATUS_FAULT for fb, _ in rows[first:])
    emcy = [e for _, frames in rows for e in frames]
    assert [e["EMCY_ErrorCode"] for e in emcy] == [EMCY_POSITION_LIMIT]
    assert abs(info_value_urad(emcy[0]["EMCY_Info"])) > POS_MAX_URAD
    assert rows[first][1] == emcy and emcy[0]["EMCY_Info"] >> 32 == rows[first][0]["DF1_Counter"]


def test_noise_that_overflows_to_inf_or_nan_is_reported_at_a_limit():
    # Samples of 1e308 rad overflow to +-inf, and opposite infinities sum to NaN: with the drive's seed
    # the first infinite report comes at the 2nd SYNC, the first NaN at the 363rd.
    drive = Drive1(("drive1:noise=1e308", "drive1:noise=1e308"))
    try:
        rows = [drive.tick() for _ in range(400)]
    finally:
        drive.close()
    assert all(abs(fb["DF1_ActualPos"]) == pytest.approx(POS_MAX_RAD) and fb["DF1_Statusword"] & STATUS_FAULT
               for fb, _ in rows)
    emcy = [e for _, frames in rows for e in frames]
    assert len(emcy) == 1 and abs(info_value_urad(emcy[0]["EMCY_Info"])) >= POS_MAX_URAD


LIMITS = f"[{-POS_MAX_RAD:.6f}, {POS_MAX_RAD:.6f}] at every position within its limits [-6.283185, 6.283185]"


@pytest.mark.parametrize("spec, message", [
    ("drive1:bias=20", f"--inject drive1:bias=20: bias 20 rad puts joint 1 outside DF1_ActualPos's range {LIMITS}"),
    ("drive4:bias=-18.85@2s",
     f"--inject drive4:bias=-18.85@2s: bias -18.85 rad puts joint 4 outside DF4_ActualPos's range {LIMITS}"),
])
def test_a_bias_beyond_the_field_at_every_position_is_refused_when_built(spec, message):
    with pytest.raises(UserError) as caught:
        build_nodes(CODEC, faults=parse_faults([spec]))
    assert str(caught.value) == message


def test_a_bias_the_field_can_carry_somewhere_within_the_limits_is_accepted():
    # 12.566371 + 2 pi = 18.849556: below it some position within +-2 pi still reports in range.
    for spec in ("drive1:bias=18.849", "drive1:bias=-18.849"):
        assert len(build_nodes(CODEC, faults=parse_faults([spec]))) == 7


@pytest.mark.parametrize("initial_deg, message", [
    ("721,0,0,0,0,0", "--initial-deg: joint 1 at 721 deg is outside DF1_ActualPos's range [-720, 720] deg"),
    ("0,0,0,0,0,-1e4", "--initial-deg: joint 6 at -10000 deg is outside DF6_ActualPos's range [-720, 720] deg"),
])
def test_a_power_up_position_no_feedback_can_carry_is_one_line_exit_2(initial_deg, message):
    done = subprocess.run([sys.executable, "-m", "weldemu", "nodes", "--interface", "virtual", "--channel",
                           "failsafe-initial", "--duration", "0.1", "--initial-deg", initial_deg],
                          capture_output=True, text=True, timeout=60)
    assert (done.returncode, done.stdout, done.stderr.splitlines()) == (2, "", [f"weldemu nodes: error: {message}"])


def test_a_power_up_position_at_the_field_limit_is_accepted():
    nodes = build_nodes(CODEC, initial_positions_rad=[POS_MAX_RAD, -POS_MAX_RAD, 0, 0, 0, 0])
    assert len(nodes) == 7


@pytest.mark.parametrize("flag", ["--setpoint-timeout-ms", "--sync-timeout-ms", "--heartbeat-timeout-ms",
                                  "--watchdog-ms", "--ignition-timeout-ms", "--status-period-ms", "--cycle-ms",
                                  "--poll-ms", "--burnback-ms"])
def test_no_node_timer_takes_an_infinite_time(flag):
    # An infinite watchdog would be a watchdog switched off; an infinite poll would stop every timer.
    done = subprocess.run([sys.executable, "-m", "weldemu", "nodes", "--interface", "virtual", "--channel",
                           "failsafe-inf", "--duration", "0.1", flag, "inf"], capture_output=True, text=True, timeout=60)
    relation = ">=" if flag == "--burnback-ms" else ">"
    assert (done.returncode, done.stderr.splitlines()) == (
        2, [f"weldemu nodes: error: {flag}: must be finite and {relation} 0 ms, got inf"])


class BankTwin:
    """The same frames to a runner with the C drive bank and to one without (the Python reference)."""

    _channels = itertools.count()

    def __init__(self, config: DriveConfig, initial_rad: list[float]) -> None:
        self.sides = []
        for bank in (True, False):
            channel = f"failsafe-bank-{next(self._channels)}"
            controller, node_bus = open_bus("virtual", channel), open_bus("virtual", channel)
            nodes = build_nodes(CODEC, drive_config=config, initial_positions_rad=initial_rad)
            self.sides.append((controller, LockstepRunner(node_bus, nodes, bank=bank), nodes))
        assert self.sides[0][1].bank is not None and self.sides[1][1].bank is None
        self.tick = 0
        self.counter = 0

    def step(self, frames: list[can.Message]) -> list[can.Message]:
        sent = []
        for controller, runner, _ in self.sides:
            for msg in frames:
                controller.send(msg)
            runner.step(self.tick * 0.001)
            received = []
            while (msg := controller.recv(timeout=0)) is not None:
                received.append(msg)
            sent.append(received)
        bank, python = ([(m.arbitration_id, bytes(m.data)) for m in side] for side in sent)
        assert bank == python, f"tick {self.tick}"
        self.tick += 1
        return sent[1]

    def cycle(self, targets: list[float], ctrl: int) -> list[can.Message]:
        self.counter = next_counter(self.counter)
        frames = [CODEC.encode("Heartbeat_Controller", {"HB_State": 5})] if self.tick % 100 == 0 else []
        return self.step(frames + [CODEC.encode_joint_setpoints(targets, [ctrl] * 6, self.counter),
                                   CODEC.encode_sync(self.counter)])

    def close(self) -> None:
        for controller, runner, _ in self.sides:
            controller.shutdown()
            runner.bus.shutdown()


@requires_c(DRIVE_BANK)
def test_a_position_the_servo_reaches_beyond_the_field_faults_with_and_without_the_bank():
    # Position limits wider than the field (a drive configured so), joint 1 driven at 2 rad/s into the
    # field's limit: the axis overshoots it while braking, the bank hands over, both report the same.
    start = 12.2
    twin = BankTwin(DriveConfig(position_min_rad=-20.0, position_max_rad=20.0), [start] + [0.0] * 5)
    try:
        twin.step([])
        twin.step([CODEC.encode("NMT", {"NMT_Command": 1, "NMT_NodeId": 0})])
        for ctrl in (SHUTDOWN, SWITCH_ON, ENABLE):
            for _ in range(3):
                twin.cycle([start] + [0.0] * 5, ctrl)
        target, rows = start, []
        for k in range(400):
            target = min(target + min(10.0 * k * 1e-3, 2.0) * 1e-3, POS_MAX_RAD)   # 10 rad/s^2 up to 2 rad/s
            engaged = twin.sides[0][1].bank.engaged
            frames = twin.cycle([target] + [0.0] * 5, ENABLE)
            fb = [decode(f) for f in frames if f.arbitration_id == DF1_ID][0]
            rows.append((engaged, fb, [decode(f) for f in frames if f.arbitration_id == EMCY_DRIVE1_ID]))
        reference = twin.sides[1][2][0]
        assert reference.state.name == "FAULT" and reference.position_rad > POS_MAX_RAD
    finally:
        twin.close()
    first = next(k for k, (_, fb, _) in enumerate(rows) if fb["DF1_Statusword"] & STATUS_FAULT)
    assert rows[first - 1][0], "the bank served the drives up to the crossing"
    assert all(fb["DF1_ActualPos"] < POS_MAX_RAD and not emcy for _, fb, emcy in rows[:first])
    assert rows[first][1]["DF1_ActualPos"] == pytest.approx(POS_MAX_RAD, abs=1e-9)
    (emcy,) = rows[first][2]
    assert emcy["EMCY_ErrorCode"] == EMCY_POSITION_LIMIT and info_value_urad(emcy["EMCY_Info"]) > POS_MAX_URAD


# -- B. the power source's alive-counter check ---------------------------------------------------
OFF, ARC_ON = 0, 2
IDLE, IGNITION, WELDING, BURNBACK, POSTFLOW, FAULT = 0, 2, 3, 5, 6, 7
WELD = dict(current_a=200.0, voltage_v=24.0, wire_feed_m_min=8.0)


class Source:
    """The power source on a bench; the controller sends ArcCommand every 4 ticks with its own counter."""

    def __init__(self, config: WpsConfig = WpsConfig(current_noise_a=0.0, voltage_noise_v=0.0)) -> None:
        self.wps = WpsNode(CODEC, config)
        self.bench = LockstepBench(CODEC, [self.wps])
        self.alive = 0          # the controller's next counter
        self.sent_tick = -1     # when the controller last sent
        self.status: list[tuple[int, dict]] = []     # (tick, WpsStatus)
        self.bench.step()
        self.bench.nmt(NmtCommand.START, ids.WPS_NODE_ID)
        self.bench.step()

    def controller_frame(self, mode: int) -> None:
        self.bench.arc_command(mode, **WELD, alive=self.alive)
        self.alive = next_counter(self.alive)
        self.sent_tick = self.bench.tick

    def run(self, ticks: int, mode: int | None) -> None:
        for _ in range(ticks):
            if mode is not None and self.bench.tick % 4 == 0:
                self.controller_frame(mode)
            self.step()

    def step(self) -> None:
        tick = self.bench.tick
        self.status += [(tick, decode(f)) for f in self.bench.step() if f.arbitration_id == ids.WPS_STATUS_ID]

    def state_at(self, tick: int) -> int:
        return [s for t, s in self.status if t <= tick][-1]["Wps_State"]

    def close(self) -> None:
        self.bench.close()


def test_an_off_after_a_spoofed_arc_on_is_obeyed_at_once_and_the_source_ends_off():
    src = Source()
    try:
        src.run(600, ARC_ON)
        src.run(450, OFF)                              # burnback 400 ms, then postflow
        while src.bench.tick % 4 != 1:
            src.run(1, OFF)
        assert src.wps.state == POSTFLOW
        spoof_tick = src.bench.tick
        src.bench.arc_command(ARC_ON, **WELD, alive=src.alive)      # valid CRC, the controller's next counter
        src.run(800, OFF)
        off_tick = spoof_tick + 3                     # the controller's next frame: the spoof's counter
        assert src.state_at(spoof_tick) == IGNITION   # obeyed: the controller must notice (its detection)
        assert src.state_at(off_tick - 1) == IGNITION
        assert src.state_at(off_tick) == POSTFLOW     # the OFF is obeyed although its counter is stale
        assert all(s["Wps_ArcEstablished"] == 0 for t, s in src.status if t >= spoof_tick)
        assert src.wps.state == IDLE and src.status[-1][1]["Wps_Fault"] == 0
    finally:
        src.close()


@pytest.mark.parametrize("offset", [0, 1, 2, 3, 128, 255])
def test_one_foreign_frame_costs_the_controller_at_most_its_next_frame(offset):
    # During a weld a foreign ARC_ON at 300 A with a counter ``offset`` past the controller's next one;
    # the controller's own frames (200 A) must be fresh again from the second one on.
    src = Source()
    try:
        src.run(600, ARC_ON)
        while src.bench.tick % 4 != 1:
            src.run(1, ARC_ON)
        spoof_tick = src.bench.tick
        src.bench.arc_command(ARC_ON, **{**WELD, "current_a": 300.0}, alive=(src.alive + offset) % 256)
        src.run(8, ARC_ON)                              # the controller's frames at spoof_tick + 3 and + 7
        assert src.wps.command.current_a == 200.0
        src.run(40, None)                               # then silence: the watchdog counts from the last fresh
        fault_tick = next(t for t, s in src.status if s["Wps_State"] == FAULT)
        assert fault_tick == spoof_tick + 7 + 20        # so the second frame was fresh
    finally:
        src.close()


def test_a_stale_off_is_obeyed_but_neither_feeds_the_watchdog_nor_acknowledges_its_fault():
    src = Source()
    try:
        src.run(600, ARC_ON)
        last_fresh = src.sent_tick
        stale = (src.alive - 1) % 256                  # the counter of its last frame
        for _ in range(300):
            if src.bench.tick % 4 == 0:
                src.bench.arc_command(OFF, **WELD, alive=stale)
            src.step()
        assert src.state_at(last_fresh + 3) == WELDING
        assert src.state_at(last_fresh + 4) == BURNBACK    # at the first stale OFF
        assert src.state_at(last_fresh + 20) == FAULT  # the watchdog: 20 ms after the last fresh frame
        assert src.wps.state == FAULT                  # 280 ms of stale OFFs: no acknowledgement
        src.run(10, OFF)                               # the controller's fresh OFF acknowledges it
        assert src.wps.state == IDLE
    finally:
        src.close()


def test_power_source_noise_of_any_size_is_reported_within_the_dbc_ranges():
    # The measured current and voltage carry noise; however large, WpsStatus stays encodable.
    ranges = {name: (signal.minimum, signal.maximum) for name in ("Wps_Current", "Wps_Voltage")
              for signal in [DB.get_message_by_name("WpsStatus").get_signal_by_name(name)]}
    src = Source(WpsConfig(current_noise_a=1e300, voltage_noise_v=1e300))
    try:
        src.run(800, ARC_ON)
        assert any(s["Wps_State"] == WELDING for _, s in src.status)
        for name, (low, high) in ranges.items():
            values = {s[name] for _, s in src.status}
            assert values <= {0.0, low, high} and high in values, name
    finally:
        src.close()


# -- C. the injection parser --------------------------------------------------------------------
@pytest.mark.parametrize("spec", [
    "drive1:noise=nan", "drive1:noise=inf", "drive1:bias=-inf", "drive1:bias=1e999", "drive1:noise=-1",
    "drive1:noise=", "drive1:bias=abc", "wps:ignition_fail=0", "wps:ignition_fail=1.5", "wps:ignition_fail=nan",
    "wps:wire_stick=-1", "wps:wire_stick=", "wps:arc_loss=-0.1", "wps:arc_loss=nan", "wps:arc_loss=inf",
    "drive1:drop=1", "drive1:drop@-1s", "drive1:drop@1e999s", "drive1:drop@nan", "drive1:drop@inf",
    "drive1:drop@", "drive1:drop@1h", "drive1:drop@1s+0s", "drive1:drop@1s+0ms", "drive1:drop@1s+1e999",
    "drive1:drop@1s+-1s", "drive1:drop@1s+", "drive1:drop@1s+1e-400s",
])
def test_every_numeric_part_of_a_spec_is_checked_with_one_line_naming_it(spec):
    with pytest.raises(UserError) as caught:
        parse_fault(spec)
    message = str(caught.value)
    assert message.startswith(f"--inject {spec!r}: ") and "\n" not in message


@pytest.mark.parametrize("spec, start_s, duration_s", [
    ("drive3:drop@2s+0.5s", 2.0, 0.5), ("drive3:drop@500ms+5.ms", 0.5, 0.005), ("drive3:drop@.25", 0.25, None),
    ("drive3:drop@1e1s+2E-1s", 10.0, 0.2), ("drive3:drop", 0.0, None),
])
def test_times_in_every_written_form_are_read(spec, start_s, duration_s):
    fault = parse_fault(spec)
    assert fault.start_s == pytest.approx(start_s) and (
        fault.duration_s is None if duration_s is None else fault.duration_s == pytest.approx(duration_s))


# -- end to end through weldemu run ------------------------------------------------------------------
def weldemu_run(tmp_path: Path, inject: str) -> tuple[subprocess.CompletedProcess, Path, Path]:
    log, report = tmp_path / "run.log", tmp_path / "run.json"
    done = subprocess.run([sys.executable, "-m", "weldemu", "run", str(ROOT / "examples" / "line_380mm.toml"),
                           "--quiet", "--inject", inject, "--log", str(log), "--report", str(report)],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    return done, log, report


# Noise of 10 rad: the controller's own following-error monitor may see a wild sample inside the field
# before the drive faults on one outside it; either names joint 1. The drive's fault is in the log.
JOINT1_FAULTS = ("following_error: joint 1 ", "drive_fault: Drive1 ")


@pytest.mark.parametrize("inject, faults, arc_was_on", [
    ("drive1:noise=10@1.0s", JOINT1_FAULTS, False),
    ("drive1:noise=10@3.0s", JOINT1_FAULTS, True),             # the arc burns from 1.7 s
    ("drive1:bias=15", ("drive_fault: Drive1 POSITION_LIMIT",), False),
])
def test_a_position_beyond_the_field_aborts_the_run_with_the_drive_fault_and_the_arc_off(tmp_path, inject, faults,
                                                                                       arc_was_on):
    done, log, report = weldemu_run(tmp_path, inject)
    assert "Traceback" not in done.stderr
    assert done.returncode == 3, done.stderr
    fault = json.loads(report.read_text())["fault"]
    assert fault.startswith(faults), fault
    frames = list(can.LogReader(str(log)))
    modes = [decode(m)["ArcCmd_Mode"] for m in frames if m.arbitration_id == ids.ARC_COMMAND_ID]
    assert modes[-1] == OFF and (ARC_ON in modes) == arc_was_on
    emcy = [decode(m) for m in frames if m.arbitration_id == EMCY_DRIVE1_ID]
    assert emcy and emcy[0]["EMCY_ErrorCode"] == EMCY_POSITION_LIMIT
    assert all(abs(decode(m)["DF1_ActualPos"]) <= POS_MAX_RAD for m in frames if m.arbitration_id == DF1_ID)


def test_a_bias_beyond_the_field_is_refused_before_anything_is_sent(tmp_path):
    done, log, report = weldemu_run(tmp_path, "drive1:bias=20")
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.splitlines() == [
        f"weldemu run: error: --inject drive1:bias=20: bias 20 rad puts joint 1 outside DF1_ActualPos's "
        f"range {LIMITS}"]
    assert not report.exists()
    assert not log.exists() or not list(can.LogReader(str(log)))
