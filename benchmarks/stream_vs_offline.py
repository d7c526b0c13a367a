"""Streaming vs the offline optimum: does StreamingIK track every fast path the arm can follow?

For each robot and each path of :mod:`benchmarks.fast_paths` (timed, 1 kHz, from rest at the
home pose, flange): ``optimize_path(..., mode="fixed")`` says whether a compliant trajectory
tracking the path within 0.1 mm / 0.05° exists (its verdict and deviation), and StreamingIK
streams the same targets tick by tick (max and median position error, max orientation
error, the validator's verdict on its commands).

    python benchmarks/stream_vs_offline.py [--robots fr3 panda] [--no-offline]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import machine_info, print_machine, publish  # noqa: E402
from benchmarks.fast_paths import suite  # noqa: E402
from qpik.check import check_trajectory  # noqa: E402
from qpik.paths import home_configuration, home_pose  # noqa: E402
from qpik.playback import playback  # noqa: E402
from qpik.robot import Robot  # noqa: E402
from qpik.stream import StreamingIK  # noqa: E402


def stream_errors(robot: Robot, q0: np.ndarray, poses: np.ndarray) -> dict:
    """Stream ``poses`` at 1 kHz; errors of each command against the pose of its tick."""
    run = playback(StreamingIK(robot, q0), list(poses))
    out = run.outputs[:len(poses)]
    pos = np.array([c.position_error for c in out])
    rot = np.array([c.orientation_error for c in out])
    report = check_trajectory(robot, run.commands, q0)
    return {"max_mm": float(pos.max() * 1e3), "median_mm": float(np.median(pos) * 1e3),
            "max_deg": float(math.degrees(rot.max())), "accepted": bool(report.ok),
            "failed": [c.name for c in report.failed()]}


def offline(robot: Robot, q0: np.ndarray, times: np.ndarray, poses: np.ndarray) -> dict:
    from qpik.offline import optimize_path

    t0 = time.perf_counter()
    res = optimize_path(robot, poses, q0, times=times, mode="fixed", verbose=False)
    return {"ok": bool(res.ok), "deviation_mm": float(np.max(res.position_deviation) * 1e3),
            "deviation_deg": float(math.degrees(np.max(res.orientation_deviation))),
            "wall_s": time.perf_counter() - t0}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robots", nargs="+", default=["fr3", "panda"])
    parser.add_argument("--no-offline", action="store_true", help="skip the offline optimiser")
    args = parser.parse_args(argv)
    info = print_machine(machine_info())
    rows, results = [], {}
    for name in args.robots:
        robot = Robot.load(name)
        q0, centre = home_configuration(robot), home_pose(robot)
        for label, (times, poses) in suite(robot, centre).items():
            s = stream_errors(robot, q0, poses)
            o = None if args.no_offline else offline(robot, q0, times, poses)
            results[f"{name} {label}"] = {"stream": s, "offline": o}
            rows.append([name, label, f"{s['max_mm']:.4f}", f"{s['median_mm']:.4f}", f"{s['max_deg']:.4f}",
                         "accepted" if s["accepted"] else "REJECTED " + ",".join(s["failed"]),
                         "-" if o is None else f"{o['deviation_mm']:.4f} mm / {o['deviation_deg']:.4f}°",
                         "-" if o is None else ("ok" if o["ok"] else "ok=False")])
            print(rows[-1], flush=True)
    headers = ["robot", "path", "stream max (mm)", "stream median (mm)", "stream max (°)", "stream verdict",
               "offline fixed deviation", "offline verdict"]
    return publish("stream_vs_offline",
                   "Streaming vs the offline optimum (1 kHz timed paths from the home pose, flange)",
                   headers, rows, results, info)


if __name__ == "__main__":
    raise SystemExit(main())
