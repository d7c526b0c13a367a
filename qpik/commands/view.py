"""``qpik view``: a self-contained HTML page that animates a joint trajectory in the browser."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

NAME = "view"
HELP = "write one offline HTML page animating a joint trajectory (.csv or .npz): arm, paths, obstacles, limit marks"
#: arguments that name a file to write: their folder must exist before any work starts
OUTPUT_FILES = ('out',)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("trajectory", help="joint trajectory file: CSV t,q1..q7 or npz (t, q); first row = start state")
    p.add_argument("--robot", default="fr3", help="fr3, panda or a path to a .toml config (default fr3)")
    p.add_argument("--tool", default="flange", help="end-effector frame: flange or hand")
    p.add_argument("--targets", help="Cartesian path CSV t,x,y,z,qx,qy,qz,qw to draw as the target path")
    p.add_argument("--scene", help="scene TOML whose obstacles are drawn (e.g. configs/scenes/table.toml)")
    p.add_argument("--statuses", help="text file of the controller's statuses, one per command and line "
                   "(tracking, limited, unreachable, ...); limited/unreachable spans are marked")
    p.add_argument("--fps", type=float, default=60.0, help="display samples per second of animation (default 60)")
    p.add_argument("--title", help="page title")
    p.add_argument("--out", default="view.html", help="output HTML file (default view.html); open it in any "
                   "browser, offline; view.html#t=1.5 opens paused at 1.5 s, #t=1.5&play=1 plays from there")


def read_statuses(path: str) -> list[str]:
    """One status per non-empty line."""
    from qpik.errors import TrajectoryFileError

    try:
        return [line.strip() for line in Path(path).read_text().splitlines() if line.strip()]
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryFileError(f"{path}: cannot read statuses: {exc}") from None


def run(args: argparse.Namespace) -> int:
    from qpik.io import load_cartesian_path, load_joint_trajectory
    from qpik.robot import Robot
    from qpik.viewer import view

    robot = Robot.load(args.robot, tool=args.tool)
    traj = load_joint_trajectory(args.trajectory)
    statuses = read_statuses(args.statuses) if args.statuses else None
    targets = target_times = None
    if args.targets:
        target_times, targets = load_cartesian_path(args.targets)
    try:
        page = view(robot, traj.commands, traj.q_start, dt=traj.dt, targets=targets, target_times=target_times,
                    statuses=statuses, scene=args.scene, fps=args.fps, title=args.title or Path(args.trajectory).name)
    except ValueError as exc:
        from qpik.errors import QpikError

        if isinstance(exc, QpikError):
            raise
        print(f"qpik view: error: {exc}", file=sys.stderr)
        return 2
    page.save(args.out)
    print(f"wrote {args.out} ({len(page.encode()) / 1e6:.2f} MB)")
    return 0
