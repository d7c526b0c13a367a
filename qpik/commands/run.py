"""``qpik run``: stream a Cartesian path to a real robot through pylibfranka (:mod:`qpik.franka`)."""

from __future__ import annotations

import argparse
import signal

NAME = "run"
HELP = "drive a real Franka robot along a Cartesian path (needs pylibfranka: pip install 'qpik[franka]')"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot-ip", required=True, help="the robot's FCI address")
    p.add_argument("--targets", required=True, help="Cartesian CSV (t,x,y,z,qx,qy,qz,qw), base frame")
    p.add_argument("--robot", default="fr3", help="fr3, panda or a path to a .toml config (default fr3)")
    p.add_argument("--tool", default="flange", help="frame the targets are for: flange or hand (default flange)")
    p.add_argument("--no-realtime", action="store_true", help="RealtimeConfig.kIgnore (no real-time kernel)")


def run(args: argparse.Namespace) -> int:
    from qpik.franka import load_pylibfranka, run_path
    from qpik.io import load_cartesian_path
    from qpik.robot import Robot

    franka = load_pylibfranka()
    robot = Robot.load(args.robot, tool=args.tool)
    times, poses = load_cartesian_path(args.targets)
    interrupted = []
    previous = signal.signal(signal.SIGINT, lambda *_: interrupted.append(True))
    try:
        result = run_path(args.robot_ip, times, poses, robot, franka=franka, realtime=not args.no_realtime,
                          stop_requested=lambda: bool(interrupted))
    finally:
        signal.signal(signal.SIGINT, previous)
    if interrupted:
        print("interrupted: the controller was stopped and brought to rest")
    print(result.summary())
    return 0 if result.ok else 1
