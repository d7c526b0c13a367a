"""Solve time of qpik's offline optimiser against path duration.

For each robot and each duration (1, 2, 4, 8, 16 s) the figure-eight (0.2 m × 0.15 m,
vertical yz plane, orientation fixed, from the home pose) is optimised in ``fixed`` mode
(``--repeats`` times; the first call of each problem size also builds the NLP, reported
separately as build time). Printed per row: blocks (10 ms knots, bucketed), median solve
time and range, IPOPT iterations, build time, deviation (mm / deg, max over every 1 kHz
command) and the validator's verdict. The time-optimal mode is run once on the
figure-eight with ``--time-optimal`` (duration, deviation, solve time). JSON goes to
``bench-output/offline_scaling.json``.

    python benchmarks/offline_scaling.py [--robots fr3 panda] [--durations 1 2 4 8 16] [--repeats 3]
                                         [--solver ipopt|fatrop] [--time-optimal]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import machine_info, print_machine, print_tables, write_json  # noqa: E402
from qpik import paths  # noqa: E402
from qpik.offline import optimize_path  # noqa: E402
from qpik.robot import Robot  # noqa: E402


def run_fixed(robot: Robot, duration: float, repeats: int, solver: str) -> dict:
    t, poses = paths.figure_eight(paths.home_pose(robot), duration=duration)
    q0 = paths.home_configuration(robot)
    walls, solves, results = [], [], []
    for _ in range(repeats + 1):  # the first call may build the solver of this size
        t0 = time.perf_counter()
        res = optimize_path(robot, poses, q0, times=t, solver=solver, verbose=False)
        walls.append(time.perf_counter() - t0)
        solves.append(res.solve_time)
        results.append(res)
    res = results[-1]
    return {"robot": robot.name, "duration": duration, "blocks": int(np.ceil(duration / 0.01)),
            "solve_median": float(np.median(solves[1:])), "solve_min": float(np.min(solves[1:])),
            "solve_max": float(np.max(solves[1:])), "wall_median": float(np.median(walls[1:])),
            "build": results[0].build_time, "iterations": res.iterations, "status": res.status,
            "max_dev_mm": res.max_position_deviation * 1e3, "max_dev_deg": float(np.degrees(res.max_orientation_deviation)),
            "validator_ok": bool(res.report is not None and res.report.ok), "ok": res.ok}


def run_time_optimal(robot: Robot, solver: str, knots: int) -> dict:
    _, poses = paths.figure_eight(paths.home_pose(robot), duration=8.0)
    q0 = paths.home_configuration(robot)
    t0 = time.perf_counter()
    res = optimize_path(robot, poses[::10], q0, mode="time_optimal", knots=knots, solver=solver, verbose=False)
    return {"robot": robot.name, "duration": res.duration, "wall": time.perf_counter() - t0, "solve": res.solve_time,
            "build": res.build_time, "iterations": res.iterations, "status": res.status,
            "max_dev_mm": res.max_position_deviation * 1e3, "max_dev_deg": float(np.degrees(res.max_orientation_deviation)),
            "validator_ok": bool(res.report is not None and res.report.ok), "ok": res.ok, "message": res.message}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", nargs="+", default=["fr3", "panda"])
    ap.add_argument("--durations", nargs="+", type=float, default=[1.0, 2.0, 4.0, 8.0, 16.0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--solver", default="ipopt", choices=["ipopt", "fatrop"])
    ap.add_argument("--time-optimal", action="store_true")
    ap.add_argument("--knots", type=int, default=200)
    args = ap.parse_args(argv)
    info = print_machine(machine_info())
    rows = [run_fixed(Robot.load(name), d, args.repeats, args.solver) for name in args.robots for d in args.durations]
    headers = ["robot", "duration (s)", "blocks", "solve median (s)", "solve min–max (s)", "wall median (s)",
               "build (s)", "iterations", "max dev (mm)", "max dev (deg)", "validator", "ok"]
    table = [[r["robot"], r["duration"], r["blocks"], f"{r['solve_median']:.3f}",
              f"{r['solve_min']:.3f}–{r['solve_max']:.3f}", f"{r['wall_median']:.3f}", f"{r['build']:.2f}",
              r["iterations"], f"{r['max_dev_mm']:.5f}", f"{r['max_dev_deg']:.5f}",
              "ok" if r["validator_ok"] else "REJECTED", r["ok"]] for r in rows]
    print_tables(f"qpik offline, fixed mode, figure-eight, solver {args.solver}", headers, table)
    timed = []
    if args.time_optimal:
        timed = [run_time_optimal(Robot.load(name), args.solver, args.knots) for name in args.robots]
        print_tables("qpik offline, time-optimal figure-eight",
                     ["robot", "duration (s)", "solve (s)", "wall (s)", "iterations", "max dev (mm)", "validator", "ok"],
                     [[r["robot"], f"{r['duration']:.3f}", f"{r['solve']:.2f}", f"{r['wall']:.2f}", r["iterations"],
                       f"{r['max_dev_mm']:.4f}", "ok" if r["validator_ok"] else "REJECTED", r["ok"]] for r in timed])
    write_json("offline_scaling", {"machine": info, "solver": args.solver, "repeats": args.repeats,
                                   "fixed": rows, "time_optimal": timed})
    return 0


if __name__ == "__main__":
    sys.exit(main())
