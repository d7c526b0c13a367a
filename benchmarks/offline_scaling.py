"""Solve time of qpik's offline optimiser against path duration.

For each robot and each duration (1, 2, 4, 8, 16 s) the figure-eight (0.2 m × 0.15 m,
vertical yz plane, orientation fixed, from the home pose) is optimised in ``fixed`` mode,
and the 0.5 m line over 4 s (``--lines``). Each row is called ``--repeats`` + 1 times: the
first call also builds the NLP of its problem size (once per robot and size; reported as
``build`` and ``first call``), the others reuse it. Printed per row: blocks × ticks per
block, the build time, the first call's wall time, the wall time per call after it
(median and range: everything ``optimize_path`` does, from input checks and the IK seed
through IPOPT to the 1 kHz reconstruction, the safe-limit check and the validator), the
solver's share (median), IPOPT iterations and solves, deviation (mm / deg, max over every
1 kHz command) and the validator's verdict. A timing the limits cannot follow comes back
``ok=False`` with ``suggested_times`` (on by default; its cost is part of the wall time):
the suggested duration is printed, and whether a fixed-mode call with it is ok. ``--scene``
adds the 3 s line towards the base past a box behind the elbow (distance rows on, validator
with the scene). ``--q-init stream`` seeds from the streaming controller. The time-optimal mode is run once on the figure-eight with
``--time-optimal``. JSON goes to ``bench-output/offline_scaling.json``.

    python benchmarks/offline_scaling.py [--robots fr3 panda] [--durations 1 2 4 8 16] [--repeats 3]
                                         [--lines 4] [--ticks-per-block 50] [--q-init stream]
                                         [--solver ipopt|fatrop] [--time-optimal] [--scene 3]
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
from qpik.scene import Scene  # noqa: E402


def run_fixed(robot: Robot, path: str, duration: float, repeats: int, solver: str, ticks_per_block: int,
              q_init: str | None) -> dict:
    """Optimise ``path`` ("figure-eight", "line" or "line past a box") over ``duration`` s ``repeats`` + 1 times."""
    scene = None
    if path == "line":
        t, poses = paths.line(paths.home_pose(robot), duration=duration)
    elif path == "line past a box":
        t, poses = paths.line(paths.home_pose(robot), displacement=(-0.15, 0.0, 0.0), duration=duration)
        t, poses = t[::10], poses[::10]
        scene = Scene.default().add_box((-0.30, 0.0, 0.62), (0.04, 0.03, 0.1), name="post")
    else:
        t, poses = paths.figure_eight(paths.home_pose(robot), duration=duration)
    q0 = paths.home_configuration(robot)
    walls, solves, results = [], [], []
    for _ in range(repeats + 1):  # the first call may build the solver of this size
        t0 = time.perf_counter()
        res = optimize_path(robot, poses, q0, times=t, solver=solver, ticks_per_block=ticks_per_block,
                            q_init=q_init, scene=scene, verbose=False)
        walls.append(time.perf_counter() - t0)
        solves.append(res.solve_time)
        results.append(res)
    res = results[-1]
    suggested, suggested_ok = None, None
    if res.suggested_times is not None:
        suggested = float(res.suggested_times[-1] - res.suggested_times[0])
        suggested_ok = optimize_path(robot, poses, q0, times=res.suggested_times, solver=solver,
                                     ticks_per_block=ticks_per_block, scene=scene, verbose=False).ok
    return {"suggested": suggested, "suggested_ok": suggested_ok,"robot": robot.name, "path": path, "duration": duration, "blocks": res.blocks,
            "ticks_per_block": res.ticks_per_block, "q_init": q_init or "ik chain",
            "build": results[0].build_time, "first_call": walls[0],
            "wall_median": float(np.median(walls[1:])), "wall_min": float(np.min(walls[1:])),
            "wall_max": float(np.max(walls[1:])), "solve_median": float(np.median(solves[1:])),
            "iterations": res.iterations, "solves": res.solves, "status": res.status,
            "max_dev_mm": res.max_position_deviation * 1e3, "max_dev_deg": float(np.degrees(res.max_orientation_deviation)),
            "validator_ok": bool(res.report is not None and res.report.ok), "ok": res.ok,
            "min_distance_mm": (None if scene is None else float(scene.smallest_distance(robot, res.q)[0].min()) * 1e3)}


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
    ap.add_argument("--lines", nargs="*", type=float, default=[4.0], help="durations (s) of the 0.5 m line")
    ap.add_argument("--ticks-per-block", type=int, default=50)
    ap.add_argument("--q-init", choices=["stream"], default=None, help="seed from the streaming controller")
    ap.add_argument("--time-optimal", action="store_true")
    ap.add_argument("--scene", nargs="*", type=float, default=[],
                    help="durations (s) of the line towards the base past a box (distance rows)")
    ap.add_argument("--knots", type=int, default=200)
    args = ap.parse_args(argv)
    info = print_machine(machine_info())
    cases = ([("figure-eight", d) for d in args.durations] + [("line", d) for d in args.lines]
             + [("line past a box", d) for d in args.scene])
    rows = [run_fixed(Robot.load(name), path, d, args.repeats, args.solver, args.ticks_per_block, args.q_init)
            for name in args.robots for path, d in cases]
    headers = ["robot", "path", "duration (s)", "blocks × ticks", "build (s)", "first call (s)",
               "wall per call, median (s)", "wall min–max (s)", "solver (s)", "iterations (solves)", "max dev (mm)",
               "max dev (deg)", "validator", "ok", "suggested timing (s)", "scene: smallest distance (mm)"]
    table = [[r["robot"], r["path"], r["duration"], f"{r['blocks']} × {r['ticks_per_block']}", f"{r['build']:.2f}",
              f"{r['first_call']:.2f}", f"{r['wall_median']:.3f}", f"{r['wall_min']:.3f}–{r['wall_max']:.3f}",
              f"{r['solve_median']:.3f}", f"{r['iterations']} ({r['solves']})", f"{r['max_dev_mm']:.5f}",
              f"{r['max_dev_deg']:.5f}", "ok" if r["validator_ok"] else "REJECTED", r["ok"],
              "–" if r["suggested"] is None else f"{r['suggested']:.3f} ({'ok' if r['suggested_ok'] else 'NOT ok'})",
              "–" if r["min_distance_mm"] is None else f"{r['min_distance_mm']:.2f}"] for r in rows]
    print_tables(f"qpik offline, fixed mode, solver {args.solver}, seed {rows[0]['q_init'] if rows else ''}",
                 headers, table, caption=f"median of {args.repeats} calls after the first; build once per robot "
                                         "and problem size")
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
