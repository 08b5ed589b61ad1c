"""The object dictionaries of the emulated CiA 402 drive (nodes 2..7) and welding power source (node 8).

Defaults that are parameters of the FD nodes (limits, windows, timeouts, sequence
times) are read from ``DriveConfig`` and ``WpsConfig``: one source for both
profiles. Units: 1 position increment = 1 urad of the joint coordinate q (the
q of JointSetpoints); velocities in urad/s, accelerations in urad/s^2; times in
the unit CiA 301/402 gives each object (ms or us, in its description).

The power source has no CiA device profile (0x1000 = 0: "no standard
profile"); its process data are manufacturer objects 0x2000..0x2200 in the
units of the FD cell's ArcCommand/WpsStatus signals (0.1 A, 0.01 V, 0.01 m/min).
"""
from __future__ import annotations

from canbus import ids
from canbus.canopen.od import Access, DataType, DeviceInfo, Entry, ObjectDictionary, ObjectType, OdObject, compound, var
from canbus.ids import ArcMode, Status
from canbus.nodes.cia402 import STATE_BITS, SWITCH_ON_DISABLED
from canbus.nodes.drive import DriveConfig
from canbus.nodes.wps import WpsConfig

RO, RW, CONST = Access.RO, Access.RW, Access.CONST
U8, U16, U32 = DataType.UNSIGNED8, DataType.UNSIGNED16, DataType.UNSIGNED32
I8, I16, I32 = DataType.INTEGER8, DataType.INTEGER16, DataType.INTEGER32
VISIBLE_STRING = DataType.VISIBLE_STRING

VENDOR_NAME = "weldemu"
#: No CiA-assigned vendor id: an emulator (CiA 301 0x1018 sub 1 = 0).
VENDOR_ID = 0x00000000
REVISION = 0x00010000            # major 1, minor 0 (CiA 301: upper/lower 16 bits)
DRIVE_PRODUCT_CODE = 0x00000402
WPS_PRODUCT_CODE = 0x00000801
#: CiA 402 device type: bits 0..15 profile 402, bits 16..23 "servo drive" (0x02).
DRIVE_DEVICE_TYPE = 0x00020192
#: No standard device profile (CiA 301).
WPS_DEVICE_TYPE = 0x00000000
#: CiA 301 COB-id bit 31: the PDO does not exist / is not valid.
COB_ID_INVALID = 0x80000000
#: 0x6502 bit 7: cyclic synchronous position mode, the only mode.
CSP_MODE = 8
SUPPORTED_DRIVE_MODES_CSP = 1 << (CSP_MODE - 1)
#: 0x605A: decelerate on the quick-stop ramp, then SWITCH_ON_DISABLED (canbus.nodes.cia402).
QUICK_STOP_OPTION = 2
MAX_MAPPED_OBJECTS = 8
#: Entries of 0x1003, the pre-defined error field.
ERROR_HISTORY = 8
#: CiA 301 pre-defined connection set: RPDO1/RPDO2 COB-id = base + node id.
RPDO1_BASE = 0x200
RPDO2_BASE = 0x300
BAUD_RATES_KBIT_S = (125, 250, 500, 1000)


def mapping(index: int, sub: int, bits: int) -> int:
    """A PDO mapping entry (CiA 301): index << 16 | sub << 8 | length in bits."""
    return index << 16 | sub << 8 | bits


def _urad(value_rad: float) -> int:
    return round(value_rad * 1e6)


def _ms(value_s: float) -> int:
    return round(value_s * 1e3)


