"""Streaming IK side by side: qpik's StreamingIK against mink, pink, Drake's differential IK
and the frankik analytic IK, on the same target streams (``benchmarks/streams.py``), for the
Panda and the FR3.

For every peer, robot and stream the benchmark reports:

* per-tick latency p50 / p99 / p99.9 / max (µs): the process pinned to one core
  (``os.sched_setaffinity``), then unpinned; ``--repeats`` runs of each, all ticks pooled;
  plus the thread CPU time per tick (pinned runs), which excludes preemption by other
  processes: on a loaded machine the wall-time tail is theirs, the CPU-time tail the peer's;
* Cartesian tracking error at each tick, fk(command[k]) against target[k]: position (mm)
  and orientation (deg), median and max;
* the validator's verdict (``qpik.check.check_trajectory``, spec limits) on the resulting
  1 kHz command stream: violating ticks and worst ratio value/limit per condition. The
  ``end`` condition (at rest after the last command) is left out of the verdict: the
  streams are cut where they end, mid-motion for some.

Peers whose packages are absent are skipped with a note. Writes ``bench-output/peers.json``,
``bench-output/peers.md`` and the latency histograms ``bench-output/peers_latency.png``.

    python benchmarks/peers.py [--quick] [--repeats N] [--robots fr3 panda]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import (  # noqa: E402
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
from benchmarks.peer_solvers import Peer, all_peers  # noqa: E402
from benchmarks.streams import Stream, make_streams  # noqa: E402
from qpik.check import check_trajectory  # noqa: E402
from qpik.robot import Robot  # noqa: E402

#: table column -> validator conditions it summarises (violating ticks summed, worst ratio max)
CONDITION_GROUPS: dict[str, tuple[str, ...]] = {
    "position": ("joint_position",),
    "velocity": ("joint_velocity",),
    "accel.": ("joint_acceleration",),
    "jerk": ("joint_jerk",),
    "Cart. vel.": ("cartesian_translation_velocity", "cartesian_rotation_velocity"),
    "Cart. acc.": ("cartesian_translation_acceleration", "cartesian_rotation_acceleration"),
    "Cart. jerk": ("cartesian_translation_jerk", "cartesian_rotation_jerk"),
    "elbow": ("elbow_velocity", "elbow_acceleration", "elbow_jerk"),
    "flip": ("elbow_flip",),
    "start": ("start",),
    "torque*": ("torque",),
    "torque rate*": ("torque_rate",),
}
VERDICT_KINDS = ("necessary", "start")
DT = 1e-3  # s
SETTLE_JUMP_M = 0.01  # a target move larger than this in one tick is a jump
SETTLE_TOLERANCE_MM = 1.0
WARM_UP_TICKS = 300


def run_stream(peer: Peer, stream: Stream) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Feed the stream tick by tick: (commands (N, 7) rad, per-tick wall times (N,) s,
    per-tick CPU times of this thread (N,) s). Wall time includes any preemption by other
    processes on the core; thread CPU time does not, so its tail is the code's own."""
    peer.reset(stream.q_start)
    n = len(stream.poses)
    commands = np.empty((n, 7))
    wall = np.empty(n)
    cpu = np.empty(n)
    clock, cpu_clock = time.perf_counter_ns, time.thread_time_ns
    for k in range(n):
        c0 = cpu_clock()
        t0 = clock()
        q = peer.step(stream.poses[k])
        wall[k] = (clock() - t0) * 1e-9
        cpu[k] = (cpu_clock() - c0) * 1e-9
        commands[k] = q
    return commands, wall, cpu


def warm_up(peer: Peer, stream: Stream) -> None:
    """One untimed run of the first WARM_UP_TICKS ticks, so one-off first-use costs (lazy
    imports, JIT compilation, solver set-up) are not reported as per-tick latency."""
    run_stream(peer, replace(stream, poses=stream.poses[:WARM_UP_TICKS]))


def tracking_error(robot: Robot, commands: np.ndarray, poses: np.ndarray) -> dict[str, float | None]:
    """fk(command[k]) against target[k]: position (mm) and orientation (deg), median and max;
    and ``settle_1mm_s``: from the last jump of the target (a tick where it moves > 1 cm, as
    in the step stream) until the position error stays ≤ 1 mm (s; None if no jump or if it
    never settles)."""
    pos, rot = robot.kinematics.fk_many(commands, robot.ee_frame)
    dp = np.linalg.norm(pos - poses[:, :3, 3], axis=1) * 1e3
    R = np.einsum("nij,nkj->nik", poses[:, :3, :3], rot)
    angle = np.degrees(np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)))
    jumps = np.flatnonzero(np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1) > SETTLE_JUMP_M) + 1
    settle = None
    if jumps.size:
        outside = np.flatnonzero(dp[jumps[-1]:] > SETTLE_TOLERANCE_MM)
        if outside.size == 0 or outside[-1] < len(dp) - jumps[-1] - 1:
            settle = float((0 if outside.size == 0 else outside[-1] + 1) * DT)
    return {"position_median_mm": float(np.median(dp)), "position_max_mm": float(dp.max()),
            "orientation_median_deg": float(np.median(angle)), "orientation_max_deg": float(angle.max()),
            "settle_1mm_s": settle}


