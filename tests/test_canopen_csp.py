"""Cyclic synchronous position on the CANopen drive: the servo model's documented dynamics seen through
RPDO + SYNC + TPDO, the CiA 402 statusword bits, faults with their EMCY (CiA 301 byte layout, and decoded
by the canopen library's EMCY consumer), and the watchdogs.

Expectations come from the servo model's documented equations (canbus/nodes/servo.py), worked by hand:
with ``ServoLimits()`` (Kp = 300 1/s, feed-forward 1, a_max = 30 rad/s^2) a small ramp is in the linear
region, where the following error at SYNC k obeys ``e[k+1] = (1 - Kp*dt) e[k] + dT[k+1] - dT[k]``
(``dT`` the target's step per cycle); a large step starts acceleration-limited, ``p[n] = a dt^2 n(n+1)/2``.
"""
from __future__ import annotations

import struct
import threading
import time

import can
import canopen
import pytest
from canopen.sdo.exceptions import SdoAbortedError

from canbus.canopen.drive import CanopenDrive
from canbus.canopen.eds import DRIVE_EDS, eds_path
from canbus.nodes.servo import ServoLimits
from canopen_bus import frame, master, new_channel, nmt_frame, sdo_download, served

NODE_ID = 2
SYNC = frame(0x080, b"")
EMCY_ID = 0x080 + NODE_ID
KP_1_S = ServoLimits().position_gain_1_s
A_MAX_URAD_S2 = ServoLimits().acceleration_max_rad_s2 * 1e6
#: CiA 402 statusword bits (CSP)
TARGET_REACHED, DRIVE_FOLLOWS, FOLLOWING_ERROR = 1 << 10, 1 << 12, 1 << 13
STATE_MASK = 0x6F
OPERATION_ENABLED, FAULT_REACTION, FAULT, SWITCH_ON_DISABLED = 0x27, 0x0F, 0x08, 0x40
CW_ENABLE = 0x0F
#: CiA 301 error register: generic (bit 0), communication (bit 4), device profile (bit 5)
REG_PROFILE, REG_COMMUNICATION = 0x21, 0x11


class Cell:
    """One CANopen drive on emulated time: frames in, frames out, 1 ms per SYNC."""

    def __init__(self) -> None:
        self.drive = CanopenDrive(1)
        self.now_s = 0.0
        self.drive.poll(0.0)                        # boot-up

    def send(self, msg: can.Message) -> list[can.Message]:
        self.drive.on_message(msg, self.now_s)
        return self.drive.poll(self.now_s)

    def sdo(self, index: int, sub: int, fmt: str, value: int) -> None:
        (response,) = [m for m in self.send(sdo_download(NODE_ID, index, sub, fmt, value))
                       if m.arbitration_id == 0x580 + NODE_ID]
        assert response.data[0] == 0x60, f"0x{index:04X} refused: {bytes(response.data).hex()}"

    def cycle(self, controlword: int, target_urad: int, advance_s: float = 0.001) -> list[can.Message]:
        """RPDO1, then SYNC; the frames answering it."""
        self.send(frame(0x200 + NODE_ID, struct.pack("<Hi", controlword, target_urad)))
        out = self.send(SYNC)
        self.now_s += advance_s
        return out

    def enable(self) -> None:
        self.send(nmt_frame(0x01, NODE_ID))
        for controlword in (0x06, 0x07, CW_ENABLE):
            self.cycle(controlword, 0)


def tpdo1(out: list[can.Message]) -> tuple[int, int]:
    (msg,) = [m for m in out if m.arbitration_id == 0x180 + NODE_ID]
    return struct.unpack("<Hi", msg.data)


def emcys(out: list[can.Message]) -> list[tuple[int, int, bytes]]:
    """(error code, error register, manufacturer bytes) of each EMCY (CiA 301: 8 bytes)."""
    return [(*struct.unpack_from("<HB", m.data), bytes(m.data[3:])) for m in out if m.arbitration_id == EMCY_ID]


