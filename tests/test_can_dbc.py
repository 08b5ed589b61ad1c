"""The DBC contract (issue 4 table) as loaded by cantools, and `cantools dump`."""
from __future__ import annotations

import subprocess
import sys

import pytest

from canbus import ids
from canbus.codec import DEFAULT_DBC_PATH, load_database
from canbus.errors import UserError

DRIVES = [f"Drive{j}" for j in range(1, 7)]

# (id, name, bytes, cycle ms or None, key signals) straight from the issue's table.
CONTRACT = [
    (0x000, "NMT", 2, None, ["NMT_Command", "NMT_NodeId"]),
    (0x080, "SYNC", 1, 1, ["SYNC_Counter"]),
    (0x081, "EMCY_Controller", 8, None, []),
    *[(0x081 + j, f"EMCY_Drive{j}", 8, None, []) for j in range(1, 7)],
    (0x088, "EMCY_Wps", 8, None, []),
    (0x181, "ArcCommand", 16, 4, ["ArcCmd_Mode", "ArcCmd_Current", "ArcCmd_Voltage", "ArcCmd_WireFeed",
                                  "ArcCmd_Alive", "ArcCmd_Crc"]),
    *[(0x181 + j, f"DriveFeedback{j}", 8, 1, [f"DF{j}_ActualPos", f"DF{j}_Statusword", f"DF{j}_Counter"])
      for j in range(1, 7)],
    (0x188, "WpsStatus", 16, 4, ["Wps_State", "Wps_ArcEstablished", "Wps_Current", "Wps_Voltage",
                                 "Wps_WireFeed", "Wps_WireStick", "Wps_Fault", "Wps_Counter"]),
    (0x281, "JointSetpoints", 32, 1, [f"SP_J{j}" for j in range(1, 7)] + ["SP_Counter", "SP_Crc"]),
    (0x701, "Heartbeat_Controller", 1, 100, []),
    *[(0x701 + j, f"Heartbeat_Drive{j}", 1, 100, []) for j in range(1, 7)],
    (0x708, "Heartbeat_Wps", 1, 100, []),
]


@pytest.fixture(scope="module")
def db():
    return load_database()


def test_cantools_dump_runs_and_lists_every_message():
    out = subprocess.run([sys.executable, "-m", "cantools", "dump", str(DEFAULT_DBC_PATH)],
                         capture_output=True, text=True, check=True).stdout
    for _id, name, *_ in CONTRACT:
        assert f"Name:           {name}\n" in out


@pytest.mark.parametrize("frame_id,name,length,cycle_ms,signals", CONTRACT, ids=[c[1] for c in CONTRACT])
def test_message_matches_the_contract(db, frame_id, name, length, cycle_ms, signals):
    message = db.get_message_by_name(name)
    assert message.frame_id == frame_id
    assert not message.is_extended_frame
    assert message.length == length
    assert message.cycle_time == cycle_ms
    assert message.is_fd
    assert message.dbc.attributes["CANFD_BRS"].value == 1
    names = {s.name for s in message.signals}
    assert set(signals) <= names


def test_no_other_messages(db):
    assert sorted(m.name for m in db.messages) == sorted(c[1] for c in CONTRACT)


def test_bus_is_can_fd_with_the_issue_bitrates(db):
    attributes = db.dbc.attributes
    assert attributes["BusType"].value == "CAN FD"
    assert attributes["Baudrate"].value == 1_000_000
    assert attributes["BaudrateCANFD"].value == 5_000_000


def test_nodes_and_their_ids(db):
    node_ids = {n.name: n.dbc.attributes["NodeId"].value for n in db.nodes}
    assert node_ids == {"Controller": 1, **{f"Drive{j}": j + 1 for j in range(1, 7)}, "Wps": 8}


