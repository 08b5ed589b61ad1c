"""The console's fail-safe part: live $WEAVE changes proven and blended, the E-stop never lost, a bounded
cost per tick, and `weldemu serve` surviving whatever a program or a run raises (issue 20 item 8, 23)."""
import argparse
import itertools
import math
import random
import re
import signal
import socket
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import serial

from canbus.codec import CellCodec
from canbus.io import read_log
from firmware_py.clock import LockstepClock
from firmware_py.console.port import PtyPort, ServedSocketPort
from firmware_py.console.service import ConsoleService
from firmware_py.pattern.params import WeaveParams
from firmware_py.pattern.sinlut import MathTrig
from firmware_py.pattern.weave import WeaveGenerator
from firmware_py.pattern.stitch import ArcMode, StitchState
from firmware_py.preflight import preflight
from firmware_py.program import load_program
from firmware_py.sequencer import CellState
from test_console_common import Cell, write_program
from test_console_service import arc_commands, setpoints
from weldemu.cell import Cell as EmulatedCell

TICK_S = 0.001
CODEC = CellCodec()
SEAM_X_MM = 450.0        # the test seam runs along +y at x = 450 with the torch down: +W (left) is -x
PROGRAMMED = WeaveParams(pattern="sine", amplitude_mm=2.0, frequency_hz=2.0)


def as_programmed(weave: WeaveParams) -> WeaveParams:
    """The running weave without the acceleration limit pre-flight derived from the arm (the program gives none)."""
    return replace(weave, max_lateral_accel_mm_s2=None)
_channels = itertools.count()


def make_cell(directory: Path, extra: str = "", port=None, seam_end_y_mm: float = 6.0, weave_extra: str = "",
              **service_kwargs) -> Cell:
    """The test program (its seam ending at ``seam_end_y_mm``, ``weave_extra`` lines added to its [weave])
    on the cell weldemu builds (the power source set from the program), stepped by hand."""
    path = write_program(directory, extra=extra)
    path.write_text(path.read_text().replace("[450, 6, 100]", f"[450, {seam_end_y_mm:g}, 100]")
                    .replace("[weave]\n", "[weave]\n" + weave_extra))
    plan = preflight(load_program(path))
    bus_args = argparse.Namespace(interface="virtual", channel=f"console-failsafe-{next(_channels)}", bitrate=None,
                                  data_bitrate=None, fd=True)
    log_path = directory / "frames.log"
    emulated = EmulatedCell(bus_args, log_path=str(log_path))
    clock = LockstepClock(plan.program.motion.tick_s)
    ctrl = emulated.controller(plan, clock, lockstep=True)
    clock.start()
    port = port or PtyPort()
    # A served port's clients are the test's own sockets.
    client = serial.Serial(port.path, 115200, timeout=0.5) if isinstance(port, PtyPort) else serial.Serial()
    service = ConsoleService(port, directory, can_run=False, **service_kwargs)
    service.attach(ctrl)
    return Cell(ctrl, service, client, log_path, ctrl.recorder, (emulated.bus, emulated.node_bus))


@pytest.fixture
def cell(tmp_path):
    c = make_cell(tmp_path)
    yield c
    c.close()


def welding(cell, after_s: float) -> None:
    cell.step_until(lambda: cell.ctrl.sequencer.stitch_state is StitchState.WELD)
    cell.step(round(after_s / TICK_S))


def lateral_mm(frames) -> tuple[np.ndarray, np.ndarray]:
    """(ticks, +W offset of the commanded TCP from the seam in mm) of the JointSetpoints frames from
    the first ArcCommand ARC_ON to the first CRATER (the weld on the seam)."""
    arcs = arc_commands(frames)
    start = next(t for t, m in arcs if m is ArcMode.ARC_ON)
    end = next(t for t, m in arcs if m is ArcMode.CRATER)
    sps = setpoints(frames)
    ticks = np.array([t for t in sorted(sps) if start <= t < end])
    return ticks, np.array([SEAM_X_MM - sps[t][0][0] for t in ticks])


def ended_clean(cell) -> bool:
    seq = cell.ctrl.sequencer
    return seq.state is CellState.DONE and not cell.ctrl.counters.emcy


