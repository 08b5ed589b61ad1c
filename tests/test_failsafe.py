"""Issue 20, item by item: whatever ends the loop, the arc goes out; bad input is refused before motion.

Each test provokes one way out of a weld and judges it from what a user
has: the exit status, the report, and the frames on the bus (the ``--log``
decoded with cantools, or a tap bus on the same virtual channel when the
log itself is what fails). "Arc out" means the last ArcCommand the
controller sent is OFF and the power source's last status shows no arc.

Items 5 and 6 (derived values, hostile program files, tiny minimums) are
reproduced in ``test_program_limits.py`` and item 8 (the console) in
``test_console_failsafe.py``, beside the code they test; this module has
the others.
"""
from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

import weldemu.commands.run as run_command
from canbus.bus import LOCKSTEP_INTERFACE
from canbus.nodes.wps import WpsNode
from run_log import ARC_MODES, WPS_STATES, run_program, write_program
from weldemu.cli import main

ROOT = Path(__file__).resolve().parents[1]
DB = cantools.database.load_file(str(ROOT / "dbc" / "weld_cell.dbc"))
ARC_COMMAND = DB.get_message_by_name("ArcCommand")
WPS_STATUS = DB.get_message_by_name("WpsStatus")
EXIT_BAD_INPUT, EXIT_ABORTED = 2, 3


# ---- helpers ---------------------------------------------------------------------------

def _decoded(frames, message):
    return [message.decode(m.data, decode_choices=False) for m in frames if m.arbitration_id == message.frame_id]


def _log_frames(path: Path) -> list[can.Message]:
    return list(can.LogReader(str(path)))


def assert_arc_out(frames: list[can.Message]) -> None:
    """The controller's last ArcCommand is OFF and the power source's last status has no arc."""
    commands = _decoded([m for m in frames if not m.is_rx], ARC_COMMAND) or _decoded(frames, ARC_COMMAND)
    assert commands, "no ArcCommand on the bus"
    assert ARC_MODES[commands[-1]["ArcCmd_Mode"]] == "OFF"
    statuses = _decoded(frames, WPS_STATUS)
    if statuses:
        assert statuses[-1]["Wps_ArcEstablished"] == 0
        assert WPS_STATES[statuses[-1]["Wps_State"]] not in ("IGNITION", "WELD", "CRATER")


def _weldemu(*argv: str, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "weldemu", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT, **kwargs)


def _wait_for_arc_on(log: Path, proc: subprocess.Popen, timeout_s: float = 120.0) -> None:
    """Block until the candump log being written shows an ArcCommand ARC_ON (the weld is under way)."""
    marker = f" {ARC_COMMAND.frame_id:03X}##"
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        if log.exists():
            for line in log.read_text().splitlines(keepends=True):
                if marker in line and line.endswith("\n"):          # a whole line: "(t) ch 181##<flags><data> T"
                    data = bytes.fromhex(line.split("##", 1)[1][1:].split()[0])
                    if data[0] == 2:                                  # ArcCmd_Mode ARC_ON
                        return
        time.sleep(0.05)
    raise AssertionError("the weld never lit the arc")


def _one_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


@pytest.fixture
def long_program(tmp_path: Path) -> Path:
    return write_program(tmp_path, length_mm=60.0, speed=10.0)


# ---- 1. SIGTERM / SIGHUP / two SIGINTs mid-weld ----------------------------------------

@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_stop_signal_mid_weld_puts_the_arc_out_and_writes_the_report(tmp_path, long_program, signum):
    log, report = tmp_path / "run.log", tmp_path / "run.json"
    proc = _weldemu("run", str(long_program), "--quiet", "--log", str(log), "--report", str(report))
    _wait_for_arc_on(log, proc)
    proc.send_signal(signum)
    time.sleep(0.05)
    if proc.poll() is None:
        proc.send_signal(signum)          # a second signal during the shutdown changes nothing
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == EXIT_ABORTED, err
    assert "Traceback" not in err
    result = json.loads(report.read_text())
    assert (result["result"], result["fault"]) == ("aborted", signal.Signals(signum).name.lower())
    assert_arc_out(_log_frames(log))


