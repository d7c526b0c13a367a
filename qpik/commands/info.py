"""``qpik info``: print a robot's limits as loaded from its config."""

from __future__ import annotations

import argparse

NAME = "info"
HELP = "print the robot's limits and kinematics as qpik loads them"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", default="fr3", help="fr3, panda or a path to a .toml config (default fr3)")
    p.add_argument("--tool", default="flange", help="end-effector frame: flange or hand")


def run(args: argparse.Namespace) -> int:
    from qpik.robot import Robot

    print(Robot.load(args.robot, tool=args.tool).summary())
    return 0
