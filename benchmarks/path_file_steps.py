"""Steps in path files: a coarse Cartesian file whose target jumps, read as qpik reads it (the
interval crossed faster than the Cartesian velocity limits is held, then jumped:
``qpik.paths.resample(..., jump_speed=...)``, what ``qpik stream`` does) and through one
natural cubic spline (what it did before), streamed at 1 kHz through StreamingIK; and the same
samples handed to StreamingIK live, each at its stamp (``step(pose, stamp=t)``: the
interpolation of :mod:`qpik.target_stream`, as a policy's stream would be).

Each case (its own seed): a robot, a resting start within ±0.4 rad of the home configuration
(:func:`benchmarks.step_response.random_steps`), a file sampled at a random 10–100 Hz with
uneven stamps (each interval × U(0.7, 1.3)), the start pose held 0.2–0.5 s, then a step of
0.1–0.4 m in a random direction (half the cases also turned by up to 0.3 rad about a random
axis), held 2.5 s. Reported per robot and reader: how far the flange ran past the goal along
the step and backwards before it (mm; over the files whose goal is reached), the time from the step's sample to within 1 mm /
0.01 rad of the goal for good, its ratio to the time-optimal jerk-limited joint move to the
configuration qpik ends in (``qpik.timing``, safe limits, a lower bound; the FR3 curve
included), whether a joint-space move was planned and followed, and the validator's verdict on every
stream.

    python benchmarks/path_file_steps.py [--cases 20] [--seed 0]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import machine_info, print_machine, publish  # noqa: E402
from benchmarks.step_response import random_steps  # noqa: E402
from qpik.check import check_trajectory  # noqa: E402
from qpik.geometry import pose_distance, so3_exp  # noqa: E402
from qpik.paths import resample  # noqa: E402
from qpik.playback import playback, playback_stamped  # noqa: E402
from qpik.robot import Robot  # noqa: E402
from qpik.stream import StreamingIK  # noqa: E402
from qpik.timing import time_optimal_joint_move  # noqa: E402

HOLD_AFTER = 2.5  # s the goal is held in the file


def step_file(robot: Robot, q0: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float]:
    """(stamps s, poses, the step's sample time s) of one random case (module doc)."""
    start = robot.fk(q0)
    goal = start.copy()
    d = rng.normal(size=3)
    goal[:3, 3] += rng.uniform(0.1, 0.4) * d / np.linalg.norm(d)
    if rng.random() < 0.5:
        axis = rng.normal(size=3)
        goal[:3, :3] = so3_exp(rng.uniform(0.0, 0.3) * axis / np.linalg.norm(axis)) @ start[:3, :3]
    period = 1.0 / rng.uniform(10.0, 100.0)
    hold = rng.uniform(0.2, 0.5)
    stamps = [0.0]
    while stamps[-1] < hold + HOLD_AFTER:
        stamps.append(stamps[-1] + period * rng.uniform(0.7, 1.3))
    stamps = np.array(stamps)
    jump = int(np.searchsorted(stamps, hold))
    poses = np.array([start if k < jump else goal for k in range(len(stamps))])
    return stamps, poses, float(stamps[jump])


def live(robot: Robot, q0: np.ndarray, stamps: np.ndarray, poses: np.ndarray) -> tuple[np.ndarray, int, bool]:
    """The file's samples handed to StreamingIK as a live stream, each at its stamp's tick
    (``step(pose, stamp=t)``, :mod:`qpik.target_stream`), then its stop: (commands, ticks
    before the stop, whether a joint-space move was planned and followed)."""
    run = playback_stamped(StreamingIK(robot, q0), poses, stamps)
    ticks = len(run.outputs) - run.stop_ticks - 2
    return run.commands, ticks, any("approaching it on a" in o.reason for o in run.outputs)


def measure(robot: Robot, q0: np.ndarray, stamps: np.ndarray, poses: np.ndarray, t_jump: float,
            reader: str) -> dict:
    """Stream one file (module doc) read by ``reader``: "jumps" (the jump cut), "spline" or
    "live" (:func:`live`)."""
    c = robot.cartesian_limits
    if reader == "live":
        commands, ticks, planned = live(robot, q0, stamps, poses)
    else:
        targets = resample(stamps, poses, jump_speed=(c.translation_velocity_max, c.rotation_velocity_max)
                           if reader == "jumps" else None)
        run = playback(StreamingIK(robot, q0), targets)
        commands, ticks = run.commands, len(targets)
        planned = any("approaching it on a" in o.reason for o in run.outputs)
    start, goal = poses[0], poses[-1]
    flange = np.array([robot.fk(q) for q in commands])
    d = goal[:3, 3] - start[:3, 3]
    along = (flange[:, :3, 3] - start[:3, 3]) @ d / np.linalg.norm(d)
    off = np.array([pose_distance(goal[:3, 3].copy(), goal[:3, :3].copy(), T[:3, 3].copy(), T[:3, :3].copy())
                    for T in flange[:ticks]])
    outside = np.flatnonzero((off[:, 0] > 1e-3) | (off[:, 1] > 1e-2))
    reached = outside.size < len(off) - 1
    t_reach = (outside[-1] + 2) * 1e-3 - t_jump if outside.size else 0.0
    t_opt = time_optimal_joint_move(robot, q0, commands[ticks - 1], position_dependent=True)
    return {"past_goal_mm": float(max(0.0, along.max() - np.linalg.norm(d)) * 1e3),
            "backwards_mm": float(max(0.0, -along.min()) * 1e3), "reached": bool(reached),
            "reach_s": float(t_reach), "ratio": float(t_reach / t_opt) if t_opt > 0 else float("nan"),
            "planned": planned, "accepted": check_trajectory(robot, commands, q0).ok}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", type=int, default=20, help="cases per robot (default 20)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    info = print_machine(machine_info())
    rows, results = [], {}
    for name in ("fr3", "panda"):
        robot = Robot.load(name)
        rng = np.random.default_rng([args.seed, 7])
        runs = {"held, then jumped (qpik stream)": [], "one spline": [], "live, stamped (TargetStream)": []}
        for q0, _ in random_steps(robot, args.cases, args.seed):
            stamps, poses, t_jump = step_file(robot, q0, rng)
            for label, reader in zip(runs, ("jumps", "spline", "live")):
                runs[label].append(measure(robot, q0, stamps, poses, t_jump, reader))
        for reader, rs in runs.items():
            reach = np.array([r["reach_s"] for r in rs if r["reached"]])
            ratio = np.array([r["ratio"] for r in rs if r["reached"]])
            past = np.array([r["past_goal_mm"] for r in rs if r["reached"]])  # an unreached goal has no "past"
            back = np.array([r["backwards_mm"] for r in rs if r["reached"]])
            rows.append([name, reader, len(rs), sum(r["reached"] for r in rs), float(np.median(past)),
                         float(past.max()), float(np.median(back)), float(back.max()), float(np.median(reach)),
                         float(np.median(ratio)), float(ratio.max()), sum(r["planned"] for r in rs),
                         sum(r["accepted"] for r in rs)])
        results[name] = runs
    return publish("path_file_steps", f"Steps in 10-100 Hz path files (seed {args.seed})",
                   ["robot", "reader", "files", "within 1 mm", "past the goal median (mm)", "max",
                    "backwards median (mm)", "max", "to 1 mm median (s)", "ratio median", "ratio max",
                    "joint move followed", "validator accepted"], rows,
                   {"machine": info, "results": results}, info,
                   "past the goal / backwards: the flange's furthest run beyond the goal along the step and behind "
                   "its start (over the files whose goal is reached); to 1 mm: from the step's sample time to within 1 mm / 0.01 rad for good; ratio: that "
                   "time over the time-optimal joint move to the configuration qpik ends in (safe limits, FR3 curve "
                   "included: a lower bound)")


if __name__ == "__main__":
    sys.exit(main())
