"""``weldemu inspect`` against ``python -m cantools decode`` over the same log, side by side.

Runs, alternately and ``--repeats`` times each (so both see the same machine
load), in subprocesses with their output sent to /dev/null:

* ``python -m weldemu inspect LOG --program PROGRAM``
* ``python -m cantools decode dbc/weld_cell.dbc < LOG`` (multi-line output)

and prints per command the median wall time (s), the median CPU time (user +
system, s: on a shared machine the steadier figure) and the largest peak RSS
(MB, the child's ``ru_maxrss`` from ``os.wait4``), then the ratios cantools /
inspect. Target (issue 24): inspect at least 2x faster than cantools decode,
under 300 MB RSS.

Without ``--log`` the log is made first with ``weldemu run PROGRAM --quiet
--log`` in a temporary directory (multipass_v: ~210 MB, 3.8 M frames, a few
minutes) and deleted afterwards.

Run: python benchmarks/bench_inspect.py [--log /tmp/mpv.log] [--program examples/multipass_v.toml] [--repeats 3]
"""
from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

REPO = Path(__file__).resolve().parent.parent
DEFAULT_PROGRAM = REPO / "examples" / "multipass_v.toml"
DBC = REPO / "dbc" / "weld_cell.dbc"
KIB_PER_MB = 1024.0            # ru_maxrss is in KiB on Linux


class Sample(NamedTuple):
    wall_s: float
    cpu_s: float
    rss_mb: float


def measure(argv: list[str], stdin_path: Path | None = None) -> Sample:
    """Wall time, CPU time and peak RSS of one run of ``argv`` (exit status must be 0)."""
    with open(stdin_path, "rb") if stdin_path is not None else contextlib.nullcontext(subprocess.DEVNULL) as stdin:
        started = time.perf_counter()
        child = subprocess.Popen(argv, cwd=REPO, stdin=stdin, stdout=subprocess.DEVNULL)
        _, status, usage = os.wait4(child.pid, 0)
        wall_s = time.perf_counter() - started
    code = os.waitstatus_to_exitcode(status)
    if code != 0:
        raise SystemExit(f"{' '.join(argv)}: exit status {code}")
    return Sample(wall_s, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / KIB_PER_MB)


def make_log(program: Path, log: Path) -> None:
    print(f"making {log} with weldemu run {program.name} ...", flush=True)
    subprocess.run([sys.executable, "-m", "weldemu", "run", str(program), "--quiet", "--log", str(log)],
                   cwd=REPO, check=True, stdout=subprocess.DEVNULL)


def bench(log: Path, program: Path, repeats: int) -> None:
    commands = {
        "weldemu inspect": ([sys.executable, "-m", "weldemu", "inspect", str(log), "--program", str(program)], None),
        "cantools decode": ([sys.executable, "-m", "cantools", "decode", str(DBC)], log),
    }
    samples: dict[str, list[Sample]] = {name: [] for name in commands}
    for k in range(repeats):
        for name, (argv, stdin) in commands.items():
            sample = measure(argv, stdin)
            samples[name].append(sample)
            print(f"run {k + 1}/{repeats} {name}: {sample.wall_s:.1f} s wall, {sample.cpu_s:.1f} s CPU, "
                  f"{sample.rss_mb:.0f} MB", flush=True)
    size_mb = log.stat().st_size / 1e6
    print(f"\n{log} ({size_mb:.0f} MB), median of {repeats}, largest RSS")
    print(f"{'command':16s} {'wall s':>8s} {'CPU s':>8s} {'RSS MB':>8s}")
    medians = {}
    for name, runs in samples.items():
        medians[name] = (statistics.median(s.wall_s for s in runs), statistics.median(s.cpu_s for s in runs))
        print(f"{name:16s} {medians[name][0]:8.1f} {medians[name][1]:8.1f} {max(s.rss_mb for s in runs):8.0f}")
    (inspect_wall, inspect_cpu), (cantools_wall, cantools_cpu) = medians.values()
    print(f"cantools / inspect: {cantools_wall / inspect_wall:.2f}x wall, {cantools_cpu / inspect_cpu:.2f}x CPU "
          "(target >= 2x; inspect RSS < 300 MB)")


def main() -> None:
    parser = argparse.ArgumentParser(description="weldemu inspect against python -m cantools decode over the same log")
    parser.add_argument("--log", type=Path, help="an existing log of PROGRAM (default: make one)")
    parser.add_argument("--program", type=Path, default=DEFAULT_PROGRAM, help="the program (default: %(default)s)")
    parser.add_argument("--repeats", type=int, default=3, help="runs of each command (default: %(default)s)")
    args = parser.parse_args()
    program = args.program.resolve()
    if args.log is not None:
        bench(args.log.resolve(), program, args.repeats)
        return
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / f"{program.stem}.log"
        make_log(program, log)
        bench(log, program, args.repeats)


if __name__ == "__main__":
    main()
