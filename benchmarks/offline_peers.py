"""Offline trajectory generation side by side: qpik's whole-path optimiser against TOPP-RA
(time-optimal, joint velocity + acceleration limits) and ruckig (jerk-limited, joint space,
rest-to-rest from waypoint to waypoint) on the same Cartesian paths, for the FR3 and Panda.

Paths (:func:`make_paths`; each means the C² curve through its poses,
``qpik.offline.curve.GeometricCurve``, for every method):

* ``figure_eight``: 0.2 m × 0.15 m vertical (yz) figure-eight from the home pose (8001 poses);
* ``line``: 0.5 m straight line along +y (4001 poses);
* ``arc``: a quarter circle of 0.15 m in the xy plane (1001 poses);
* ``circle_xz (issue)``: issue 12's 0.1 m vertical circle from q = [0, −0.3, 0, −2.2, 0, 2, 0.785];
* ``ellipse_yaw``: a 0.24 m × 0.12 m horizontal ellipse with a ±0.5 rad yaw, same start;
* ``waypoints_12``: 12 unevenly spaced waypoints of a figure-eight with a ±0.3 rad yaw;
* ``waypoints_40``: 40 unevenly spaced waypoints of the issue's circle;
* ``line_tilt``: a 0.3 m diagonal line (x, y, z) with a 0.4 rad roll about the line's x axis;
* ``waypoints_25``: 25 unevenly spaced waypoints of a 0.12 m half circle in the xy plane with a
  ±0.3 rad pitch and 0.05 m of lift.

TOPP-RA and ruckig work in joint space, so the curve is first turned into a joint path by
``qpik.offline.seed.ik_chain`` (the IK chain that seeds qpik, with its null-space use) at
``JOINT_PATH_SAMPLES`` values of the curve's length parameter. TOPP-RA time-parametrises the cubic
spline through them; ruckig moves rest-to-rest between waypoints spaced ≈ ``RUCKIG_SPACING``
along the path. Both are given qpik's safe limits (``robot.safe_joint_limits``; constant
velocity caps: neither can express the FR3's position-dependent bounds).

Reported per method and path: duration (s); solve time (s, median of ``--repeats``; for
TOPP-RA the parametrisation, for ruckig the sum of its ``calculate`` calls, both excluding
the shared IK chain, which is timed separately; for qpik the wall time of a whole
``optimize_path`` call with its own IK chain, median of ``--repeats`` warm calls, and the
first call separately ("first call", building the timing NLP if no earlier path did:
it is cached per grid size, shared by both robots)); the duration against TOPP-RA's
("vs TOPP-RA", %); the validator's verdict on the 1 kHz
samples (violating ticks ×worst ratio per condition); Cartesian deviation of fk(q) from the
curve (distance to a 20001-point polyline on it, mm; orientation, deg), median and max. For TOPP-RA
also the uniform slow-down factor c (trajectory q(t/c)) at which its 1 kHz samples first meet
the jerk limit, and the duration then. A plot of solve time against line length goes to
``bench-output/offline_solve_time.png``.

    python benchmarks/offline_peers.py [--quick] [--repeats N] [--robots fr3 panda] [--paths NAME …] [--no-scaling]
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import (  # noqa: E402
    machine_info,
    machine_line,
    median_and_range,
    print_machine,
    print_tables,
    savefig,
    write_json,
    write_markdown,
)
from benchmarks.peers import CONDITION_GROUPS, condition_cell, verdict  # noqa: E402
from qpik import paths  # noqa: E402
from qpik.offline.curve import GeometricCurve  # noqa: E402
from qpik.offline.seed import ik_chain, seed_bounds  # noqa: E402
from qpik.robot import Robot  # noqa: E402

DT = 1e-3  # s
JOINT_PATH_SAMPLES = 201
RUCKIG_SPACING = 0.05  # m between ruckig waypoints along the path
IK_TOLERANCE = 1e-7  # m / rad
REST_TICKS = 3  # samples of the final pose appended, so the stream ends at rest
LINE_LENGTHS = (0.1, 0.2, 0.3, 0.4, 0.5)  # m, for the solve-time plot (the last = the benchmark line)
QPIK_SCALING_LENGTHS = (0.1,)  # m, extra qpik solves for the plot (FR3; 0.5 m comes from the main run)
QPIK_TIMING_MARGIN = 0.01  # fraction below the safe limits in qpik's timing NLP (optimize_path's timing_margin)


# ---------------------------------------------------------------------------- paths
ISSUE_Q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])  # the start of issue 12's measurements


def _uneven(n: int, seed: int) -> np.ndarray:
    """n increasing fractions in [0, 1] with random gaps (ratio up to 9:1)."""
    gaps = np.random.default_rng(seed).uniform(0.2, 1.8, n - 1)
    return np.concatenate([[0.0], np.cumsum(gaps) / gaps.sum()])


def _from(T0: np.ndarray, offsets: np.ndarray, yaw: np.ndarray | None = None) -> np.ndarray:
    poses = np.repeat(T0[None], len(offsets), axis=0)
    poses[:, :3, 3] += offsets
    if yaw is not None:
        from scipy.spatial.transform import Rotation

        poses[:, :3, :3] = Rotation.from_euler("z", yaw[:, None]).as_matrix() @ T0[:3, :3]
    return poses


def make_paths(robot: Robot) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The benchmark paths: name → (q_start, poses). From the home pose unless said otherwise;
    dense ones at 1 kHz of their generator's timing, waypoint ones with few uneven samples."""
    home_q = paths.home_configuration(robot)
    home = paths.home_pose(robot)
    _, eight = paths.figure_eight(home, width=0.2, height=0.15, plane="yz")
    _, line = paths.line(home, displacement=(0.0, 0.5, 0.0))
    u = np.linspace(0.0, 1.0, 1001)
    arc = _from(home, np.column_stack([0.15 * (np.cos(0.5 * np.pi * u) - 1), 0.15 * np.sin(0.5 * np.pi * u),
                                       np.zeros_like(u)]))  # quarter circle, r = 0.15 m, xy
    T0 = robot.fk(ISSUE_Q0)
    a = 2 * np.pi * u
    circle = _from(T0, np.column_stack([0.1 * np.sin(a), 0 * a, 0.1 * (1 - np.cos(a))]))  # issue: 0.1 m, xz
    yaw = _from(T0, np.column_stack([0.12 * np.sin(a), 0.06 * (1 - np.cos(a)), 0 * a]), 0.5 * np.sin(a))
    w = _uneven(12, seed=1)  # 12 uneven waypoints of a figure-eight with a ±0.3 rad yaw
    b = 2 * np.pi * w
    wp12 = _from(home, np.column_stack([0 * b, 0.1 * np.sin(b), 0.075 * np.sin(2 * b)]), 0.3 * np.sin(b))
    w = _uneven(40, seed=2)  # 40 uneven waypoints of the issue's vertical circle
    b = 2 * np.pi * w
    wp40 = _from(T0, np.column_stack([0.1 * np.sin(b), 0 * b, 0.1 * (1 - np.cos(b))]))
    from scipy.spatial.transform import Rotation

    tilt = _from(home, np.outer(u, [0.15, -0.2, -0.15]))  # 0.29 m diagonal with a 0.4 rad roll
    tilt[:, :3, :3] = Rotation.from_euler("x", 0.4 * u[:, None]).as_matrix() @ home[:3, :3]
    w = _uneven(25, seed=3)  # 25 uneven waypoints of a lifted half circle with a ±0.3 rad pitch
    b = np.pi * w
    wp25 = _from(home, np.column_stack([0.12 * (np.cos(b) - 1), 0.12 * np.sin(b), 0.05 * w]))
    wp25[:, :3, :3] = Rotation.from_euler("y", 0.3 * np.sin(2 * b)[:, None]).as_matrix() @ home[:3, :3]
    return {"figure_eight": (home_q, eight), "line": (home_q, line), "arc": (home_q, arc),
            "circle_xz (issue)": (ISSUE_Q0, circle), "ellipse_yaw": (ISSUE_Q0, yaw),
            "waypoints_12": (home_q, wp12), "waypoints_40": (ISSUE_Q0, wp40), "line_tilt": (home_q, tilt),
            "waypoints_25": (home_q, wp25)}


