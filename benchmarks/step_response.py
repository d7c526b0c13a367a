"""Step response: how long StreamingIK takes to bring the arm within 1 mm of a 0.3 m target
jump, next to the fastest jerk-limited joint-space move to the same joint configuration.

For each robot and each step direction: qpik's time to be (and stay) within 1 mm of the
target, the joint configuration it ends in, the time-optimal rest-to-rest jerk-limited
joint move to that configuration under the same safe limits (`qpik.timing`, the slowest
joint decides, FR3 position-dependent bounds ignored: a lower bound), their ratio, and the
validator's verdict on qpik's command stream.

    python benchmarks/step_response.py [--quick]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import machine_info, print_machine, publish  # noqa: E402
from qpik.check import check_trajectory  # noqa: E402
from qpik.paths import home_configuration, home_pose  # noqa: E402
from qpik.playback import playback  # noqa: E402
from qpik.robot import Robot  # noqa: E402
from qpik.stream import StreamingIK  # noqa: E402
from qpik.timing import time_optimal_joint_move  # noqa: E402

STEPS = {"+y 0.3 m": (0.0, 0.3, 0.0), "-x 0.3 m": (-0.3, 0.0, 0.0), "-z 0.3 m": (0.0, 0.0, -0.3),
         "diag 0.3 m": tuple(0.3 * np.array([1.0, -1.0, -1.0]) / np.sqrt(3.0)), "+x 0.3 m": (0.3, 0.0, 0.0),
         "-y 0.3 m": (0.0, -0.3, 0.0), "+z 0.3 m": (0.0, 0.0, 0.3)}


def measure(robot: Robot, offset, hold_ticks: int = 5000) -> dict:
    q0 = home_configuration(robot)
    start = home_pose(robot)
    goal = start.copy()
    goal[:3, 3] += offset
    run = playback(StreamingIK(robot, q0), [start] * 10 + [goal] * hold_ticks)
    err = np.array([c.position_error for c in run.outputs[10:10 + hold_ticks]])
    outside = np.flatnonzero(err > 1e-3)
    reached = outside.size < len(err)
    t_qpik = (outside[-1] + 2) * 1e-3 if outside.size else 1e-3
    q_end = run.outputs[10 + hold_ticks - 1].q
    t_opt = time_optimal_joint_move(robot, q0, q_end)
    report = check_trajectory(robot, run.commands, q0)
    return {"reached": bool(reached and outside.size < len(err) - 1), "qpik_s": float(t_qpik), "optimal_s": t_opt,
            "ratio": float(t_qpik / t_opt), "final_error_mm": float(err[-1] * 1e3), "accepted": report.ok,
            "recommended_ok": report.recommended_ok}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="one direction per robot")
    args = parser.parse_args(argv)
    info = print_machine(machine_info())
    rows, results = [], {}
    for name in ("fr3", "panda"):
        robot = Robot.load(name)
        for label, offset in list(STEPS.items())[: 1 if args.quick else None]:
            r = measure(robot, np.array(offset))
            results[f"{name} {label}"] = r
            rows.append([name, label, "yes" if r["reached"] else "no", r["qpik_s"], r["optimal_s"], r["ratio"],
                         r["final_error_mm"], "accepted" if r["accepted"] else "REJECTED",
                         "ok" if r["recommended_ok"] else "violated"])
    return publish("step_response", "Step response: 0.3 m target jump",
                   ["robot", "step", "within 1 mm", "qpik (s)", "time-optimal joint move (s)", "ratio",
                    "final error (mm)", "validator", "torque (rec.)"], rows,
                   {"machine": info, "results": results}, info,
                   "qpik: time until within 1 mm for good; optimal: jerk-limited rest-to-rest joint move to the "
                   "same configuration, safe limits")


if __name__ == "__main__":
    sys.exit(main())
