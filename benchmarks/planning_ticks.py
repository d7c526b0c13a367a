"""What a jumped target's planning costs the ticks it runs in: StreamingIK's step time on the
ticks after a target jumps, pinned to one core, against the controller's own tick before it.

A jumped target is approached on a planned joint-space move (:mod:`qpik.joint_move`), computed
in stages, one per tick, while the arm holds or follows its certified stop. Every stage runs
inside a 1 ms period, beside the controller's own work (QP, certified stop); a tick longer
than the period is a packet the robot does not get in time. Cases per robot: the 0.3 m steps
from rest at home along ±x, ±y, ±z (``benchmarks/step_response.py``'s), and ``--cases``
random jumps while the arm moves (``benchmarks/moving_jumps.py``'s draw from ``--seed``).
Each case runs ``--repeats`` times from scratch; per tick after the jump the smallest step
time of the repeats is kept (the work, without the machine's interruptions). Reported per
robot and kind: the controller's own tick (median over the cases of the median of the 20 ticks
before the jump), the planning ticks per case (ticks whose reason says "planning a joint-space
move"), and over the cases the median, 90th percentile and maximum of the case's worst tick
among the first ``PLANNING_TICKS`` after the jump.

    python benchmarks/planning_ticks.py [--cases 10] [--seed 0] [--repeats 3]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import machine_info, pin_core, pinned, print_machine, publish  # noqa: E402
from benchmarks.moving_jumps import PLANNING_TICKS, moving_jump  # noqa: E402
from qpik.paths import home_configuration  # noqa: E402
from qpik.robot import Robot  # noqa: E402
from qpik.stream import StreamingIK  # noqa: E402

STEP = 0.3  # m: the steps from rest
BEFORE = 20  # ticks before the jump whose step time is the controller's own


def home_steps(robot: Robot) -> list[tuple[np.ndarray, list[np.ndarray], int]]:
    """(q0, targets, jump tick) of the six 0.3 m steps from rest at home."""
    q0 = home_configuration(robot)
    start = robot.fk(q0)
    cases = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            goal = start.copy()
            goal[axis, 3] += sign * STEP
            cases.append((q0, [start] * 100 + [goal] * PLANNING_TICKS, 100))
    return cases


def measure(robot: Robot, q0, targets, jump_tick: int, repeats: int) -> dict:
    """The case's step times (ms): the controller's own tick before the jump and, per tick after
    it, the smallest over ``repeats`` runs; and its planning ticks."""
    after, before = [], []
    for _ in range(repeats):
        ik = StreamingIK(robot, q0)
        outputs = [ik.step(t) for t in targets[:jump_tick + PLANNING_TICKS]]
        before.append([c.step_time for c in outputs[jump_tick - BEFORE:jump_tick]])
        after.append([c.step_time for c in outputs[jump_tick:]])
    planning = sum("planning a joint-space move" in c.reason for c in outputs[jump_tick:])
    ticks = np.min(after, axis=0) * 1e3
    return {"own_ms": float(np.median(np.min(before, axis=0)) * 1e3), "ticks_ms": ticks.tolist(),
            "worst_ms": float(ticks.max()), "planning_ticks": planning}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", type=int, default=10, help="random moving cases per robot (default 10)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    info = print_machine(machine_info())
    rows, results = [], {}
    with pinned(pin_core()):
        for name in ("fr3", "panda"):
            robot = Robot.load(name)
            rng = np.random.default_rng([args.seed, 11])
            kinds = {"from rest (home steps)": home_steps(robot),
                     "moving": [moving_jump(robot, rng) for _ in range(args.cases)]}
            for kind, cases in kinds.items():
                rs = [measure(robot, *case, args.repeats) for case in cases]
                worst = np.array([r["worst_ms"] for r in rs])
                planning = [r["planning_ticks"] for r in rs]
                rows.append([name, kind, len(rs), float(np.median([r["own_ms"] for r in rs])),
                             f"{min(planning)}–{max(planning)}", float(np.median(worst)),
                             float(np.percentile(worst, 90)), float(worst.max()), int(np.sum(worst > 1.0))])
                results[f"{name} {kind}"] = rs
    return publish("planning_ticks", f"Planning ticks after a jumped target (pinned, seed {args.seed})",
                   ["robot", "start", "cases", "own tick median (ms)", "planning ticks", "worst tick median (ms)",
                    "p90 (ms)", "max (ms)", "cases with a tick > 1 ms"], rows, results, info,
                   caption=f"step() time pinned to one core, smallest of {args.repeats} runs per tick; "
                           f"worst tick: the largest of the first {PLANNING_TICKS} after the jump")


if __name__ == "__main__":
    sys.exit(main())
