"""mink's own solve loop with qpik's limits (``qpik.mink_limits``) next to StreamingIK.

The question this answers: should StreamingIK run on mink (tasks + qpik's ``mink.Limit``s
through ``mink.solve_ik``) or on its own QP? Same robot, same streams (smooth circle, 0.3 m
step), pinned to one core: per-tick latency, tracking error and the validator's verdict.
mink's FrameTask has no target shaping, so it runs with a gentle gain (greedy gain 1 drives
the unshaped QP into states where the Cartesian rows and the joint box have no common
point); when mink finds no solution the tick brakes joint by joint inside qpik's box
(counted; StreamingIK itself follows its certified stop instead).

    python benchmarks/mink_qpik_limits.py [--quick]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import latency_stats, machine_info, pin_core, pinned, print_machine, publish  # noqa: E402
from qpik.check import check_trajectory  # noqa: E402
from qpik.paths import circle, home_configuration, home_pose, step  # noqa: E402
from qpik.robot import Robot  # noqa: E402
from qpik.stream import StreamingIK  # noqa: E402

DT = 1e-3


def run_mink(robot: Robot, targets: np.ndarray, gain: float) -> tuple[np.ndarray, np.ndarray, int]:
    import mink

    from qpik.mink_limits import CartesianMotionLimit, CommandHistory, JointMotionLimit
    from qpik.sim import mink_configuration

    q0 = home_configuration(robot)
    configuration = mink_configuration(robot)
    configuration.update(q0.copy())
    task = mink.FrameTask(robot.ee_frame, "site", position_cost=1.0, orientation_cost=0.3, gain=gain)
    posture = mink.PostureTask(configuration.model, cost=1e-3)
    posture.set_target(q0)
    history = CommandHistory(robot, q0)
    limits = [JointMotionLimit(history), CartesianMotionLimit(history)]
    commands, times, failures = [], [], 0
    for target in targets:
        t0 = time.perf_counter()
        task.set_target(mink.SE3.from_matrix(target))
        try:
            v = mink.solve_ik(configuration, [task, posture], DT, "daqp", limits=limits)
            configuration.integrate_inplace(v, DT)
        except mink.NoSolutionFound:
            failures += 1  # brake joint by joint inside qpik's box (counted)
            lower, upper, _, _ = history.bounds.box(history.state)
            brake = np.clip(history.bounds.brake_delta(history.state), lower, upper)
            configuration.update(history.state.q + history.free_displacement + brake)
        history.push(configuration.q)
        times.append(time.perf_counter() - t0)
        commands.append(configuration.q[:7].copy())
    return np.array(commands), np.array(times), failures


def run_qpik(robot: Robot, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ik = StreamingIK(robot, home_configuration(robot))
    commands, times = [], []
    for target in targets:
        t0 = time.perf_counter()
        cmd = ik.step(target)
        times.append(time.perf_counter() - t0)
        commands.append(cmd.q)
    return np.array(commands), np.array(times)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="FR3 only, shorter streams")
    parser.add_argument("--gain", type=float, default=0.05, help="mink FrameTask gain")
    args = parser.parse_args(argv)
    info = print_machine(machine_info())
    rows, results = [], {}
    duration = 2.0 if args.quick else 6.0
    for name in ("fr3",) if args.quick else ("fr3", "panda"):
        robot = Robot.load(name)
        pose = home_pose(robot)
        streams = {"circle": circle(pose, duration=duration, ramp=min(2.0, duration / 2))[1],
                   "step": step(pose, (0.0, 0.3, 0.0), at_time=0.2, duration=duration)[1]}
        q0 = home_configuration(robot)
        for stream, targets in streams.items():
            with pinned(pin_core()):
                run_qpik(robot, targets[:300])  # warm-up (imports, JIT, solver set-up), untimed
                qpik_cmds, qpik_t = run_qpik(robot, targets)
                run_mink(robot, targets[:300], args.gain)
                mink_cmds, mink_t, failures = run_mink(robot, targets, args.gain)
            for label, cmds, t, fails in (("StreamingIK (own QP, daqp)", qpik_cmds, qpik_t, 0),
                                          (f"mink.solve_ik + qpik limits (daqp, gain {args.gain})", mink_cmds, mink_t,
                                           failures)):
                report = check_trajectory(robot, cmds, q0)
                necessary = [c for c in report.conditions if c.kind in ("necessary", "start")]
                failed = [f"{c.name} ×{c.worst_ratio:.2g}" for c in necessary if not c.passed]
                err = np.array([np.linalg.norm(robot.fk(q)[:3, 3] - T[:3, 3]) for q, T in zip(cmds, targets)])
                lat = latency_stats(t[100:])
                results[f"{name} {stream} {label}"] = {"latency_us": lat, "failures": fails, "failed": failed,
                                                       "error_median_mm": float(np.median(err) * 1e3)}
                rows.append([name, stream, label, lat["p50"], lat["p99"], lat["max"], fails,
                             float(np.median(err) * 1e3), float(err.max() * 1e3), ", ".join(failed) or "accepted"])
    return publish("mink_qpik_limits", "StreamingIK vs mink.solve_ik with qpik's limits (µs, pinned)",
                   ["robot", "stream", "loop", "p50", "p99", "max", "no solution", "error median (mm)",
                    "error max (mm)", "validator (necessary)"], rows, {"machine": info, "results": results}, info)


if __name__ == "__main__":
    sys.exit(main())