def joint_path(robot: Robot, poses: np.ndarray, q_start: np.ndarray, samples: int = JOINT_PATH_SAMPLES
               ) -> tuple[np.ndarray, np.ndarray]:
    """(s, q): the length parameter s ∈ [0, 1] of the C² curve through the poses (the one qpik
    optimises along, ``qpik.offline.curve.GeometricCurve``) at ``samples`` equidistant values
    and qpik's IK chain there (``qpik.offline.seed.ik_chain``: same seed, bounds and null space)."""
    s = np.linspace(0.0, 1.0, samples)
    lower, upper = seed_bounds(robot, q_start)
    return s, ik_chain(robot, GeometricCurve(poses)(s), q_start, lower, upper, IK_TOLERANCE)


def deviation(robot: Robot, commands: np.ndarray, poses: np.ndarray) -> dict[str, float]:
    """Distance of fk(q) from the curve through the poses (as a polyline of 20001 points on
    it, mm) and rotation angle from the nearest of those poses (deg): median and max over the
    1 kHz samples."""
    from scipy.spatial import cKDTree

    poses = GeometricCurve(poses)(np.linspace(0.0, 1.0, 20001))
    pos, rot = robot.kinematics.fk_many(commands, robot.ee_frame)
    path = poses[:, :3, 3]
    _, nearest = cKDTree(path).query(pos)
    best = np.full(len(pos), np.inf)
    for a_idx in (nearest - 1, nearest):  # the segments on both sides of the nearest vertex
        a_idx = np.clip(a_idx, 0, len(path) - 2)
        a, b = path[a_idx], path[a_idx + 1]
        ab = b - a
        w = np.clip(np.einsum("ij,ij->i", pos - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-30), 0, 1)
        best = np.minimum(best, np.linalg.norm(pos - (a + w[:, None] * ab), axis=1))
    R = np.einsum("nij,nkj->nik", poses[nearest, :3, :3], rot)
    angle = np.degrees(np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)))
    mm = best * 1e3
    return {"position_median_mm": float(np.median(mm)), "position_max_mm": float(mm.max()),
            "orientation_median_deg": float(np.median(angle)), "orientation_max_deg": float(angle.max())}


