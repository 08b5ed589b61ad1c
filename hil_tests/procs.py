"""Processes of a HIL run: candump capture, ``weldemu nodes``, ``weldemu run``.

Every process is the command a user runs, started with ``sys.executable``
(a real interpreter, not a pyenv shim). Their Python byte code is cached
under the temporary directory (``PYTHONPYCACHEPREFIX``; a tmpfs in the QEMU
guest), never written into the checkout: under emulation compiling the
project's modules costs tens of seconds per process.

The nodes run on the SYNC clock (``weldemu nodes --clock sync``): their
timers count the lockstep controller's ticks, however slow the guest, so
they keep their defaults. The only wall-clock limits left are the dead-peer
ones, generous (docs/hil.md, "Determinism"). ``CpuHog`` loads the CPUs for
the runs that must not depend on it.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import can

from canbus import ids

HOME_DEG = (0.0, 90.0, -120.0, 0.0, -120.0, 0.0)   # home of every HIL program; the drives power up there
# The arc job of every programs.write_program program, which the power source is given too (see node_flags).
PREFLOW_S, BURNBACK_S, POSTFLOW_S = 0.1, 0.05, 0.1
START_TIMEOUT_S = 180.0          # process start-up under emulation (imports) is slow
RUN_TIMEOUT_S = 600.0
# candump is the one reader nobody waits for: descheduled on a busy guest, its socket's default 208 KiB
# (~200 CAN FD frames, ~15 ticks) would overflow. 16 MiB holds ~16,000 frames (root in the guest:
# SO_RCVBUFFORCE); a drop that still happens is named (``Candump.stop``).
CANDUMP_RCVBUF_BYTES = 1 << 24
POLL_MS = 10.0                   # the nodes' longest wait for a frame: how late they notice a dead controller
# The dead-peer limits (wall clock). Under TCG a process stalls for up to a second, longer beside a CPU
# hog. The nodes' limit is above the controller's: a dead drive is named by the controller (which then
# goes on sending SYNC) before the drives still alive could take the controller for dead.
FEEDBACK_TIMEOUT_MS = 5000.0
DEAD_MASTER_MS = 10000.0


def _wps_job_flags(preflow_s: float, burnback_s: float, postflow_s: float) -> tuple[str, ...]:
    return ("--preflow-ms", repr(preflow_s * 1e3), "--burnback-ms", repr(burnback_s * 1e3),
            "--postflow-ms", repr(postflow_s * 1e3))


LOCKSTEP_NODE_FLAGS = (
    "--clock", "sync", "--dead-master-ms", f"{DEAD_MASTER_MS:g}", "--poll-ms", f"{POLL_MS:g}",
    "--initial-deg", ",".join(f"{q:g}" for q in HOME_DEG), *_wps_job_flags(PREFLOW_S, BURNBACK_S, POSTFLOW_S))
CPU_HOG_WORKERS = 2
CPU_HOG_LOAD_PERCENT = 60
# Where stress-ng is missing: one process per worker, busy 60 ms of every 100 ms.
_BUSY_LOOP = f"""\
import time
while True:
    end = time.monotonic() + {CPU_HOG_LOAD_PERCENT / 1000:g}
    while time.monotonic() < end:
        pass
    time.sleep({(100 - CPU_HOG_LOAD_PERCENT) / 1000:g})
