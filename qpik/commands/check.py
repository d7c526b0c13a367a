"""``qpik check``: validate a joint trajectory file against a robot's spec limits."""

from __future__ import annotations

import argparse
import json

from qpik.errors import TrajectoryFileError

NAME = "check"
HELP = "validate a 1 kHz joint trajectory (.csv or .npz) as the robot would; exit 0 if accepted, 1 if not"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("trajectory", help="joint trajectory file: CSV t,q1..q7 or npz (t, q); first row = start state")
    p.add_argument("--robot", default="fr3", help="fr3, panda or a path to a .toml config (default fr3)")
    p.add_argument("--tool", default="flange", help="end-effector frame for the Cartesian checks: flange or hand")
    p.add_argument("--json", action="store_true", help="print the report as JSON instead of a table")
    p.add_argument("--scene", default=None, metavar="SCENE.toml",
                   help="also check the distances to a scene's obstacles (e.g. configs/scenes/table.toml); "
                        "self-collision is always checked")
    p.add_argument("--q-start", default=None, metavar="Q1,...,Q7",
                   help="start state (rad) to use instead of the file's first row (the robot's measured q)")


def parse_q_start(text: str) -> list[float]:
    """Seven comma-separated numbers (rad)."""
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise TrajectoryFileError(f"--q-start: {text!r} is not 7 comma-separated numbers") from None
    if len(values) != 7:
        raise TrajectoryFileError(f"--q-start: expected 7 numbers, got {len(values)}")
    return values


def run(args: argparse.Namespace) -> int:
    from qpik.check import check_trajectory
    from qpik.io import load_joint_trajectory
    from qpik.robot import Robot

    robot = Robot.load(args.robot, tool=args.tool)
    traj = load_joint_trajectory(args.trajectory)
    q_start = traj.q_start if args.q_start is None else parse_q_start(args.q_start)
    scene = None
    if args.scene is not None:
        from qpik.scene import Scene

        scene = Scene.load(args.scene)
    report = check_trajectory(robot, traj.commands, q_start, dt=traj.dt, scene=scene)
    if args.json:
        print(json.dumps(report.to_dict(), indent=2, allow_nan=False))
    else:
        print(report.table())
    return 0 if report.ok else 1