# ---- live $WEAVE changes ----------------------------------------------------------------------
def test_the_generator_blends_a_change_in_from_the_cycle_it_was_asked_for():
    gen = WeaveGenerator(PROGRAMMED, TICK_S, 7.0, trig=MathTrig())
    x, down, ds = (1.0, 0.0, 0.0), (0.0, 0.0, -1.0), 0.007       # +W = +y
    for _ in range(100):
        gen.step(x, down, ds)
    assert gen.request_params(replace(PROGRAMMED, bias_mm=1.0), at_cycle=2)
    y, cycles = [], []
    for _ in range(1500):
        out = gen.step(x, down, ds)
        y.append(out.offset_mm[1])
        cycles.append(out.cycles)
    k = np.arange(101, 1601)                                     # the steps taken, 1-based
    sine = 2.0 * np.sin(2 * math.pi * 2.0 * k * TICK_S)
    boundary = cycles.index(2)                                   # the wrap that completes cycle 2
    assert k[boundary] in (999, 1000, 1001)
    y = np.array(y)
    assert y[:boundary] == pytest.approx(sine[:boundary], abs=1e-9)        # untouched before it
    assert y[boundary + 201:] == pytest.approx(sine[boundary + 201:] + 1.0, abs=1e-9)
    assert np.abs(np.diff(y - sine)).max() <= 1.5 * 1.0 / 200 + 1e-9       # the smoothstep's peak rate
    assert not gen.request_params(PROGRAMMED, at_cycle=2)                 # that boundary has passed


def test_bias_change_is_blended_in_and_the_weld_ends_done(tmp_path):
    cell = make_cell(tmp_path, seam_end_y_mm=20.0)     # 3.7 s of weld
    welding(cell, after_s=0.7)              # the weave envelope (0.2 s) has been up for a whole cycle
    request = cell.ctrl.counters.ticks
    cell.send(b"$WEAVE bias_mm=1\n")
    lines = cell.replies(1, expect=2)
    assert lines[-1] == "ok"
    cell.step_until(lambda: cell.ctrl.sequencer.finished)
    assert ended_clean(cell), (cell.ctrl.sequencer.fault, cell.ctrl.counters.emcy)
    assert "bias_mm=1" in lines[0] and "blended in over 0.2 s" in lines[0]
    t, w = lateral_mm(cell.frames())
    period = 500                             # ticks of one 2 Hz cycle
    before = w[(t >= request - period) & (t < request)]
    after = w[(t >= request + period + 201) & (t < request + 2 * period + 201)]   # boundary <= 1 cycle, blend 0.2 s
    assert len(after) == period
    assert before.mean() == pytest.approx(0.0, abs=0.01) and after.mean() == pytest.approx(1.0, abs=0.01)
    # No step: per tick the TCP moves at most the sine's own slope (A w dt) plus the smoothstep's
    # peak rate (1.5 * 1 mm over 200 ticks), where a step would move it 1 mm in one tick.
    steps = np.abs(np.diff(w[(t >= request) & (t < request + 2 * period)]))
    assert steps.max() <= 2.0 * 2 * math.pi * 2.0 * TICK_S + 1.5 * 1.0 / 200 + 1e-3
    cell.close()


@pytest.fixture
def loose_cell(tmp_path):
    """The test program with a lateral acceleration limit above what the arm follows (10000 mm/s^2)."""
    c = make_cell(tmp_path, weave_extra="max_lateral_accel_mm_s2 = 10000.0\n")
    yield c
    c.close()


def test_a_change_beyond_the_joint_limits_is_refused_naming_why_and_nothing_changes(loose_cell):
    cell = loose_cell
    welding(cell, after_s=0.3)
    cell.send(b"$WEAVE amplitude_mm=10 frequency_hz=5\n")      # within the weave's own limits (9870 mm/s^2)
    (line,) = cell.replies(1, expect=1)
    assert line.startswith("error:13 $WEAVE amplitude_mm=10 frequency_hz=5: joint ")
    assert "exceeds its limit" in line and "mm along short" in line
    seq = cell.ctrl.sequencer
    assert seq.weave_params == replace(PROGRAMMED, max_lateral_accel_mm_s2=10000.0)
    cell.step_until(lambda: seq.finished)
    assert ended_clean(cell)
    _, w = lateral_mm(cell.frames())
    assert np.abs(w).max() == pytest.approx(2.0, abs=0.01)      # the programmed amplitude throughout


