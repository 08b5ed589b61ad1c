"""Logging and replay through python-can's Logger/LogReader (.log, .asc, .blf)."""
from __future__ import annotations

import os
import shutil
import subprocess
import time

import can
import pytest

from canbus.bus import open_bus
from canbus.codec import CellCodec
from canbus.errors import UserError
from canbus.io import LOG_EPOCH_S, FrameRecorder, read_log, replay
from run_log import write_program
from weldemu.cli import main

CODEC = CellCodec()


def cell_frames():
    return [
        CODEC.encode_joint_setpoints([0.1, -0.2, 0.3, -0.4, 0.5, -0.6], [15] * 6, 200),
        CODEC.encode("SYNC", {"SYNC_Counter": 200}),
        CODEC.encode_drive_feedback(4, 0.123456, 0x1237, 200, -0.0005),
        CODEC.encode("ArcCommand", dict(ArcCmd_Mode="CRATER", ArcCmd_Alive=255, ArcCmd_Current=150.0,
                                        ArcCmd_Voltage=21.0, ArcCmd_WireFeed=7.5, ArcCmd_CraterCurrent=90.0,
                                        ArcCmd_CraterVoltage=17.5, ArcCmd_CraterWireFeed=3.2)),
        CODEC.encode("Heartbeat_Wps", {"HB_State": "OPERATIONAL"}),
    ]


class EmulatedClock:
    """1 ms per reading, from 0 s: what the lockstep loop would stamp."""

    def __init__(self):
        self.t_s = -0.001

    def __call__(self):
        self.t_s += 0.001
        return self.t_s


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_log_round_trip(tmp_path, suffix):
    path = tmp_path / f"cell{suffix}"
    frames = cell_frames()
    with FrameRecorder(path, clock=EmulatedClock()) as recorder:
        for k, frame in enumerate(frames):
            (recorder.on_message_received if k % 2 else recorder.record_sent)(frame)
    back = list(read_log(path))
    assert len(back) == len(frames)
    for k, (sent, got) in enumerate(zip(frames, back)):
        assert got.arbitration_id == sent.arbitration_id and not got.is_extended_id
        assert bytes(got.data) == bytes(sent.data)
        assert got.is_fd and got.bitrate_switch
        assert got.is_rx == bool(k % 2)
        assert got.timestamp == pytest.approx(0.001 * k, abs=1e-6)
        # and what comes back still passes the receivers' checks
        assert CODEC.decode(got)[0] == CODEC.decode(sent)[0]


def test_deferred_recorder_writes_at_write_pending_with_the_stamps_of_recording(tmp_path, monkeypatch):
    frames = cell_frames()
    with FrameRecorder(tmp_path / "now.log", clock=EmulatedClock()) as immediate:
        for k, frame in enumerate(frames):
            (immediate.on_message_received if k % 2 else immediate.record_sent)(frame)
    deferred = FrameRecorder(tmp_path / "later.log", clock=EmulatedClock(), deferred=True)
    # Count what reaches python-can's log writer: nothing may before write_pending (no I/O in the tick).
    handed: list[can.Message] = []
    writer_receive = deferred._writer.on_message_received
    monkeypatch.setattr(deferred._writer, "on_message_received", lambda m: (handed.append(m), writer_receive(m)))
    for k, frame in enumerate(frames[:3]):
        (deferred.on_message_received if k % 2 else deferred.record_sent)(frame)
    assert handed == []
    deferred.write_pending()
    assert len(handed) == 3
    for k, frame in enumerate(frames[3:], start=3):
        (deferred.on_message_received if k % 2 else deferred.record_sent)(frame)
    assert len(handed) == 3
    deferred.stop()                                             # writes the rest
    assert len(handed) == deferred.count == len(frames)
    assert (tmp_path / "later.log").read_text() == (tmp_path / "now.log").read_text()


def test_recorder_does_not_touch_the_callers_frame(tmp_path):
    frame = CODEC.encode("SYNC", {"SYNC_Counter": 1}, timestamp=12.5)
    with FrameRecorder(tmp_path / "x.log", clock=lambda: 99.0) as recorder:
        recorder.record_sent(frame)
    assert frame.timestamp == 12.5 and frame.is_rx
    assert next(read_log(tmp_path / "x.log")).timestamp == pytest.approx(99.0)


