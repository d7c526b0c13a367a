"""Time-optimal mode on random paths that turn back (shuttles, wipes: cusps), each at two
samplings: an even one of 40–120 poses and a random one of 150–500.

Path ``seed``: from the home pose, position ``p₀ + A sin(2π c τ) d`` and rotation
``R₀ exp(ρ sin(2π c τ) a)`` — a random unit direction d and axis a, amplitude A ∈ [0.03,
0.15] m, ρ ∈ [0, 0.3] rad, c ∈ {1, 1.5, 2, 2.5} cycles (2c cusps, position and orientation
turning back together); robot FR3 for even seeds, Panda for odd ones; flange. Seeds from 100
on: not the inputs the cusp code was written on (``x = 0.1 sin(2π·3τ)``, the test's).
Per call: ``ok``, duration (s), wall time (s), pieces; per seed the spread of the two
durations when both are ok (the sampling-invariance figure). ``--old PATH`` runs a checkout
of qpik at PATH instead (the comparison before the cusp code).

    python benchmarks/shuttle_paths.py [--seeds 16] [--first 100] [--old /path/to/checkout]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def shuttle(robot, rng: np.random.Generator, n: int, uneven: bool, direction: np.ndarray, amplitude: float,
            cycles: float, axis: np.ndarray, rotation: float) -> np.ndarray:
    """The seed's path at n samples (module doc); uneven: random sorted parameters."""
    from qpik import paths
    from qpik.geometry import so3_exp

    tau = np.concatenate([[0.0], np.sort(rng.uniform(0, 1, n - 2)), [1.0]]) if uneven else np.linspace(0, 1, n)
    start = paths.home_pose(robot)
    poses = np.repeat(start[None], n, axis=0)
    wave = np.sin(2 * np.pi * cycles * tau)
    poses[:, :3, 3] += amplitude * wave[:, None] * direction
    for k in range(n):
        poses[k, :3, :3] = start[:3, :3] @ so3_exp(rotation * wave[k] * axis)
    return poses


def run_seed(seed: int) -> list:
    from qpik import paths
    from qpik.offline import PathUnreachable, optimize_path
    from qpik.robot import Robot

    rng = np.random.default_rng(seed)
    name = ("fr3", "panda")[seed % 2]
    robot = Robot.load(name)
    q0 = paths.home_configuration(robot)
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    a = rng.normal(size=3)
    a /= np.linalg.norm(a)
    amplitude, cycles, rotation = rng.uniform(0.03, 0.15), rng.choice([1.0, 1.5, 2.0, 2.5]), rng.uniform(0, 0.3)
    cells, durations = [], []
    for n, uneven in ((int(rng.integers(40, 120)), False), (int(rng.integers(150, 500)), True)):
        poses = shuttle(robot, rng, n, uneven, d, amplitude, cycles, a, rotation)
        t0 = time.perf_counter()
        try:
            r = optimize_path(robot, poses, q0, mode="time_optimal", verbose=False)
            ok, duration = bool(r.ok), r.duration
            pieces = next((line.split("into ")[1].split(" pieces")[0] for line in r.message.splitlines()
                           if "pieces, each timed" in line), "1")
        except PathUnreachable:
            ok, duration, pieces = False, 0.0, "unreachable"
        wall = time.perf_counter() - t0
        cells.append(f"{n}{' random' if uneven else ' even'}: {'ok' if ok else 'NOT ok'} {duration:.3f} s "
                     f"({wall:.1f} s, {pieces} piece(s))")
        durations.append(duration if ok else None)
    both = all(x is not None for x in durations)
    spread = f"{100 * abs(durations[0] - durations[1]) / min(durations):.2f}" if both else "–"
    return [seed, name, f"{amplitude:.3f}", f"{cycles:g}", f"{rotation:.2f}", *cells, spread]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=16)
    parser.add_argument("--first", type=int, default=100)
    parser.add_argument("--old", type=Path, default=None, help="a qpik checkout to run instead of this one")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(args.old.resolve() if args.old else ROOT))
    sys.path.insert(1, str(ROOT))
    from benchmarks.common import machine_info, print_machine, publish

    info = print_machine(machine_info())
    rows = []
    for seed in range(args.first, args.first + args.seeds):
        rows.append(run_seed(seed))
        print(" | ".join(map(str, rows[-1])), flush=True)
    ok = sum(cell.count(": ok ") for row in rows for cell in row[5:7])
    headers = ["seed", "robot", "A (m)", "cycles", "ρ (rad)", "even sampling", "random sampling", "spread (%)"]
    caption = (f"{ok} of {2 * len(rows)} calls ok" + (f"; qpik from {args.old}" if args.old else "")
               + "; spread: |duration difference| / shorter, when both are ok")
    return publish("shuttle_paths", "Time-optimal mode on random paths that turn back", headers, rows,
                   {"rows": rows, "headers": headers, "old": str(args.old) if args.old else None}, info, caption)


if __name__ == "__main__":
    raise SystemExit(main())
