"""Hostile stamped streams: how far does the interpolated target leave the samples it was given?

Random streams of position samples (orientation fixed) through :class:`qpik.target_stream.TargetStream`
configured as :class:`qpik.stream.StreamingIK` configures its own (stop bounds, slope caps, jump speed),
without the arm: what the controller would be asked to aim at. Each stream: a random rate
(5–200 Hz), a random smooth path (per-axis sines, amplitude ≤ 0.2 m, 0.1–1 Hz), 3 s of samples
arriving 2 ms + exp(1 ms) after their stamps, and one kind of trouble:

* ``clean``: none;
* ``jitter``: stamps ±40 % of a period off the even grid;
* ``burst``: five samples at a time arrive together;
* ``rate change``: five times the rate after the first second;
* ``clutch``: the samples jump 0.1 m after the first second (teleop re-engaged);
* ``near duplicate``: a fifth of the samples followed 1 µs later by a copy 5 mm off;
* ``latency``: a third of the samples delayed by exp(0.3 periods) more;
* ``glitch``: one sample stamped 1000 s ahead;
* ``restart``: after 1.5 s the stamps start again from 0 (a restarted caller).

Per stream: the largest distance (mm) of the output from the polyline through the samples the
stream accepted, while samples still arrive (after the last one a stream that dies moving
overshoots by the stop segment: documented physics, not measured here), the output's peak
speed (m/s) and the share of the samples accepted. Printed per kind: streams, medians and
extremes. The arm never follows the output faster than its reference allows; the distance
is what it would be steered towards.

    python benchmarks/stamped_fuzz.py [--streams 300] [--seed 0]
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import machine_info, print_machine, print_tables, write_markdown  # noqa: E402
from qpik.paths import home_configuration  # noqa: E402
from qpik.robot import Robot  # noqa: E402
from qpik.stream import StreamingIK  # noqa: E402
from qpik.target_stream import SampleResult, TargetStream  # noqa: E402

KINDS = ("clean", "jitter", "burst", "rate change", "clutch", "near duplicate", "latency", "glitch", "restart")
DT = 1e-3


def like_streaming_ik(robot: Robot) -> TargetStream:
    """A fresh TargetStream with the parameters StreamingIK gives its own."""
    own = StreamingIK(robot, home_configuration(robot)).stream
    return TargetStream(own.stop_acceleration, own.stop_jerk, own.stale_timeout, own.window, own.lookahead,
                        velocity_cap=own.velocity_cap, acceleration_cap=own.acceleration_cap, jump_speed=own.jump_speed)


def samples_of(kind: str, rng: np.random.Generator) -> list[tuple[float, float, np.ndarray]]:
    """(stamp, arrival, position) of one stream, in arrival order (module doc)."""
    rate = rng.uniform(5.0, 200.0)
    period = 1.0 / rate
    amplitude, frequency = rng.uniform(0.0, 0.2, 3), rng.uniform(0.1, 1.0, 3)
    base = np.array([0.4, 0.0, 0.5])
    out, s, i = [], 0.0, 0
    while s < 3.0:
        stamp = s + (rng.uniform(-0.4, 0.4) * period if kind == "jitter" else 0.0)
        arrival = s + 0.002 + rng.exponential(0.001)
        if kind == "latency" and rng.random() < 1 / 3:
            arrival += rng.exponential(0.3 * period)
        if kind == "burst":
            arrival = (s // (5 * period) + 1) * 5 * period
        position = base + amplitude * np.sin(2 * np.pi * frequency * stamp)
        if kind == "clutch" and s > 1.0:
            position = position + np.array([0.1, 0.0, 0.0])
        shown = stamp - 1.5 if kind == "restart" and s > 1.5 else stamp
        out.append((shown + (1000.0 if kind == "glitch" and i == int(rate) else 0.0), arrival, position))
        if kind == "near duplicate" and rng.random() < 0.2:
            out.append((stamp + 1e-6, arrival, position + rng.normal(0.0, 0.005 / np.sqrt(3), 3)))
        s += period / 5 if kind == "rate change" and s > 1.0 else period
        i += 1
    return sorted(out, key=lambda x: x[1])


def run(stream: TargetStream, samples) -> tuple[float, float, float]:
    """(largest distance (m) of the output from the accepted samples' polyline while samples
    arrive, peak output speed (m/s), share of the samples accepted)."""
    outputs, accepted, i = [], [], 0
    pose = np.eye(4)
    for k in range(int(samples[-1][1] / DT) + 1):
        now = k * DT
        while i < len(samples) and samples[i][1] <= now:
            pose[:3, 3] = samples[i][2]
            if stream.push(pose, samples[i][0], now) == SampleResult.NEW:
                accepted.append(samples[i][2].copy())
            i += 1
        target = stream.target(now)
        if target is not None:
            outputs.append(target[:3, 3].copy())
    out, acc = np.array(outputs), np.array(accepted)
    share = len(acc) / len(samples)
    if len(acc) < 2:
        return float(np.linalg.norm(out - acc[0], axis=1).max()), 0.0, share
    worst = 0.0
    for p in out[::5]:  # the nearest chord: the polyline's distance, vectorised over its chords
        d = acc[1:] - acc[:-1]
        t = np.clip(np.einsum("ij,ij->i", p - acc[:-1], d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0, 1)
        worst = max(worst, float(np.linalg.norm(p - acc[:-1] - t[:, None] * d, axis=1).min()))
    return worst, float(np.linalg.norm(np.diff(out, axis=0), axis=1).max() / DT), share


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--streams", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    info = print_machine(machine_info())
    robot = Robot.load("fr3")
    results = collections.defaultdict(list)
    t0 = time.time()
    for n in range(args.streams):
        rng = np.random.default_rng(args.seed + n)
        kind = KINDS[n % len(KINDS)]
        results[kind].append(run(like_streaming_ik(robot), samples_of(kind, rng)))
    rows = []
    for kind in KINDS:
        r = np.array(results[kind])
        rows.append([kind, len(r), f"{np.median(r[:, 0]) * 1e3:.3g}", f"{r[:, 0].max() * 1e3:.3g}",
                     f"{np.median(r[:, 1]):.3g}", f"{r[:, 1].max():.3g}", f"{100 * np.median(r[:, 2]):.0f}",
                     f"{100 * r[:, 2].min():.0f}"])
    section = print_tables("Hostile stamped streams: the interpolated target against its samples",
                           ["stream", "streams", "off the samples' polyline, median (mm)", "max (mm)",
                            "peak speed, median (m/s)", "max (m/s)", "samples accepted, median (%)",
                            "min (%)"], rows,
                           caption=f"FR3's StreamingIK stream parameters; seeds {args.seed}–"
                                   f"{args.seed + args.streams - 1}; {time.time() - t0:.0f} s")
    write_markdown("stamped_fuzz", [section], info)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
