"""Reference poses along the path and a continuous IK chain to seed the NLP.

* :func:`interpolate_poses` samples the Cartesian path (positions linearly, rotations by
  slerp via ``exp(s·log(R_aᵀR_b))``) at arbitrary times or path parameters.
* :func:`ik_chain` solves IK pose after pose, each seeded with the previous solution
  (damped least squares inside the safe joint limits), so consecutive solutions stay on
  one branch: a path the arm cannot follow is reported with the first failing sample.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numba
import numpy as np

from qpik.geometry import pose_error, so3_exp_kernel, so3_log_kernel
from qpik.offline.errors import PathUnreachable

if TYPE_CHECKING:
    from qpik.robot import Robot


def interpolate_poses(grid: np.ndarray, poses: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Poses (len(at)×4×4) at the values ``at`` of the increasing sample ``grid`` (N,) of
    ``poses`` (N×4×4); values outside the grid are clamped to its ends. Between samples
    ``i`` and ``i+1``, at fraction ``w``: ``p = (1−w) p_i + w p_{i+1}``,
    ``R = R_i exp(w log(R_iᵀ R_{i+1}))``; at a sample (``w = 0``) the pose is copied exactly."""
    grid = np.asarray(grid, dtype=float)
    poses = np.ascontiguousarray(poses, dtype=float)
    at = np.clip(np.asarray(at, dtype=float), grid[0], grid[-1])
    if len(grid) == 1:
        return np.repeat(poses[:1], len(at), axis=0)
    idx = np.clip(np.searchsorted(grid, at, side="right") - 1, 0, len(grid) - 2)
    span = grid[idx + 1] - grid[idx]
    w = np.where(span > 0, (at - grid[idx]) / np.where(span > 0, span, 1.0), 0.0)
    return _interpolate(poses, idx, w)


@numba.njit(cache=True)
def _interpolate(poses: np.ndarray, idx: np.ndarray, w: np.ndarray) -> np.ndarray:
    out = np.zeros((len(idx), 4, 4))
    for k in range(len(idx)):
        i, x = idx[k], w[k]
        out[k, 3, 3] = 1.0
        if x == 0.0:
            out[k, :3, :] = poses[i, :3, :]
            continue
        Ra = np.ascontiguousarray(poses[i, :3, :3])
        Rb = np.ascontiguousarray(poses[i + 1, :3, :3])
        out[k, :3, :3] = Ra @ so3_exp_kernel(x * so3_log_kernel(Ra.T @ Rb))
        out[k, :3, 3] = (1 - x) * poses[i, :3, 3] + x * poses[i + 1, :3, 3]
    return out


def arc_parameter(poses: np.ndarray, rotation_length: float = 0.1) -> np.ndarray:
    """Normalised path parameter s ∈ [0, 1] of each pose: cumulative translation (m) plus
    ``rotation_length`` (m/rad) × rotation angle (rad) between consecutive poses."""
    poses = np.asarray(poses, dtype=float)
    translation = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    rel = np.einsum("nij,nkj->nik", poses[1:, :3, :3], poses[:-1, :3, :3])  # R_b R_aᵀ
    sin = 0.5 * np.linalg.norm(np.stack([rel[:, 2, 1] - rel[:, 1, 2], rel[:, 0, 2] - rel[:, 2, 0],
                                         rel[:, 1, 0] - rel[:, 0, 1]], axis=1), axis=1)
    cos = 0.5 * (np.trace(rel, axis1=1, axis2=2) - 1.0)
    length = np.concatenate([[0.0], np.cumsum(translation + rotation_length * np.arctan2(sin, cos))])
    if length[-1] <= 0:
        raise PathUnreachable("the path has zero length: all poses are equal")
    return length / length[-1]


def ik(robot: "Robot", target: np.ndarray, seed: np.ndarray, lower: np.ndarray, upper: np.ndarray,
       tolerance: float = 1e-10, iterations: int = 100, damping: float = 1e-6) -> tuple[np.ndarray, float]:
    """Damped least-squares IK of one pose from ``seed``, clamped to [lower, upper].

    Newton step ``Δq = Jᵀ (J Jᵀ + λ I)⁻¹ e`` on ``e = pose_error(target, fk(q))`` (m, rad).
    Returns the solution and the norm of its remaining error."""
    q = np.clip(np.asarray(seed, dtype=float).copy(), lower, upper)
    err = np.inf
    for _ in range(iterations):
        e = pose_error(target, robot.fk(q))
        err = float(np.linalg.norm(e))
        if err < tolerance:
            break
        J = robot.jacobian(q)
        step = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), e)
        q = np.clip(q + step, lower, upper)
    return q, err


def ik_chain(robot: "Robot", poses: np.ndarray, q_seed: np.ndarray, lower: np.ndarray, upper: np.ndarray,
             tolerance: float, seeds: np.ndarray | None = None) -> np.ndarray:
    """IK of every pose (N×4×4), each seeded with the previous solution (the first with
    ``q_seed``), or with ``seeds[k]`` (N×7) when given, inside [lower, upper]. Raises
    :class:`PathUnreachable` naming the first sample whose pose cannot be reached within
    ``tolerance`` (m / rad)."""
    out = np.empty((len(poses), 7))
    q = np.asarray(q_seed, dtype=float)
    for k, target in enumerate(poses):
        q, err = ik(robot, target, q if seeds is None else seeds[k], lower, upper)
        if err > tolerance:
            at_limit = [i + 1 for i in range(7) if min(q[i] - lower[i], upper[i] - q[i]) < 1e-6]
            why = f"; joint(s) {at_limit} at their limit" if at_limit else ""
            raise PathUnreachable(f"path sample {k} (position {np.round(target[:3, 3], 4).tolist()} m) cannot be "
                                  f"reached continuously from the previous sample: IK error {err:.3g}{why}")
        out[k] = q
    return out


def stream_commands(robot: "Robot", times: np.ndarray, poses: np.ndarray, q_start: np.ndarray, ticks: int,
                    dt: float) -> np.ndarray:
    """The streaming controller's commands (``ticks``×7, rad) for the timed path: a
    :class:`qpik.StreamingIK` from rest at ``q_start`` is stepped at ``dt`` with the pose due
    at each tick (``interpolate_poses(times, poses, (k+1)·dt)``); row ``k`` is its command for
    time ``(k+1)·dt``. Every row meets the controller's limits; it lags the path where its
    reference shaping or a limit holds it back."""
    from qpik.stream import StreamingIK

    controller = StreamingIK(robot, q_start, dt=dt)
    targets = interpolate_poses(times, poses, dt * np.arange(1, ticks + 1))
    return np.array([controller.step(target).q for target in targets]).reshape(ticks, 7)