def verdict(robot: Robot, commands: np.ndarray, q_start: np.ndarray) -> dict[str, Any]:
    """Validator result: accepted (necessary + start conditions), and per condition
    (violating ticks, worst ratio)."""
    if not np.all(np.isfinite(commands)):
        return {"accepted": False, "non_finite": True, "conditions": {}}
    report = check_trajectory(robot, commands, q_start)
    conditions = {c.name: {"kind": c.kind, "passed": c.passed, "violations": c.violations,
                           "worst_ratio": c.worst_ratio, "first_tick": c.first_tick} for c in report.conditions}
    accepted = all(c["passed"] for c in conditions.values() if c["kind"] in VERDICT_KINDS)
    return {"accepted": accepted, "non_finite": False, "conditions": conditions}


def measure(robot: Robot, peer: Peer, stream: Stream, repeats: int, core: int) -> tuple[dict[str, Any], np.ndarray]:
    """Pinned and unpinned runs of one peer on one stream, tracking error and verdict;
    also the pooled pinned per-tick times (s) for the histograms."""
    warm_up(peer, stream)
    runs: dict[str, list[np.ndarray]] = {"pinned": [], "unpinned": [], "cpu": []}
    reference = None
    deterministic = True
    for mode, where in (("pinned", core), ("unpinned", None)):
        with pinned(where):
            for _ in range(repeats):
                commands, wall, cpu = run_stream(peer, stream)
                runs[mode].append(wall)
                if mode == "pinned":
                    runs["cpu"].append(cpu)
                if reference is None:
                    reference, extra = commands, peer.extra()
                elif not np.array_equal(commands, reference):
                    deterministic = False
    assert reference is not None
    result = {
        "robot": robot.name, "peer": peer.name, "stream": stream.name, "ticks": len(stream.poses),
        "latency_pinned_us": latency_stats(np.concatenate(runs["pinned"])),
        "latency_unpinned_us": latency_stats(np.concatenate(runs["unpinned"])),
        "cpu_time_pinned_us": latency_stats(np.concatenate(runs["cpu"])),
        "p99_per_repeat_pinned_us": [latency_stats(t)["p99"] for t in runs["pinned"]],
        "tracking": tracking_error(robot, reference, stream.poses),
        "verdict": verdict(robot, reference, stream.q_start),
        "deterministic": deterministic, "extra": extra,
    }
    return result, np.concatenate(runs["pinned"])


def condition_cell(conditions: dict[str, Any], names: tuple[str, ...]) -> str:
    """'0' when every named condition passes, else 'ticks ×worst'."""
    present = [conditions[n] for n in names if n in conditions]
    if not present:
        return "–"
    violations = sum(c["violations"] for c in present)
    worst = max(c["worst_ratio"] for c in present)
    if violations == 0:
        return "0"
    return f"{violations} ×{worst:.3g}"


def _settle_cell(r: dict[str, Any]) -> str | float:
    if r["stream"] != "step":
        return "–"
    settle = r["tracking"]["settle_1mm_s"]
    return "never" if settle is None else settle


def tables(results: list[dict[str, Any]], info: dict[str, Any], skipped: list[str]) -> list[str]:
    caption = machine_line(info)
    sections = []
    for robot in sorted({r["robot"] for r in results}):
        rows = [r for r in results if r["robot"] == robot]
        lat = [[r["peer"], r["stream"], r["latency_pinned_us"]["p50"], r["latency_pinned_us"]["p99"],
                r["latency_pinned_us"]["p99_9"], r["latency_pinned_us"]["max"], r["latency_unpinned_us"]["p50"],
                r["latency_unpinned_us"]["p99"], r["latency_unpinned_us"]["p99_9"], r["latency_unpinned_us"]["max"],
                r["cpu_time_pinned_us"]["p50"], r["cpu_time_pinned_us"]["p99"]] for r in rows]
        sections.append(print_tables(
            f"{robot}: per-tick latency (µs), wall time pinned to one core | unpinned | thread CPU time (pinned)",
            ["peer", "stream", "p50", "p99", "p99.9", "max", "p50 (u)", "p99 (u)", "p99.9 (u)", "max (u)",
             "CPU p50", "CPU p99"], lat, caption))
        trk = [[r["peer"], r["stream"], r["tracking"]["position_median_mm"], r["tracking"]["position_max_mm"],
                r["tracking"]["orientation_median_deg"], r["tracking"]["orientation_max_deg"],
                _settle_cell(r), "accepted" if r["verdict"]["accepted"] else "REJECTED"] for r in rows]
        sections.append(print_tables(
            f"{robot}: tracking error fk(command[k]) vs target[k], and the validator's verdict",
            ["peer", "stream", "pos. median (mm)", "pos. max (mm)", "rot. median (°)", "rot. max (°)",
             "settle ≤1 mm after step (s)", "verdict"], trk, caption))
        viol = [[r["peer"], r["stream"], *(condition_cell(r["verdict"]["conditions"], names)
                                         for names in CONDITION_GROUPS.values())] for r in rows]
        sections.append(print_tables(
            f"{robot}: violating ticks ×worst ratio (value/limit) per condition; * = recommended only",
            ["peer", "stream", *CONDITION_GROUPS], viol, caption))
    if skipped:
        note = "Skipped: " + "; ".join(skipped)
        print("\n" + note)
        sections.append(note)
    return sections


