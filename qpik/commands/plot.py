"""``qpik plot``: PNG figures of a joint trajectory file against the robot's limits."""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "plot"
HELP = ("plot a joint trajectory: q, dq, ddq, dddq over time (<out>), velocity over position (<stem>_pv.png) "
        "and the smallest capsule distances over time (<stem>_distance.png)")
#: arguments that name a file to write: their folder must exist before any work starts
OUTPUT_FILES = ('out',)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("trajectory", help="joint trajectory file: CSV t,q1..q7 or npz (t, q); first row = start state")
    p.add_argument("--robot", default="fr3", help="fr3, panda or a path to a .toml config (default fr3)")
    p.add_argument("--tool", default="flange", help="end-effector frame: flange or hand")
    p.add_argument("--out", default="plot.png", help="PNG of the time signals (default plot.png); the "
                   "position-velocity figure goes to <stem>_pv.png next to it, the distances to <stem>_distance.png")
    p.add_argument("--scene", default=None, metavar="SCENE.toml", help="also plot the distance to a scene's obstacles")


def run(args: argparse.Namespace) -> int:
    from qpik.io import load_joint_trajectory
    from qpik.plot import plot_distances, plot_joint_signals, plot_position_velocity
    from qpik.robot import Robot

    robot = Robot.load(args.robot, tool=args.tool)
    traj = load_joint_trajectory(args.trajectory)
    out = Path(args.out)
    pv = out.with_name(f"{out.stem}_pv.png")
    plot_joint_signals(robot, traj.q_start, traj.commands, out, dt=traj.dt)
    plot_position_velocity(robot, traj.q_start, traj.commands, pv, dt=traj.dt)
    written = [out, pv]
    if robot.has_collision_model:
        from qpik.scene import Scene

        scene = Scene.load(args.scene) if args.scene else None
        written.append(plot_distances(robot, traj.commands, out.with_name(f"{out.stem}_distance.png"), dt=traj.dt,
                                      scene=scene))
    print("wrote " + ", ".join(str(p) for p in written))
    return 0