def _catches(pid: int, signum: int) -> bool:
    """Whether process ``pid`` has a handler for ``signum`` installed (``SigCgt`` of /proc/PID/status)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) >> (signum - 1) & 1)
    return False


def test_stop_signal_during_start_up_ends_with_one_line(tmp_path):
    """SIGINT once weldemu owns the stop signals (it catches SIGTERM, which Python alone does not) and
    while it imports and pre-flights the 380 mm program (over a second): nothing has been sent."""
    log = tmp_path / "run.log"
    proc = _weldemu("run", str(ROOT / "examples" / "line_380mm.toml"), "--quiet", "--log", str(log))
    deadline = time.monotonic() + 60
    while not _catches(proc.pid, signal.SIGTERM):
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.005)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == EXIT_ABORTED:    # a very fast host reached the loop: then it is the drain's case
        assert_arc_out(_log_frames(log))
        return
    assert proc.returncode == 128 + signal.SIGINT
    assert "interrupted by SIGINT" in _one_line(err)


# ---- 2. a node that would raise inside the tick ----------------------------------------

@pytest.mark.parametrize("spec", ["drive1:noise=10@1.0s", "drive1:bias=20"])
def test_out_of_range_injection_never_leaves_a_traceback(tmp_path, long_program, spec):
    proc = _weldemu("run", str(long_program), "--quiet", "--inject", spec, "--log", str(tmp_path / "r.log"),
                    "--report", str(tmp_path / "r.json"))
    _, err = proc.communicate(timeout=120)
    assert "Traceback" not in err
    if proc.returncode == EXIT_BAD_INPUT:          # refused when parsed: nothing was sent
        assert spec in _one_line(err)
        assert not (tmp_path / "r.log").exists()
        return
    assert proc.returncode == EXIT_ABORTED, err
    assert json.loads((tmp_path / "r.json").read_text())["fault"].startswith(("drive_fault", "following_error"))
    assert_arc_out(_log_frames(tmp_path / "r.log"))


# ---- 3. the log's disk fills -----------------------------------------------------------

def _small_file_limit(limit_bytes: int):
    def apply() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)      # a write past the limit fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))
    return apply


def test_log_write_failure_mid_weld_is_a_named_fault_and_the_report_is_written(tmp_path, long_program):
    log, report = tmp_path / "run.log", tmp_path / "run.json"
    proc = _weldemu("run", str(long_program), "--quiet", "--log", str(log), "--report", str(report),
                    preexec_fn=_small_file_limit(1 << 20))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == EXIT_ABORTED, err
    assert "Traceback" not in err
    result = json.loads(report.read_text())
    assert result["result"] == "aborted"
    assert result["fault"].startswith("log_write_failed: ") and "File too large" in result["fault"]
    assert result["log_error"] is not None
    assert 0 < log.stat().st_size <= 1 << 20


def test_full_disk_log_still_gets_the_arc_out(tmp_path, monkeypatch):
    """The log on /dev/full (every write ENOSPC), judged from a tap bus on the same virtual channel."""
    program = write_program(tmp_path, length_mm=20.0)
    tap = can.Bus(interface=LOCKSTEP_INTERFACE, channel="failsafe-full", receive_own_messages=False)
    full_log = tmp_path / "full.log"             # a candump log whose writes go to /dev/full
    full_log.symlink_to("/dev/full")
    monkeypatch.setattr(run_command, "check_outputs", lambda *a, **k: None)   # it refuses devices up front
    try:
        code = main(["run", str(program), "--quiet", "--channel", "failsafe-full", "--log", str(full_log),
                     "--report", str(tmp_path / "r.json")])
        frames = []
        while (msg := tap.recv(timeout=0)) is not None:
            frames.append(msg)
    finally:
        tap.shutdown()
    result = json.loads((tmp_path / "r.json").read_text())
    assert code == EXIT_ABORTED
    assert result["fault"] == f"log_write_failed: {full_log}: No space left on device"
    controller_frames = [m for m in frames if m.arbitration_id == ARC_COMMAND.frame_id]
    assert ARC_MODES[ARC_COMMAND.decode(controller_frames[-1].data)["ArcCmd_Mode"].value] == "OFF"
    assert_arc_out(frames)


# ---- 4. bad output paths ---------------------------------------------------------------

@pytest.mark.parametrize("report", ["/no/such/dir/r.json", "{tmp}", "/dev/full", "{tmp}/run.log",
                                    "{program}"])
def test_bad_report_path_is_refused_before_anything_is_sent(tmp_path, capsys, report):
    program = write_program(tmp_path)
    target = report.format(tmp=tmp_path, program=program)
    code = main(["run", str(program), "--quiet", "--log", str(tmp_path / "run.log"), "--report", target])
    assert code == EXIT_BAD_INPUT
    assert "--report" in _one_line(capsys.readouterr().err)
    assert not (tmp_path / "run.log").exists()


def test_log_format_inspect_cannot_read_is_refused(tmp_path, capsys):
    code = main(["run", str(write_program(tmp_path)), "--quiet", "--log", str(tmp_path / "run.txt")])
    assert code == EXIT_BAD_INPUT
    assert ".txt" in _one_line(capsys.readouterr().err)


# ---- 7. a spoofed ArcCommand after the program's OFF -----------------------------------

class _ProgressHook:
    """Stands in for ``weldemu run``'s progress (weldemu.progress.RunProgress): ``hook`` is called every
    tick as the bar would be."""

    def __init__(self, hook) -> None:
        self._hook = hook

    def __call__(self, ctrl) -> None:
        self._hook(ctrl)

    def close(self) -> None:
        """The run's end: the hook has nothing to close."""