def _with_rest(samples: np.ndarray) -> np.ndarray:
    return np.vstack([samples, np.repeat(samples[-1:], REST_TICKS, axis=0)])


# ---------------------------------------------------------------------------- TOPP-RA
def toppra_trajectory(robot: Robot, s: np.ndarray, q: np.ndarray):
    """Time-optimal parametrisation of the spline through (s, q) under the safe joint
    velocity and acceleration limits; returns toppra's trajectory (``.duration``, ``(t)``)."""
    import toppra as ta

    safe = robot.safe_joint_limits
    path = ta.SplineInterpolator(s, q)
    v, a = np.array(safe.velocity_max), np.array(safe.acceleration_max)
    constraints = [ta.constraint.JointVelocityConstraint(np.stack([-v, v], axis=1)),
                   ta.constraint.JointAccelerationConstraint(np.stack([-a, a], axis=1))]
    algorithm = ta.algorithm.TOPPRA(constraints, path, gridpoints=np.linspace(0, 1, 2 * len(s) + 1),
                                    parametrizer="ParametrizeConstAccel")
    trajectory = algorithm.compute_trajectory(0.0, 0.0)
    if trajectory is None:
        raise RuntimeError("TOPP-RA found no parametrisation")
    return trajectory


def sample_slowed(trajectory, slow_down: float) -> np.ndarray:
    """1 kHz samples of q(t / c) for t = dt, 2 dt, … up to c·duration, then at rest."""
    duration = float(trajectory.duration)
    n = int(np.ceil(slow_down * duration / DT))
    t = np.minimum(np.arange(1, n + 1) * DT / slow_down, duration)
    return _with_rest(np.asarray(trajectory(t)))


