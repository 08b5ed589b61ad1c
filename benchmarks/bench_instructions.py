"""Instructions per tick of ``weldemu run`` (lockstep, in-process bus), counted by valgrind: immune to host noise.

Wall-clock figures on this shared VM move by 2-4x from one hour to the next
(``bench_run.py`` prints the bus floor to show it); a change worth 5 % is
lost in that. The number of instructions the CPU executes per tick does not
depend on the neighbours, so it compares two versions of the code exactly.

Method: the paper's program (default ``examples/line_380mm.toml``) with its
first seam cut to two lengths from its start (``--weld-s``: short and long
weld times at the program's travel speed), each run under ``valgrind
--tool=cachegrind --cache-sim=no`` twice: pre-flight alone, then pre-flight
and the full lockstep run as ``bench_run.py`` builds it. The difference
between the two lengths removes start-up, imports, the arc start and end
and the move to the start, so what is printed is per *extra* tick, nearly
all of them steady welding (the move home from the two seam ends differs
by a few ticks):

* loop: instructions per tick of the run (controller, in-process nodes,
  the in-process bus, weldemu-lockstep);
* pre-flight: instructions per tick of the pre-flight dry run.

The four valgrind runs take a few minutes (two at a time). For a side-by-side
comparison run it twice with ``PYTHONPATH`` pointing at each checkout.

Run: python benchmarks/bench_instructions.py [--program P] [--weld-s 2 5]
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tomllib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

import bench_run
from canbus.errors import UserError
from firmware_py.preflight import preflight
from firmware_py.program import parse_program


def _cut_program(path: str, weld_s: float):
    """The program with only its first seam, cut to the first ``weld_s`` seconds at the travel speed
    along its first segment (the same start: the moves before the weld are the same)."""
    doc = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    seam = doc["seam"][0]
    first, second = (np.array(p["pos_mm"], dtype=float) for p in seam["points"][:2])
    speed_mm_s = doc.get("motion", {}).get("travel_speed_mm_s")
    if speed_mm_s is None:
        raise UserError(f"{path}: motion.travel_speed_mm_s is needed to cut the seam")
    direction = (second - first) / np.linalg.norm(second - first)
    end = first + speed_mm_s * weld_s * direction
    seam["points"] = [seam["points"][0], {**seam["points"][1], "pos_mm": end.tolist()}]
    seam.pop("stitch", None)
    doc["seam"] = [seam]
    return parse_program(doc, source=path)


def _child(program_path: str, weld_s: float, run: bool) -> None:
    """Pre-flight (and with ``run`` the lockstep run) of the cut program; prints the ticks run."""
    program = _cut_program(program_path, weld_s)
    plan = preflight(program)
    ticks = 0
    if run:
        cell, clock, ctrl = bench_run._build(program, plan, None)
        bench_run._run(cell, clock, ctrl, None, None)
        ticks = ctrl.counters.ticks
    print(f"ticks {ticks}")


def _counted(program_path: str, weld_s: float, run: bool) -> tuple[int, int]:
    """(instructions, ticks) of one child under cachegrind."""
    command = ["valgrind", "--tool=cachegrind", "--cache-sim=no", "--cachegrind-out-file=/dev/null",
               sys.executable, __file__, "--child", "run" if run else "preflight", "--program", program_path,
               "--weld-s", str(weld_s)]
    # valgrind counts every thread: one BLAS thread (no idle workers spinning), and a fixed hash seed
    # (the same dict and set layouts in every run).
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "PYTHONHASHSEED": "0"}
    done = subprocess.run(command, capture_output=True, text=True, check=False, env=env)
    refs = re.search(r"I\s+refs:\s+([\d,]+)", done.stderr)
    ticks = re.search(r"^ticks (\d+)$", done.stdout, re.MULTILINE)
    if done.returncode != 0 or refs is None or ticks is None:
        raise SystemExit(f"valgrind run failed ({' '.join(command)}):\n{done.stderr[-2000:]}")
    return int(refs.group(1).replace(",", "")), int(ticks.group(1))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--program", default=str(bench_run.DEFAULT_PROGRAM))
    parser.add_argument("--weld-s", type=float, nargs="*", default=[2.0, 5.0],
                        help="the two weld times (s) of the cut seams")
    parser.add_argument("--child", choices=("preflight", "run"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child is not None:
        _child(args.program, args.weld_s[0], args.child == "run")
        return 0
    if len(args.weld_s) != 2 or not 0 < args.weld_s[0] < args.weld_s[1]:
        parser.error("--weld-s: two increasing positive weld times")
    if shutil.which("valgrind") is None:
        raise SystemExit("valgrind not found (Debian: apt-get install valgrind)")

    jobs = [(weld_s, run) for run in (False, True) for weld_s in args.weld_s]
    with ThreadPoolExecutor(max_workers=2) as pool:
        counts = dict(zip(jobs, pool.map(lambda job: _counted(args.program, *job), jobs)))
    short_s, long_s = args.weld_s
    (pre_short, _), (pre_long, _) = counts[(short_s, False)], counts[(long_s, False)]
    (all_short, ticks_short), (all_long, ticks_long) = counts[(short_s, True)], counts[(long_s, True)]
    extra_ticks = ticks_long - ticks_short
    preflight_per_tick = (pre_long - pre_short) / extra_ticks
    loop_per_tick = (all_long - all_short) / extra_ticks - preflight_per_tick
    print(f"program            {Path(args.program).name}, first seam cut to {short_s:g} s and {long_s:g} s of welding "
          f"({ticks_short} and {ticks_long} ticks)")
    print(f"loop               {loop_per_tick:,.0f} instructions per tick (controller, nodes, in-process bus)")
    print(f"pre-flight         {preflight_per_tick:,.0f} instructions per tick")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