class _Attacker:
    """A foreign node on the cell's in-process channel, stepped once per tick after the cell's nodes, in
    the clock's hand-off (the run's progress hook, called first after tick 0, puts it there).

    It watches the bus; from the first controller ArcCommand OFF after the weld's CRATER on it sends
    ``attack(attacker, ctrl)``'s frames every tick for ``ticks`` ticks, with valid CRCs and the next
    alive counters of the frames it imitates."""

    def __init__(self, channel: str, ticks: int) -> None:
        self.bus = can.Bus(interface=LOCKSTEP_INTERFACE, channel=channel, receive_own_messages=False)
        self.frames: list[can.Message] = []
        self.alive = {ARC_COMMAND.frame_id: 0, WPS_STATUS.frame_id: 0}
        self.crater_seen = False
        self.attack_at: int | None = None      # index in ``frames`` where the attack began
        self.ticks_left = ticks
        self._stepped = False

    def __call__(self, ctrl) -> None:
        if self._stepped:
            return
        self._stepped = True
        step_nodes = ctrl.clock.hand_off

        def hand_off(now_s: float) -> None:
            step_nodes(now_s)
            self.step(ctrl)

        ctrl.clock.hand_off = hand_off

    def step(self, ctrl) -> None:
        while (msg := self.bus.recv(timeout=0)) is not None:
            self.frames.append(msg)
            if msg.arbitration_id == ARC_COMMAND.frame_id:
                signals = ARC_COMMAND.decode(msg.data, decode_choices=False)
                self.alive[msg.arbitration_id] = signals["ArcCmd_Alive"]
                self.crater_seen |= signals["ArcCmd_Mode"] == 3
                if self.crater_seen and signals["ArcCmd_Mode"] == 0 and self.attack_at is None:
                    self.attack_at = len(self.frames)
            elif msg.arbitration_id == WPS_STATUS.frame_id:
                self.alive[msg.arbitration_id] = WPS_STATUS.decode(msg.data)["Wps_Counter"]
        if self.attack_at is not None and self.ticks_left > 0:
            self.ticks_left -= 1
            self.bus.send(self.frame(ctrl))

    def frame(self, ctrl) -> can.Message:
        raise NotImplementedError


class _ArcOnSpoofer(_Attacker):
    """ARC_ON as if from the controller."""

    def frame(self, ctrl) -> can.Message:
        signals = {"ArcCmd_Mode": 2, "ArcCmd_Alive": (self.alive[ARC_COMMAND.frame_id] + 1) % 256,
                   "ArcCmd_Current": 180, "ArcCmd_Voltage": 22, "ArcCmd_WireFeed": 6.5,
                   "ArcCmd_CraterCurrent": 120, "ArcCmd_CraterVoltage": 18, "ArcCmd_CraterWireFeed": 4.3}
        return ctrl.codec.encode("ArcCommand", signals)


class _ArcReporter(_Attacker):
    """A power source reporting a burning arc (WELD, arc established) while the controller says OFF."""

    def frame(self, ctrl) -> can.Message:
        signals = {"Wps_State": 3, "Wps_Counter": (self.alive[WPS_STATUS.frame_id] + 1) % 256,
                   "Wps_ArcEstablished": 1, "Wps_WireStick": 0, "Wps_GasValve": 1, "Wps_Fault": 0,
                   "Wps_Current": 180, "Wps_Voltage": 22, "Wps_WireFeed": 6.5}
        return ctrl.codec.encode("WpsStatus", signals)


