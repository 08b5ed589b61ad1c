"""The emulated welding power source on CANopen (node 8): the FD power source's sequence on its
manufacturer objects.

One behaviour, two wire formats: the sequence, watchdog, outputs and fault EMCYs are
``canbus.nodes.wps.WpsSequence`` (the FD ``WpsNode``'s); this class maps them onto
0x2000..0x2200 (docs/canopen.md, "Welding power source profile").

* Command: RPDO1 (0x2000: mode, current 0.1 A, voltage 0.01 V, wire feed
  0.01 m/min; synchronous) is taken at its SYNC together with the crater
  values of 0x2001 (RPDO2, event-driven: written on arrival). A received
  RPDO1 is fresh (CANopen has no alive counter): it feeds the watchdog
  0x2200 sub 6, whose expiry is FAULT WATCHDOG with EMCY 0xFF14, as in the
  FD cell. Writes by SDO change the objects but are not a command.
* Status: 0x2100 (state, flags bit 0 arc / 1 wire stick / 2 gas valve,
  measured current, voltage, wire feed, fault), read when TPDO1/TPDO2 are
  built at a SYNC (after the SYNC's command has run the sequence once) or by SDO.
* Sequence times 0x2200 (ms) apply from the next poll.
* Leaving OPERATIONAL switches everything off (IDLE); the faults' EMCYs are the
  FD power source's codes (0xFF10..0xFF14, info = the state left).
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import replace

import can

from canbus import ids
from canbus.canopen.dictionaries import wps_dictionary
from canbus.canopen.node import CanopenNode
from canbus.canopen.od import Value
from canbus.ids import ArcMode
from canbus.nodes.faults import WPS_NAME, FaultSpec
from canbus.nodes.wps import ArcCommand, WpsConfig, WpsSequence

_RPDO1_COMM = 0x1400
#: 0x2200 sub -> the WpsConfig field it sets (ms there, s here).
_SEQUENCE_TIMES = {1: "preflow_s", 2: "arc_detect_s", 3: "ignition_timeout_s", 4: "burnback_s", 5: "postflow_s",
                   6: "watchdog_timeout_s", 7: "fault_hold_s"}
#: Object units (docs/canopen.md): 0.1 A, 0.01 V, 0.01 m/min.
_A, _V, _M_MIN = 0.1, 0.01, 0.01


class CanopenWps(WpsSequence, CanopenNode):
    """The power source, node 8 (see the module docstring), with the sequence's injected ``faults``
    (``--inject wps:ignition_fail|arc_loss|wire_stick|gas_fault``)."""

    def __init__(self, config: WpsConfig | None = None, faults: Iterable[FaultSpec] = ()) -> None:
        self._base_config = self.config = config or WpsConfig()
        super().__init__(wps_dictionary(self._base_config), ids.WPS_NODE_ID, WPS_NAME)
        self._inject(faults)
        self._lag_gains: dict[float, tuple[float | None, ...]] = {}
        self._now_s = 0.0
        store = self.store
        for sub in _SEQUENCE_TIMES:
            store.writers[0x2200, sub] = self._times_written
        cfg = self.config
        for sub, reader in {
                1: lambda: int(self.state),
                2: lambda: int(self.arc_established) | int(self.wire_stick) << 1 | int(self.gas_valve_open) << 2,
                3: lambda: round(self._measured(self.current_a, cfg.current_noise_a, 0.0, 1000.0) / _A),
                4: lambda: round(self._measured(self.voltage_v, cfg.voltage_noise_v, 0.0, 100.0) / _V),
                5: lambda: round(min(max(self.wire_feed_m_min, -30.0), 30.0) / _M_MIN),
                6: lambda: int(self.fault)}.items():
            store.readers[0x2100, sub] = reader
        self._reset_application()

    def _times_written(self, value: Value) -> None:
        self._config_stale = True

    def _reset_application(self) -> None:
        self._config_stale = True
        self._reset_sequence(self._now_s)

    def _command(self) -> ArcCommand:
        s = self.store
        return ArcCommand(ArcMode(int(s[0x2000, 1])), int(s[0x2000, 2]) * _A, int(s[0x2000, 3]) * _V,
                          int(s[0x2000, 4]) * _M_MIN, int(s[0x2001, 1]) * _A, int(s[0x2001, 2]) * _V,
                          int(s[0x2001, 3]) * _M_MIN)

    def _run(self, now_s: float) -> None:
        self._now_s = now_s
        if self._config_stale:
            self.config = replace(self._base_config, **{
                field: int(self.store[0x2200, sub]) * 1e-3 for sub, field in _SEQUENCE_TIMES.items()})
            self._config_stale = False
        if self.nmt.operational:
            self._run_sequence(now_s)

    def _on_sync(self, now_s: float, counter: int) -> None:
        fresh = self.pdo.waiting(_RPDO1_COMM)
        self.pdo.apply_received()
        if fresh:
            self._take_command(self._command(), now_s)
        self._run(now_s)
        self._outbox += self.pdo.due_tpdos()

    def _left_operational(self) -> None:
        self._switch_off(self._now_s)

    def on_message(self, msg: can.Message, now_s: float) -> None:
        self._now_s = now_s
        super().on_message(msg, now_s)

    def poll(self, now_s: float) -> list[can.Message]:
        self._run(now_s)
        return super().poll(now_s)