def test_a_change_beyond_the_arms_weave_limit_is_refused_naming_a_frequency_that_fits(cell):
    # The program gives no max_lateral_accel_mm_s2: the change is checked against the arm's (docs/pattern.md
    # "Limits from the arm"); a sine of 10 mm needs A (2 pi f)^2, so the named maximum is sqrt(limit / A) / 2 pi.
    welding(cell, after_s=0.3)
    cell.send(b"$WEAVE amplitude_mm=10 frequency_hz=5\n")
    (line,) = cell.replies(1, expect=1)
    match = re.fullmatch(r"error:13 weave\.frequency_hz: 5 needs a peak lateral acceleration of 9870 mm/s\^2 > "
                         r"max_lateral_accel_mm_s2 = ([\d.]+); maximum frequency_hz here ([\d.]+)", line)
    assert match, line
    limit, f_max = float(match.group(1)), float(match.group(2))
    assert f_max == pytest.approx(math.sqrt(limit / 10.0) / (2.0 * math.pi), abs=0.05)
    assert as_programmed(cell.ctrl.sequencer.weave_params) == PROGRAMMED
    cell.step_until(lambda: cell.ctrl.sequencer.finished)
    assert ended_clean(cell)


RANDOM_RANGES = {"amplitude_mm": (0.5, 10.0), "frequency_hz": (0.5, 5.0), "bias_mm": (-3.0, 3.0),
                 "dwell_left_s": (0.0, 0.2), "dwell_right_s": (0.0, 0.2), "tilt_deg": (-40.0, 40.0),
                 "travel_angle_deg": (-40.0, 40.0)}


def test_random_changes_either_run_to_the_end_or_are_refused(tmp_path):
    """One long weld, a random change every 0.7 s: whatever is answered ok never aborts it, a refusal
    changes nothing."""
    rng = random.Random(26)
    cell = make_cell(tmp_path, seam_end_y_mm=40.0)     # 6.6 s of weld
    try:
        seq = cell.ctrl.sequencer
        welding(cell, after_s=0.3)
        answers = []
        for _ in range(8):
            keys = rng.sample(sorted(RANDOM_RANGES), rng.randint(1, 2))
            text = " ".join(f"{k}={rng.uniform(*RANDOM_RANGES[k]):.2f}" for k in keys)
            before = seq.weave_params
            cell.send(f"$WEAVE {text}\n".encode())
            lines = cell.replies(1, expect=1)
            answers.append((text, lines[-1]))
            if lines[-1] != "ok":
                assert lines[-1].split()[0] in ("error:13", "error:7"), lines
                assert seq.weave_params == before
            cell.step(700)
            assert not seq.finished, answers
        cell.step_until(lambda: seq.finished)
        assert ended_clean(cell), (answers, seq.fault, cell.ctrl.counters.emcy)
        assert sum(answer == "ok" for _, answer in answers) >= 4
    finally:
        cell.close()


def test_a_worker_check_answers_later_the_loop_and_realtime_characters_go_on(tmp_path):
    cell = make_cell(tmp_path, weave_check_thread=True)
    try:
        welding(cell, after_s=0.3)
        cell.send(b"$WEAVE amplitude_mm=3\n$STATUS\n")
        cell.step_until(lambda: cell.service.check_thread is not None)
        ticks = cell.ctrl.counters.ticks
        cell.send(b"?")
        (status,) = cell.replies(2, expect=1)       # the loop goes on, `?` is answered, the lines wait
        assert status.startswith("<WELD|") and int(status.rstrip(">").split("Tick:")[1]) > ticks
        cell.service.check_thread.join()
        lines = cell.replies(1)
        assert lines[0].startswith("[MSG:weave change checked for the rest of the pass: amplitude_mm=3")
        assert lines[1] == "ok" and lines[2] == "[STATUS:state=WELD]" and lines[-1] == "ok"
        cell.step_until(lambda: cell.ctrl.sequencer.finished)
        assert ended_clean(cell)
        _, w = lateral_mm(cell.frames())
        assert np.abs(w).max() == pytest.approx(3.0, abs=0.01)
    finally:
        cell.close()


def test_a_worker_check_that_missed_its_cycle_is_redone_further_ahead(tmp_path):
    cell = make_cell(tmp_path, seam_end_y_mm=60.0, weave_check_thread=True)     # 9.4 s of weld
    try:
        welding(cell, after_s=0.2)
        cell.send(b"$WEAVE bias_mm=0.5\n")
        cell.step_until(lambda: cell.service.check_thread is not None)
        first = cell.service.check_thread
        first.join()
        for _ in range(1100):               # the loop passes the boundary the check was for (2 Hz: 500 ticks)
            cell.ctrl.tick()                # without the console's poll; the clock's hand-off steps the nodes
            cell.ctrl.clock.wait_next()
        cell.step()                          # sees the late result: a new check, further ahead
        second = cell.service.check_thread
        assert second is not None and second is not first
        second.join()
        lines = cell.replies(1, expect=2)
        assert lines[-1] == "ok"
        cycle = int(lines[0].split("from weave cycle ")[1].rstrip("]"))
        assert cycle >= 2 + 2 * 2            # 2 cycles passed during the first: redone twice as far ahead
        cell.step_until(lambda: cell.ctrl.sequencer.finished)
        assert ended_clean(cell)
    finally:
        cell.close()


