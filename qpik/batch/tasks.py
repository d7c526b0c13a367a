"""One unit of batch work, as a worker runs it: load, check or optimise, one summary row.

A task never raises for a bad input: a malformed file, an unreachable path or any other
exception becomes a row with ``ok = None`` and the ``error`` text, so one bad file never
stops a batch. Rows are plain dicts (cheap to send back to the client):

``file``, ``key``, ``kind`` ("check" / "optimize"), ``ok`` (the robot would accept the
trajectory; optimize: :attr:`qpik.OfflineResult.ok`), ``failing`` (failed conditions,
``;``-separated), ``worst_condition`` / ``worst_ratio`` (largest value/limit among the
conditions that decide ``ok``: necessary, start, end), ``recommended_ok``, ``duration`` (s),
``n_ticks``, ``ratio_<condition>`` (each condition's worst ratio), and for optimize
``max_position_deviation`` (m), ``max_orientation_deviation`` (rad), ``solve_time`` /
``build_time`` (s), ``iterations``, ``status``, ``message``, ``output`` (the NPZ written, ""
when the validator rejected the result); then ``error``, ``task_time`` (s, on the worker)
and ``worker`` (host:pid).
"""

from __future__ import annotations

import math
import os
import socket
import time
import traceback
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from qpik.batch.items import Item
from qpik.batch.robots import RobotSpec, robot_for

if TYPE_CHECKING:
    from qpik.robot import Robot

#: IK of a path's first pose (when no q_start is given): error norm accepted (m / rad mixed, as
#: :func:`qpik.geometry.pose_error`), iterations, damping of the least-squares step
START_IK_TOLERANCE = 1e-9
START_IK_ITERATIONS = 200
START_IK_DAMPING = 1e-6


def base_row(item: Item, kind: str) -> dict[str, Any]:
    return {"file": item.label, "key": item.key, "kind": kind, "ok": None, "failing": "", "worst_condition": "",
            "worst_ratio": math.nan, "recommended_ok": None, "duration": math.nan, "n_ticks": 0,
            "max_position_deviation": math.nan, "max_orientation_deviation": math.nan, "solve_time": math.nan,
            "build_time": math.nan, "iterations": 0, "status": "", "message": "", "output": "", "error": "",
            "task_time": math.nan, "worker": f"{socket.gethostname()}:{os.getpid()}"}


def report_fields(report: Any) -> dict[str, Any]:
    """Row fields of a :class:`qpik.check.Report`."""
    from qpik.check import RECOMMENDED

    deciding = [c for c in report.conditions if c.kind != RECOMMENDED]
    worst = max(deciding, key=lambda c: c.worst_ratio)
    out: dict[str, Any] = {"ok": bool(report.ok), "recommended_ok": bool(report.recommended_ok),
                           "failing": ";".join(c.name for c in report.failed()),
                           "worst_condition": worst.name, "worst_ratio": float(worst.worst_ratio),
                           "n_ticks": int(report.n_ticks)}
    for c in report.conditions:
        out[f"ratio_{c.name}"] = float(c.worst_ratio)
    return out


def _run(item: Item, kind: str, body) -> dict[str, Any]:
    row = base_row(item, kind)
    t0 = time.perf_counter()
    try:
        row.update(body())
    except Exception as exc:  # a bad input is a row, never a crashed batch
        row["ok"] = None
        row["error"] = f"{type(exc).__name__}: {exc}"
        if not isinstance(exc, ValueError):  # qpik's input errors are ValueErrors; anything else: keep where
            row["error"] += " | " + traceback.format_exc(limit=-3).strip().replace("\n", " / ")
    row["task_time"] = time.perf_counter() - t0
    return row


# ------------------------------------------------------------------------------------ check
def check_task(spec: RobotSpec, item: Item) -> dict[str, Any]:
    """Validate one joint trajectory (a file, a :class:`qpik.io.JointTrajectory`, or a tuple
    ``(q_start, commands)`` / ``(q_start, commands, dt)``) with :func:`qpik.check.check_trajectory`."""
    return _run(item, "check", lambda: check_fields(robot_for(spec), item))


def check_fields(robot: "Robot", item: Item) -> dict[str, Any]:
    from qpik.check import check_trajectory
    from qpik.io import JointTrajectory, load_joint_trajectory

    if item.path is not None:
        traj = load_joint_trajectory(item.path)
        q_start, commands, dt = traj.q_start, traj.commands, traj.dt
    elif isinstance(item.data, JointTrajectory):
        q_start, commands, dt = item.data.q_start, item.data.commands, item.data.dt
    elif isinstance(item.data, (tuple, list)) and len(item.data) in (2, 3):
        q_start, commands = item.data[0], item.data[1]
        dt = float(item.data[2]) if len(item.data) == 3 else 1e-3
    else:
        raise ValueError("an in-memory check item is a JointTrajectory or (q_start, commands[, dt])")
    report = check_trajectory(robot, commands, q_start, dt=dt)
    fields = report_fields(report)
    fields["duration"] = len(np.asarray(commands)) * dt
    return fields


