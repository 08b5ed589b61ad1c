"""``weldemu nodes --profile canopen`` with the canopen library as master on a python-can virtual bus, and
``weldemu busload --profile canopen`` against the CiA 301 frame sizes of the dictionaries' PDOs."""
from __future__ import annotations

import os
import signal
import threading
import time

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


def _run_against_the_command(channel: str, session, log_path=None) -> tuple[int, dict]:
    """Run ``weldemu nodes --profile canopen`` in this thread and ``session(network, seen, ready)`` as master
    in another; the command starts once the session sets ``ready`` (its nodes added: it hears the
    boot-ups), and the session's end stops it (SIGTERM, its handler). Returns the exit code and ``seen``."""
    ready = threading.Event()
    seen: dict[str, object] = {}
    before = signal.getsignal(signal.SIGTERM)

    def command_running() -> bool:
        """The command's SIGTERM handler is installed (it runs, and the signal stops it, not pytest)."""
        return signal.getsignal(signal.SIGTERM) is not before

    def run_master() -> None:
        try:
            with master(channel) as network:
                session(network, seen, ready)
        except Exception as exc:    # reported by the test, in the main thread
            seen["error"] = exc
        finally:
            ready.set()
            for _ in range(1000):
                if command_running():
                    os.kill(os.getpid(), signal.SIGTERM)
                    break
                time.sleep(0.01)

    thread = threading.Thread(target=run_master)
    thread.start()
    ready.wait(10.0)
    extra = ["--log", str(log_path)] if log_path else []
    code = cli_main(["nodes", "--profile", "canopen", "--interface", "virtual", "--channel", channel,
                     "--duration", str(DURATION_S), *extra])
    thread.join(10.0)
    assert "error" not in seen, seen.get("error")
    return code, seen


def test_nodes_profile_canopen_boots_and_a_master_enables_drive_2(tmp_path):
    log = tmp_path / "nodes.log"

    def session(network: canopen.Network, seen: dict, ready: threading.Event) -> None:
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

    code, seen = _run_against_the_command(new_channel(), session, log)
    assert code == 0
    assert seen["device types"] == (0x00020192, 0x00000000)        # CiA 402 servo drive; no profile
    assert seen["nmt"] == ("OPERATIONAL", "OPERATIONAL")
    assert seen["statusword"] & 0x6F == 0x27                         # CiA 402: operation enabled
    frames = list(can.LogReader(str(log)))
    boot_ups = sorted(m.arbitration_id for m in frames if 0x700 < m.arbitration_id < 0x780 and m.data[0] == 0)
    assert boot_ups == [0x700 + node for node in range(2, 9)]        # drives 2..7, power source 8
    assert frames and not any(m.is_fd or m.bitrate_switch for m in frames)


def test_six_drives_of_the_command_follow_a_2_ms_csp_move_and_fault_beyond_the_limit():
    # per 2 ms cycle and joint number: 0.005..0.03 rad/s, within the servo's linear region (no acceleration
    # limit: below 30 rad/s^2 / (1/dt + Kp) = 0.0375 rad/s), where it settles as 0.4^k
    ramp_urad = 10
    ramp_cycles, hold_cycles = 15, 12

    def session(network: canopen.Network, seen: dict, ready: threading.Event) -> None:
        drives = []
        for node_id in range(2, 8):
            drive = canopen.BaseNode402(node_id, str(eds_path(DRIVE_EDS)))
            drive.sdo.RESPONSE_TIMEOUT = 2.0
            drive.TIMEOUT_SWITCH_STATE_SINGLE = drive.TIMEOUT_SWITCH_STATE_FINAL = 2.0
            network.add_node(drive)
            drives.append(drive)
        ready.set()
        drives[-1].nmt.wait_for_bootup(10.0)
        answers = threading.Semaphore(0)
        for drive in drives:
            assert drive.sdo[0x1000].raw == 0x00020192 and drive.sdo[0x1018][2].raw == 0x402
            drive.sdo[0x6060].raw = 8
            assert drive.sdo[0x6061].raw == 8
            drive.sdo[0x60C2][1].raw = 2                                # 2 ms
            drive.tpdo.read()
            drive.rpdo.read()
            drive.tpdo[1].add_callback(lambda _pdo: answers.release())
        network.nmt.state = "OPERATIONAL"
        for drive in drives:
            drive.state = "OPERATION ENABLED"
        words = []
        for k in range(1, ramp_cycles + hold_cycles + 1):
            for joint, drive in enumerate(drives, start=1):
                drive.rpdo[1]["Controlword"].raw = 0x0F
                drive.rpdo[1]["Target position"].raw = joint * ramp_urad * min(k, ramp_cycles)
                drive.rpdo[1].transmit()
            network.sync.transmit()
            for _ in drives:
                assert answers.acquire(timeout=5.0)
            words += [drive.tpdo[1]["Statusword"].raw for drive in drives]
        seen["words"] = words
        seen["tpdo"] = [drive.tpdo[1]["Position actual value"].raw for drive in drives]
        seen["sdo"] = [drive.sdo[0x6064].raw for drive in drives]
        # joint 3 beyond its 0x607D maximum: EMCY 0x8612 and FAULT, then a fault reset
        drive = drives[2]
        drive.rpdo[1]["Target position"].raw = drive.sdo[0x607D][2].raw + 1
        drive.rpdo[1].transmit()
        network.sync.transmit()
        seen["emcy"] = drive.emcy.wait(0x8612, timeout=5.0)
        for _ in range(3):                                               # the fault reaction: at rest at once
            network.sync.transmit()
        seen["fault"] = drive.sdo[0x6041].raw
        drive.sdo[0x6040].raw = 0x80
        seen["reset"] = drive.sdo[0x6041].raw

    code, seen = _run_against_the_command(new_channel(), session)
    assert code == 0
    targets = [joint * ramp_urad * ramp_cycles for joint in range(1, 7)]
    assert seen["tpdo"] == seen["sdo"]                                   # TPDO and SDO agree
    assert seen["sdo"] == pytest.approx(targets, abs=1)                  # settled on the targets
    assert all(w & 0x6F == 0x27 and w & 1 << 12 and not w & 1 << 13 for w in seen["words"])
    assert seen["emcy"] is not None and seen["emcy"].register == 0x21
    assert seen["fault"] & 0x4F == 0x08 and seen["reset"] & 0x4F == 0x40


@pytest.mark.parametrize("flags, message", [
    (["--inject", "drive1:drop"], "--inject drive1:drop: with --profile canopen only the power source's"),
    (["--sync-timeout-ms", "5"], "--sync-timeout-ms: not with --profile canopen"),
    (["--cycle-ms", "0.5"], "--cycle-ms: whole ms in 1..255"),
])
def test_nodes_profile_canopen_refuses_fd_only_flags(capsys, flags, message):
    assert cli_main(["nodes", "--profile", "canopen", "--interface", "virtual", *flags]) == 2
    assert message in capsys.readouterr().err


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
