"""Targets that jump while the arm moves: how long StreamingIK takes to be within 1 mm of the
jumped-to pose, with the joint-space move from a moving arm (``jump_approach="joint"``, the
default: :mod:`qpik.joint_move`, "From a moving arm") and with the reference's straight line
(``jump_approach="line"``, the only approach from a moving arm before), next to ruckig's
time-optimal jerk-limited joint move from the arm's state at the jump.

Each case (its own draw from ``--seed``): a robot, a resting start within ±0.3 rad (joints 1,
3, 5, 7) / ±0.15 rad (2, 4, 6) of the home configuration, a target that accelerates smoothly
(0.2 s) to 0.1–0.5 m/s in a random direction and moves on for 0.3–0.7 s in all, then jumps
0.1–0.35 m in a random direction from where it is (half the cases also turned about a random
axis, ~N(0, 0.3 rad) per axis) and stays 4 s. Reported per robot and approach: the jumps
whose target is reached, the time from the jump to within 1 mm for good, its ratio to
ruckig's move (from the commanded q, q̇, q̈ at the jump to rest at the configuration qpik ends
in, under the safe joint velocity, acceleration and jerk limits — no FR3 velocity curve, no
Cartesian or torque limit: optimistic, so a ratio below 1 is possible), how many jumps got a
planned move, the largest step time of the ticks after the jump (the planning stages), and
the validator's verdict on every stream (the stop to rest after the hold included).

    python benchmarks/moving_jumps.py [--cases 20] [--seed 0]
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import machine_info, print_machine, publish  # noqa: E402
from qpik.check import check_trajectory  # noqa: E402
from qpik.geometry import so3_exp  # noqa: E402
from qpik.paths import home_configuration  # noqa: E402
from qpik.playback import playback  # noqa: E402
from qpik.robot import Robot  # noqa: E402
from qpik.stream import StreamingIK  # noqa: E402

HOLD_TICKS = 4000
PLANNING_TICKS = 10  # the ticks after the jump whose step time is reported (the planning stages and the first of the move)
SPREAD = np.array([0.3, 0.15, 0.3, 0.15, 0.3, 0.15, 0.3])  # rad: the start's spread about home, per joint


def moving_jump(robot: Robot, rng: np.random.Generator) -> tuple[np.ndarray, list[np.ndarray], int]:
    """(q0, targets, jump tick) of one random case (module doc)."""
    q0 = home_configuration(robot) + rng.uniform(-1.0, 1.0, 7) * SPREAD
    start = robot.fk(q0)
    speed = rng.uniform(0.1, 0.5)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    ticks = int(rng.uniform(300, 700))
    t, ramp = np.arange(ticks) * 1e-3, 0.2
    travel = speed * np.where(t < ramp, t**3 / ramp**2 * (1 - t / (2 * ramp)), t - ramp / 2)
    targets = [start.copy() for _ in t]
    for pose, x in zip(targets, travel):
        pose[:3, 3] += x * direction
    jump = rng.normal(size=3)
    jump *= rng.uniform(0.1, 0.35) / np.linalg.norm(jump)
    goal = targets[-1].copy()
    goal[:3, 3] += jump
    if rng.random() < 0.5:
        goal[:3, :3] = so3_exp(rng.normal(size=3) * 0.3) @ goal[:3, :3]
    return q0, targets + [goal] * HOLD_TICKS, ticks


def ruckig_time(robot: Robot, q, v, a, q_end) -> float:
    """ruckig's time-optimal move from (q, v, a) to rest at q_end under the safe joint limits (s)."""
    import ruckig

    limits = robot.safe_joint_limits
    inp = ruckig.InputParameter(7)
    inp.current_position, inp.current_velocity, inp.current_acceleration = list(q), list(v), list(a)
    inp.target_position, inp.target_velocity, inp.target_acceleration = list(q_end), [0.0] * 7, [0.0] * 7
    inp.max_velocity = list(limits.velocity_max)
    inp.max_acceleration, inp.max_jerk = list(limits.acceleration_max), list(limits.jerk_max)
    trajectory = ruckig.Trajectory(7)
    result = ruckig.Ruckig(7).calculate(inp, trajectory)
    return float(trajectory.duration) if result in (ruckig.Result.Working, ruckig.Result.Finished) else float("nan")


def measure(robot: Robot, q0, targets, jump_tick: int, approach: str) -> dict:
    ik = StreamingIK(robot, q0, jump_approach=approach)
    outputs = [ik.step(target) for target in targets[:jump_tick]]
    state = ik.state.q.copy(), ik.state.v.copy(), ik.state.a.copy()
    run = playback(ik, targets[jump_tick:])
    after = run.outputs[:HOLD_TICKS]
    err = np.array([c.position_error for c in after])
    outside = np.flatnonzero(err > 1e-3)
    reached = outside.size == 0 or outside[-1] < len(err) - 2
    reach = float((outside[-1] + 2) * 1e-3 if outside.size else 1e-3)
    optimal = ruckig_time(robot, *state, after[-1].q)
    commands = np.vstack([[c.q for c in outputs], run.commands])
    report = check_trajectory(robot, commands, q0)
    planned = any(re.search(r"approaching it on a [0-9.]+ s joint-space move", c.reason) for c in after[:PLANNING_TICKS])
    return {"reached": bool(reached), "reach_s": reach, "optimal_s": optimal, "ratio": reach / optimal,
            "planned": bool(planned), "accepted": bool(report.ok),
            "speed_at_jump": float(np.linalg.norm(state[1])),
            "planning_tick_ms": float(max(c.step_time for c in after[:PLANNING_TICKS]) * 1e3)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", type=int, default=20, help="cases per robot (default 20)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    try:
        import ruckig  # noqa: F401
    except ImportError:
        print("moving_jumps: ruckig is not installed (pip install -e '.[bench]'); skipped")
        return 0
    info = print_machine(machine_info())
    rows, results = [], {}
    for name in ("fr3", "panda"):
        robot = Robot.load(name)
        rng = np.random.default_rng([args.seed, 11])
        runs = {"joint": [], "line": []}
        for _ in range(args.cases):
            q0, targets, jump_tick = moving_jump(robot, rng)
            for approach in runs:
                runs[approach].append(measure(robot, q0, targets, jump_tick, approach))
        for approach, rs in runs.items():
            ratio = np.array([r["ratio"] for r in rs if r["reached"]])
            rows.append([name, approach, len(rs), sum(r["reached"] for r in rs), float(np.median(ratio)),
                         float(np.percentile(ratio, 90)), float(ratio.max()), int(np.sum(ratio <= 1.25)),
                         sum(r["planned"] for r in rs), max(r["planning_tick_ms"] for r in rs),
                         sum(r["accepted"] for r in rs)])
        results[name] = runs
    return publish("moving_jumps", f"Jumps while the arm moves (seed {args.seed})",
                   ["robot", "jump_approach", "jumps", "within 1 mm", "ratio median", "p90", "max", "≤ 1.25×",
                    "joint move planned", "step time after the jump, max (ms)", "validator accepted"], rows,
                   {"machine": info, "results": results}, info,
                   "ratio: the time from the jump to within 1 mm for good over ruckig's time-optimal joint move from "
                   "the arm's state at the jump to the configuration qpik ends in (safe joint limits only: "
                   "optimistic); over the jumps whose target is reached")


if __name__ == "__main__":
    sys.exit(main())