def _pdo_objects(rpdos: list[tuple[int, int, list[int]]], tpdos: list[tuple[int, int, list[int]]]) -> list[OdObject]:
    """0x1400.., 0x1600.., 0x1800.., 0x1A00..: (COB-id offset from the node id, transmission type, mapping).

    A COB-id offset with bit 31 set starts the PDO disabled.
    """
    objects: list[OdObject] = []
    for base_comm, base_map, pdos, kind in ((0x1400, 0x1600, rpdos, "RPDO"), (0x1800, 0x1A00, tpdos, "TPDO")):
        for n, (cob_offset, transmission, mapped) in enumerate(pdos):
            comm = [Entry(1, f"COB-ID used by {kind}", U32, RW, cob_offset, node_id_relative=True),
                    Entry(2, "Transmission type", U8, RW, transmission,
                          description="1..240: synchronous (every n-th SYNC), 254/255: event-driven")]
            if kind == "TPDO":
                comm += [Entry(3, "Inhibit time", U16, RW, 0, description="100 us"),
                         Entry(5, "Event timer", U16, RW, 0, description="ms, 0 = off")]
            else:   # CiA 301: an RPDO's event timer is its deadline monitoring
                comm.append(Entry(5, "Event timer", U16, RW, 0,
                                  description="ms, deadline monitoring after the first reception; 0 = off"))
            objects.append(compound(base_comm + n, f"{kind}{n + 1} communication parameter", ObjectType.RECORD,
                                    comm))
            entries = [Entry(s, f"Mapped object {s}", U32, RW, mapped[s - 1] if s <= len(mapped) else 0)
                       for s in range(1, MAX_MAPPED_OBJECTS + 1)]
            objects.append(compound(base_map + n, f"{kind}{n + 1} mapping parameter", ObjectType.RECORD, entries,
                                    sub0_access=RW, sub0_default=len(mapped), sub0_high=MAX_MAPPED_OBJECTS))
    return sorted(objects, key=lambda o: o.index)


def _communication_objects(device_type: int, device_name: str, product_code: int, heartbeat_period_s: float,
                           heartbeat_timeout_s: float | None) -> list[OdObject]:
    """CiA 301 objects 0x1000..0x1019 shared by both devices; ``heartbeat_timeout_s`` ``None``: the
    controller's heartbeat is not consumed (0x1016 sub 1 = 0)."""
    consumer = 0 if heartbeat_timeout_s is None else ids.CONTROLLER_NODE_ID << 16 | _ms(heartbeat_timeout_s)
    return [
        var(0x1000, "Device type", U32, RO, device_type),
        var(0x1001, "Error register", U8, RO, 0, pdo_mappable=True),
        # CiA 301: sub 0 = number of errors recorded (only 0 may be written: clears the list), sub 1 the newest.
        compound(0x1003, "Pre-defined error field", ObjectType.ARRAY, [
            Entry(s, f"Standard error field {s}", U32, RO, 0,
                  description="bits 0..15 EMCY error code; sub 1 the newest" if s == 1 else "")
            for s in range(1, ERROR_HISTORY + 1)], sub0_access=RW, sub0_default=0, sub0_high=0),
        var(0x1005, "COB-ID SYNC", U32, RW, ids.SYNC_ID),
        var(0x1006, "Communication cycle period", U32, RW, 0,
            description="us; SYNC watchdog of the device, 0 = off"),
        var(0x1008, "Manufacturer device name", VISIBLE_STRING, CONST, device_name),
        var(0x1014, "COB-ID EMCY", U32, RO, ids.EMCY_BASE, node_id_relative=True),
        compound(0x1016, "Consumer heartbeat time", ObjectType.ARRAY, [
            Entry(1, "Consumer heartbeat time 1", U32, RW, consumer,
                  description="bits 16..23 node id, bits 0..15 time ms (0 = off); the controller's heartbeat")]),
        var(0x1017, "Producer heartbeat time", U16, RW, _ms(heartbeat_period_s), description="ms, 0 = off"),
        compound(0x1018, "Identity object", ObjectType.RECORD, [
            Entry(1, "Vendor-ID", U32, RO, VENDOR_ID),
            Entry(2, "Product code", U32, RO, product_code),
            Entry(3, "Revision number", U32, RO, REVISION),
            Entry(4, "Serial number", U32, RO, 0)]),
        # CiA 301: 0 = SYNC without counter byte, 2..240 = its overflow value (1 is reserved, refused).
        var(0x1019, "Synchronous counter overflow value", U8, RW, 0, high=240, refused=(1,),
            description="0: SYNC without counter; 2..240: with counter byte"),
    ]