def jerk_slow_down(robot: Robot, trajectory, q_start: np.ndarray, tolerance: float = 0.005) -> dict[str, Any]:
    """Smallest uniform slow-down c (to ``tolerance`` relative) whose 1 kHz samples meet the
    jerk limit: doubling until it passes, then bisection. Also whether all necessary
    conditions pass at that c."""
    def jerk_ok(c: float) -> bool:
        return verdict(robot, sample_slowed(trajectory, c), q_start)["conditions"]["joint_jerk"]["passed"]

    low, high = 1.0, 1.0
    if jerk_ok(1.0):
        c = 1.0
    else:
        while not jerk_ok(high):
            low, high = high, high * 2
            if high > 1024:
                return {"factor": None, "duration": None, "accepted": False}
        while high / low - 1 > tolerance:
            mid = np.sqrt(low * high)
            low, high = (low, mid) if jerk_ok(mid) else (mid, high)
        c = high
    result = verdict(robot, sample_slowed(trajectory, c), q_start)
    return {"factor": c, "duration": c * float(trajectory.duration), "accepted": result["accepted"],
            "failed": [k for k, v in result["conditions"].items() if not v["passed"]]}


# ---------------------------------------------------------------------------- ruckig
def ruckig_waypoints(q: np.ndarray, s: np.ndarray, length: float) -> np.ndarray:
    """Joint waypoints at path parameters spaced ≈ RUCKIG_SPACING (m) along the path."""
    count = max(1, int(round(length / RUCKIG_SPACING)))
    idx = np.unique(np.searchsorted(s, np.linspace(0, 1, count + 1)).clip(0, len(s) - 1))
    return q[idx]


def ruckig_trajectory(robot: Robot, waypoints: np.ndarray) -> tuple[np.ndarray, float]:
    """Rest-to-rest jerk-limited joint motions waypoint to waypoint (durations discretised
    to 1 ms, so each segment ends on a sample); (1 kHz samples, summed calculate time s)."""
    import ruckig

    safe = robot.safe_joint_limits
    otg = ruckig.Ruckig(7, DT)
    inp = ruckig.InputParameter(7)
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = (list(map(float, safe.velocity_max)),
                                                            list(map(float, safe.acceleration_max)),
                                                            list(map(float, safe.jerk_max)))
    inp.duration_discretization = ruckig.DurationDiscretization.Discrete
    samples, solve = [], 0.0
    for a, b in zip(waypoints[:-1], waypoints[1:]):
        inp.current_position, inp.current_velocity, inp.current_acceleration = list(a), [0.0] * 7, [0.0] * 7
        inp.target_position, inp.target_velocity, inp.target_acceleration = list(b), [0.0] * 7, [0.0] * 7
        trajectory = ruckig.Trajectory(7)
        t0 = time.perf_counter()
        result = otg.calculate(inp, trajectory)
        solve += time.perf_counter() - t0
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise RuntimeError(f"ruckig failed: {result}")
        n = int(round(trajectory.duration / DT))
        samples.extend(trajectory.at_time(k * DT)[0] for k in range(1, n + 1))
    return _with_rest(np.array(samples)), solve


# ---------------------------------------------------------------------------- qpik
def qpik_offline_available() -> bool:
    try:
        from qpik.offline import optimize_path  # noqa: F401
    except ImportError:
        return False
    return True


