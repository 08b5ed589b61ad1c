"""The power source on CANopen (node 8): the FD power source's documented sequence (canbus/nodes/wps.py, the
WpsConfig defaults: preflow 300 ms, arc detect 16 ms, command watchdog 20 ms) driven by RPDO1 + SYNC, seen in
TPDO1/TPDO2 (the 0x2100 layout of docs/canopen.md) and EMCY, on emulated time."""
from __future__ import annotations

import math
import struct

import can
import pytest

from canbus.canopen.wps import CanopenWps
from canbus.nodes.faults import FaultSpec, parse_fault
from canopen_bus import frame, nmt_frame, sdo_download

NODE_ID = 8
SYNC = frame(0x080, b"")
GAS_VALVE, ARC = 0x04, 0x01
IDLE, PREFLOW, IGNITION, WELD, FAULT = 0, 1, 2, 3, 7
ARC_ON, OFF = 2, 0


class Source:
    def __init__(self, faults: tuple[FaultSpec, ...] = ()) -> None:
        self.wps = CanopenWps(faults=faults)
        self.now_s = 0.0
        self.wps.poll(0.0)
        self.wps.on_message(nmt_frame(0x01, NODE_ID), 0.0)

    def cycle(self, mode: int | None, current_da: int = 2000, voltage_cv: int = 2400,
              feed_cm_min: int = 800) -> list[can.Message]:
        """RPDO1 (unless ``mode`` is None), SYNC, 1 ms on."""
        if mode is not None:
            self.wps.on_message(frame(0x208, struct.pack("<BHHH", mode, current_da, voltage_cv, feed_cm_min)),
                                self.now_s)
        self.wps.on_message(SYNC, self.now_s)
        out = self.wps.poll(self.now_s)
        self.now_s = round(self.now_s + 0.001, 9)
        return out


def status(out: list[can.Message]) -> tuple[int, int, int, int, int, int]:
    """(state, flags, current 0.1 A, voltage 0.01 V, wire feed 0.01 m/min, fault) of TPDO1 and TPDO2."""
    (t1,) = [m for m in out if m.arbitration_id == 0x188]
    (t2,) = [m for m in out if m.arbitration_id == 0x288]
    return (*struct.unpack("<BBHHh", t1.data), t2.data[0])


def test_arc_on_runs_preflow_ignition_weld_then_the_watchdog_faults_with_emcy():
    source = Source()
    first = status(source.cycle(ARC_ON))
    assert first[:2] == (PREFLOW, GAS_VALVE)
    states = [status(source.cycle(ARC_ON))[0] for _ in range(1, 400)]       # SYNCs at 1..399 ms
    # preflow 300 ms from the gas on (t = 0): IGNITION at 300 ms; arc detected 16 ms later: WELD at 316 ms
    assert states.index(IGNITION) + 1 == 300 and states.index(WELD) + 1 == 316
    state, flags, current_da, voltage_cv, feed_cm_min, fault = status(source.cycle(ARC_ON))
    assert (state, flags, fault) == (WELD, ARC | GAS_VALVE, 0)
    # 84 ms after WELD, the 5 ms lags have settled (noise: 1 A and 0.1 V standard deviation)
    assert current_da == pytest.approx(2000, abs=60) and voltage_cv == pytest.approx(2400, abs=60)
    # wire feed: first-order lag, 20 ms, running since IGNITION 100 ms ago
    assert feed_cm_min == pytest.approx(800 * (1 - math.exp(-0.100 / 0.020)), abs=1)
    # commands stop: 20 ms without RPDO1 -> FAULT WATCHDOG, EMCY 0xFF14 with the state left (WELD)
    out = []
    for _ in range(25):
        out += source.cycle(None)
    emcy = [m for m in out if m.arbitration_id == 0x088]
    assert [struct.unpack("<HB", m.data[:3]) + (m.data[3],) for m in emcy] == [(0xFF14, 0x91, WELD)]
    assert status(source.cycle(None))[0::5] == (FAULT, 5)          # Wps_Fault WATCHDOG
    assert status(source.cycle(None))[1:3] == (0, 0)               # arc out, gas off


def test_sequence_times_are_objects_0x2200():
    source = Source()
    source.wps.on_message(nmt_frame(0x80, NODE_ID), 0.0)            # pre-operational: write by SDO
    source.wps.on_message(sdo_download(NODE_ID, 0x2200, 1, "H", 50), 0.0)     # preflow 50 ms
    source.wps.on_message(nmt_frame(0x01, NODE_ID), 0.0)
    states = [status(source.cycle(ARC_ON))[0] for _ in range(60)]
    assert states.index(IGNITION) == 50


def test_off_ends_the_weld_through_burnback_and_postflow_to_idle():
    source = Source()
    for _ in range(330):
        source.cycle(ARC_ON)
    states = [status(source.cycle(OFF))[0] for _ in range(1000)]
    # burnback 400 ms, then postflow 500 ms, then IDLE
    assert states[0] == 5 and states.index(6) == 400 and states.index(IDLE) == 900


def test_an_injected_gas_fault_faults_preflow_with_emcy_ff13():
    source = Source((parse_fault("wps:gas_fault@0.1s"),))
    outs = [source.cycle(ARC_ON) for _ in range(101)]              # SYNCs at 0..100 ms
    assert [status(out)[0] for out in outs[:100]] == [PREFLOW] * 100
    assert status(outs[100])[0::5] == (FAULT, 4)                   # Wps_Fault GAS_FAULT at 100 ms
    emcy = [m for out in outs for m in out if m.arbitration_id == 0x088]
    # code 0xFF13, register generic + manufacturer (0x81), info the state left (PREFLOW)
    assert [struct.unpack("<HB", m.data[:3]) + (m.data[3],) for m in emcy] == [(0xFF13, 0x81, PREFLOW)]