# ------------------------------------------------------------------------------------ optimize
def optimize_task(spec: RobotSpec, item: Item, out_dir: str | None, options: dict[str, Any]) -> dict[str, Any]:
    """Optimise one Cartesian path (a CSV file, or a tuple ``(times, poses)`` /
    ``(times, poses, q_start)``) with :func:`qpik.optimize_path`; ``options`` are its keyword
    arguments. With ``out_dir``, a validator-accepted result is written to
    ``out_dir/trajectories/<key>.npz`` (joint trajectory format, first row q_start)."""
    return _run(item, "optimize", lambda: optimize_fields(robot_for(spec), item, out_dir, options))


def optimize_fields(robot: "Robot", item: Item, out_dir: str | None, options: dict[str, Any]) -> dict[str, Any]:
    from qpik.io import load_cartesian_path
    from qpik.offline import optimize_path

    q_start = None
    if item.path is not None:
        times, poses = load_cartesian_path(item.path)
    elif isinstance(item.data, (tuple, list)) and len(item.data) in (2, 3):
        times, poses = np.asarray(item.data[0], dtype=float), np.asarray(item.data[1], dtype=float)
        if len(item.data) == 3:
            q_start = np.asarray(item.data[2], dtype=float)
    else:
        raise ValueError("an in-memory optimize item is (times, poses) or (times, poses, q_start)")
    if q_start is None:
        q_start = start_configuration(robot, poses[0])
    options = dict(options)
    mode = options.pop("mode", "fixed")
    result = optimize_path(robot, poses, q_start, times=None if mode == "time_optimal" else times, mode=mode,
                           verbose=False, **options)
    fields: dict[str, Any] = {"duration": float(result.duration), "status": str(result.status),
                              "message": str(result.message), "iterations": int(result.iterations),
                              "solve_time": float(result.solve_time), "build_time": float(result.build_time),
                              "max_position_deviation": _max(result.position_deviation),
                              "max_orientation_deviation": _max(result.orientation_deviation)}
    if result.report is not None:
        fields.update(report_fields(result.report))
    fields["ok"] = bool(result.ok)  # solver success, validator accepted, deviation within tolerance
    if out_dir is not None and result.report is not None and result.report.ok:
        fields["output"] = write_trajectory(Path(out_dir) / "trajectories" / (item.key.rsplit(".", 1)[0] + ".npz"),
                                            q_start, result.q)
    return fields


def _max(x: np.ndarray) -> float:
    return float(np.max(x)) if len(x) else math.nan


def start_configuration(robot: "Robot", pose: np.ndarray) -> np.ndarray:
    """The start joints for a path: damped least-squares IK of its first pose from the home
    configuration, inside the safe position limits (what ``qpik optimize`` does without
    ``--q-start``). Newton steps Δq = Jᵀ (J Jᵀ + λ I)⁻¹ e on e = pose_error(target, fk(q)).
    Raises ``ValueError`` when the pose is not reached within :data:`START_IK_TOLERANCE`."""
    from qpik.geometry import pose_error, validate_pose
    from qpik.paths import home_configuration

    validate_pose(pose)
    lower, upper = robot.safe_joint_limits.position_min, robot.safe_joint_limits.position_max
    q = np.clip(home_configuration(robot), lower, upper)
    err = math.inf
    for _ in range(START_IK_ITERATIONS):
        e = pose_error(pose, robot.fk(q))
        err = float(np.linalg.norm(e))
        if err < START_IK_TOLERANCE:
            return q
        J = robot.jacobian(q)
        q = np.clip(q + J.T @ np.linalg.solve(J @ J.T + START_IK_DAMPING * np.eye(6), e), lower, upper)
    raise ValueError(f"the first pose (position {np.round(pose[:3, 3], 4).tolist()} m) is not reachable from the "
                     f"home configuration: IK error {err:.3g}")


def write_trajectory(path: Path, q_start: np.ndarray, commands: np.ndarray) -> str:
    """Write atomically (a retried task or a reader never sees half a file). Returns the path."""
    from qpik.io import save_joint_trajectory

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.tmp-{os.getpid()}.npz")
    save_joint_trajectory(tmp, q_start, commands)
    os.replace(tmp, path)
    return str(path)