def _attacked_run(tmp_path, monkeypatch, attacker: _Attacker, channel: str) -> tuple[int, dict]:
    program = write_program(tmp_path, length_mm=20.0)
    monkeypatch.setattr(run_command, "RunProgress", lambda weld_ticks, pass_count: _ProgressHook(attacker))
    try:
        code = main(["run", str(program), "--channel", channel, "--report", str(tmp_path / "r.json")])
    finally:
        attacker.bus.shutdown()
    assert attacker.attack_at is not None
    return code, json.loads((tmp_path / "r.json").read_text())


def test_spoofed_arc_on_cannot_light_the_arc_nor_lock_the_controller_out(tmp_path, monkeypatch):
    """ARC_ON every tick for 300 ms from the program's OFF on (through burnback and postflow, when the
    gas still flows): the controller's own OFF, every 4 ms, keeps the power source from welding."""
    attacker = _ArcOnSpoofer("failsafe-spoof", ticks=300)
    code, result = _attacked_run(tmp_path, monkeypatch, attacker, "failsafe-spoof")
    assert (code, result["result"]) == (0, "ok")
    after = _decoded(attacker.frames[attacker.attack_at:], WPS_STATUS)
    assert after and not any(s["Wps_State"] == 3 for s in after[1:])    # no WELD after the burnback status
    assert_arc_out(attacker.frames)


def test_arc_reported_while_commanded_off_is_a_fault(tmp_path, monkeypatch):
    attacker = _ArcReporter("failsafe-arc", ticks=300)
    code, result = _attacked_run(tmp_path, monkeypatch, attacker, "failsafe-arc")
    assert code == EXIT_ABORTED
    assert result["fault"].startswith("arc_uncommanded: the power source reports an arc (WELD)")
    commands = _decoded(attacker.frames, ARC_COMMAND)
    assert ARC_MODES[commands[-1]["ArcCmd_Mode"]] == "OFF"


# ---- 9. a flood of EMCY frames ---------------------------------------------------------

class _Flooder:
    def __init__(self, channel: str, per_tick: int, ticks: range) -> None:
        self.bus = can.Bus(interface=LOCKSTEP_INTERFACE, channel=channel, receive_own_messages=False)
        self.per_tick, self.ticks, self.sent = per_tick, ticks, 0
        emcy = DB.get_message_by_name("EMCY_Wps")
        self.frame = can.Message(arbitration_id=emcy.frame_id, is_extended_id=False, is_fd=True,
                                 data=emcy.encode({"EMCY_ErrorCode": 0, "EMCY_ErrorRegister": 0, "EMCY_Info": 0}))

    def __call__(self, ctrl) -> None:
        while self.bus.recv(timeout=0) is not None:
            pass
        if ctrl.counters.ticks in self.ticks:
            for _ in range(self.per_tick):
                self.bus.send(self.frame)
            self.sent += self.per_tick


def test_emcy_flood_keeps_the_report_small(tmp_path, monkeypatch):
    program = write_program(tmp_path, length_mm=5.0)
    flooder = _Flooder("failsafe-emcy", per_tick=1000, ticks=range(500, 700))
    monkeypatch.setattr(run_command, "RunProgress", lambda weld_ticks, pass_count: _ProgressHook(flooder))
    try:
        code = main(["run", str(program), "--channel", "failsafe-emcy", "--report", str(tmp_path / "r.json")])
    finally:
        flooder.bus.shutdown()
    report_bytes = (tmp_path / "r.json").stat().st_size
    result = json.loads((tmp_path / "r.json").read_text())
    assert code == 0 and result["result"] == "ok"
    assert result["emcy_total"] == flooder.sent == 200_000
    assert result["emcy_counts"] == {"Wps NO_ERROR": 200_000}
    assert len(result["emcy"]) == 100
    assert report_bytes < 100_000


# ---- 10. the controller's own monitors -------------------------------------------------

