"""IK speed: µs per solve (medians) for weldemu's solvers and, when installed, the peers.

Prints, on the same random poses in the same run:
- closed form single pose: ``robot.ik`` (numpy path), the plain-float
  solver for all branches, and the per-tick ``ik_nearest`` (pruned search
  for the in-limit branch nearest the reference) with numpy and with float
  arguments (``ik_nearest_scalar``), the latter side by side on the
  pure-Python path and on the C core (``_nearest_core``);
- closed form vectorised: ``robot.ik_batch`` over a batch, per pose;
- general 6R single pose (Raghavan–Roth / Manocha–Canny): manocha1994,
  a random general arm, ninh2022 (spherical-wrist column grouping);
- the floor: one 24×24 ``np.linalg.eig`` (the general solver's eigenproblem);
- roboticstoolbox-python ``analytic_ik`` and ``eaik`` (dev extras:
  ``pip install roboticstoolbox-python eaik sympy``), with their FK-verified
  solution counts, or a line saying they are not installed.

Usage: python benchmarks/bench_ik.py [--poses 200] [--batch 10000] [--skip-rtb-general]
On a shared machine compare each line with the eig floor printed in the same run.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from firmware_py.kinematics import DHRobot, builtin_robot, dh
from firmware_py.transforms import pose_error

FK_TOL = 1e-9


def median_us(fn, items, repeat: int = 1) -> float:
    """Median wall time (µs) of fn(item) over the items, best of ``repeat`` passes."""
    best = np.inf
    for _ in range(repeat):
        times = []
        for item in items:
            t0 = time.perf_counter()
            fn(item)
            times.append(time.perf_counter() - t0)
        best = min(best, float(np.median(times)))
    return best * 1e6


def python_path_robot() -> DHRobot:
    """A ninh2022 arm whose per-tick IK takes the pure-Python reference, as when the C core is not built."""
    saved, dh._nearest_core = dh._nearest_core, None
    try:
        robot = builtin_robot("ninh2022")
        _ = robot._nearest_search  # evaluated and cached now: stays on the Python path
    finally:
        dh._nearest_core = saved
    return robot


def random_poses(robot: DHRobot, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Random joint vectors inside the limits (and ±π) and their poses."""
    lo, hi = np.maximum(robot.limits[:, 0], -np.pi), np.minimum(robot.limits[:, 1], np.pi)
    q = np.random.default_rng(seed).uniform(lo, hi, (n, 6))
    return q, robot.fk_batch(q)


def report(label: str, us: float, note: str = "") -> None:
    print(f"{label:<58s} {us:10.1f} µs  {note}")


def bench_weldemu(n: int, batch: int) -> None:
    ninh = builtin_robot("ninh2022")
    q, poses = random_poses(ninh, n, 1)
    solver = ninh._closed_form
    flange_rows = [f.tolist() for f in ninh.flange_pose(poses)]
    pose_rows, q_lists = [p.tolist() for p in poses], q.tolist()
    ninh.ik(poses[0])
    report("closed form, single pose, robot.ik", median_us(lambda t: ninh.ik(t), poses, 3))
    report("closed form, single pose, solver only, all branches (floats)",
           median_us(lambda k: solver.solve_fast(flange_rows[k], 0.0, 0.0), range(n), 3))
    report("closed form, ik_nearest (per-tick: nearest in-limit branch)",
           median_us(lambda k: ninh.ik_nearest(poses[k], q[k]), range(n), 3))
    scalar_us = {path: median_us(lambda k, r=robot: r.ik_nearest_scalar(pose_rows[k], q_lists[k]), range(n), 3)
                 for path, robot in (("Python", python_path_robot()), ("C", ninh))}
    if dh._nearest_core is None:
        report("closed form, ik_nearest_scalar (float lists; C core not built)", scalar_us["Python"])
    else:
        search_us = median_us(lambda k: ninh._nearest_search(flange_rows[k], q_lists[k]), range(n), 3)
        print(f"{'closed form, ik_nearest_scalar (float lists): Python | C':<58s} {scalar_us['Python']:10.1f} µs | "
              f"{scalar_us['C']:.2f} µs  ({scalar_us['Python'] / scalar_us['C']:.1f}× faster; "
              f"C search alone {search_us:.2f} µs)")
    _, big = random_poses(ninh, batch, 2)
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        ninh.ik_batch(big)
        times.append((time.perf_counter() - t0) / batch * 1e6)
    report(f"closed form, vectorised ik_batch over {batch} poses, per pose", float(np.median(times)))

    arms = {
        "manocha1994": builtin_robot("manocha1994"),
        "random general arm": DHRobot(a=[0.4, 0.9, 0.3, 0.7, 0.2, 0.5], alpha=[0.8, -1.9, 2.4, 1.1, -0.6, 2.9],
                                      d=[0.1, -0.3, 0.25, 0.4, -0.15, 0.2]),
        "ninh2022 (column grouping)": ninh,
    }
    for name, robot in arms.items():
        _, gp = random_poses(robot, n, 3)
        robot.ik(gp[0], method="general")
        counts = [len(robot.ik(t, method="general")) for t in gp]
        report(f"general 6R, single pose, {name}", median_us(lambda t, r=robot: r.ik(t, method="general"), gp, 3),
               f"solutions {min(counts)}–{max(counts)}")
    mat = np.random.default_rng(4).standard_normal((24, 24))
    report("floor: np.linalg.eig of one 24×24 matrix", median_us(lambda _: np.linalg.eig(mat), range(300), 3))