def test_weave_refused_during_a_feed_hold(cell):
    welding(cell, after_s=0.3)
    cell.send(b"!$WEAVE bias_mm=1\n")
    lines = cell.replies(1, expect=2)
    assert lines[0] == "[MSG:feed hold (arc_off)]" and lines[1].startswith("error:7 $WEAVE: not during a feed hold")


# ---- the E-stop is never lost -----------------------------------------------------------------
def recv_until(cell, conn: socket.socket, marker: bytes) -> bytes:
    """What ``conn`` received up to ``marker``, stepping the loop meanwhile (at most 2000 ticks)."""
    conn.settimeout(0.001)
    data = b""
    for _ in range(2000):
        if marker in data:
            break
        cell.step()
        try:
            chunk = conn.recv(4096)
        except TimeoutError:
            continue
        except OSError:                      # reset: the console turned it away
            break
        if not chunk:
            break
        data += chunk
    return data


def estop_cuts_the_arc(cell) -> None:
    """The run faulted with estop; from the tick after the E-stop was read every ArcCommand is OFF."""
    cell.step_until(lambda: cell.ctrl.sequencer.finished)
    cell.step(100)
    assert cell.ctrl.sequencer.fault == "estop"
    (estop,) = [e for e in cell.service.events if e["event"] == "estop"]
    arcs = arc_commands(cell.frames())
    assert [m for t, m in arcs if t < estop["tick"]][-1] is ArcMode.ARC_ON
    assert all(m is ArcMode.OFF for t, m in arcs if t >= estop["tick"])


@pytest.fixture
def served(tmp_path):
    port = ServedSocketPort("socket://127.0.0.1:0")
    c = make_cell(tmp_path, port=port)
    sockets = []

    def connect() -> socket.socket:
        conn = socket.create_connection(port.address, timeout=1.0)
        sockets.append(conn)
        return conn

    yield c, connect
    for conn in sockets:
        conn.close()
    c.close()


def test_a_client_that_reconnects_at_once_is_the_console_and_its_ctrl_x_acts(served):
    cell, connect = served
    welding(cell, after_s=0.2)
    first = connect()
    first.sendall(b"?")
    cell.step(3)
    assert recv_until(cell, first, b">\r\n").startswith(b"<WELD|")
    first.close()
    second = connect()                       # accepted while the first's end is not read yet
    second.sendall(b"\x18")
    reply = recv_until(cell, second, b"emergency stop]\r\n")
    assert b"error:6" not in reply and reply.endswith(b"[MSG:emergency stop]\r\n")
    estop_cuts_the_arc(cell)


def test_ctrl_x_from_a_second_connection_stops_the_weld(served):
    cell, connect = served
    welding(cell, after_s=0.2)
    console = connect()
    cell.step(2)
    other = connect()
    cell.step(2)
    assert recv_until(cell, other, b"\r\n").startswith(b"error:6 console already in use")
    other.sendall(b"$STOP\n\x18")             # a busy connection's lines are not read; its Ctrl-X is
    assert recv_until(cell, other, b"passed to the console]\r\n").endswith(b"[MSG:emergency stop passed to the console]\r\n")
    assert recv_until(cell, console, b"emergency stop]\r\n").endswith(b"[MSG:emergency stop]\r\n")
    estop_cuts_the_arc(cell)
    assert not cell.ctrl.sequencer.stopping   # the $STOP line was not taken


