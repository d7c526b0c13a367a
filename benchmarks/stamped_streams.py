"""Targets at policy and teleop rates: a smooth figure-eight sampled at 10, 30 and 100 Hz.

The path: ``qpik.paths.ramped_figure_eight_at`` around the home pose (flange), ±0.1 m (y) ×
±0.08 m (z), period 3 s, speed ramped in over 1 s and out over the last 1 s of 5.5 s (so it
ends at rest at the centre); peak speed 0.40 m/s, acceleration 1.4 m/s². A caller at rate f
produces the sample of stamp s = k/f at s and the controller sees it from the first tick at
or after its arrival; between samples the caller repeats it (the 1 kHz loop is stepped
every tick). Variants of the stream:

* ``stamped``: ``ik.step(sample, stamp=s)``, arrivals at the stamps;
* ``jitter``: stamps s_k = k/f + U(±20 % of a period) (the pose is the path's at the real
  s_k) and arrival latency 2 ms + an exponential of mean 1 ms;
* ``dropped``: stamped, 10 % of the samples never arrive (seeded);
* ``staircase``: the same samples without stamps, ``ik.step(sample)``: today's behaviour.

Measured on the commands (what the robot is sent; flange by FK): the error against the path
delayed by one sample period, ``|p(t) − path(t − 1/f)|`` (median and max over the whole
run), and the median against the path delayed by the delay the stream ended up using
(period + jitter margin, :mod:`qpik.target_stream`: the interpolation's own error); the
speed along the path in the constant-pace part (1.2–4.3 s) as the ratio of the
arm's speed to the delayed path's, its minimum (a stop-and-go stream dips towards 0) and the
amplitude of its spectrum at the sample rate relative to its mean (speed ripple at f, %);
the validator's verdict on the commands (stop to rest included); the delay the stream used
(ms). Each with the default ``ReferenceLimits`` (50 %/50 %/5 % of the Cartesian limits)
and with ``ReferenceLimits.for_robot(robot, 0.9, 0.9, 0.9)``.

    python benchmarks/stamped_streams.py [--robots fr3 panda] [--rates 10 30 100] [--quick]

writes ``bench-output/stamped_streams.{json,md}`` and ``stamped_streams_speed.png`` (the
speed profiles of the FR3 at 30 Hz, stamped against staircase). Timing is not measured here
(see tick_latency.py); the numbers are deterministic for a given seed.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import print_machine, print_tables, savefig, write_json, write_markdown  # noqa: E402

from qpik.check import check_trajectory  # noqa: E402
from qpik.paths import home_configuration, home_pose, ramped_figure_eight_at  # noqa: E402
from qpik.reference import ReferenceLimits  # noqa: E402
from qpik.robot import Robot  # noqa: E402
from qpik.stream import StreamingIK  # noqa: E402

DT = 1e-3
DURATION = 5.5  # s: 1 s ramp, 3.5 s at pace, 1 s ramp; ends at the centre
PACE = (1.2, 4.3)  # s: where the speed profile is judged (constant pace, delayed by ≤ 0.1 s)
VARIANTS = ("stamped", "jitter", "dropped", "staircase")
SEED = 16


def samples(variant: str, rate: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(stamps, arrival times) of the variant's samples, s."""
    period = 1.0 / rate
    stamps = np.arange(0.0, DURATION + 0.5 + 1e-9, period)
    arrivals = stamps.copy()
    if variant == "jitter":
        stamps = stamps + rng.uniform(-0.2, 0.2, len(stamps)) * period
        stamps[0] = 0.0
        arrivals = stamps + 0.002 + rng.exponential(0.001, len(stamps))
    elif variant == "dropped":
        keep = rng.random(len(stamps)) >= 0.1
        keep[:2] = True
        stamps, arrivals = stamps[keep], arrivals[keep]
    return stamps, arrivals