def _verified(robot: DHRobot, theta: np.ndarray, target: np.ndarray) -> int:
    """How many DH-angle rows reproduce the flange target within FK_TOL."""
    if len(theta) == 0:
        return 0
    q = robot.joints_from_dh(np.asarray(theta, dtype=float))
    pos, rot = pose_error(robot.fk_batch(q), target)
    return int(np.sum((pos <= FK_TOL) & (rot <= FK_TOL)))


def bench_eaik(n: int, batch: int) -> None:
    try:
        from eaik.IK_DH import DhRobot
    except ImportError:
        print("eaik: not installed (pip install eaik) — skipped")
        return
    ninh = builtin_robot("ninh2022")
    # eaik works on DH angles θ with zero offsets: poses from θ = offset + sign·q are the same poses
    _, poses = random_poses(ninh, n, 1)
    robot = DhRobot(ninh.alpha, ninh.a, ninh.d)
    sols = [robot.IK(t) for t in poses]
    ok = [_verified(ninh, np.array(s.Q)[~np.array(s.is_LS, dtype=bool)], t) for s, t in zip(sols, poses, strict=True)]
    report("eaik (C++), closed form, single pose, ninh2022", median_us(robot.IK, poses, 3),
           f"exact solutions {min(ok)}–{max(ok)}")
    _, big = random_poses(ninh, batch, 2)
    for threads in (1, 4):
        t0 = time.perf_counter()
        robot.IK_batched(big, num_worker_threads=threads)
        report(f"eaik IK_batched over {batch} poses, {threads} thread(s), per pose",
               (time.perf_counter() - t0) / batch * 1e6)


def bench_rtb(n: int, skip_general: bool) -> None:
    try:
        import roboticstoolbox as rtb
    except ImportError:
        print("roboticstoolbox-python: not installed (pip install roboticstoolbox-python sympy) — skipped")
        return
    cases = [("ninh2022", builtin_robot("ninh2022"))]
    if not skip_general:
        cases.append(("manocha1994", builtin_robot("manocha1994")))
    for name, ours in cases:
        links = [rtb.RevoluteDH(d=ours.d[i], a=ours.a[i], alpha=ours.alpha[i]) for i in range(6)]
        robot = rtb.DHRobot(links, name=name)
        t0 = time.perf_counter()
        try:
            solver = robot.analytic_ik()
        except ImportError as exc:
            print(f"roboticstoolbox analytic_ik: {exc} — skipped")
            return
        setup_s = time.perf_counter() - t0
        _, poses = random_poses(ours, n, 3 if name == "manocha1994" else 1)
        ok = [_verified(ours, solver.solve(t, joint_limits=False).q, t) for t in poses[: min(n, 50)]]
        report(f"roboticstoolbox analytic_ik, single pose, {name}",
               median_us(lambda t, s=solver: s.solve(t, joint_limits=False), poses, 1),
               f"set-up {setup_s:.1f} s, exact solutions {min(ok)}–{max(ok)}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=200, help="random poses per case (default 200)")
    parser.add_argument("--batch", type=int, default=10_000, help="batch size for the vectorised runs")
    parser.add_argument("--skip-rtb-general", action="store_true",
                        help="skip roboticstoolbox's general-6R case (its symbolic set-up takes seconds)")
    args = parser.parse_args()
    print(f"numpy {np.__version__}; medians over {args.poses} random poses")
    bench_weldemu(args.poses, args.batch)
    bench_eaik(args.poses, args.batch)
    bench_rtb(args.poses, args.skip_rtb_general)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