"""
NODE_HEARTBEAT_IDS = {name: ids.heartbeat_id(node_id) for name, node_id in
                      [(f"drive{j}", ids.drive_node_id(j)) for j in range(1, ids.JOINT_COUNT + 1)]
                      + [("wps", ids.WPS_NODE_ID)]}


def node_flags(program: Path) -> tuple[str, ...]:
    """LOCKSTEP_NODE_FLAGS with ``program``'s tick as the drives' cycle and SYNC period, and its preflow,
    burnback and postflow as the power source's job, as the in-process cell sets up its nodes. On the SYNC
    clock these are ticks: the WPS's own 0.3 s preflow would outlast a 0.1 s preflow and 0.1 s ignition
    timeout, and its 0.4 s burnback the gap to the next stitch."""
    from firmware_py.program import load_program

    loaded = load_program(program)
    arc = loaded.arc
    return (*LOCKSTEP_NODE_FLAGS, "--cycle-ms", repr(loaded.motion.tick_s * 1e3),
            *_wps_job_flags(arc.preflow_s, arc.burnback_s, arc.postflow_s))


def child_env() -> dict[str, str]:
    """Environment of the child processes: byte code cached outside the checkout."""
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    env["PYTHONPYCACHEPREFIX"] = str(Path(tempfile.gettempdir()) / "weldemu-hil-pycache")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def weldemu(*args: str) -> list[str]:
    return [sys.executable, "-m", "weldemu", *args]


_STARTED: list[subprocess.Popen] = []


def _start(argv: Sequence[str], **popen: object) -> subprocess.Popen:
    """``subprocess.Popen(argv, **popen)``, remembered so that ``kill_leftovers`` can end it."""
    proc = subprocess.Popen(argv, **popen)
    _STARTED.append(proc)
    return proc


def kill_leftovers() -> list[str]:
    """Kill every process a test started and left running (a failed test skips its own stop).

    Without this, a controller or node left over from one failed test keeps talking on vcan0 and
    makes the next test fail for no reason of its own. Returns the killed command lines.
    """
    killed = []
    while _STARTED:
        proc = _STARTED.pop()
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
            killed.append(" ".join(map(str, proc.args)))
    return killed


def _raw_sockets(channel: str) -> int:
    """Raw CAN sockets registered on ``channel`` without a filter (kernel receive list)."""
    text = Path("/proc/net/can/rcvlist_all").read_text()
    return sum(1 for line in text.splitlines() if line.split()[:1] == [channel])


class Candump:
    """``candump -L CHANNEL`` writing ``path``; ready once its socket is in the kernel's list.

    With a large receive buffer, and ``-d``: a frame the kernel dropped on candump's socket makes
    ``stop`` fail saying so (candump writes a DROPCOUNT line), not the checks of an incomplete capture.
    The capture is returned in the order of the kernel timestamps, taken when each frame is queued for
    delivery. On a 2-CPU guest candump's socket can receive a frame sent from one CPU before an earlier
    one sent from the other: the controller's SYNC k + 1 before drive 6's answer to SYNC k, which the
    controller had read before sending it (the checks then saw SYNC k answered by five drives).
    """

    def __init__(self, channel: str, path: Path) -> None:
        self.path = path
        before = _raw_sockets(channel)
        with path.open("w") as out:
            self.proc = _start(["candump", "-L", "-d", "-r", str(CANDUMP_RCVBUF_BYTES), channel], stdout=out,
                               stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 30.0
        while _raw_sockets(channel) <= before:
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.proc.kill()
                raise RuntimeError(f"candump did not start: {self.proc.communicate()[1]}")
            time.sleep(0.05)

    def stop(self) -> list[can.Message]:
        """Stop candump (SIGINT: it flushes) and return the capture through python-can's reader."""
        if self.proc.poll() is None:
            time.sleep(0.5)    # let the kernel hand candump the last frames
            self.proc.send_signal(signal.SIGINT)
            self.proc.wait(timeout=30)
        drops = [line for line in self.path.read_text().splitlines() if line.startswith("DROPCOUNT")]
        if drops:
            raise AssertionError(f"candump lost frames, the capture is incomplete: {drops[-1]}")
        return sorted(can.LogReader(str(self.path)), key=lambda msg: msg.timestamp)


