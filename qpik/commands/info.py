"""``qpik info``: print a robot's limits as loaded from its config."""

from __future__ import annotations

import argparse

NAME = "info"
HELP = "print the robot's limits and kinematics as qpik loads them"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", default="fr3", help="fr3, panda or a path to a .toml config (default fr3)")
    p.add_argument("--tool", default="flange", help="end-effector frame: flange or hand")
    p.add_argument("--scene", default=None, metavar="SCENE.toml", help="also print a scene (default: the mounting plane)")


def run(args: argparse.Namespace) -> int:
    from qpik.robot import Robot

    from qpik.scene import Scene

    robot = Robot.load(args.robot, tool=args.tool)
    print(robot.summary())
    if robot.has_collision_model:
        print(robot.collision.summary())
        print(f"margins: self-collision {robot.margins.self_collision} m, scene {robot.margins.scene} m "
              "(kept by the controllers; the validator flags contact)")
    print((Scene.load(args.scene) if args.scene else Scene.default()).summary())
    return 0
