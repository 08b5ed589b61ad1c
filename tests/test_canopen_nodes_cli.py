"""``weldemu nodes --profile canopen`` with the canopen library as master on a python-can virtual bus, and
``weldemu busload --profile canopen`` against the CiA 301 frame sizes of the dictionaries' PDOs."""
from __future__ import annotations

import os
import signal
import threading

import can
import canopen
import pytest

from canbus.canopen.eds import DRIVE_EDS, WPS_EDS, eds_path
from canopen_bus import master, new_channel
from weldemu.cli import main as cli_main

def frame_bits(n_bytes: int) -> int:
    """ISO 11898-1 base data frame without stuffing, 3-bit intermission included: 47 + 8 n."""
    return 47 + 8 * n_bytes


#: the command's run is ended by SIGTERM once the master is done; this bounds it if the master hangs
DURATION_S = 30.0


def test_nodes_profile_canopen_boots_and_a_master_enables_drive_2(tmp_path):
    channel = new_channel()
    log = tmp_path / "nodes.log"
    ready = threading.Event()
    seen: dict[str, object] = {}

    def run_master() -> None:
        try:
            with master(channel) as network:
                drive = canopen.BaseNode402(2, str(eds_path(DRIVE_EDS)))
                wps = canopen.RemoteNode(8, str(eds_path(WPS_EDS)))
                for node in (drive, wps):
                    node.sdo.RESPONSE_TIMEOUT = 2.0
                    network.add_node(node)
                drive.TIMEOUT_SWITCH_STATE_SINGLE = drive.TIMEOUT_SWITCH_STATE_FINAL = 2.0
                ready.set()
                drive.nmt.wait_for_bootup(10.0)
                seen["device types"] = (drive.sdo[0x1000].raw, wps.sdo[0x1000].raw)
                network.nmt.state = "OPERATIONAL"           # broadcast: every node
                wps.nmt.wait_for_heartbeat(2.0)
                seen["nmt"] = (drive.nmt.state, wps.nmt.state)
                drive.state = "OPERATION ENABLED"
                seen["statusword"] = drive.sdo[0x6041].raw
        except Exception as exc:    # reported by the test, in the main thread
            seen["error"] = exc
        finally:
            ready.set()
            os.kill(os.getpid(), signal.SIGTERM)       # the command's handler ends the run

    thread = threading.Thread(target=run_master)
    thread.start()
    ready.wait(10.0)
    code = cli_main(["nodes", "--profile", "canopen", "--interface", "virtual", "--channel", channel,
                     "--duration", str(DURATION_S), "--log", str(log)])
    thread.join(10.0)
    assert "error" not in seen, seen.get("error")
    assert code == 0
    assert seen["device types"] == (0x00020192, 0x00000000)        # CiA 402 servo drive; no profile
    assert seen["nmt"] == ("OPERATIONAL", "OPERATIONAL")
    assert seen["statusword"] & 0x6F == 0x27                         # CiA 402: operation enabled
    frames = list(can.LogReader(str(log)))
    boot_ups = sorted(m.arbitration_id for m in frames if 0x700 < m.arbitration_id < 0x780 and m.data[0] == 0)
    assert boot_ups == [0x700 + node for node in range(2, 9)]        # drives 2..7, power source 8
    assert frames and not any(m.is_fd or m.bitrate_switch for m in frames)


def test_nodes_profile_canopen_refuses_fd_only_flags(capsys):
    assert cli_main(["nodes", "--profile", "canopen", "--interface", "virtual", "--inject", "drive1:drop"]) == 2
    assert "--inject: not with --profile canopen" in capsys.readouterr().err


def _busload_rows(capsys, *args: str) -> dict[str, list[str]]:
    assert cli_main(["busload", "--profile", "canopen", *args]) == 0
    lines = capsys.readouterr().out.splitlines()
    return {line.split()[0]: line.split() for line in lines[2:]}


def test_busload_profile_canopen_counts_the_dictionaries_pdos_at_2_ms(capsys):
    rows = _busload_rows(capsys, "--tick-hz", "500")
    # per SYNC (2 ms): SYNC 0 B; per drive RPDO1 6 B + TPDO1 6 B; power source RPDO1 7 B, TPDO1 8 B,
    # TPDO2 1 B; RPDO2 of the power source event-driven; heartbeats 1 B at 100 ms from 7 nodes
    bits = frame_bits(0) + 6 * 2 * frame_bits(6) + sum(map(frame_bits, (7, 8, 1)))
    expected = (bits * 500 + 7 * frame_bits(1) * 10) / 1e6
    assert float(rows["total"][1]) == pytest.approx(100 * expected, abs=0.01)
    assert rows["RPDO1_drive3"][1] == "0x204" and rows["RPDO2_wps"][4] == "event"
    assert all(row[3] == "CAN" for name, row in rows.items() if name != "total")


def test_busload_profile_canopen_refuses_a_schedule_over_100_percent(capsys):
    assert cli_main(["busload", "--profile", "canopen", "--tick-hz", "1000"]) == 2
    captured = capsys.readouterr()
    assert "total" in captured.out and "over 100 %" in captured.err     # the table first, then the refusal
