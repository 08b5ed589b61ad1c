"""End-to-end speed of ``weldemu run`` on the paper's 380 mm / 7 mm/s line (lockstep, in-process bus).

Builds the run exactly as ``weldemu/commands/run.py`` does (pre-flight, a
private channel of the default in-process bus, ``weldemu-lockstep``, or the
one ``--interface`` names, the six drives and the power source in-process in
a ``LockstepRunner`` that the lockstep clock hands every tick to) and prints,
from one run:

* the interpreter (version, executable, compiler, libpython shared or
  static): the same code runs the loop about 1.2x faster on Debian's
  ``/usr/bin/python3.11`` than on a default pyenv build (docs/run_speed.md);
* pre-flight wall time (s);
* tick compute p50/p99/max (µs): the controller's own work per tick as
  ``Controller.tick`` measures it (read → sequencer/motion/weave/IK → send);
* lockstep speed: emulated seconds / wall seconds of ``Controller.run``;
* wall time per tick outside the controller's compute (nodes, bus, loop);
* the bus floor: the run's bus carrying one tick's frames with no
  computation at all, timed after the run; and the frame floor: the same
  with every frame encoded and decoded by the codec (no state machine), the
  least any Python emulation with this bus and these frames costs;
* this machine's own timing tail: p50/p99/p99.9 of a fixed pure-Python
  workload as long as the run's median tick, timed after the run, to
  compare with the compute p99 (what the VM alone does to a job that size);
* with ``--nodes-ceiling``: the lockstep speed of the same run again with the
  nodes replaced by their recorded frames (each step drains the bus and sends
  what the nodes sent at that step): the ceiling of any node emulation on
  this bus, the controller unchanged;
* with ``--stages``: the per-stage split (median µs per tick): nodes step
  (``LockstepRunner.step``), controller read/decode (``_read_frames``),
  sequencer+IK (``CellSequencer.step``), encode+send (``_send``). The stages
  are timed by wrapping those methods on the instances; the wrappers then
  add ~0.2 µs per stage to the figures above, so they are off by default
  (the speed and compute are those of ``weldemu run``).

``--seconds N`` stops after N emulated seconds (the run then ends in WELD,
not DONE) for quick iterations; ``--log FILE`` records every frame
(candump -L via python-can) for byte-for-byte comparisons between versions;
``--profile FILE`` writes a cProfile of the loop (then figures are inflated).

Run: python benchmarks/bench_run.py [--seconds 5] [--program examples/line_380mm.toml]
"""
from __future__ import annotations

import argparse
import cProfile
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

from canbus.bus import DEFAULT_INTERFACE
from firmware_py.clock import LockstepClock
from firmware_py.controller import Controller
from firmware_py.preflight import preflight
from firmware_py.program import load_program
from weldemu.cell import Cell

DEFAULT_PROGRAM = Path(__file__).resolve().parent.parent / "examples" / "line_380mm.toml"


class _StopAfter(BaseException):
    """Raised by the progress hook to end a ``--seconds`` run (a BaseException: the controller's
    fail-safe path turns every ``Exception`` of a tick into a fault)."""


def _timed(samples: list[int], fn: Callable) -> Callable:
    """``fn`` wrapped to append its duration (ns) to ``samples``."""
    clock = time.perf_counter_ns

    def wrapper(*args, **kwargs):
        started = clock()
        result = fn(*args, **kwargs)
        samples.append(clock() - started)
        return result

    return wrapper


def _build(program, plan, log_path: str | None,
           interface: str | None = None) -> tuple[Cell, LockstepClock, Controller]:
    """The cell exactly as `weldemu run` builds it (``interface`` None: its default); a fixed channel name
    keeps logs comparable."""
    cell = Cell(argparse.Namespace(interface=interface, channel="bench-run", fd=True, bitrate=None,
                                   data_bitrate=None), log_path=log_path)
    clock = LockstepClock(program.motion.tick_s, gc_freeze=True)
    return cell, clock, cell.controller(plan, clock, lockstep=True)


