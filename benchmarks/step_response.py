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
from qpik.paths import home_configuration  # noqa: E402
from qpik.playback import playback  # noqa: E402
from qpik.robot import Robot  # noqa: E402
from qpik.stream import StreamingIK  # noqa: E402
from qpik.timing import time_optimal_joint_move  # noqa: E402

STEPS = {"+y 0.3 m": (0.0, 0.3, 0.0), "-x 0.3 m": (-0.3, 0.0, 0.0), "-z 0.3 m": (0.0, 0.0, -0.3),
         "diag 0.3 m": tuple(0.3 * np.array([1.0, -1.0, -1.0]) / np.sqrt(3.0)), "+x 0.3 m": (0.3, 0.0, 0.0),
         "-y 0.3 m": (0.0, -0.3, 0.0), "+z 0.3 m": (0.0, 0.0, 0.3)}
PLANNING_TICKS = 8  # the jump's tick and the next ones: the joint-space move is planned in these (one stage each)


def measure(robot: Robot, offset, q0=None, approach: str = "joint", hold_ticks: int = 5000) -> dict:
    """One step: ``offset`` (m) from the pose of ``q0`` (default the home configuration), the
    target held ``hold_ticks``; ``approach``: StreamingIK's ``jump_approach``."""
    q0 = home_configuration(robot) if q0 is None else np.asarray(q0, dtype=float)
    start = robot.fk(q0)
    goal = start.copy()
    goal[:3, 3] += offset
    run = playback(StreamingIK(robot, q0, jump_approach=approach), [start] * 10 + [goal] * hold_ticks)
    err = np.array([c.position_error for c in run.outputs[10:10 + hold_ticks]])
    outside = np.flatnonzero(err > 1e-3)
    reached = outside.size < len(err)
    t_qpik = (outside[-1] + 2) * 1e-3 if outside.size else 1e-3
    q_end = run.outputs[10 + hold_ticks - 1].q
    t_opt = time_optimal_joint_move(robot, q0, q_end)
    t_curve = time_optimal_joint_move(robot, q0, q_end, position_dependent=True)
    report = check_trajectory(robot, run.commands, q0)
    planned = any("approaching it on a" in c.reason for c in run.outputs[10:10 + PLANNING_TICKS])
    return {"reached": bool(reached and outside.size < len(err) - 1), "qpik_s": float(t_qpik), "optimal_s": t_opt,
            "ratio": float(t_qpik / t_opt), "ratio_curve": float(t_qpik / t_curve),
            "final_error_mm": float(err[-1] * 1e3), "accepted": report.ok,
            "recommended_ok": report.recommended_ok, "planned": planned,
            "jump_tick_ms": float(max(c.step_time for c in run.outputs[10:10 + PLANNING_TICKS]) * 1e3)}


def random_steps(robot: Robot, count: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``count`` (start, offset) pairs: starts at rest within ±0.4 rad of the home configuration
    (inside the safe range), 0.3 m steps in directions uniform on the sphere."""
    rng = np.random.default_rng(seed)
    lim = robot.safe_joint_limits
    home = home_configuration(robot)
    out = []
    while len(out) < count:
        q0 = np.clip(home + rng.uniform(-0.4, 0.4, 7), lim.position_min + 0.1, lim.position_max - 0.1)
        d = rng.normal(size=3)
        out.append((q0, 0.3 * d / np.linalg.norm(d)))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="one direction per robot")
    parser.add_argument("--random", type=int, default=12, metavar="N",
                        help="also N random steps per robot from random starts (default 12; 0: none)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random steps")
    args = parser.parse_args(argv)
    info = print_machine(machine_info())
    rows, results = [], {}
    for name in ("fr3", "panda"):
        robot = Robot.load(name)
        for label, offset in list(STEPS.items())[: 1 if args.quick else None]:
            r = measure(robot, np.array(offset))
            line = measure(robot, np.array(offset), approach="line")
            results[f"{name} {label}"] = {"joint": r, "line": line}
            rows.append([name, label, "yes" if r["reached"] else "no", r["qpik_s"], r["optimal_s"], r["ratio"],
                         r["ratio_curve"], line["ratio"], "yes" if r["planned"] else "no", r["jump_tick_ms"],
                         "accepted" if r["accepted"] and line["accepted"] else "REJECTED",
                         "ok" if r["recommended_ok"] else "violated"])
    publish("step_response", "Step response: 0.3 m target jump",
            ["robot", "step", "within 1 mm", "qpik (s)", "time-optimal joint move (s)", "ratio",
             "ratio to the curve-aware bound", "ratio, jump_approach=line", "planned", "planning ticks max (ms)",
             "validator (both)", "torque (rec.)"], rows,
            {"machine": info, "results": results}, info,
            "qpik: time until within 1 mm for good (default jump_approach='joint'); optimal: jerk-limited "
            "rest-to-rest joint move to the same configuration, safe limits, FR3 curve ignored (a lower bound); "
            "curve-aware bound: the larger of it and the jerk-free move under the FR3's position-dependent velocity "
            "bounds (qpik.timing, also a lower bound); planning ticks: the longest step() of the jump's first "
            f"{PLANNING_TICKS} ticks (wall time, not pinned)")
    if args.random <= 0 or args.quick:
        return 0
    rows, random_results = [], {}
    for name in ("fr3", "panda"):
        robot = Robot.load(name)
        runs = {"joint": [], "line": []}
        for q0, offset in random_steps(robot, args.random, args.seed):
            for approach in runs:
                runs[approach].append(measure(robot, offset, q0=q0, approach=approach, hold_ticks=4000))
        for approach, rs in runs.items():
            ratios = np.array([r["ratio"] for r in rs if r["reached"]])
            curve = np.array([r["ratio_curve"] for r in rs if r["reached"]])
            rows.append([name, approach, len(rs), sum(r["reached"] for r in rs), float(np.median(ratios)),
                         float(np.percentile(ratios, 90)), float(ratios.max()), int(np.sum(ratios <= 1.25)),
                         int(np.sum(curve <= 1.25)),
                         sum(r["planned"] for r in rs), max(r["jump_tick_ms"] for r in rs),
                         sum(r["accepted"] for r in rs)])
        random_results[name] = runs
    return publish("step_response_random", f"Random 0.3 m steps from random starts (seed {args.seed})",
                   ["robot", "jump_approach", "steps", "within 1 mm", "ratio median", "p90", "max", "≤ 1.25×",
                    "≤ 1.25× the curve-aware bound", "planned", "planning ticks max (ms)", "validator accepted"], rows,
                   {"machine": info, "results": random_results}, info,
                   "ratio: time to within 1 mm for good / the time-optimal joint move to the configuration qpik "
                   "ends in (safe limits, FR3 curve ignored)")


if __name__ == "__main__":
    sys.exit(main())
