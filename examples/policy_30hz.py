"""A 30 Hz "policy" in its own thread drives the simulated arm's 1 kHz loop.

The policy (here: a figure-eight generator standing in for a learned policy) produces a
pose every 1/30 s and hands it over with ``ik.set_target(pose, stamp=t)``; the loop steps
``ik.step()`` every millisecond and never waits for the policy. The controller follows the
samples' smooth interpolation one sample period late (qpik.target_stream).

    python examples/policy_30hz.py [--robot fr3] [--duration 6] [--fast] [--wall-clock]

The loop is paced to real time (``--fast``: as fast as the machine allows) and the policy
stamps its samples with the controller's clock ``ik.time``, which is what a real robot's
loop is. ``--wall-clock`` stamps with ``time.monotonic`` instead: that only works if the
simulated loop keeps up with real time — on a loaded machine it falls behind, the two clocks
drift apart by percent, and the offset estimate (which follows only slow drift) cannot
follow. Prints the validator's verdict, the error against the path one period late and what
the stream saw.
"""

from __future__ import annotations

import argparse

import numpy as np

import qpik
from qpik.live import PolicyThread, run_simulated
from qpik.paths import home_configuration, home_pose, ramped_figure_eight_at
from qpik.sim import Simulator

RATE = 30.0  # Hz


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--robot", default="fr3")
    parser.add_argument("--duration", type=float, default=6.0, help="s of policy output (path: duration − 0.5 s)")
    parser.add_argument("--fast", action="store_true", help="do not pace the loop to real time")
    parser.add_argument("--wall-clock", action="store_true", help="stamp with time.monotonic, not ik.time")
    args = parser.parse_args()
    robot = qpik.Robot.load(args.robot)
    q0 = home_configuration(robot)
    ik = qpik.StreamingIK(robot, q0)
    sim = Simulator(robot, q0)
    center = home_pose(robot)
    path_duration = args.duration - 0.5
    start: list[float] = []  # the policy's first call (s, its own clock)

    def policy(t: float) -> np.ndarray:  # the stand-in policy: where the flange should be at time t
        if not start:
            start.append(t)
        return ramped_figure_eight_at(center, t - start[0], duration=path_duration)

    thread = PolicyThread(ik, policy, RATE, **({} if args.wall_clock else {"clock": lambda: ik.time}))
    with thread:
        result = run_simulated(ik, sim, args.duration, realtime=not args.fast)
    report = qpik.check_trajectory(robot, result.commands, q0)
    position, _ = robot.kinematics.fk_many(result.commands, robot.ee_frame)
    t = np.arange(1, len(position) + 1) * ik.dt
    moving = t < path_duration
    late = ramped_figure_eight_at(center, t - 1.0 / RATE - ik.stream.offset - start[0], duration=path_duration)
    error = np.linalg.norm(position - late[:, :3, 3], axis=1)[moving]
    counts = ik.stream.counts
    print(f"{thread.samples} policy samples at {RATE:g} Hz; the stream saw {counts.new} new, period "
          f"{1e3 * ik.stream.period:.1f} ms, delay {1e3 * ik.stream.delay:.1f} ms, {counts.stops} stop segments")
    print(f"error against the path one period late: median {1e3 * np.median(error):.2f} mm, "
          f"max {1e3 * error.max():.2f} mm (includes the thread's scheduling jitter)")
    print(f"validator: {'accepted' if report.ok else 'REJECTED'}; at rest: {result.at_rest}")
    if thread.error is not None:
        print(f"policy failed: {thread.error!r}")
    return 0 if report.ok and result.at_rest and thread.error is None else 1


if __name__ == "__main__":
    raise SystemExit(main())