def run(robot: Robot, rate: float, variant: str, limits: ReferenceLimits | None, rng: np.random.Generator) -> dict:
    q0 = home_configuration(robot)
    center = home_pose(robot)
    ik = StreamingIK(robot, q0, reference_limits=limits)
    stamps, arrivals = samples(variant, rate, rng)
    poses = ramped_figure_eight_at(center, np.clip(stamps, 0.0, None), duration=DURATION)
    n = int(round((DURATION + 0.5) / DT))
    commands, i = [], -1
    for k in range(1, n + 1):
        now = k * DT
        while i + 1 < len(stamps) and arrivals[i + 1] <= now + 1e-12:
            i += 1
        if i < 0:
            cmd = ik.step(center)
        elif variant == "staircase":
            cmd = ik.step(poses[i])
        else:
            cmd = ik.step(poses[i], stamp=stamps[i])
        commands.append(cmd.q)
    delay = ik.stream.delay
    ik.stop()
    while not ik.at_rest:
        commands.append(ik.step().q)
    commands += [commands[-1]] * 2
    commands = np.array(commands)
    report = check_trajectory(robot, commands, q0)
    t = np.arange(1, n + 1) * DT
    position, _ = robot.kinematics.fk_many(commands[:n], robot.ee_frame)
    delayed = ramped_figure_eight_at(center, t - 1.0 / rate, duration=DURATION)[:, :3, 3]
    error = np.linalg.norm(position - delayed, axis=1)
    own = delayed if delay is None else ramped_figure_eight_at(center, t - delay, duration=DURATION)[:, :3, 3]
    own_error = np.linalg.norm(position - own, axis=1)
    pace = (t >= PACE[0]) & (t <= PACE[1])
    speed = np.linalg.norm(np.gradient(position, DT, axis=0), axis=1)
    path_speed = np.linalg.norm(np.gradient(delayed, DT, axis=0), axis=1)
    ratio = speed[pace] / path_speed[pace]
    spectrum = np.abs(np.fft.rfft(speed[pace] - speed[pace].mean())) * 2 / pace.sum()
    freqs = np.fft.rfftfreq(pace.sum(), DT)
    ripple = spectrum[np.argmin(np.abs(freqs - rate))] / speed[pace].mean()
    return {"robot": robot.name, "rate": rate, "variant": variant, "limits": "default" if limits is None else "0.9",
            "error_median_mm": 1e3 * float(np.median(error)), "error_max_mm": 1e3 * float(error.max()),
            "own_delay_error_median_mm": 1e3 * float(np.median(own_error)),
            "speed_ratio_min": float(ratio.min()), "ripple_pct": 100 * float(ripple),
            "accepted": bool(report.ok),
            "delay_ms": math.nan if delay is None or variant == "staircase" else 1e3 * delay,
            "stops": ik.stream.counts.stops, "t": t, "speed": speed, "path_speed": path_speed}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--robots", nargs="+", default=["fr3", "panda"])
    parser.add_argument("--rates", nargs="+", type=float, default=[10.0, 30.0, 100.0])
    parser.add_argument("--quick", action="store_true", help="FR3 only, 0.9 limits only")
    args = parser.parse_args(argv)
    info = print_machine()
    robots = ["fr3"] if args.quick else args.robots
    rows, results, sections = [], [], []
    profiles = {}
    for name in robots:
        robot = Robot.load(name)
        limit_sets = [("0.9", ReferenceLimits.for_robot(robot, 0.9, 0.9, 0.9))]
        if not args.quick:
            limit_sets.insert(0, ("default", None))
        for label, limits in limit_sets:
            for rate in args.rates:
                for variant in VARIANTS:
                    r = run(robot, rate, variant, limits, np.random.default_rng(SEED))
                    if name == "fr3" and rate == 30.0 and label == "0.9":
                        profiles[variant] = (r["t"], r["speed"], r["path_speed"])
                    for key in ("t", "speed", "path_speed"):
                        r.pop(key)
                    results.append(r)
                    rows.append([name, label, f"{rate:g}", variant, r["error_median_mm"], r["error_max_mm"],
                                 r["own_delay_error_median_mm"] if variant != "staircase" else math.nan,
                                 r["speed_ratio_min"], r["ripple_pct"], r["delay_ms"], r["stops"],
                                 "accepted" if r["accepted"] else "REJECTED"])
                    print(*rows[-1], flush=True)
    headers = ["robot", "reference limits", "rate (Hz)", "stream", "error median (mm)", "error max (mm)",
               "median at own delay (mm)",
               "min speed ratio", "ripple at rate (%)", "delay (ms)", "stop segments", "validator"]
    sections.append(print_tables(
        "Figure-eight sampled at policy/teleop rates: error against the path one sample period late", headers, rows,
        "commands' flange by FK; speed ratio = arm speed / delayed path speed over 1.2–4.3 s"))
    write_json("stamped_streams", {"machine": info, "results": results})
    write_markdown("stamped_streams", sections, info)
    if profiles:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(9, 3.5))
        for variant, (t, speed, path_speed) in profiles.items():
            ax.plot(t, speed, label=variant, lw=0.8)
        ax.plot(t, path_speed, "k--", lw=0.8, label="path, 1/30 s late")
        ax.set(xlabel="t (s)", ylabel="flange speed (m/s)", title="FR3, 30 Hz samples, reference limits 0.9")
        ax.legend(loc="upper right", fontsize=8)
        savefig(fig, "stamped_streams_speed")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