def run_qpik(robot: Robot, poses: np.ndarray, q_start: np.ndarray) -> tuple[np.ndarray, float, Any]:
    """qpik's time-optimal whole-path optimisation: (1 kHz commands, wall time s, result).
    The wall time is the whole ``optimize_path`` call (IK chain, spline, timing NLP, 1 kHz
    sampling, checks, validator), including building the NLP when it is not cached yet;
    ``result.build_time``/``solve_time`` split it."""
    from qpik.offline import optimize_path

    t0 = time.perf_counter()
    result = optimize_path(robot, poses, q_start, mode="time_optimal", timing_margin=QPIK_TIMING_MARGIN, verbose=False)
    return np.asarray(result.q, dtype=float), time.perf_counter() - t0, result


# ---------------------------------------------------------------------------- driver
def timed(repeats: int, fn: Callable[[], Any], warm_up: bool = False) -> tuple[Any, list[float]]:
    """Run ``fn`` ``repeats`` times (after one untimed call if ``warm_up``: first calls pay
    for lazy imports and caches); (last value, wall times s)."""
    times, value = [], None
    if warm_up:
        fn()
    for _ in range(repeats):
        t0 = time.perf_counter()
        value = fn()
        times.append(time.perf_counter() - t0)
    return value, times


def evaluate(robot: Robot, name: str, commands: np.ndarray, q_start: np.ndarray, poses: np.ndarray,
             solve_times: list[float], extra: dict[str, Any], rest_ticks: int = REST_TICKS) -> dict[str, Any]:
    return {"robot": robot.name, "method": name, "duration_s": (len(commands) - rest_ticks) * DT,
            "solve_time_s": median_and_range(solve_times), "verdict": verdict(robot, commands, q_start),
            "deviation": deviation(robot, commands, poses), **extra}


def run_path(robot: Robot, path_name: str, q_start: np.ndarray, poses: np.ndarray, repeats: int,
             with_qpik: bool) -> list[dict[str, Any]]:
    """TOPP-RA and ruckig (``repeats`` timed runs each) and qpik (a first call, which builds
    its NLP if no earlier path did, then ``repeats`` warm calls) on one path."""
    (s, q), ik_times = timed(1, lambda: joint_path(robot, poses, q_start))
    length = float(GeometricCurve(poses).length)  # m, rotation counted 0.1 m/rad
    common = {"path": path_name, "path_length_m": length, "ik_chain_time_s": ik_times[0]}
    out = []

    trajectory, toppra_times = timed(repeats, lambda: toppra_trajectory(robot, s, q), warm_up=True)
    samples = sample_slowed(trajectory, 1.0)
    out.append(evaluate(robot, "TOPP-RA (vel+acc)", samples, q_start, poses, toppra_times,
                        {**common, "jerk_slow_down": jerk_slow_down(robot, trajectory, q_start)}))

    waypoints = ruckig_waypoints(q, s, length)
    runs = [ruckig_trajectory(robot, waypoints) for _ in range(repeats)]
    out.append(evaluate(robot, f"ruckig ({len(waypoints) - 1} rest-to-rest segments)", runs[-1][0], q_start, poses,
                        [r[1] for r in runs], {**common, "waypoints": len(waypoints)}))

    if with_qpik:
        from qpik.offline.time_optimal import optimize_time_optimal

        commands, first, result = run_qpik(robot, poses, q_start)
        warm = [run_qpik(robot, poses, q_start)[1] for _ in range(repeats)]
        fixed_path = optimize_time_optimal(robot, poses, q_start, margin=QPIK_TIMING_MARGIN, null_space=False,
                                           verbose=False)
        # qpik's stream already ends with three identical commands (at rest): no padding
        out.append(evaluate(robot, "qpik offline (time-optimal)", commands, q_start, poses, warm,
                            {**common, "qpik_ok": bool(result.ok), "qpik_status": result.status,
                             "qpik_message": result.message, "qpik_build_time_s": result.build_time,
                             "qpik_first_call_s": first, "qpik_solve_time_s": result.solve_time,
                             "qpik_iterations": result.iterations, "qpik_solves": result.solves,
                             "qpik_fixed_path_duration_s": fixed_path.duration if fixed_path.ok else None,
                             "qpik_null_space_used": "null-space stage: joint path optimised" in result.message},
                            rest_ticks=0))
    reference = out[0]["duration_s"]  # TOPP-RA's
    for r in out:
        r["vs_toppra_percent"] = 100.0 * (r["duration_s"] / reference - 1.0)
    return out