def test_enable_by_rpdo_reports_operation_enabled_following_and_target_reached():
    cell = Cell()
    cell.enable()
    statusword, position = tpdo1(cell.cycle(CW_ENABLE, 0))
    assert statusword & STATE_MASK == OPERATION_ENABLED
    assert statusword & (DRIVE_FOLLOWS | TARGET_REACHED) == DRIVE_FOLLOWS | TARGET_REACHED
    assert not statusword & FOLLOWING_ERROR and position == 0


def test_following_error_window_and_time_out_fault_with_emcy_8611_then_fault_reset():
    cell = Cell()
    cell.sdo(0x6065, 0, "I", 1000)          # window 1000 urad
    cell.sdo(0x6066, 0, "H", 3)             # 3 ms = 3 SYNCs at the 1 ms interpolation period
    cell.enable()
    step_urad = 5000                        # below the step limit v_max * dt = 7000 urad
    # acceleration-limited start: p[n] = a dt^2 n(n+1)/2 = 30, 90 urad after 1, 2 cycles
    seen = [cell.cycle(CW_ENABLE, step_urad) for _ in range(3)]
    positions = [tpdo1(out)[1] for out in seen]
    assert positions == [0, round(A_MAX_URAD_S2 * 1e-6), round(3 * A_MAX_URAD_S2 * 1e-6)]
    words = [tpdo1(out)[0] for out in seen]
    assert all(w & FOLLOWING_ERROR for w in words)
    assert [w & STATE_MASK for w in words] == [OPERATION_ENABLED, OPERATION_ENABLED, FAULT_REACTION]
    assert emcys(seen[0] + seen[1]) == []
    (code, register, info), = emcys(seen[2])
    # manufacturer bytes: the following error in urad (INTEGER32), then the SYNC counter (none: 0)
    assert (code, register) == (0x8611, REG_PROFILE)
    assert struct.unpack("<iB", info) == (step_urad - positions[2], 0)
    assert cell.drive.store[0x603F, 0] == 0x8611 and cell.drive.store[0x1001, 0] == REG_PROFILE
    assert (cell.drive.store[0x1003, 0], cell.drive.store[0x1003, 1]) == (1, 0x8611)
    # the fault reaction brakes to standstill, then FAULT; fault reset (bit 7 rising) ends it
    for _ in range(3):
        statusword, _ = tpdo1(cell.cycle(0x00, step_urad))
    assert statusword & 0x4F == FAULT
    out = cell.cycle(0x80, step_urad)
    assert tpdo1(out)[0] & 0x4F == SWITCH_ON_DISABLED
    assert emcys(out) == [(0x0000, 0x00, bytes(5))]
    assert cell.drive.store[0x603F, 0] == 0 and cell.drive.store[0x1001, 0] == 0


def test_a_target_beyond_the_software_position_limit_faults_with_emcy_8612():
    cell = Cell()
    cell.sdo(0x607D, 2, "i", 1000)
    cell.enable()
    out = cell.cycle(CW_ENABLE, 1500)
    assert emcys(out)[0][:2] == (0x8612, REG_PROFILE)
    assert struct.unpack("<iB", emcys(out)[0][2]) == (1500, 0)
    assert tpdo1(out)[0] & STATE_MASK == FAULT_REACTION


def test_the_emcy_carries_the_counter_of_the_sync_that_detected_the_fault():
    cell = Cell()
    cell.sdo(0x607D, 2, "i", 1000)
    cell.sdo(0x1019, 0, "B", 240)           # SYNC with counter byte
    cell.enable()
    cell.send(frame(0x200 + NODE_ID, struct.pack("<Hi", CW_ENABLE, 1500)))
    (code, _, info), = emcys(cell.send(frame(0x080, bytes([17]))))
    assert code == 0x8612 and struct.unpack("<iB", info) == (1500, 17)