def test_recorder_on_a_notifier_logs_both_directions(tmp_path):
    path = tmp_path / "both.log"
    controller = open_bus(channel="logboth")
    drive = open_bus(channel="logboth")
    recorder = FrameRecorder(path, clock=EmulatedClock())
    notifier = can.Notifier(controller, [recorder])
    try:
        sync = CODEC.encode("SYNC", {"SYNC_Counter": 3})
        controller.send(sync)
        recorder.record_sent(sync)
        assert drive.recv(1.0) is not None
        drive.send(CODEC.encode_drive_feedback(1, 0.5, 0x0237, 3, 0.0))
        for _ in range(200):                     # wait for the notifier thread (no timing asserted)
            if recorder.count == 2:
                break
            time.sleep(0.01)
    finally:
        notifier.stop()
        recorder.stop()
        controller.shutdown()
        drive.shutdown()
    back = list(read_log(path))
    assert [(m.arbitration_id, m.is_rx) for m in back] == [(0x080, False), (0x182, True)]


def test_replay_sends_the_logged_frames(tmp_path):
    path = tmp_path / "replay.asc"
    frames = cell_frames()
    with FrameRecorder(path, clock=EmulatedClock()) as recorder:
        for frame in frames:
            recorder.record_sent(frame)
    with open_bus(channel="replay") as player, open_bus(channel="replay") as listener:
        assert replay(path, player) == len(frames)
        got = [listener.recv(1.0) for _ in frames]
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == [(f.arbitration_id, bytes(f.data)) for f in frames]


def test_missing_log_is_a_user_error(tmp_path):
    with pytest.raises(UserError, match="log: no such file"):
        list(read_log(tmp_path / "nothing.log"))


def test_two_lockstep_runs_of_one_program_log_the_same_bytes(tmp_path):
    """The in-process cell's private channel stays out of the log: the lines name the interface's
    default channel, so a capture compares byte for byte with the next run's (and across hosts)."""
    program = write_program(tmp_path, length_mm=5.0)
    logs = []
    for run in ("first", "second"):
        log = tmp_path / f"{run}.log"
        assert main(["run", str(program), "--quiet", "--log", str(log)]) == 0
        logs.append(log.read_bytes())
    assert logs[0] == logs[1]
    lines = logs[0].decode().splitlines()
    assert {line.split()[1] for line in lines} == {"weldcell"}
    # Emulated time 0 is logged at the documented epoch (log2asc needs a non-zero start), 1 ms a tick.
    assert lines[0].startswith(f"({LOG_EPOCH_S:.6f}) ") and LOG_EPOCH_S == 1_000_000
    assert any(line.startswith("(1000000.001000) weldcell 080#") for line in lines)


def test_can_utils_log2asc_reads_a_run_log_with_one_header(tmp_path):
    """can-utils' log2asc takes a weldemu log as a candump log: one ASC header (a log from t = 0 had one
    before every frame of the first second), and python-can reads the ASC back frame for frame."""
    log2asc = shutil.which("log2asc")
    if log2asc is None:
        if os.environ.get("CI") == "true":      # tools/test_all.sh installs can-utils on CI
            pytest.fail("log2asc (can-utils) is not installed")
        pytest.skip("log2asc (can-utils) is not installed")
    log, asc = tmp_path / "run.log", tmp_path / "run.asc"
    assert main(["run", str(write_program(tmp_path, length_mm=2.0)), "--quiet", "--log", str(log)]) == 0
    subprocess.run([log2asc, "-I", str(log), "-O", str(asc), "weldcell"], check=True)
    assert sum(line.startswith("date ") for line in asc.read_text().splitlines()) == 1
    logged, converted = list(read_log(log)), list(read_log(asc))
    assert [(m.arbitration_id, bytes(m.data)) for m in converted] == [(m.arbitration_id, bytes(m.data)) for m in logged]
    assert converted[-1].timestamp == pytest.approx(logged[-1].timestamp - logged[0].timestamp, abs=1e-6)