class Nodes:
    """``weldemu nodes --interface socketcan ...`` in the background; stderr to ``<log_dir>/<tag>.err``."""

    def __init__(self, channel: str, log_dir: Path, *, only: Sequence[str] | None = None,
                 inject: Iterable[str] = (), flags: Sequence[str] = LOCKSTEP_NODE_FLAGS, tag: str = "nodes") -> None:
        self.names = tuple(only) if only else tuple(NODE_HEARTBEAT_IDS)
        argv = weldemu("nodes", "--interface", "socketcan", "--channel", channel, *flags)
        if only:
            argv += ["--only", ",".join(only)]
        for spec in inject:
            argv += ["--inject", spec]
        self.err_path = log_dir / f"{tag}.err"
        with self.err_path.open("w") as err:
            self.proc = _start(argv, stdout=subprocess.DEVNULL, stderr=err, env=child_env())

    def stop(self) -> int:
        """SIGINT (a clean stop that prints the per-node statistics); the exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        return self.proc.wait(timeout=60)

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait(timeout=30)

    def stderr(self) -> str:
        return self.err_path.read_text()

    def rejected(self, node: str) -> dict[str, int]:
        """``{reason: count}`` from the node's closing statistics line (``rejected: crc 3, length 1``)."""
        for line in self.stderr().splitlines():
            prefix = f"weldemu nodes: {node}: received"
            if line.startswith(prefix):
                text = line.split("rejected: ", 1)[1]
                if text == "none":
                    return {}
                return {reason: int(count) for reason, count in
                        (item.rsplit(" ", 1) for item in text.split(", "))}
        raise AssertionError(f"no statistics line for {node} in:\n{self.stderr()}")


def wait_for_heartbeats(channel: str, names: Iterable[str], timeout_s: float = START_TIMEOUT_S,
                        procs: Sequence[Nodes] = ()) -> dict[str, float]:
    """Block until every node of ``names`` has sent a heartbeat on ``channel``.

    Returns ``time.monotonic()`` at each node's first heartbeat seen: no earlier than the start of
    that node's clock (its boot-up heartbeat is sent at its first poll).
    """
    names = tuple(names)
    by_id = {NODE_HEARTBEAT_IDS[name]: name for name in names}
    wanted = set(by_id)
    seen: dict[str, float] = {}
    filters = [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in wanted]
    deadline = time.monotonic() + timeout_s
    with can.Bus(interface="socketcan", channel=channel, fd=True, can_filters=filters) as bus:
        while wanted:
            for p in procs:
                if p.proc.poll() is not None:
                    raise AssertionError(f"weldemu nodes exited with {p.proc.returncode}:\n{p.stderr()}")
            if time.monotonic() > deadline:
                raise AssertionError(f"no heartbeat from ids {sorted(hex(i) for i in wanted)} in {timeout_s:g} s")
            msg = bus.recv(timeout=0.5)
            if msg is not None and msg.arbitration_id in wanted:
                wanted.discard(msg.arbitration_id)
                seen[by_id[msg.arbitration_id]] = time.monotonic()
    return seen


@dataclass
class RunResult:
    returncode: int
    report: dict
    output: str


class Controller:
    """``weldemu run PROGRAM --interface socketcan --no-nodes ...`` in the background."""

    def __init__(self, program: Path, channel: str, work_dir: Path, *, extra: Sequence[str] = ()) -> None:
        self.report_path = work_dir / "run.json"
        self.log_path = work_dir / "run.log"
        self.out_path = work_dir / "run.out"
        argv = weldemu("run", str(program), "--interface", "socketcan", "--channel", channel, "--no-nodes",
                       "--feedback-timeout-ms", f"{FEEDBACK_TIMEOUT_MS:g}", "--log", str(self.log_path),
                       "--report", str(self.report_path), *extra)
        with self.out_path.open("w") as out:
            self.proc = _start(argv, stdout=out, stderr=subprocess.STDOUT, env=child_env())

    def wait(self, timeout_s: float = RUN_TIMEOUT_S) -> RunResult:
        try:
            code = self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise AssertionError(f"weldemu run did not finish in {timeout_s:g} s:\n{self.out_path.read_text()}")
        report = json.loads(self.report_path.read_text()) if self.report_path.is_file() else {}
        return RunResult(code, report, self.out_path.read_text())


@dataclass
class Session:
    """One HIL run's processes; ``finish()`` stops them and returns the capture."""

    channel: str
    work_dir: Path
    candump: Candump
    nodes: list[Nodes]
    heartbeat_seen: dict[str, float]     # node name -> monotonic time of its first heartbeat

    def finish(self) -> list[can.Message]:
        for n in self.nodes:
            n.stop()
        return self.candump.stop()


