"""Per-tick latency of qpik's StreamingIK.step with every constraint on (its defaults:
joint, braking, Cartesian, elbow and torque rows; its default QP backend and OSQP), pinned
to one core, and mink's stock solve loop (FrameTask + PostureTask, ConfigurationLimit +
VelocityLimit; daqp and osqp) measured in the same run, on the smooth circle and on the
0.3 m step, FR3 and Panda.

Reports p50 / p99 / p99.9 / max (µs) of wall time over all ticks of ``--repeats`` runs,
the median over repeats of each run's p99, the thread CPU time per tick (immune to
preemption by other processes on the core, whose time slices otherwise set the wall-time
tail of a loaded machine), and for qpik the QP-only time (``Command.solve_time``)
and QP iterations per tick. Target (issue 3): p99 ≤ 150 µs. Before the runs, an
interruption probe (``benchmarks.common.interruption_probe``) measures what the machine
itself takes from a busy loop on the pinned core: when more than 1 % of 1 ms windows lose
≥ 100 µs, no 1 kHz loop can show a p99 within 100 µs of its median there. The
*work-only* columns (≥ 3 repeats) take, tick by tick, the fastest of the repeats — every
repeat does the same work at each tick, so this drops interruptions that hit a tick in some
repeats only (with 20 % of windows hit and 5 repeats, a tick is hit in all of them with
probability 0.2⁵ ≈ 3e-4): an estimate of the code's own tail, not a measured latency. Writes
``bench-output/tick_latency.json|.md`` and the histogram ``bench-output/tick_latency.png``.

    python benchmarks/tick_latency.py [--quick] [--repeats N (default 5)]
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import (  # noqa: E402
    interruption_line,
    interruption_probe,
    latency_stats,
    machine_info,
    machine_line,
    pin_core,
    pinned,
    print_machine,
    print_tables,
    savefig,
    write_json,
    write_markdown,
)
from benchmarks.peer_solvers import MinkPeer, Peer, QpikPeer  # noqa: E402
from benchmarks.peers import run_stream, warm_up  # noqa: E402
from benchmarks.streams import make_streams  # noqa: E402
from qpik.robot import Robot  # noqa: E402

TARGET_P99_US = 150.0  # issue 3's budget for qpik's step, every constraint on
MIN_REPEATS_FOR_WORK = 3  # repeats needed before the per-tick minimum over repeats is reported
STREAMS = ("circle", "step")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="short streams, one repeat")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--robots", nargs="+", default=["fr3", "panda"])
    args = parser.parse_args(argv)
    repeats = 1 if args.quick else max(1, args.repeats)
    warnings.filterwarnings("ignore", module="qpsolvers")
    info = print_machine(machine_info())
    core = pin_core()
    print(f"pinned to core {core}; {repeats} repeat(s); target p99 ≤ {TARGET_P99_US:.0f} µs for qpik")
    peers: list[tuple[type[Peer], dict[str, Any]]] = [(QpikPeer, {}), (QpikPeer, {"geometry": "none"}),
                                                      (QpikPeer, {"geometry": "scene"}), (QpikPeer, {"solver": "osqp"}),
                                                      (MinkPeer, {"solver": "daqp"}), (MinkPeer, {"solver": "osqp"})]
    results, skipped, raw = [], [], {}
    with pinned(core):
        probe = interruption_probe(1.0 if args.quick else 3.0)
        print(interruption_line(probe))
        for robot_name in args.robots:
            robot = Robot.load(robot_name)
            streams = {s.name: s for s in make_streams(robot, quick=args.quick) if s.name in STREAMS}
            for cls, kwargs in peers:
                if cls.missing():
                    skipped.append(f"{cls.__name__}{kwargs or ''}: {', '.join(cls.missing())} not installed")
                    continue
                peer = cls(robot, **kwargs)
                for stream in streams.values():
                    runs, commands = [], []
                    warm_up(peer, stream)
                    for _ in range(repeats):
                        _, wall, cpu = run_stream(peer, stream)
                        runs.append((wall, cpu))
                        commands += getattr(peer, "commands", [])
                    times = np.concatenate([w for w, _ in runs])
                    raw[(robot_name, peer.name, stream.name)] = times
                    row: dict[str, Any] = {
                        "robot": robot_name, "peer": peer.name, "stream": stream.name,
                        "latency_us": latency_stats(times),
                        "p99_median_over_repeats_us": float(np.median([latency_stats(w)["p99"] for w, _ in runs])),
                        "cpu_time_us": latency_stats(np.concatenate([c for _, c in runs])),
                    }
                    if repeats >= MIN_REPEATS_FOR_WORK:  # every repeat does the same work tick by tick
                        row["work_only_us"] = latency_stats(np.min(np.stack([w for w, _ in runs]), axis=0))
                    if commands:
                        row["qp_solve_us"] = latency_stats([c.solve_time for c in commands])
                        iterations = np.array([c.qp_iterations for c in commands])
                        row["qp_iterations"] = {"median": float(np.median(iterations)),
                                                "p99": float(np.percentile(iterations, 99)),
                                                "max": int(iterations.max())}
                    results.append(row)
                    print(f"{robot_name:5s} {peer.name:12s} {stream.name:7s} p99 {row['latency_us']['p99']:8.1f} µs")
    rows = [[r["robot"], r["peer"], r["stream"], r["latency_us"]["p50"], r["latency_us"]["p99"],
             r["latency_us"]["p99_9"], r["latency_us"]["max"], r["p99_median_over_repeats_us"],
             r["cpu_time_us"]["p50"], r["cpu_time_us"]["p99"], r["cpu_time_us"]["p99_9"],
             r.get("work_only_us", {}).get("p50", float("nan")), r.get("work_only_us", {}).get("p99", float("nan")),
             r.get("qp_solve_us", {}).get("p99", float("nan")), r.get("qp_iterations", {}).get("median", float("nan"))]
            for r in results]
    load = ", ".join(f"{x:.2f}" for x in info["load_average_1_5_15min"])
    sections = [print_tables(f"tick latency (µs), pinned to core {core}, {repeats} repeat(s); load average {load}",
                             ["robot", "peer", "stream", "p50", "p99", "p99.9", "max", "p99 (median of repeats)",
                              "CPU p50", "CPU p99", "CPU p99.9", "work-only p50", "work-only p99", "QP-only p99",
                              "QP iterations (median)"], rows,
                             machine_line(info) + "; " + interruption_line(probe))]
    verdicts = []
    for r in results:
        if r["peer"].startswith("qpik"):
            met = r["latency_us"]["p99"] <= TARGET_P99_US
            cpu_met = r["cpu_time_us"]["p99"] <= TARGET_P99_US
            verdicts.append(f"{r['peer']} {r['robot']}/{r['stream']}: wall p99 {r['latency_us']['p99']:.0f} µs "
                            f"{'meets' if met else 'MISSES'} the {TARGET_P99_US:.0f} µs target; CPU-time p99 "
                            f"{r['cpu_time_us']['p99']:.0f} µs {'meets' if cpu_met else 'misses'} it"
                            + (f"; work-only p99 {r['work_only_us']['p99']:.0f} µs "
                               f"{'meets' if r['work_only_us']['p99'] <= TARGET_P99_US else 'misses'} it"
                               if "work_only_us" in r else ""))
    for line in verdicts + [f"skipped: {s}" for s in skipped]:
        print(line)
    sections += verdicts + [f"skipped: {s}" for s in skipped]
    write_json("tick_latency", {"machine": info, "pinned_core": core, "interruption_probe": probe,
                                "repeats": repeats, "quick": args.quick,
                                "target_p99_us": TARGET_P99_US, "results": results, "skipped": skipped})
    write_markdown("tick_latency", sections, info)
    plot(raw)
    return 0


def plot(raw: dict[tuple[str, str, str], np.ndarray]) -> None:
    """One panel per robot and stream: histogram of per-tick times, one line per peer."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = sorted({(r, s) for r, _, s in raw})
    if not panels:
        return
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 3.8), squeeze=False)
    for ax, (robot, stream) in zip(axes[0], panels):
        series = {p: t * 1e6 for (r, p, s), t in raw.items() if (r, s) == (robot, stream)}
        every = np.concatenate(list(series.values()))
        bins = np.logspace(np.log10(max(every.min(), 1.0)), np.log10(every.max() * 1.01), 70)
        for peer, us in series.items():
            ax.hist(us, bins=bins, histtype="step", label=peer, linewidth=1.3)
        ax.axvline(TARGET_P99_US, color="k", linestyle=":", linewidth=1)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(f"{robot}, {stream}")
        ax.set_xlabel("per-tick time (µs), pinned")
    axes[0][0].set_ylabel("ticks")
    axes[0][0].legend(fontsize=8)
    savefig(fig, "tick_latency")
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