def test_position_jump_mid_weld_is_the_controllers_following_error(tmp_path):
    """From 1.5 s on drive 2 reports 0.05 rad (2.865 deg) more than it is at: its own servo sees nothing
    wrong (no fault bit); the controller's monitor does, in the first tick that reads it."""
    run = run_program(tmp_path, write_program(tmp_path), "--inject", "drive2:bias=0.05@1.5s")
    assert run.exit_code == EXIT_ABORTED
    fault = run.report["fault"]
    assert fault == "following_error: joint 2 is 2.865 deg from its setpoint (motion.following_error_limit_deg = 1)"
    assert run.report["fault_at_s"] == pytest.approx(1.5, abs=0.0021)
    assert ARC_MODES[run.of("ArcCommand")[-1][1]["ArcCmd_Mode"]] == "OFF"


def test_an_in_process_node_that_raises_is_a_named_fault_and_the_arc_goes_out(tmp_path, monkeypatch):
    """The power source's poll raises from 1.5 s on (mid weld): the runner steps it in the clock's
    hand-off, so the fault is the next tick's, and the drain still sends OFF."""
    poll = WpsNode.poll

    def crashing_poll(self, now_s, *args, **kwargs):
        if now_s >= 1.5:
            raise RuntimeError("power source crashed")
        return poll(self, now_s, *args, **kwargs)

    monkeypatch.setattr(WpsNode, "poll", crashing_poll)
    run = run_program(tmp_path, write_program(tmp_path))
    assert run.exit_code == EXIT_ABORTED
    assert run.report["fault"] == "node_error: RuntimeError: power source crashed"
    assert run.report["fault_at_s"] == pytest.approx(1.501, abs=1e-9)
    assert ARC_MODES[run.of("ArcCommand")[-1][1]["ArcCmd_Mode"]] == "OFF"


def test_following_error_limit_is_the_programs(tmp_path):
    """A 0.01 rad (0.573 deg) jump stays under the default 1 deg and trips a 0.5 deg limit."""
    ok = run_program(tmp_path, write_program(tmp_path), "--inject", "drive2:bias=0.01@1.5s")
    assert ok.exit_code == 0, ok.report["fault"]
    tight = write_program(tmp_path, "")
    tight.write_text(tight.read_text().replace("approach_lift_mm = 5.0",
                                               "approach_lift_mm = 5.0\nfollowing_error_limit_deg = 0.5"))
    run = run_program(tmp_path, tight, "--inject", "drive2:bias=0.01@1.5s")
    assert run.exit_code == EXIT_ABORTED
    assert run.report["fault"].startswith("following_error: joint 2 is 0.573 deg")


def test_silent_power_source_is_noticed_within_its_status_timeout(tmp_path):
    run = run_program(tmp_path, write_program(tmp_path, length_mm=20.0), "--inject", "wps:drop@2.0s")
    assert run.exit_code == EXIT_ABORTED
    assert run.report["fault"].startswith("power_source_silent: no WpsStatus for ")
    last_status_s = run.of("WpsStatus")[-1][0]
    # the fault tick: the last frame of the controller before the drain's 100 ms of FAULT ticks
    assert run.report["fault_at_s"] - last_status_s == pytest.approx(0.020, abs=0.0021)
    assert ARC_MODES[run.of("ArcCommand")[-1][1]["ArcCmd_Mode"]] == "OFF"


# ---- 11. honest reports and one-line flag errors ---------------------------------------

def test_power_source_fault_names_its_cause(tmp_path):
    run = run_program(tmp_path, write_program(tmp_path, length_mm=20.0), "--inject", "wps:wire_stick")
    assert run.exit_code == EXIT_ABORTED
    assert run.report["fault"] == "power_source: WIRE_STICK"


def test_failed_ignitions_are_not_arc_time(tmp_path):
    """Two failed ignitions with one retry: no arc ever burns, so arc time is 0."""
    run = run_program(tmp_path, write_program(tmp_path, retries=1), "--inject", "wps:ignition_fail=2")
    assert run.exit_code == EXIT_ABORTED
    assert not any(s["Wps_ArcEstablished"] for _, s in run.of("WpsStatus"))
    assert run.report["arc_on_s"] == 0.0


@pytest.mark.parametrize("flags, named", [(["--spin-us", "nan"], "--spin-us"),
                                          (["--priority", "-5"], "--priority"),
                                          (["--cpu", "4096"], "--cpu"),
                                          (["--feedback-timeout-ms", "nan"], "--feedback-timeout-ms"),
                                          (["--heartbeat-timeout-ms", "inf"], "--heartbeat-timeout-ms"),
                                          (["--console", "socket://[::1"], "--console")])