def test_senders_and_receivers(db):
    sp = db.get_message_by_name("JointSetpoints")
    assert sp.senders == ["Controller"] and sorted(sp.receivers) == DRIVES
    for j in range(1, 7):
        df = db.get_message_by_name(f"DriveFeedback{j}")
        assert df.senders == [f"Drive{j}"] and df.receivers == {"Controller"}
    assert db.get_message_by_name("ArcCommand").receivers == {"Wps"}
    assert db.get_message_by_name("WpsStatus").senders == ["Wps"]


def test_value_tables(db):
    def choices(msg, sig):
        return [str(v) for _k, v in sorted(db.get_message_by_name(msg).get_signal_by_name(sig).choices.items())]
    assert choices("ArcCommand", "ArcCmd_Mode") == ["OFF", "GAS", "ARC_ON", "CRATER", "WIRE_INCH", "WIRE_RETRACT"]
    assert choices("WpsStatus", "Wps_State") == ["IDLE", "PREFLOW", "IGNITION", "WELD", "CRATER", "BURNBACK",
                                                 "POSTFLOW", "FAULT"]
    assert {"NONE", "IGNITION_FAILED", "ARC_LOST", "WIRE_STICK", "GAS_FAULT", "WATCHDOG"} <= set(
        choices("WpsStatus", "Wps_Fault"))
    # CiA 301 / 402 error codes.
    codes = db.get_message_by_name("EMCY_Drive1").get_signal_by_name("EMCY_ErrorCode").choices
    assert str(codes[0x8611]) == "FOLLOWING_ERROR" and str(codes[0x8130]) == "HEARTBEAT_LOST"
    assert str(codes[0x0000]) == "NO_ERROR"


def test_setpoints_are_int32_with_microradian_resolution_or_finer(db):
    sp = db.get_message_by_name("JointSetpoints")
    for j in range(1, 7):
        s = sp.get_signal_by_name(f"SP_J{j}")
        assert (s.length, s.is_signed, s.unit) == (32, True, "rad")
        assert s.scale <= 1e-6
        assert s.minimum <= -6.3 and s.maximum >= 6.3  # at least a full turn either way


def test_units(db):
    arc = db.get_message_by_name("ArcCommand")
    assert [arc.get_signal_by_name(n).unit for n in ("ArcCmd_Current", "ArcCmd_Voltage", "ArcCmd_WireFeed")] \
        == ["A", "V", "m/min"]
    assert db.get_message_by_name("DriveFeedback4").get_signal_by_name("DF4_ActualPos").unit == "rad"


def test_ids_module_agrees_with_the_dbc(db):
    by_id = {m.frame_id: m.name for m in db.messages}
    assert by_id[ids.NMT_ID] == "NMT" and by_id[ids.SYNC_ID] == "SYNC"
    assert by_id[ids.ARC_COMMAND_ID] == "ArcCommand"
    assert by_id[ids.WPS_STATUS_ID] == "WpsStatus"
    assert by_id[ids.JOINT_SETPOINTS_ID] == "JointSetpoints"
    for j in range(1, 7):
        assert by_id[ids.drive_feedback_id(j)] == f"DriveFeedback{j}"
        assert by_id[ids.emcy_id(ids.drive_node_id(j))] == f"EMCY_Drive{j}"
        assert by_id[ids.heartbeat_id(ids.drive_node_id(j))] == f"Heartbeat_Drive{j}"
    assert by_id[ids.heartbeat_id(ids.WPS_NODE_ID)] == "Heartbeat_Wps"
    assert by_id[ids.emcy_id(ids.CONTROLLER_NODE_ID)] == "EMCY_Controller"


def test_crc_and_counter_rules_are_in_the_dbc_comments(db):
    text = db.buses[0].comment
    assert "CRC-16/CCITT-FALSE" in text and "0x29B1" in text and "wrap 255 -> 0" in text


def test_bad_dbc_path_is_a_user_error(tmp_path):
    with pytest.raises(UserError, match="dbc: cannot load"):
        load_database(tmp_path / "missing.dbc")
    bad = tmp_path / "bad.dbc"
    bad.write_text("BO_ this is not a dbc\n")
    with pytest.raises(UserError, match="dbc: cannot load"):
        load_database(bad)