def solve_time_scaling(robot: Robot, lengths: tuple[float, ...], qpik_lengths: tuple[float, ...]
                       ) -> list[dict[str, Any]]:
    """Solve time (s) of each method on +y lines of the given lengths (one run each; qpik
    only at ``qpik_lengths``, its NLP being slow)."""
    home = paths.home_pose(robot)
    q_start = paths.home_configuration(robot)
    rows = []
    for length in lengths:
        _, poses = paths.line(home, displacement=(0.0, length, 0.0))
        s, q = joint_path(robot, poses, q_start)
        _, t_toppra = timed(1, lambda: toppra_trajectory(robot, s, q), warm_up=True)
        _, t_ruckig = ruckig_trajectory(robot, ruckig_waypoints(q, s, length))
        row = {"length_m": length, "TOPP-RA": t_toppra[0], "ruckig": t_ruckig, "qpik offline": float("nan")}
        if length in qpik_lengths:
            row["qpik offline"] = run_qpik(robot, poses, q_start)[1]
        rows.append(row)
    return rows


def plot_scaling(scaling: dict[str, list[dict[str, Any]]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for robot, rows in scaling.items():
        for method in [k for k in rows[0] if k != "length_m"]:
            pts = [(r["length_m"], r[method]) for r in rows if np.isfinite(r[method])]
            if pts:
                ax.plot(*zip(*pts), marker="o", label=f"{method} ({robot})")
    ax.set_yscale("log")
    ax.set_xlabel("line length (m)")
    ax.set_ylabel("solve time (s)")
    ax.legend(fontsize=8)
    savefig(fig, "offline_solve_time")
    plt.close(fig)


def _verdict_cell(r: dict[str, Any]) -> str:
    cell = "accepted" if r["verdict"]["accepted"] else "REJECTED"
    if "qpik_ok" in r and not r["qpik_ok"]:
        cell += f" (qpik: {r['qpik_status']})"
    return cell


def tables(results: list[dict[str, Any]], info: dict[str, Any]) -> list[str]:
    caption = machine_line(info)
    rows = []
    for r in results:
        slow = r.get("jerk_slow_down")
        jerk_note = "–" if not slow else (f"×{slow['factor']:.3f} → {slow['duration']:.3f} s"
                                          if slow["factor"] else "none ≤ ×1024")
        first = r.get("qpik_first_call_s")
        rows.append([r["robot"], r["path"], r["method"], r["duration_s"], f"{r['vs_toppra_percent']:+.1f} %",
                     r["solve_time_s"]["median"], "–" if first is None else first,
                     r["deviation"]["position_median_mm"], r["deviation"]["position_max_mm"],
                     r["deviation"]["orientation_max_deg"], _verdict_cell(r), jerk_note])
    sections = [print_tables("offline: duration, solve time (median), Cartesian deviation, verdict at 1 kHz",
                             ["robot", "path", "method", "duration (s)", "vs TOPP-RA", "solve (s)",
                              "first call (s)", "dev. median (mm)",
                              "dev. max (mm)", "rot. max (°)", "verdict", "TOPP-RA slowed to meet jerk"],
                             rows, caption)]
    topt = []
    by_path = {(r["robot"], r["path"]): r for r in results if r["method"] == "TOPP-RA (vel+acc)"}
    for r in results:
        if "qpik_fixed_path_duration_s" not in r:
            continue
        ref = by_path[(r["robot"], r["path"])]["duration_s"]
        fixed = r["qpik_fixed_path_duration_s"]
        topt.append([r["robot"], r["path"], ref, "–" if fixed is None else fixed,
                     "–" if fixed is None else f"{fixed / ref:.3f}", r["duration_s"], f"{r['duration_s'] / ref:.3f}",
                     "yes" if r["duration_s"] <= 0.95 * ref else "no", r["solve_time_s"]["median"],
                     r["qpik_first_call_s"], r["deviation"]["position_max_mm"], r["deviation"]["orientation_max_deg"],
                     _verdict_cell(r)])
    if topt:
        sections.append(print_tables(
            "time-optimal against TOPP-RA (vel+acc) on the IK chain: fixed-path stage and with the null-space stage",
            ["robot", "path", "TOPP-RA (s)", "qpik fixed path (s)", "ratio", "qpik null space (s)", "ratio",
             "≤ 0.95×", "warm solve (s, median)", "first call (s)", "dev. max (mm)", "rot. max (°)", "validator"],
            topt, caption))
    viol = [[r["robot"], r["path"], r["method"], *(condition_cell(r["verdict"]["conditions"], names)
                                                   for names in CONDITION_GROUPS.values())] for r in results]
    sections.append(print_tables("offline: violating ticks ×worst ratio per condition; * = recommended only",
                                 ["robot", "path", "method", *CONDITION_GROUPS], viol, caption))
    return sections


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="one repeat, FR3 only, three line lengths, qpik on the line only")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--robots", nargs="+", default=["fr3", "panda"])
    parser.add_argument("--paths", nargs="*", help="only these paths (names as in the table)")
    parser.add_argument("--no-scaling", action="store_true", help="skip the solve time against line length rows")
    args = parser.parse_args(argv)
    logging.getLogger("toppra").setLevel(logging.WARNING)
    repeats = 1 if args.quick else max(1, args.repeats)
    robots = ["fr3"] if args.quick else args.robots
    info = print_machine(machine_info())
    with_qpik = qpik_offline_available()
    skipped = [] if with_qpik else ["qpik offline: qpik.offline.optimize_path is not available"]
    for note in skipped:
        print("skip " + note)
    results: list[dict[str, Any]] = []
    scaling: dict[str, list[dict[str, Any]]] = {}
    for robot_name in robots:
        robot = Robot.load(robot_name)
        for path_name, (q_start, poses) in make_paths(robot).items():
            if args.paths and path_name not in args.paths:
                continue
            t0 = time.perf_counter()
            results.extend(run_path(robot, path_name, q_start, poses, repeats,
                                    with_qpik and (path_name == "line" or not args.quick)))
            print(f"{robot_name} {path_name}: {time.perf_counter() - t0:.1f} s", flush=True)
        if args.no_scaling:
            continue
        qpik_lengths = QPIK_SCALING_LENGTHS if with_qpik and robot_name == "fr3" and not args.quick else ()
        scaling[robot_name] = solve_time_scaling(robot, LINE_LENGTHS[::2] if args.quick else LINE_LENGTHS, qpik_lengths)
        for r in results:  # the 0.5 m line of the main run is the scaling's 0.5 m point
            if r["robot"] == robot_name and r["path"] == "line" and r["method"].startswith("qpik"):
                scaling[robot_name][-1]["qpik offline"] = r["solve_time_s"]["median"]
    sections = tables(results, info)
    if not scaling:
        sections += skipped
        write_json("offline_peers", {"machine": info, "repeats": repeats, "quick": args.quick, "skipped": skipped,
                                     "results": results})
        write_markdown("offline_peers", sections, info)
        return 0
    scale_rows = [[robot, row["length_m"], *(row[k] for k in row if k != "length_m")]
                  for robot, rows in scaling.items() for row in rows]
    methods = [k for k in next(iter(scaling.values()))[0] if k != "length_m"]
    sections.append(print_tables("offline: solve time (s) against line length", ["robot", "length (m)", *methods],
                                 scale_rows, machine_line(info)))
    sections += skipped
    write_json("offline_peers", {"machine": info, "repeats": repeats, "quick": args.quick, "skipped": skipped,
                                 "results": results, "solve_time_vs_length": scaling})
    write_markdown("offline_peers", sections, info)
    plot_scaling(scaling)
    return 0


if __name__ == "__main__":
    sys.exit(main())
