"""Streaming lag on random fast paths: how far behind the target StreamingIK falls on curves
nobody tuned it on.

For each robot and seed: a random smooth curve (:func:`benchmarks.fast_paths.random_smooth`:
three random sinusoids per axis, periods 1.5–4 s, ramped in and out over 1 s, 6 s) from the
home pose, with position amplitudes ``--amplitudes`` (m; larger is faster: at 0.35 m the
flange reaches ~1 m/s and joints their velocity or acceleration limits) and rotation
amplitude 0.4 rad, streamed at 1 kHz. Reported per robot and amplitude, over the seeds: the
max and median of each stream's largest position error (mm), the share of all ticks more
than 1 mm off, and how many streams the validator accepted — over all curves, and over the
*trackable* ones alone: those for which ``optimize_path(..., mode="fixed")`` returns
``ok=True`` (a compliant 1 kHz trajectory within 0.1 mm / 0.05° of the curve exists), the
curves "the arm can follow", and the trackable ones streamed again with that result as the
controller's preview (``StreamingIK(preview=...)``, :mod:`qpik.preview`: the caller knows the
curve in advance). ``--no-offline`` skips that (and the second row).

    python benchmarks/random_lag.py [--robots fr3 panda] [--seeds 12] [--amplitudes 0.2 0.35] [--no-offline]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import machine_info, print_machine, publish  # noqa: E402
from benchmarks.fast_paths import random_smooth  # noqa: E402
from qpik.check import check_trajectory  # noqa: E402
from qpik.paths import home_configuration, home_pose  # noqa: E402
from qpik.playback import playback  # noqa: E402
from qpik.preview import Preview  # noqa: E402
from qpik.robot import Robot  # noqa: E402
from qpik.stream import StreamingIK  # noqa: E402

FIRST_SEED = 1000  # seeds not used by any test or other benchmark


def stream_lag(robot: Robot, seed: int, amplitude: float, offline: bool) -> dict:
    """One random curve through StreamingIK: largest and median error (m), ticks > 1 mm off,
    the validator's verdict; with ``offline``, whether the fixed-mode optimiser tracks it."""
    q0 = home_configuration(robot)
    times, poses = random_smooth(home_pose(robot), seed, amplitude=amplitude)
    run = playback(StreamingIK(robot, q0), list(poses))
    error = np.array([c.position_error for c in run.outputs[:len(poses)]])
    report = check_trajectory(robot, run.commands, q0)
    out = {"max": float(error.max()), "median": float(np.median(error)), "late": int(np.sum(error > 1e-3)),
           "ticks": len(error), "accepted": bool(report.ok), "trackable": None}
    if offline:
        from qpik.offline import PathUnreachable, optimize_path

        try:
            result = optimize_path(robot, poses, q0, times=times, mode="fixed", verbose=False)
        except PathUnreachable:
            result = None
        out["trackable"] = bool(result is not None and result.ok)
        if out["trackable"]:  # the same stream with the optimiser's result as its preview
            preview = Preview.from_result(robot, q0, times, poses, result)
            run = playback(StreamingIK(robot, q0, preview=preview), list(poses))
            error = np.array([c.position_error for c in run.outputs[:len(poses)]])
            out["preview"] = {"max": float(error.max()), "median": float(np.median(error)),
                              "late": int(np.sum(error > 1e-3)), "ticks": len(error),
                              "accepted": bool(check_trajectory(robot, run.commands, q0).ok)}
    return out


def _row(name: str, amplitude: float, which: str, runs: list[dict]) -> list[str]:
    if not runs:
        return [name, f"{amplitude:g}", which, "0", "–", "–", "–", "–", "–"]
    worst = np.array([r["max"] for r in runs]) * 1e3
    late = sum(r["late"] for r in runs) / sum(r["ticks"] for r in runs)
    return [name, f"{amplitude:g}", which, str(len(runs)), f"{np.median(worst):.3g}", f"{worst.max():.3g}",
            f"{np.sum(worst <= 1.0)}", f"{late:.2%}", f"{sum(r['accepted'] for r in runs)} / {len(runs)}"]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robots", nargs="+", default=["fr3", "panda"])
    parser.add_argument("--seeds", type=int, default=12)
    parser.add_argument("--amplitudes", nargs="+", type=float, default=[0.2, 0.35])
    parser.add_argument("--no-offline", action="store_true", help="skip the offline trackability check")
    args = parser.parse_args(argv)
    info = print_machine(machine_info())
    rows, results = [], {}
    for name in args.robots:
        robot = Robot.load(name)
        for amplitude in args.amplitudes:
            runs = [stream_lag(robot, FIRST_SEED + s, amplitude, not args.no_offline) for s in range(args.seeds)]
            results[f"{name} {amplitude}"] = runs
            rows.append(_row(name, amplitude, "all", runs))
            print(rows[-1], flush=True)
            if not args.no_offline:
                rows.append(_row(name, amplitude, "trackable (offline ok)", [r for r in runs if r["trackable"]]))
                print(rows[-1], flush=True)
                rows.append(_row(name, amplitude, "trackable, with the offline result as preview",
                                 [r["preview"] for r in runs if r["trackable"]]))
                print(rows[-1], flush=True)
    headers = ["robot", "amplitude (m)", "curves", "streams", "largest error: median over streams (mm)",
               "largest error: worst stream (mm)", "streams never > 1 mm off", "ticks > 1 mm off", "validator"]
    return publish("random_lag", f"Streaming lag on random smooth curves (seeds {FIRST_SEED}–"
                   f"{FIRST_SEED + args.seeds - 1}, 6 s, from the home pose, flange)", headers, rows, results, info)


if __name__ == "__main__":
    raise SystemExit(main())