def start_session(channel: str, work_dir: Path, node_groups: Sequence[dict] = ({},)) -> Session:
    """candump first, then each ``Nodes(**group)``, then wait for every node's heartbeat."""
    candump = Candump(channel, work_dir / "candump.log")
    nodes = [Nodes(channel, work_dir, tag=group.pop("tag", f"nodes{i}"), **group)
             for i, group in enumerate(dict(g) for g in node_groups)]
    try:
        seen = wait_for_heartbeats(channel, [name for n in nodes for name in n.names], procs=nodes)
    except BaseException:
        for n in nodes:
            n.kill()
        candump.stop()
        raise
    return Session(channel, work_dir, candump, nodes, seen)


def run_program(channel: str, program: Path, work_dir: Path, *, node_groups: Sequence[dict] = ({},),
                extra: Sequence[str] = ()) -> tuple[RunResult, list[can.Message], Session]:
    """The whole run: capture, nodes (with ``node_flags(program)`` unless a group gives its own flags),
    controller to its end, nodes stopped; (result, capture, session)."""
    session = start_session(channel, work_dir, [{"flags": node_flags(program), **group} for group in node_groups])
    try:
        result = Controller(program, channel, work_dir, extra=extra).wait()
    finally:
        frames = session.finish()
    return result, frames, session


class WeldWatch:
    """A python-can listener on vcan0 for SYNC and WpsStatus: tells when the weld is ``n`` ticks old.

    Open it before the controller starts, so that no frame is missed.
    """

    def __init__(self, channel: str) -> None:
        from canbus.codec import CellCodec

        self._codec = CellCodec()
        self._status_id = self._codec.frame_id("WpsStatus")
        self._sync_id = self._codec.frame_id("SYNC")
        filters = [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in (self._status_id, self._sync_id)]
        self.bus = can.Bus(interface="socketcan", channel=channel, fd=True, can_filters=filters)
        self.last_sync_counter: int | None = None

    def wait_weld_ticks(self, ticks: int, controller: Controller, timeout_s: float = RUN_TIMEOUT_S) -> None:
        """Return once ``ticks`` SYNCs followed the first WpsStatus in state WELD (arc established)."""
        welding = False
        count = 0
        deadline = time.monotonic() + timeout_s
        while count < ticks:
            if controller.proc.poll() is not None:
                raise AssertionError(f"weldemu run ended early:\n{controller.out_path.read_text()}")
            if time.monotonic() > deadline:
                raise AssertionError(f"no weld {ticks} ticks old within {timeout_s:g} s")
            msg = self.bus.recv(timeout=1.0)
            if msg is None:
                continue
            if msg.arbitration_id == self._sync_id:
                self.last_sync_counter = msg.data[0]
                count += welding
            elif msg.arbitration_id == self._status_id and not welding and self._codec.check(msg) is None:
                # the id test matters: frames can reach the socket before its kernel filter is set
                _, signals = self._codec.decode(msg, decode_choices=False)
                welding = int(signals["Wps_State"]) == 3 and signals["Wps_ArcEstablished"] == 1

    def close(self) -> None:
        self.bus.shutdown()


class CpuHog:
    """``stress-ng --cpu 2 --cpu-load 60`` in the background (without stress-ng: a pure-Python duty-cycle
    loop per worker), each in its own process group; ``stop()`` ends the group."""

    def __init__(self, work_dir: Path) -> None:
        stress_ng = shutil.which("stress-ng")
        if stress_ng is not None:
            self.tool = "stress-ng"
            argvs = [[stress_ng, "--cpu", str(CPU_HOG_WORKERS), "--cpu-load", str(CPU_HOG_LOAD_PERCENT),
                      "--temp-path", str(work_dir), "--timeout", "3600s", "--quiet"]]
        else:
            self.tool = "python busy loop"
            argvs = [[sys.executable, "-c", _BUSY_LOOP]] * CPU_HOG_WORKERS
        self.procs = [_start(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
                      for argv in argvs]

    def running(self) -> bool:
        return all(proc.poll() is None for proc in self.procs)

    def stop(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=30)
