"""``qpik demo``: the figure-eight with a hostile middle, streamed into StreamingIK on the
simulated robot (logic in :mod:`qpik.demo`)."""

from __future__ import annotations

import argparse

NAME = "demo"
HELP = "stream a figure-eight with a hostile middle into the IK on the simulated robot, validate and plot"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", default="fr3", help="fr3, panda or a path to a .toml config (default fr3)")
    p.add_argument("--tool", default="flange", help="end-effector frame: flange or hand (default flange)")
    p.add_argument("--duration", type=float, default=None,
                   help="seconds of streaming before stop() (default 10, or the length of --targets)")
    p.add_argument("--targets", default=None, help="stream this Cartesian CSV (t,x,y,z,qx,qy,qz,qw) instead")
    p.add_argument("--out", default="demo-output", help="directory for plots and commands.csv (default demo-output)")
    p.add_argument("--viewer", action="store_true", help="show the MuJoCo viewer (needs a display)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary table; exit status only")


def run(args: argparse.Namespace) -> int:
    from qpik.demo import run_demo

    result = run_demo(args.robot, args.duration, tool=args.tool, targets=args.targets, out=args.out,
                      viewer=args.viewer, quiet=args.quiet)
    if not args.quiet:
        print(result.summary())
    return 0 if result.ok else 1