def drive_dictionary(config: DriveConfig | None = None) -> ObjectDictionary:
    """The object dictionary of an emulated CiA 402 drive (cyclic synchronous position only)."""
    cfg = config or DriveConfig()
    cycle_ms = _ms(cfg.cycle_s)
    statusword = int(STATE_BITS[SWITCH_ON_DISABLED] | Status.REMOTE)
    objects = _communication_objects(DRIVE_DEVICE_TYPE, "weldemu CiA 402 drive", DRIVE_PRODUCT_CODE,
                                     cfg.heartbeat_period_s, cfg.heartbeat_timeout_s)
    objects += _pdo_objects(
        rpdos=[(RPDO1_BASE, 1, [mapping(0x6040, 0, 16), mapping(0x607A, 0, 32)]),
               (COB_ID_INVALID | RPDO2_BASE, 1, [])],
        tpdos=[(ids.TPDO1_BASE, 1, [mapping(0x6041, 0, 16), mapping(0x6064, 0, 32)]),
               (COB_ID_INVALID | ids.TPDO2_BASE, 1, [mapping(0x606C, 0, 32), mapping(0x60F4, 0, 32)])])
    limit = [_urad(cfg.position_min_rad), _urad(cfg.position_max_rad)]
    objects += [
        var(0x603F, "Error code", U16, RO, 0, pdo_mappable=True, description="the last EMCY error code"),
        var(0x6040, "Controlword", U16, RW, 0, pdo_mappable=True),
        var(0x6041, "Statusword", U16, RO, statusword, pdo_mappable=True),
        var(0x605A, "Quick stop option code", I16, RW, QUICK_STOP_OPTION, low=QUICK_STOP_OPTION,
            high=QUICK_STOP_OPTION, description="2: quick-stop ramp, then switch on disabled (the only option)"),
        var(0x6060, "Modes of operation", I8, RW, CSP_MODE, low=CSP_MODE, high=CSP_MODE,
            pdo_mappable=True, description="8: cyclic synchronous position (the only mode)"),
        var(0x6061, "Modes of operation display", I8, RO, CSP_MODE, pdo_mappable=True),
        var(0x6064, "Position actual value", I32, RO, 0, pdo_mappable=True, description="urad of q"),
        var(0x6065, "Following error window", U32, RW, _urad(cfg.following_error_window_rad),
            description="urad of q"),
        var(0x6066, "Following error time out", U16, RW, cfg.following_error_cycles * cycle_ms, description="ms"),
        var(0x606C, "Velocity actual value", I32, RO, 0, pdo_mappable=True, description="urad/s of q"),
        var(0x607A, "Target position", I32, RW, 0, pdo_mappable=True, description="urad of q"),
        compound(0x607D, "Software position limit", ObjectType.ARRAY, [
            Entry(1, "Min position limit", I32, RW, limit[0], description="urad of q"),
            Entry(2, "Max position limit", I32, RW, limit[1], description="urad of q")]),
        var(0x6085, "Quick stop deceleration", U32, RW, _urad(cfg.quick_stop_rad_s2), low=1,
            description="urad/s^2 of q"),
        compound(0x60C2, "Interpolation time period", ObjectType.RECORD, [
            Entry(1, "Interpolation time period value", U8, RW, cycle_ms, low=1),
            Entry(2, "Interpolation time index", I8, RW, -3, low=-128, high=63,
                  description="period = value * 10^index s")]),
        var(0x60F4, "Following error actual value", I32, RO, 0, pdo_mappable=True, description="urad of q"),
        var(0x6502, "Supported drive modes", U32, RO, SUPPORTED_DRIVE_MODES_CSP),
    ]
    return ObjectDictionary(
        "weld_drive.eds", "weldemu emulated CiA 402 servo drive, one joint (nodes 2..7)",
        DeviceInfo(VENDOR_NAME, VENDOR_ID, "weldemu CiA 402 drive", DRIVE_PRODUCT_CODE, REVISION, BAUD_RATES_KBIT_S),
        tuple(objects),
        comments=("Cyclic synchronous position (0x6060 = 8) only; other modes are refused (abort 0x06090030).",
                  "Position unit: 1 increment = 1 urad of the joint coordinate q (as JointSetpoints);",
                  "velocity urad/s, acceleration urad/s^2.",
                  "Node id = joint + 1 (2..7). Generated by python3 -m canbus.canopen.eds."))