# ---- a bounded cost per tick ------------------------------------------------------------------
def test_a_flood_of_realtime_characters_costs_one_status_and_one_event_a_tick(cell, monkeypatch):
    welding(cell, after_s=0.2)
    computed = []
    status = cell.service.status
    monkeypatch.setattr(cell.service, "status", lambda: computed.append(1) or status())
    cell.send(b"?" * 640 + b"!" * 64 + b"~" * 64)
    polls = 0
    while cell.service.bytes_in < 768:
        before = len(computed)
        cell.step()
        polls += 1
        assert len(computed) - before <= 1 and polls <= 100
    lines = []
    for _ in range(200):
        lines += cell.replies(1)
        if len(lines) >= 768:
            break
    assert sum(line.startswith("<WELD|") for line in lines) == 640      # every `?` answered
    assert lines.count("[MSG:feed hold (arc_off)]") == 64 and lines.count("[MSG:resume]") == 64
    kinds = [e["event"] for e in cell.service.events]
    assert kinds.count("feed_hold") == 1 and kinds.count("resume") == 1


def test_repeated_ctrl_x_is_acted_on_and_logged_once(cell, capsys):
    welding(cell, after_s=0.2)
    cell.send(b"\x18" * 64)
    lines = cell.replies(1, expect=64)
    assert lines == ["[MSG:emergency stop]"] * 64
    assert [e["event"] for e in cell.service.events].count("estop") == 1
    assert capsys.readouterr().err.count("console: estop") == 1
    estop_cuts_the_arc(cell)


# ---- whatever $LOAD or a command raises is one error line -------------------------------------
@pytest.fixture
def idle(tmp_path):
    programs = tmp_path / "programs"
    programs.mkdir()
    write_program(programs, "good.toml")
    port = PtyPort()
    client = serial.Serial(port.path, 115200, timeout=0.01)
    service = ConsoleService(port, programs, can_run=True)

    def ask(data: bytes) -> list[str]:
        """The reply lines up to the one that ends the answer (ok, error, or the `?` report)."""
        client.write(data)
        client.flush()
        text = b""
        for _ in range(2000):
            service.poll()
            text += client.read(client.in_waiting or 1)
            last = text.rsplit(b"\r\n", 2)[-2] if text.endswith(b"\r\n") else b""
            if last == b"ok" or last.startswith((b"error:", b"<")):
                break
        return text.decode().split("\r\n")[:-1]

    yield service, ask
    client.close()
    port.close()


@pytest.mark.parametrize("exc", [UnicodeDecodeError("utf-8", b"\xe9", 0, 1, "invalid continuation byte"),
                                 RecursionError("maximum recursion depth exceeded"),
                                 ValueError("Exceeds the limit (4300 digits) for integer string conversion")])
def test_any_loader_exception_is_the_files_error_line_and_the_console_goes_on(idle, monkeypatch, exc):
    service, ask = idle
    (service.program_dir / "bad.toml").write_text("name = 'x'\n")
    import firmware_py.console.service as module

    real = module.load_program
    monkeypatch.setattr(module, "load_program",
                        lambda path: (_ for _ in ()).throw(exc) if path.name == "bad.toml" else real(path))
    (line,) = ask(b"$LOAD bad.toml\n")
    assert line.startswith(f"error:11 bad.toml: cannot be read ({type(exc).__name__}: ")
    assert ask(b"?")[0].startswith("<IDLE|")
    assert ask(b"$LOAD good.toml\n")[-1] == "ok" and service.plan is not None


def test_a_preflight_or_command_exception_is_an_error_line(idle, monkeypatch):
    service, ask = idle
    import firmware_py.console.service as module

    monkeypatch.setattr(module, "preflight", lambda program: 1 / 0)
    (line,) = ask(b"$LOAD good.toml\n")
    assert line.startswith("error:12 good.toml: pre-flight failed (ZeroDivisionError: ")
    monkeypatch.setattr(ConsoleService, "_cmd_param", lambda self, command: {}["x"])
    (line,) = ask(b"$PARAM\n")
    assert line == "error:16 $PARAM: unexpected KeyError: 'x'"
    assert ask(b"$HELP\n")[-1] == "ok"


# ---- weldemu serve ----------------------------------------------------------------------------
# serve with a fault injected into this process's modules, then the CLI (the injection is ours).
SERVE = """
import sys, time
import firmware_py.console.service as service
import firmware_py.sequencer as sequencer
real_load, real_step = service.load_program, sequencer.CellSequencer.step

def load_program(path):
    if path.name == "raises.toml":
        raise RecursionError("maximum recursion depth exceeded")
    return real_load(path)

def preflight(program):
    print("preflight started", file=sys.stderr, flush=True)
    while True:          # a pre-flight that does not end, in Python (as a huge pass would)
        pass

def step(self, inputs):
    if self.state is sequencer.CellState.WELD and self._ticks_in_state > 300:
        raise RuntimeError("injected")
    return real_step(self, inputs)

service.load_program = load_program
sequencer.CellSequencer.step = step
if sys.argv[1] == "endless-preflight":
    service.preflight = preflight
from weldemu.cli import main
sys.exit(main(sys.argv[2:]))
"""


