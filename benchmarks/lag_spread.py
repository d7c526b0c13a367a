"""How much of a streaming lag figure is the path, and how much the start's last bits?

Near its limits the per-tick controller is chaotic: a start configuration 1e-9 rad away can
turn a 2 mm lag into a 50 mm one. So one run of a lagging path says little; this script runs
each lagging path of :mod:`benchmarks.fast_paths` (the 1.2 s circle, the shuttle, the 4 s
figure-eight; 1 kHz, from rest at the home pose, flange) from ``--starts`` starts, the home
configuration plus N(0, ``--eps``²) rad per joint (seeded), and reports the distribution of
each run's largest position error: median, 90th percentile, max and the share of runs within
5 mm. ``--posture-return`` sets ``Weights.posture_return`` (1 = the full posture pull).
``--preview-starts N`` (default 4) runs the first N starts again with the timed path as the
controller's preview (:mod:`qpik.preview`; optimised offline from each start).

    python benchmarks/lag_spread.py [--robots fr3 panda] [--starts 16] [--eps 1e-9] [--posture-return R]
                                    [--preview-starts 4]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import machine_info, print_machine, publish  # noqa: E402
from benchmarks.fast_paths import fast_circle, fast_figure_eight, shuttle  # noqa: E402
from qpik.paths import home_configuration, home_pose  # noqa: E402
from qpik.playback import playback  # noqa: E402
from qpik.preview import Preview  # noqa: E402
from qpik.robot import Robot  # noqa: E402
from qpik.stream import StreamingIK, Weights  # noqa: E402

SEED = 123


def worst_errors(robot: Robot, poses: np.ndarray, starts: int, eps: float, weights: Weights,
                 times: np.ndarray | None = None) -> np.ndarray:
    """Largest position error (m) of each run, from ``starts`` perturbed home configurations;
    with ``times``, each run previews the timed path (optimised from its own start)."""
    q0, rng = home_configuration(robot), np.random.default_rng(SEED)
    out = []
    for _ in range(starts):
        start = q0 + eps * rng.normal(size=7)
        preview = None if times is None else Preview.optimise(robot, start, times, poses)
        run = playback(StreamingIK(robot, start, weights=weights, preview=preview), poses)
        out.append(max(c.position_error for c in run.outputs[:len(poses)]))
    return np.array(out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robots", nargs="+", default=["fr3", "panda"])
    parser.add_argument("--starts", type=int, default=16)
    parser.add_argument("--eps", type=float, default=1e-9, help="rad, standard deviation of the start's perturbation")
    parser.add_argument("--posture-return", type=float, default=Weights().posture_return)
    parser.add_argument("--preview-starts", type=int, default=4,
                        help="starts run again with the path as preview (optimised from each start; 0: none)")
    args = parser.parse_args(argv)
    info = print_machine(machine_info())
    weights = Weights(posture_return=args.posture_return)
    rows, results = [], {}
    for name in args.robots:
        robot = Robot.load(name)
        centre = home_pose(robot)
        paths = {"circle r 0.1 m, 1.2 s": fast_circle(centre), "shuttle 0.4 m, 0.8 s legs": shuttle(centre),
                 "figure-eight in 4 s": fast_figure_eight(centre, duration=4.0)}
        for label, (times, poses) in paths.items():
            for previewed in (False, True):
                if previewed and not args.preview_starts:
                    continue
                starts = args.preview_starts if previewed else args.starts
                mm = worst_errors(robot, poses, starts, args.eps, weights, times if previewed else None) * 1e3
                results[f"{name} {label}{' preview' if previewed else ''}"] = mm.tolist()
                rows.append([name, label, "yes" if previewed else "no", str(starts), f"{np.median(mm):.3g}",
                             f"{np.percentile(mm, 90):.3g}", f"{mm.max():.3g}", f"{np.mean(mm <= 5.0):.0%}"])
                print(rows[-1], flush=True)
    headers = ["robot", "path", "preview", "starts", "median (mm)", "p90 (mm)", "max (mm)", "runs ≤ 5 mm"]
    return publish("lag_spread", f"Largest streaming error over {args.starts} starts {args.eps:g} rad apart "
                   f"(posture_return {args.posture_return:g})", headers, rows, results, info)


if __name__ == "__main__":
    raise SystemExit(main())
