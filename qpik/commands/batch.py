"""``qpik batch check|optimize``: a whole folder of trajectories or paths on Dask (qpik.batch)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

NAME = "batch"
HELP = "check or optimise a whole folder of trajectories in parallel on Dask (pip install 'qpik[batch]')"


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("inputs", help="a folder (searched recursively), a glob pattern in quotes, or one file")
    p.add_argument("--robot", default="fr3", help="fr3, panda or a path to a .toml config (default fr3)")
    p.add_argument("--tool", default="flange", help="end-effector frame: flange or hand")
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: the number of cores); with --scheduler: wait for that many")
    p.add_argument("--scheduler", default=None, metavar="ADDR", help="a running Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--out", default="results", help="output folder: rows/, summary.csv/.parquet, summary.png (default results)")
    p.add_argument("--no-resume", action="store_true", help="redo items whose results are already in --out")
    p.add_argument("--plot", default=None, help="figure path (default OUT/summary.png)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="batch_command", required=True)
    check = sub.add_parser("check", help="validate every joint trajectory (.csv / .npz) as the robot would",
                           description="validate every joint trajectory (.csv / .npz) as the robot would")
    _common(check)
    opt = sub.add_parser("optimize", help="optimise every Cartesian path (.csv) into a 1 kHz joint trajectory",
                         description="optimise every Cartesian path (.csv); accepted results go to OUT/trajectories/")
    _common(opt)
    opt.add_argument("--time-optimal", action="store_true", help="ignore the paths' times, run them as fast as allowed")
    opt.add_argument("--tolerance", type=float, default=1e-4, help="allowed position deviation (m, default 1e-4)")
    opt.add_argument("--orientation-tolerance", type=float, default=0.05, help="allowed orientation deviation (deg)")
    opt.add_argument("--knots", type=int, default=100, help="segments of the time-optimal timing grid (default 100)")
    opt.add_argument("--solver", default="ipopt", choices=["ipopt", "fatrop"], help="fixed-mode NLP solver")


def run(args: argparse.Namespace) -> int:
    from qpik.batch import check_many, optimize_many
    from qpik.batch.report import plot_summary, summary_text

    common = dict(out=args.out, workers=args.workers, scheduler=args.scheduler, resume=not args.no_resume,
                  progress=not args.quiet, tool=args.tool)
    if args.batch_command == "check":
        table = check_many(args.robot, args.inputs, **common)
    else:
        table = optimize_many(args.robot, args.inputs, mode="time_optimal" if args.time_optimal else "fixed",
                              tolerance=args.tolerance, orientation_tolerance=math.radians(args.orientation_tolerance),
                              knots=args.knots, solver=args.solver, **common)
    print(summary_text(table, args.batch_command))
    plot = plot_summary(table, args.batch_command, args.plot or Path(args.out) / "summary.png")
    print(f"wrote {Path(args.out) / 'summary.csv'} (and .parquet), {plot}")
    return 0 if bool((table["ok"] == True).all()) else 1  # noqa: E712