@pytest.fixture
def serve(tmp_path):
    """Start ``weldemu serve --lockstep`` on a served socket (a fault mode for SERVE); (process, console, stderr)."""
    programs = tmp_path / "programs"
    programs.mkdir()
    write_program(programs, "good.toml")
    (programs / "raises.toml").write_text("name = 'x'\n")
    (programs / "latin1.toml").write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    (programs / "nested.toml").write_text("x = " + "[" * 100000 + "]" * 100000 + "\n")
    (programs / "hugeint.toml").write_text("name = 'x'\nx = 1" + "0" * 100000 + "\n")
    started = []

    def start(mode: str, *flags: str):
        proc = subprocess.Popen([sys.executable, "-c", SERVE, mode, "serve", "--console", "socket://127.0.0.1:0",
                                 "--program-dir", str(programs), "--lockstep", *flags],
                                stderr=subprocess.PIPE, text=True, cwd=tmp_path)
        started.append(proc)
        first = proc.stderr.readline()
        assert first.startswith("console: socket://127.0.0.1:"), first
        number = int(first.split("socket://127.0.0.1:")[1].split()[0])
        console = socket.create_connection(("127.0.0.1", number), timeout=30.0)
        return proc, console

    yield start
    for proc in started:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        proc.stderr.close()


def ask(console: socket.socket, data: bytes) -> list[str]:
    """Send, and read the reply lines up to the one that ends the answer (ok, error, `?` report)."""
    console.sendall(data)
    text = b""
    while True:
        chunk = console.recv(4096)
        assert chunk, text
        text += chunk
        last = text.rsplit(b"\r\n", 2)[-2] if text.endswith(b"\r\n") else b""
        if last == b"ok" or last.startswith((b"error:", b"<")):
            return text.decode().split("\r\n")[:-1]


@pytest.mark.parametrize("flag, value", [("--heartbeat-timeout-ms", "nan"), ("--feedback-timeout-ms", "inf"),
                                         ("--heartbeat-timeout-ms", "0")])
def test_serve_refuses_a_timeout_that_is_not_a_finite_positive_number(flag, value):
    done = subprocess.run([sys.executable, "-m", "weldemu", "serve", "--console", "pty", flag, value],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert done.stderr == f"weldemu serve: error: {flag}: must be a finite number > 0 ms, got {value}\n"


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_serve_ends_on_a_stop_signal_in_the_middle_of_a_preflight(serve, signum):
    proc, console = serve("endless-preflight")
    console.sendall(b"$LOAD good.toml\n")
    assert proc.stderr.readline() == "preflight started\n"
    proc.send_signal(signum)
    assert proc.wait(timeout=30) == 0
    assert proc.stderr.read().endswith(f"console: stopped by {signal.Signals(signum).name}\n")


def test_serve_answers_what_a_program_or_a_run_raises_and_keeps_serving_with_the_arc_off(serve, tmp_path):
    log = tmp_path / "frames.log"
    proc, console = serve("run-raises", "--log", str(log))
    for name, code in (("latin1", 11), ("nested", 11), ("hugeint", 11), ("raises", 11)):
        (line,) = ask(console, f"$LOAD {name}.toml\n".encode())
        assert line.startswith(f"error:{code} {name}.toml"), line
    assert ask(console, b"$LOAD good.toml\n")[-1] == "ok"
    assert ask(console, b"$RUN\n") == ["ok"]
    text = b""
    while b"$CLEAR to run again]" not in text:
        chunk = console.recv(4096)
        assert chunk, text
        text += chunk
    assert b"[MSG:alarm: internal_error: RuntimeError: injected" in text
    assert ask(console, b"?")[0].startswith("<ALARM|")           # still serving
    assert ask(console, b"$CLEAR\n") == ["ok"]
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=30) == 0
    err = proc.stderr.read()
    assert "Traceback" not in err and "fault: internal_error: RuntimeError: injected" in err
    modes = [ArcMode(int(CODEC.decode(m, decode_choices=False)[1]["ArcCmd_Mode"])) for m in read_log(log)
             if not m.is_rx and m.arbitration_id == CODEC.frame_id("ArcCommand")]
    assert ArcMode.ARC_ON in modes and modes[-1] is ArcMode.OFF