def test_bad_flag_values_are_one_line_errors(tmp_path, capsys, flags, named):
    code = main(["run", str(write_program(tmp_path)), "--quiet", *flags])
    assert code == EXIT_BAD_INPUT
    assert named in _one_line(capsys.readouterr().err)


def test_second_sigint_50_ms_later_still_exits_3(tmp_path, long_program):
    report = tmp_path / "run.json"
    log = tmp_path / "run.log"
    proc = _weldemu("run", str(long_program), "--quiet", "--log", str(log), "--report", str(report))
    _wait_for_arc_on(log, proc)
    for _ in range(2):
        proc.send_signal(signal.SIGINT)
        time.sleep(0.05)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == EXIT_ABORTED, err
    assert json.loads(report.read_text())["fault"] == "sigint"


@pytest.fixture(autouse=True)
def _no_inherited_can_config(monkeypatch):
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)
    os.environ.setdefault("PYTHONUNBUFFERED", "1")


# ---- what pre-flight passes, the drives accept ------------------------------------------

NINH2022_RATED_DEG_S = np.array([150, 150, 180, 300, 300, 400])     # the arm's data (robots.py, the paper)
DRIVE_VELOCITY_MAX_RAD_S = 7.0                                       # ServoLimits' documented default
HALF_SPEED = 0.5                                                     # joint moves at half the rated speed
# A step between two setpoints as the log carries them is off by up to one quantum of each.
STEP_TOLERANCE_RAD = 2 * DB.get_message_by_name("JointSetpoints").get_signal_by_name("SP_J6").scale


def _largest_setpoint_steps_rad(run) -> np.ndarray:
    _, q = run.setpoints()
    return np.abs(np.diff(q, axis=0)).max(axis=0)


def test_a_fast_wrist_move_pre_flight_passes_runs_without_a_drive_fault(tmp_path):
    # Joint 6 starts 170 deg from the seam's: the move to the start reaches half of joint 6's rated
    # 400 deg/s, beyond the 3.0 rad/s a drive allowed before its limit covered the arm's ratings.
    program = write_program(tmp_path, length_mm=5.0)
    program.write_text(program.read_text().replace("home_deg = [0, 90, -120, 0, -120, 0]",
                                                   "home_deg = [0, 90, -120, 0, -120, -170]"))
    run = run_program(tmp_path, program)
    assert (run.exit_code, run.report["result"], run.report["emcy_total"]) == (0, "ok", 0), run.report["fault"]
    joint6_step_rad = _largest_setpoint_steps_rad(run)[5]
    assert 3.0e-3 < joint6_step_rad <= HALF_SPEED * np.radians(NINH2022_RATED_DEG_S[5]) * 1e-3 + STEP_TOLERANCE_RAD


def test_an_arm_without_ratings_moves_within_the_drives_limits(tmp_path):
    # The ninh2022 geometry as a DH table without speed ratings: the joint moves are planned against
    # the drives' limits instead of jumping.
    program = write_program(tmp_path, length_mm=5.0)
    program.write_text(program.read_text().replace('builtin = "ninh2022"\n', "").replace(
        "home_deg = [0, 90, -120, 0, -120, 0]", """home_deg = [0, 90, -120, 0, -120, -170]
[robot.dh]
a_m = [0.120, 0.270, 0.205, 0.0, 0.0, 0.0]
alpha_deg = [-90, 0, -90, -90, 90, 0]
d_m = [0.150, 0.0, 0.0, 0.238, 0.0, 0.339]
theta_offset_deg = [0, 90, 0, 0, 0, 0]
joint_sign = [1, -1, 1, 1, 1, 1]
limits_deg = [[-170, 170], [-10, 190], [-170, 170], [-190, 190], [-135, 135], [-360, 360]]"""))
    run = run_program(tmp_path, program)
    assert (run.exit_code, run.report["result"], run.report["emcy_total"]) == (0, "ok", 0), run.report["fault"]
    steps_rad = _largest_setpoint_steps_rad(run)
    assert steps_rad[5] > 3.0e-3                               # the move is fast ...
    assert steps_rad.max() <= HALF_SPEED * DRIVE_VELOCITY_MAX_RAD_S * 1e-3 + STEP_TOLERANCE_RAD   # ... and planned
