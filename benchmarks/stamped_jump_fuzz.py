"""Hostile stamped streams with jumps through StreamingIK, the validator on every command.

Each stream (its own seed): FR3 or Panda, flange or hand, the default scene, a random start
(:func:`benchmarks.fuzz.random_start`: anywhere in the range, a third next to a spec limit),
samples at a random 5–200 Hz with stamps ±30 % of a period off the grid, 5 % of them dropped,
arriving 2 ms + exp(1 ms) late, for 3–8 s. Its segments, drawn at random: jumps, half of them
0.1–0.3 m steps from the start pose and half to anywhere within ±0.5 m of it (half of those
with a random orientation: often out of reach, inside the body or below the table), jumps
back to the start pose (half of all jumps after 1–1.5 s of holding still), holds of 0.5–1.5 s (the arm comes to
rest, so the next jump may get a joint-space move) and smooth random motion. Then a stop to
rest. Printed: streams, ticks, streams the validator rejects (every condition, the scene's
included), exceptions, the jumps the stream saw (``ik.stream.counts.jumps``), the joint-space
moves followed, and the statuses.

    python benchmarks/stamped_jump_fuzz.py [--streams 60] [--seed 51000]
"""

from __future__ import annotations

import argparse
import sys
import traceback
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import machine_info, print_machine, print_tables, write_markdown  # noqa: E402
from benchmarks.fuzz import SCENE, random_rotation, random_start  # noqa: E402
from qpik.check import check_trajectory  # noqa: E402
from qpik.playback import playback_stamped  # noqa: E402
from qpik.robot import Robot  # noqa: E402
from qpik.stream import StreamingIK  # noqa: E402


def samples(robot: Robot, q0: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, list[np.ndarray]]:
    """(stamps s, poses) of one stream (module doc)."""
    rate = rng.uniform(5.0, 200.0)
    start = robot.fk(q0)
    pose, t, stamps, poses = start.copy(), 0.0, [], []
    duration = rng.uniform(3.0, 8.0)
    while t < duration:
        kind = rng.random()
        repeats = 1
        if kind < 0.2 and rng.random() < 0.5:  # half the jumps come after the arm has held still
            for _ in range(int(rng.uniform(1.0, 1.5) * rate)):
                stamps.append(t + rng.uniform(-0.3, 0.3) / rate)
                poses.append(pose)
                t += 1.0 / rate
        if kind < 0.15 and rng.random() < 0.5:  # a step of 0.1–0.3 m from the start pose (mostly reachable)
            d = rng.normal(size=3)
            pose = start.copy()
            pose[:3, 3] += rng.uniform(0.1, 0.3) * d / np.linalg.norm(d)
        elif kind < 0.15:  # anywhere within ±0.5 m, half of them turned at random
            pose = pose.copy()
            pose[:3, 3] = start[:3, 3] + rng.uniform(-0.5, 0.5, 3)
            if rng.random() < 0.5:
                pose[:3, :3] = random_rotation(rng)
        elif kind < 0.2:
            pose = start.copy()
        elif kind < 0.45:
            repeats = int(rng.uniform(0.5, 1.5) * rate)
        else:
            pose = pose.copy()
            pose[:3, 3] += rng.normal(0.0, 0.3, 3) / rate
        for _ in range(max(repeats, 1)):
            if rng.random() > 0.05:
                stamps.append(t + rng.uniform(-0.3, 0.3) / rate)
                poses.append(pose)
            t += 1.0 / rate
    return np.array(stamps), poses


def run(robot: Robot, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    q0 = random_start(robot, rng)
    stamps, poses = samples(robot, q0, rng)
    arrival = np.maximum.accumulate(stamps - stamps[0] + 0.002 + rng.exponential(0.001, len(stamps)))
    ik = StreamingIK(robot, q0, scene=SCENE)
    run = playback_stamped(ik, poses, stamps, arrival, ticks=int(arrival[-1] / 1e-3) + 500)
    statuses = Counter(c.status.value for c in run.outputs)
    moves = sum("approaching it on a" in c.reason for c in run.outputs)
    report = check_trajectory(robot, run.commands, q0, scene=SCENE)
    return {"ok": report.ok, "failed": [c.name for c in report.conditions if not c.passed], "ticks": len(run.commands),
            "moves": moves, "jumps": ik.stream.counts.jumps, "statuses": statuses}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--streams", type=int, default=60)
    parser.add_argument("--seed", type=int, default=51000, help="first stream seed")
    args = parser.parse_args(argv)
    info = print_machine(machine_info())
    rows, statuses = [], Counter()
    per_robot = {name: Counter() for name in ("fr3", "panda")}
    for seed in range(args.seed, args.seed + args.streams):
        name = "fr3" if seed % 2 else "panda"
        robot = Robot.load(name, tool="hand" if seed % 3 == 0 else "flange")
        tally = per_robot[name]
        tally["streams"] += 1
        try:
            r = run(robot, seed)
        except Exception:  # noqa: BLE001  (counted and printed: the controller must never raise)
            tally["exceptions"] += 1
            traceback.print_exc()
            continue
        tally["ticks"] += r["ticks"]
        tally["rejected"] += not r["ok"]
        tally["jumps"] += r["jumps"]
        tally["moves"] += r["moves"]
        statuses.update(r["statuses"])
        if not r["ok"]:
            print(f"seed {seed}: rejected ({', '.join(r['failed'])})", flush=True)
    for name, t in per_robot.items():
        rows.append([name, t["streams"], t["ticks"], t["rejected"], t["exceptions"], t["jumps"], t["moves"]])
    section = print_tables("Hostile stamped streams with jumps through StreamingIK",
                           ["robot", "streams", "ticks", "rejected by the validator", "exceptions", "jumps",
                            "joint-space moves followed"], rows, f"statuses: {dict(statuses)}")
    write_markdown("stamped_jump_fuzz", [section], info)
    return 0


if __name__ == "__main__":
    sys.exit(main())