def plot(raw: dict[tuple[str, str], list[np.ndarray]]) -> None:
    """Histogram of pinned per-tick times, one panel per robot, one line per peer."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    robots = sorted({r for r, _ in raw})
    fig, axes = plt.subplots(1, len(robots), figsize=(6.5 * len(robots), 4.2), squeeze=False)
    for ax, robot in zip(axes[0], robots):
        pooled = {peer: np.concatenate(ts) * 1e6 for (r, peer), ts in raw.items() if r == robot}
        all_us = np.concatenate(list(pooled.values()))
        bins = np.logspace(np.log10(max(all_us.min(), 1.0)), np.log10(all_us.max() * 1.01), 80)
        for peer, us in pooled.items():
            ax.hist(us, bins=bins, histtype="step", label=peer, linewidth=1.3)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("per-tick time (µs), pinned, all streams")
        ax.set_ylabel("ticks")
        ax.set_title(robot)
        ax.legend(fontsize=8)
    savefig(fig, "peers_latency")
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="short streams, one repeat")
    parser.add_argument("--repeats", type=int, default=1, help="runs per peer, stream and pinning (default 1)")
    parser.add_argument("--robots", nargs="+", default=["fr3", "panda"])
    args = parser.parse_args(argv)
    repeats = 1 if args.quick else max(1, args.repeats)
    warnings.filterwarnings("ignore", module="qpsolvers")  # OSQP's dense-to-sparse conversion notes

    info = print_machine(machine_info())
    core = pin_core()
    print(f"pinned runs on core {core}; {repeats} repeat(s) per peer, stream and pinning")
    results: list[dict[str, Any]] = []
    skipped: list[str] = []
    notes: dict[str, str] = {}
    raw: dict[tuple[str, str], list[np.ndarray]] = {}
    for robot_name in args.robots:
        robot = Robot.load(robot_name)
        streams = make_streams(robot, quick=args.quick)
        for cls, kwargs in all_peers():
            label = f"{cls.__name__}({', '.join(f'{k}={v}' for k, v in kwargs.items())})"
            missing = cls.missing()
            if missing:
                skipped.append(f"{label}: package(s) {', '.join(missing)} not installed")
                print(f"skip {label}: {', '.join(missing)} not installed")
                continue
            try:
                peer = cls(robot, **kwargs)
            except Exception as exc:  # a peer that cannot be built is reported, not fatal
                skipped.append(f"{label} on {robot_name}: {type(exc).__name__}: {exc}")
                print(f"skip {label} on {robot_name}: {exc}")
                continue
            if notes.get(peer.name, peer.model_note) != peer.model_note:  # differs by robot: name both
                notes[peer.name] = f"{notes[peer.name]}; on {robot_name}: {peer.model_note}"
            else:
                notes[peer.name] = peer.model_note
            for stream in streams:
                t0 = time.perf_counter()
                try:
                    res, pinned_times = measure(robot, peer, stream, repeats, core)
                except Exception as exc:  # a peer that crashes mid-stream is reported, not fatal
                    skipped.append(f"{peer.name} on {robot_name}/{stream.name}: {type(exc).__name__}: {exc}")
                    print(f"FAILED {peer.name} on {robot_name}/{stream.name}: {exc}")
                    continue
                results.append(res)
                raw.setdefault((robot_name, peer.name), []).append(pinned_times)
                print(f"{robot_name:5s} {peer.name:20s} {stream.name:12s} p99 {res['latency_pinned_us']['p99']:8.1f} µs  "
                      f"pos max {res['tracking']['position_max_mm']:8.3f} mm  "
                      f"{'accepted' if res['verdict']['accepted'] else 'REJECTED'}  ({time.perf_counter() - t0:.1f} s)")
    print("\nmodels: " + "; ".join(f"{k}: {v}" for k, v in notes.items()))
    sections = tables(results, info, skipped)
    sections.append("Models: " + "; ".join(f"{k}: {v}" for k, v in notes.items()))
    write_json("peers", {"machine": info, "repeats": repeats, "quick": args.quick, "pinned_core": core,
                         "models": notes, "skipped": skipped, "results": results})
    write_markdown("peers", sections, info)
    if raw:
        plot(raw)
    return 0


if __name__ == "__main__":
    sys.exit(main())