def _run(cell: Cell, clock: LockstepClock, ctrl: Controller, limit_ticks: int | None,
         profiler: cProfile.Profile | None) -> None:
    """``ctrl.run`` under ``clock``, stopped after ``limit_ticks`` (None: to the end); closes the cell."""
    def stop_after(c: Controller) -> None:
        if limit_ticks is not None and c.counters.ticks >= limit_ticks:
            raise _StopAfter

    try:
        with clock:
            if profiler is not None:
                profiler.enable()
            try:
                ctrl.run(stop_after)
            except _StopAfter:
                pass
            finally:
                if profiler is not None:
                    profiler.disable()
    finally:
        cell.close()


def _recording(steps: list[list], step: Callable) -> Callable:
    """``LockstepRunner.step`` that also keeps, per step, the frames the nodes sent."""
    def recording_step(now_s: float) -> list:
        sent = step(now_s)
        steps.append(sent)
        return sent
    return recording_step


def _replaying(steps: list[list], bus) -> Callable:
    """A ``LockstepRunner.step`` without nodes: drain ``bus``, send the next recorded step's frames
    (a sent frame is never changed, so it can be sent again)."""
    replay = iter(steps)

    def replaying_step(now_s: float) -> list:
        while bus.recv(timeout=0) is not None:
            pass
        sent = next(replay)
        for msg in sent:
            bus.send(msg)
        return sent
    return replaying_step


def _median_us(samples: list[int]) -> float:
    return statistics.median(samples) * 1e-3 if samples else float("nan")