def test_sync_loss_after_three_communication_cycles_quick_stops_with_emcy_8100():
    cell = Cell()
    cell.sdo(0x1006, 0, "I", 1000)          # 1 ms: lost after 3 ms without SYNC
    cell.enable()
    cell.cycle(CW_ENABLE, 0)
    assert emcys(cell.drive.poll(cell.now_s + 0.0019)) == []
    (code, register, _), = emcys(cell.drive.poll(cell.now_s + 0.0021))
    assert (code, register) == (0x8100, REG_COMMUNICATION)
    # quick stop, braking on the drive's own clock: the axis was at rest, so at once switch on disabled
    assert cell.drive.statusword() & 0x4F == SWITCH_ON_DISABLED
    cell.now_s += 0.003
    assert (0x0000, 0x00, bytes(5)) in emcys(cell.cycle(0x06, 0))


def test_controller_heartbeat_lost_faults_with_emcy_8130():
    cell = Cell()
    cell.enable()
    heartbeat = frame(0x701, bytes([0x05]))
    cell.send(heartbeat)                     # arms 0x1016: node 1, 250 ms
    assert emcys(cell.drive.poll(cell.now_s + 0.249)) == []
    (code, register, _), = emcys(cell.drive.poll(cell.now_s + 0.251))
    assert (code, register) == (0x8130, REG_COMMUNICATION)
    assert cell.drive.statusword() & 0x4F == FAULT            # the fault reaction ended at rest
    assert emcys(cell.send(heartbeat)) == [(0x0000, 0x00, bytes(5))]


def test_rpdo_deadline_monitoring_warns_then_quick_stops_with_emcy_8250():
    cell = Cell()
    cell.sdo(0x1400, 5, "H", 10)            # RPDO1 event timer: 10 ms deadline
    cell.enable()                           # RPDO1 at every SYNC, the last at t = 2 ms
    statusword, _ = tpdo1(cell.send(SYNC))  # a SYNC without RPDO1: warning (bit 7)
    assert statusword & 0x80 and statusword & STATE_MASK == OPERATION_ENABLED
    assert emcys(cell.drive.poll(0.0119)) == []
    (code, register, _), = emcys(cell.drive.poll(0.0121))
    assert (code, register) == (0x8250, REG_COMMUNICATION)
    assert cell.drive.statusword() & 0x4F == SWITCH_ON_DISABLED  # quick stop; the axis was at rest
    cell.now_s = 0.013
    assert emcys(cell.send(frame(0x200 + NODE_ID, struct.pack("<Hi", 0x06, 0)))) == [(0x0000, 0x00, bytes(5))]
    assert not tpdo1(cell.send(SYNC))[0] & 0x80


def _until(condition, timeout_s: float = 5.0) -> bool:
    deadline_s = time.monotonic() + timeout_s
    while not condition() and time.monotonic() < deadline_s:
        time.sleep(0.002)
    return condition()