def wps_dictionary(config: WpsConfig | None = None) -> ObjectDictionary:
    """The object dictionary of the emulated welding power source (manufacturer profile)."""
    cfg = config or WpsConfig()
    amp = "0.1 A"
    volt = "0.01 V"
    feed = "0.01 m/min"
    objects = _communication_objects(WPS_DEVICE_TYPE, "weldemu welding power source", WPS_PRODUCT_CODE,
                                     cfg.heartbeat_period_s, None)
    objects += _pdo_objects(
        rpdos=[(RPDO1_BASE, 1, [mapping(0x2000, s, b) for s, b in ((1, 8), (2, 16), (3, 16), (4, 16))]),
               (RPDO2_BASE, 254, [mapping(0x2001, s, 16) for s in (1, 2, 3)])],
        tpdos=[(ids.TPDO1_BASE, 1, [mapping(0x2100, s, b) for s, b in ((1, 8), (2, 8), (3, 16), (4, 16), (5, 16))]),
               (ids.TPDO2_BASE, 1, [mapping(0x2100, 6, 8)])])
    objects += [
        compound(0x2000, "Arc command", ObjectType.RECORD, [
            Entry(1, "Mode", U8, RW, int(ArcMode.OFF), high=int(max(ArcMode)), pdo_mappable=True,
                  description=", ".join(f"{m.value} {m.name}" for m in ArcMode)),
            Entry(2, "Current", U16, RW, 0, high=6000, pdo_mappable=True, description=amp),
            Entry(3, "Voltage", U16, RW, 0, high=6000, pdo_mappable=True, description=volt),
            Entry(4, "Wire feed", U16, RW, 0, high=3000, pdo_mappable=True, description=feed)]),
        compound(0x2001, "Crater command", ObjectType.RECORD, [
            Entry(1, "Crater current", U16, RW, 0, high=6000, pdo_mappable=True, description=amp),
            Entry(2, "Crater voltage", U16, RW, 0, high=6000, pdo_mappable=True, description=volt),
            Entry(3, "Crater wire feed", U16, RW, 0, high=3000, pdo_mappable=True, description=feed)]),
        compound(0x2100, "Source status", ObjectType.RECORD, [
            Entry(1, "State", U8, RO, 0, pdo_mappable=True,
                  description="0 IDLE, 1 PREFLOW, 2 IGNITION, 3 WELD, 4 CRATER, 5 BURNBACK, 6 POSTFLOW, 7 FAULT"),
            Entry(2, "Flags", U8, RO, 0, pdo_mappable=True,
                  description="bit 0 arc established, bit 1 wire stick, bit 2 gas valve open"),
            Entry(3, "Current actual", U16, RO, 0, pdo_mappable=True, description=amp),
            Entry(4, "Voltage actual", U16, RO, 0, pdo_mappable=True, description=volt),
            Entry(5, "Wire feed actual", I16, RO, 0, pdo_mappable=True, description=f"{feed}, negative = retract"),
            Entry(6, "Fault", U8, RO, 0, pdo_mappable=True,
                  description="0 NONE, 1 IGNITION_FAILED, 2 ARC_LOST, 3 WIRE_STICK, 4 GAS_FAULT, 5 WATCHDOG")]),
        compound(0x2200, "Sequence times", ObjectType.RECORD, [
            Entry(1, "Preflow", U16, RW, _ms(cfg.preflow_s), description="ms"),
            Entry(2, "Arc detect", U16, RW, _ms(cfg.arc_detect_s), low=1, description="ms"),
            Entry(3, "Ignition timeout", U16, RW, _ms(cfg.ignition_timeout_s), low=1, description="ms"),
            Entry(4, "Burnback", U16, RW, _ms(cfg.burnback_s), description="ms"),
            Entry(5, "Postflow", U16, RW, _ms(cfg.postflow_s), description="ms"),
            Entry(6, "Command watchdog", U16, RW, _ms(cfg.watchdog_timeout_s), low=1,
                  description="ms without a command RPDO"),
            Entry(7, "Fault hold", U16, RW, _ms(cfg.fault_hold_s), description="ms before OFF acknowledges a fault")]),
    ]
    return ObjectDictionary(
        "weld_wps.eds", "weldemu emulated welding power source (node 8), manufacturer-specific profile",
        DeviceInfo(VENDOR_NAME, VENDOR_ID, "weldemu welding power source", WPS_PRODUCT_CODE, REVISION,
                   BAUD_RATES_KBIT_S),
        tuple(objects),
        comments=("No CiA device profile exists for welding: manufacturer objects 0x2000..0x2200.",
                  "RPDO1 arc command (synchronous), RPDO2 crater values (event-driven, sent on change),",
                  "TPDO1 status (synchronous), TPDO2 fault code. Units as the FD cell's DBC signals.",
                  "Node id 8. Generated by python3 -m canbus.canopen.eds."))