def _machine_tail(target_us: float, samples: int = 20_000) -> tuple[float, float, float]:
    """(p50 µs, p99 µs, p99.9 µs) of a fixed pure-Python workload sized to take about ``target_us``:
    this machine's own timing tail for a job as long as the median tick (same work every time)."""
    clock = time.perf_counter_ns

    def work(n: int) -> float:
        total = 0.0
        for i in range(n):
            total += i * 0.5
        return total

    probe = []
    for _ in range(25):
        started = clock()
        work(10_000)
        probe.append(clock() - started)
    iterations = max(1, round(10_000 * target_us * 1e3 / statistics.median(probe)))
    durations = []
    for _ in range(samples):
        started = clock()
        work(iterations)
        durations.append(clock() - started)
    durations.sort()
    return (durations[samples // 2] * 1e-3, durations[int(samples * 0.99)] * 1e-3,
            durations[int(samples * 0.999)] * 1e-3)


def _bus_floor(interface: str, ticks: int = 5000, with_codec: bool = False) -> tuple[float, float]:
    """(median, mean) µs per tick of the python-can ``interface`` carrying one lockstep tick's frames
    and nothing else: the controller's bus sends JointSetpoints and SYNC (plus an ArcCommand every
    4th tick), the nodes' bus drains them, sends six DriveFeedback (plus a WpsStatus every 4th tick),
    and the controller's bus drains those; every drain ends with the empty receive, as in the loop.

    ``with_codec``: the frames are also encoded and decoded every tick by the cell's codec, as the
    loop does (the controller encodes its frames and decodes every answer; the nodes decode SYNC,
    JointSetpoints and ArcCommand once and encode six DriveFeedback and the WpsStatus), with no
    state machine at all: the floor of any Python emulation that keeps this bus and these frames."""
    import can

    from canbus.codec import CellCodec

    codec = CellCodec()
    status_signals = {"Wps_State": 3, "Wps_Counter": 1, "Wps_ArcEstablished": 1, "Wps_WireStick": 0,
                      "Wps_GasValve": 1, "Wps_Fault": 0, "Wps_Current": 180.0, "Wps_Voltage": 22.0,
                      "Wps_WireFeed": 6.5}

    def controller_frames(k: int) -> list:
        frames = [codec.encode_joint_setpoints([0.1] * 6, [15] * 6, k % 256), codec.encode_sync(k % 256)]
        if k % 4 == 0:
            frames.append(codec.encode_arc_command(2, k % 256, 180.0, 22.0, 6.5, 120.0, 18.0, 4.0))
        return frames

    def node_frames(k: int) -> list:
        frames = [codec.encode_drive_feedback(j, 0.1, 0x1237, k % 256, 0.0) for j in range(1, 7)]
        if k % 4 == 2:
            frames.append(codec.encode("WpsStatus", status_signals))
        return frames

    fixed_controller = [controller_frames(k) for k in range(4)]
    fixed_nodes = [node_frames(k) for k in range(4)]
    sp_id, status_id = codec.frame_id("JointSetpoints"), codec.frame_id("WpsStatus")

    def decode_at_nodes(msg) -> None:
        if msg.arbitration_id == sp_id:
            codec.decode_joint_setpoints(msg)
        else:
            codec.decode(msg, decode_choices=False)

    def decode_at_controller(msg) -> None:
        if msg.arbitration_id == status_id:
            codec.decode_wps_status(msg)
        else:
            codec.drive_feedback_fields(msg)

    controller_bus = can.Bus(interface=interface, channel="bench-bus-floor", fd=True)
    nodes_bus = can.Bus(interface=interface, channel="bench-bus-floor", fd=True)
    clock = time.perf_counter_ns
    durations = []

    def hop(sender: can.BusABC, receiver: can.BusABC, frames: list, decode) -> None:
        for msg in frames:
            sender.send(msg)
        while (msg := receiver.recv(timeout=0)) is not None:
            if decode is not None:
                decode(msg)

    try:
        for k in range(ticks):
            started = clock()
            if with_codec:
                hop(controller_bus, nodes_bus, controller_frames(k), decode_at_nodes)
                hop(nodes_bus, controller_bus, node_frames(k), decode_at_controller)
            else:
                hop(controller_bus, nodes_bus, fixed_controller[k % 4], None)
                hop(nodes_bus, controller_bus, fixed_nodes[k % 4], None)
            durations.append(clock() - started)
    finally:
        controller_bus.shutdown()
        nodes_bus.shutdown()
    return statistics.median(durations) * 1e-3, statistics.fmean(durations) * 1e-3


def interpreter() -> str:
    """The Python running the benchmark: implementation, version, executable, compiler, and whether
    libpython is a shared library mapped into the process or linked into the executable (builds of
    one CPython version differ in speed: docs/run_speed.md)."""
    try:
        with open("/proc/self/maps", encoding="ascii", errors="replace") as maps:
            mapped = sorted({line.split()[-1] for line in maps if "libpython" in line})
        libpython = f"shared {mapped[0]}" if mapped else "linked into the executable"
    except OSError:
        libpython = "unknown"
    return (f"{platform.python_implementation()} {platform.python_version()}  {sys.executable}  "
            f"({platform.python_compiler()}; libpython {libpython})")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--program", default=str(DEFAULT_PROGRAM))
    parser.add_argument("--seconds", type=float, default=None, help="stop after this much emulated time")
    parser.add_argument("--log", default=None, help="record every frame (candump -L .log)")
    parser.add_argument("--interface", default=None,
                        help="the in-process bus (default: weldemu run's, weldemu-lockstep; or virtual)")
    parser.add_argument("--profile", default=None, help="write a cProfile of the loop to this file")
    parser.add_argument("--stages", action="store_true", help="time the loop's four stages (adds ~1 us a tick)")
    parser.add_argument("--nodes-ceiling", action="store_true",
                        help="run again with the nodes replaced by their recorded frames")
    args = parser.parse_args()

    started = time.perf_counter()
    program = load_program(args.program)
    plan = preflight(program)
    preflight_s = time.perf_counter() - started

    cell, clock, ctrl = _build(program, plan, args.log, args.interface)
    recorded: list[list] = []
    if args.nodes_ceiling:
        clock.hand_off = _recording(recorded, clock.hand_off)

    stages: dict[str, list[int]] = {name: [] for name in
                                    ("nodes step", "controller read/decode", "sequencer+IK", "encode+send")}
    if args.stages:
        clock.hand_off = _timed(stages["nodes step"], clock.hand_off)
        ctrl._read_frames = _timed(stages["controller read/decode"], ctrl._read_frames)
        ctrl.sequencer.step = _timed(stages["sequencer+IK"], ctrl.sequencer.step)
        ctrl._send = _timed(stages["encode+send"], ctrl._send)

    limit_ticks = None if args.seconds is None else round(args.seconds / ctrl.tick_s)

    profiler = cProfile.Profile() if args.profile else None
    _run(cell, clock, ctrl, limit_ticks, profiler)
    if profiler is not None:
        profiler.dump_stats(args.profile)

    report = ctrl.report()
    compute = report["tick_compute_us"]
    emulated_s = report["ticks"] * ctrl.tick_s
    print(f"program            {Path(args.program).name}  result {report['result']}"
          f"{' (cut at --seconds)' if args.seconds is not None else ''}  final state {report['final_state']}"
          f"  fault {report['fault']}")
    print(f"interpreter        {interpreter()}")
    print(f"ticks              {report['ticks']}  ({emulated_s:.2f} s emulated, {ctrl.wall_s:.2f} s wall)")
    print(f"pre-flight         {preflight_s:.2f} s")
    print(f"tick compute       p50 {compute['p50']:.1f} us  p99 {compute['p99']:.1f} us  max {compute['max']:.1f} us")
    print(f"lockstep speed     {emulated_s / ctrl.wall_s:.2f}x real time")
    outside_us = (ctrl.wall_s / report["ticks"] - ctrl.compute.samples_ns.mean() * 1e-9) * 1e6
    print(f"outside compute    {outside_us:.1f} us per tick of wall time outside the controller's compute "
          f"(nodes, bus, loop); 10x real time allows 100 us for everything")
    print(f"missed feedback    {report['missed_feedback']}  rejected {report['rejected_frames']}")
    if args.stages:
        print("per-stage median (us/tick): " + "  ".join(f"{name} {_median_us(s):.1f}" for name, s in stages.items()))
    if args.nodes_ceiling:
        replay_cell, replay_clock, replay = _build(program, plan, None, args.interface)
        replay_clock.hand_off = _replaying(recorded, replay_cell.runner.bus)
        _run(replay_cell, replay_clock, replay, report["ticks"], None)
        replay_compute = replay.report()["tick_compute_us"]
        print(f"nodes ceiling      {report['ticks'] * replay.tick_s / replay.wall_s:.2f}x real time with the nodes "
              f"replaced by their recorded frames (bus traffic only), the controller unchanged (its compute "
              f"p50 {replay_compute['p50']:.1f} us, p99 {replay_compute['p99']:.1f} us)")
    interface = cell.bus.__class__.__name__
    floor_median, floor_mean = _bus_floor(args.interface or DEFAULT_INTERFACE)
    print(f"bus floor          {floor_median:.1f} us median, {floor_mean:.1f} us mean per tick: the run's bus "
          f"({interface}) carrying one tick's frames, no computation")
    floor_median, floor_mean = _bus_floor(args.interface or DEFAULT_INTERFACE, with_codec=True)
    print(f"frame floor        {floor_median:.1f} us median, {floor_mean:.1f} us mean per tick: the same with every "
          "frame encoded and decoded by the codec, no state machine")
    p50, p99, p999 = _machine_tail(compute["p50"])
    print(f"machine tail       a fixed workload as long as the median tick: p50 {p50:.1f} us  p99 {p99:.1f} us  "
          f"p99.9 {p999:.1f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