def test_canopen_master_csp_ramp_at_2_ms_follows_the_analytic_response_and_emcy_on_limit():
    """The canopen library as master: 2 ms interpolation period, a 40 urad/cycle ramp (0.02 rad/s) then a
    hold; TPDO1 (statusword, position) and TPDO2 (velocity, following error) at every SYNC."""
    channel = new_channel()
    dt_s, ramp_urad, ramp_cycles, hold_cycles = 0.002, 40, 12, 12
    pole = 1 - KP_1_S * dt_s                 # 0.4
    with master(channel) as network, served(channel, [CanopenDrive(1)]):
        node = canopen.BaseNode402(NODE_ID, str(eds_path(DRIVE_EDS)))
        node.sdo.RESPONSE_TIMEOUT = 2.0
        node.TIMEOUT_SWITCH_STATE_SINGLE = node.TIMEOUT_SWITCH_STATE_FINAL = 2.0
        network.add_node(node)
        node.nmt.wait_for_heartbeat(2.0)
        assert node.sdo[0x1000].raw == 0x00020192
        node.sdo[0x60C2][1].raw = 2                          # 2 * 10^-3 s
        node.sdo[0x6060].raw = 8
        assert node.sdo[0x6061].raw == 8
        node.tpdo.read()
        node.rpdo.read()
        node.tpdo[2].enabled = True
        node.tpdo[2].trans_type = 1
        node.tpdo[2].save()
        seen: list[tuple[int, int, int]] = []                # (statusword, position, following error)
        lock = threading.Lock()
        tpdo1_values: list[tuple[int, int]] = []

        def on_tpdo1(pdo) -> None:
            with lock:
                tpdo1_values.append((pdo["Statusword"].raw, pdo["Position actual value"].raw))

        def on_tpdo2(pdo) -> None:
            with lock:
                status, position = tpdo1_values[-1]
                seen.append((status, position, pdo["Following error actual value"].raw))

        node.tpdo[1].add_callback(on_tpdo1)
        node.tpdo[2].add_callback(on_tpdo2)
        node.nmt.state = "OPERATIONAL"
        node.state = "OPERATION ENABLED"                     # by SDO (0x6040 / 0x6041)
        targets = [ramp_urad * k for k in range(1, ramp_cycles + 1)] + [ramp_urad * ramp_cycles] * hold_cycles
        for k, target in enumerate(targets):
            node.rpdo[1]["Controlword"].raw = CW_ENABLE
            node.rpdo[1]["Target position"].raw = target
            node.rpdo[1].transmit()
            network.sync.transmit()
            assert _until(lambda: len(seen) == k + 1)
        # the linearised loop: e[1] = ramp, e[k+1] = pole e[k] + dT[k+1] - dT[k]
        steps = [targets[0]] + [b - a for a, b in zip(targets, targets[1:])]
        expected = [float(ramp_urad)]
        for k in range(1, len(targets)):
            expected.append(pole * expected[-1] + steps[k] - steps[k - 1])
        errors = [e for _, _, e in seen]
        assert errors == pytest.approx(expected, abs=1.0)
        assert [p for _, p, _ in seen] == pytest.approx([t - e for t, e in zip(targets, expected)], abs=1.0)
        assert all(e == t - p for (_, p, e), t in zip(seen, targets))     # 0x60F4 = target - actual
        assert all(s & STATE_MASK == OPERATION_ENABLED and s & DRIVE_FOLLOWS and not s & FOLLOWING_ERROR
                   for s, _, _ in seen)
        assert abs(seen[-1][2]) <= 1 and seen[-1][0] & TARGET_REACHED
        assert node.sdo[0x6064].raw == pytest.approx(targets[-1], abs=1)
        # a target beyond 0x607D: EMCY 0x8612 decoded by canopen's EMCY consumer, FAULT, then a fault reset
        limit_urad = node.sdo[0x607D][2].raw
        node.rpdo[1]["Target position"].raw = limit_urad + 1
        node.rpdo[1].transmit()
        network.sync.transmit()
        assert _until(lambda: any(e.code == 0x8612 for e in node.emcy.active))
        (error,) = node.emcy.active
        assert error.register == REG_PROFILE and struct.unpack("<i", error.data[:4])[0] == limit_urad + 1
        assert node.sdo[0x603F].raw == 0x8612
        # 0x1003: one error recorded, the newest in sub 1; only 0 may be written (clears it)
        assert (node.sdo[0x1003][0].raw, node.sdo[0x1003][1].raw) == (1, 0x8612)
        with pytest.raises(SdoAbortedError) as refused:
            node.sdo[0x1003][0].raw = 1
        assert refused.value.code == 0x06090030
        node.sdo[0x1003][0].raw = 0
        assert node.sdo[0x1003][0].raw == 0
        for _ in range(5):                                    # the fault reaction ends at standstill
            network.sync.transmit()
            time.sleep(0.01)
        assert node.sdo[0x6041].raw & 0x4F == FAULT
        node.sdo[0x6040].raw = 0x0080
        assert _until(lambda: node.emcy.active == [])         # EMCY 0x0000: error reset
        assert node.sdo[0x6041].raw & 0x4F == SWITCH_ON_DISABLED
