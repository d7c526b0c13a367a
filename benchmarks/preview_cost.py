"""What a preview costs per tick, and what it buys, on paths the arm can follow.

For each robot, the 1.2 s circle and the 4 s figure-eight (:mod:`benchmarks.fast_paths`, from
rest at the home pose, flange) are streamed at 1 kHz through ``StreamingIK`` without and
with ``preview=`` (the timed path optimised once by the offline fixed mode,
:mod:`qpik.preview`), pinned to one core, ``--repeats`` times each, alternating. Printed per
row: the wall time of ``step`` (p50 / p99 over all ticks of all repeats, µs), the preview's
construction time (the offline solve, s; not in the tick) and the largest position error
(mm). Writes ``bench-output/preview_cost.json|.md``.

    python benchmarks/preview_cost.py [--robots fr3 panda] [--repeats 3]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import latency_stats, machine_info, pin_core, pinned, print_machine, publish  # noqa: E402
from benchmarks.fast_paths import fast_circle, fast_figure_eight  # noqa: E402
from qpik.paths import home_configuration, home_pose  # noqa: E402
from qpik.preview import Preview  # noqa: E402
from qpik.robot import Robot  # noqa: E402
from qpik.stream import StreamingIK  # noqa: E402


def stream_times(robot: Robot, q0: np.ndarray, poses: np.ndarray, preview: Preview | None) -> tuple[np.ndarray, float]:
    """Wall time of every step (s) and the largest position error (m) of one run."""
    ik = StreamingIK(robot, q0, preview=preview)
    walls, worst = np.empty(len(poses)), 0.0
    for k, target in enumerate(poses):
        t0 = time.perf_counter()
        cmd = ik.step(target)
        walls[k] = time.perf_counter() - t0
        worst = max(worst, cmd.position_error)
    return walls, worst


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robots", nargs="+", default=["fr3", "panda"])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    info = print_machine(machine_info())
    rows, results = [], {}
    for name in args.robots:
        robot = Robot.load(name)
        q0, centre = home_configuration(robot), home_pose(robot)
        for label, (times, poses) in (("circle r 0.1 m, 1.2 s", fast_circle(centre)),
                                      ("figure-eight in 4 s", fast_figure_eight(centre, duration=4.0))):
            t0 = time.perf_counter()
            preview = Preview.optimise(robot, q0, times, poses)
            build = time.perf_counter() - t0
            runs: dict[str, list] = {"no": [], "yes": []}
            with pinned(pin_core()):
                for _ in range(args.repeats):
                    for key, p in (("no", None), ("yes", preview)):
                        runs[key].append(stream_times(robot, q0, poses, p))
            for key, measured in runs.items():
                stats = latency_stats(np.concatenate([w for w, _ in measured]))
                worst = max(e for _, e in measured)
                results[f"{name} {label} preview={key}"] = {"step": stats, "worst_error_m": worst,
                                                            "build_s": build if key == "yes" else None}
                rows.append([name, label, key, f"{stats['p50']:.1f}", f"{stats['p99']:.1f}",
                             f"{build:.1f}" if key == "yes" else "–", f"{worst * 1e3:.3g}"])
                print(rows[-1], flush=True)
    headers = ["robot", "path", "preview", "step p50 (µs)", "step p99 (µs)", "preview built in (s)",
               "largest error (mm)"]
    return publish("preview_cost", f"StreamingIK with and without a preview, pinned to one core, {args.repeats} "
                   "repeats alternating", headers, rows, results, info)


if __name__ == "__main__":
    raise SystemExit(main())
