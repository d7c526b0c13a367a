"""``qpik optimize``: whole-path offline optimisation of a Cartesian path CSV into a 1 kHz joint trajectory."""

from __future__ import annotations

import argparse
import sys

from qpik.commands import add_scene_argument, load_scene

NAME = "optimize"
HELP = "optimise a Cartesian path (CSV t,x,y,z,qx,qy,qz,qw) into a 1 kHz joint trajectory the robot accepts"
#: arguments that name a file to write: their folder must exist before any work starts
OUTPUT_FILES = ('out', 'plot', 'suggest', 'view')


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("path", help="Cartesian path CSV: t,x,y,z,qx,qy,qz,qw (s, m, unit quaternion)")
    p.add_argument("--robot", default="fr3", help="fr3, panda or a path to a .toml config (default fr3)")
    p.add_argument("--tool", default="flange", help="end-effector frame: flange or hand")
    p.add_argument("--out", required=True, help="output joint trajectory (.csv or .npz); first row q_start at t = 0")
    p.add_argument("--time-optimal", action="store_true", help="ignore the path's times and run it as fast as the limits allow")
    p.add_argument("--q-start", type=float, nargs=7, metavar="Q", help="start joints (rad); default: IK of the first pose from home")
    p.add_argument("--tolerance", type=float, default=1e-4, help="allowed position deviation (m, default 1e-4)")
    p.add_argument("--orientation-tolerance", type=float, default=0.05, help="allowed orientation deviation (deg, default 0.05)")
    p.add_argument("--knots", type=int, default=100, help="path samples optimised in time-optimal mode (default 100)")
    p.add_argument("--solver", default="ipopt", choices=["ipopt", "fatrop"])
    p.add_argument("--plot", help="write q, dq, ddq, dddq against their limits to this PNG (and the deviation to *-deviation.png)")
    p.add_argument("--view", nargs="?", const="", metavar="HTML",
                   help="write the browser view of the result (qpik view) to HTML; without a value, view.html "
                        "next to the --plot PNG (or next to --out)")
    p.add_argument("--quiet", action="store_true", help="no solver progress line")
    p.add_argument("--suggest", metavar="CSV", help="fixed mode: if the path's timing cannot be followed, look for a "
                   "uniformly slowed one that can and write the path with it to this CSV")
    add_scene_argument(p)


def run(args: argparse.Namespace) -> int:
    import math

    import numpy as np

    from qpik.errors import QpikError
    from qpik.io import load_cartesian_path, save_cartesian_path, save_joint_trajectory
    from qpik.offline import optimize_path
    from qpik.offline.seed import ik
    from qpik.paths import home_configuration
    from qpik.robot import Robot

    robot = Robot.load(args.robot, tool=args.tool)
    times, poses = load_cartesian_path(args.path)
    if args.q_start is not None:
        q_start = np.array(args.q_start)
    else:
        sl = robot.safe_joint_limits
        q_start, err = ik(robot, poses[0], home_configuration(robot), sl.position_min, sl.position_max)
        if err > 1e-9:
            print(f"qpik optimize: the first pose is not reachable from the home configuration (IK error {err:.3g})",
                  file=sys.stderr)
            return 2
    try:
        result = optimize_path(robot, poses, q_start, times=None if args.time_optimal else times,
                               mode="time_optimal" if args.time_optimal else "fixed", tolerance=args.tolerance,
                               orientation_tolerance=math.radians(args.orientation_tolerance), knots=args.knots,
                               solver=args.solver, suggest=bool(args.suggest) and not args.time_optimal,
                               verbose=not args.quiet, scene=load_scene(args.scene))
    except ValueError as exc:  # bad q_start, tolerances, … (qpik's own errors are reported by qpik.cli)
        if isinstance(exc, QpikError):
            raise
        print(f"qpik optimize: error: {exc}", file=sys.stderr)
        return 2
    print(result.summary())
    save_joint_trajectory(args.out, q_start, result.q)
    print(f"wrote {args.out}")
    if args.suggest and result.suggested_times is not None:
        save_cartesian_path(args.suggest, result.suggested_times, poses)
        print(f"wrote {args.suggest} (the path with the suggested timing)")
    if args.plot:
        from qpik.plot import plot_joint_signals

        plot_joint_signals(robot, q_start, result.q, args.plot)
        dev = plot_deviation(result, args.plot)
        print(f"wrote {args.plot} and {dev}")
    if args.view is not None and len(result.q):
        from pathlib import Path

        from qpik.viewer import view

        html = Path(args.view) if args.view else Path(args.plot or args.out).with_name("view.html")
        view(robot, result.q, q_start, report=result.report, targets=poses,
             target_times=None if args.time_optimal else times, title=f"qpik optimize {Path(args.path).name}", out=html)
        print(f"wrote {html}")
    return 0 if result.ok else 1


def plot_deviation(result, path: str) -> str:
    """Position (mm) and orientation (deg) deviation from the path against time, with the tolerances."""
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    out = Path(path)
    out = out.with_name(out.stem + "-deviation" + (out.suffix or ".png"))
    fig, (a, b) = plt.subplots(2, 1, figsize=(10, 6), sharex=True, layout="constrained")
    a.plot(result.t, result.position_deviation * 1e3)
    a.axhline(result.tolerance[0] * 1e3, color="r", ls="--", label="tolerance")
    a.set_ylabel("position deviation (mm)")
    a.legend()
    b.plot(result.t, np.degrees(result.orientation_deviation))
    b.axhline(np.degrees(result.tolerance[1]), color="r", ls="--")
    b.set_ylabel("orientation deviation (deg)")
    b.set_xlabel("t (s)")
    fig.suptitle(f"{result.mode}: {result.duration:.3f} s, {'ok' if result.ok else 'NOT ok'}")
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return str(out)
