"""Rigid-body helpers: SO(3) log/exp, pose errors and target validation (pure numpy)."""

from __future__ import annotations

import math

import numba
import numpy as np

from qpik.errors import InvalidTarget

ORTHONORMAL_TOLERANCE = 1e-5  # max |RᵀR − I| entry accepted for a target rotation


@numba.njit(cache=True)
def so3_log_kernel(R: np.ndarray) -> np.ndarray:
    """Rotation vector ω (rad) with exp([ω]×) = R, for a float (3, 3) array; robust near 0 and π."""
    cos = min(1.0, max(-1.0, (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0))
    angle = math.acos(cos)
    s = np.array([(R[2, 1] - R[1, 2]) / 2.0, (R[0, 2] - R[2, 0]) / 2.0, (R[1, 0] - R[0, 1]) / 2.0])  # sin(θ)·axis
    if angle < 1e-6:
        return s
    if math.pi - angle < 1e-4:
        # near π: axis from the symmetric part, sign from the skew part
        k = 0
        best = -1.0
        for i in range(3):
            d = R[i, i] - cos
            if d > best:
                best, k = d, i
        axis = np.empty(3)
        for i in range(3):
            axis[i] = (R[i, k] + R[k, i]) / 2.0 - (cos if i == k else 0.0)
        axis /= math.sqrt(max(best, 1e-300))
        if axis[0] * s[0] + axis[1] * s[1] + axis[2] * s[2] < 0:
            axis = -axis
        return angle * axis / math.sqrt(axis[0] ** 2 + axis[1] ** 2 + axis[2] ** 2)
    return (angle / math.sin(angle)) * s


@numba.njit(cache=True)
def so3_exp_kernel(w: np.ndarray) -> np.ndarray:
    """Rotation matrix exp([w]×) (Rodrigues) of a float (3,) array."""
    x, y, z = w[0], w[1], w[2]
    angle = math.sqrt(x * x + y * y + z * z)
    if angle < 1e-9:
        return np.array([[1.0, -z, y], [z, 1.0, -x], [-y, x, 1.0]])
    s, c = math.sin(angle) / angle, (1.0 - math.cos(angle)) / (angle * angle)
    return np.array([[1.0 - c * (y * y + z * z), c * x * y - s * z, c * x * z + s * y],
                     [c * x * y + s * z, 1.0 - c * (x * x + z * z), c * y * z - s * x],
                     [c * x * z - s * y, c * y * z + s * x, 1.0 - c * (x * x + y * y)]])


@numba.njit(cache=True)
def relative_rotation_log(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """log(R_a R_bᵀ) (rad) of two 3×3 rotations of any memory layout. The product is written
    out: numba's ``@`` calls BLAS, ~300 ns for a 3×3 product against ~35 ns here."""
    C = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            C[i, j] = Ra[i, 0] * Rb[j, 0] + Ra[i, 1] * Rb[j, 1] + Ra[i, 2] * Rb[j, 2]
    return so3_log_kernel(C)


@numba.njit(cache=True)
def rotation_product(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """R_a R_b of two 3×3 matrices (written out, see :func:`relative_rotation_log`)."""
    C = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            C[i, j] = Ra[i, 0] * Rb[0, j] + Ra[i, 1] * Rb[1, j] + Ra[i, 2] * Rb[2, j]
    return C


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector ω (rad) with exp([ω]×) = R; robust near 0 and π."""
    return so3_log_kernel(np.ascontiguousarray(R, dtype=float))


def so3_log_many(R: np.ndarray) -> np.ndarray:
    """Row-wise so3_log of an (N, 3, 3) stack; returns (N, 3)."""
    return np.array([so3_log(r) for r in R]).reshape(len(R), 3)


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrix exp([w]×) (Rodrigues)."""
    return so3_exp_kernel(np.ascontiguousarray(w, dtype=float))


def skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def pose_error(T_target: np.ndarray, T_current: np.ndarray) -> np.ndarray:
    """6-vector [p_t − p_c (m); log(R_t R_cᵀ) (rad)], both in the base frame."""
    return np.concatenate([T_target[:3, 3] - T_current[:3, 3], so3_log(T_target[:3, :3] @ T_current[:3, :3].T)])


@numba.njit(cache=True)
def pose_distance(position_a, rotation_a, position_b, rotation_b):
    """(|p_a − p_b| (m), |log(R_a R_bᵀ)| (rad)) of two poses given as (3,) and (3, 3) arrays."""
    d = position_a - position_b
    w = relative_rotation_log(rotation_a, rotation_b)
    return math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2), math.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)


def pose_problem(T) -> str | None:
    """Why ``T`` is not a proper homogeneous transform, or None when it is."""
    if T is None:
        return "target is None (no pose given, and no set_target pose or stamped stream to follow)"
    try:
        T = np.asarray(T, dtype=float)
    except (TypeError, ValueError):
        return "target is not numeric"
    if T.shape != (4, 4):
        return f"target has shape {T.shape}, expected (4, 4)"
    code, err = _transform_defect(np.ascontiguousarray(T), ORTHONORMAL_TOLERANCE)
    if code == 0:
        return None
    if code == 1:
        return "target contains NaN or infinity"
    if code == 2:
        return f"last row is {T[3].tolist()}, expected [0, 0, 0, 1]"
    if code == 3:
        return f"rotation is not orthonormal (max |RᵀR − I| = {err:.2e} > {ORTHONORMAL_TOLERANCE:g})"
    return "rotation is a reflection (det R < 0)"


@numba.njit(cache=True)
def _transform_defect(T, tolerance):
    """(0, 0) for a proper transform, else (1: not finite | 2: last row | 3: not orthonormal,
    with max |RᵀR − I| | 4: reflection, ·)."""
    for i in range(4):
        for j in range(4):
            if not math.isfinite(T[i, j]):
                return 1, 0.0
    last = max(abs(T[3, 0]), abs(T[3, 1]), abs(T[3, 2]), abs(T[3, 3] - 1.0))
    if last > tolerance:
        return 2, last
    err = 0.0
    for i in range(3):
        for j in range(3):
            dot = T[0, i] * T[0, j] + T[1, i] * T[1, j] + T[2, i] * T[2, j]
            err = max(err, abs(dot - (1.0 if i == j else 0.0)))
    if err > tolerance:
        return 3, err
    det = (T[0, 0] * (T[1, 1] * T[2, 2] - T[1, 2] * T[2, 1]) - T[0, 1] * (T[1, 0] * T[2, 2] - T[1, 2] * T[2, 0])
           + T[0, 2] * (T[1, 0] * T[2, 1] - T[1, 1] * T[2, 0]))
    if det < 0:
        return 4, det
    return 0, 0.0


def validate_pose(T) -> np.ndarray:
    """Return ``T`` as a float 4×4 array, or raise :class:`qpik.InvalidTarget` saying why not."""
    problem = pose_problem(T)
    if problem is not None:
        raise InvalidTarget(problem)
    return np.asarray(T, dtype=float)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation from a unit quaternion (x, y, z, w)."""
    x, y, z, w = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w), w ≥ 0, of a rotation matrix."""
    t = np.trace(R)
    if t > 0:
        s = 2.0 * np.sqrt(t + 1.0)
        q = np.array([(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s])
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = np.empty(4)
        q[i] = 0.25 * s
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
        q[3] = (R[k, j] - R[j, k]) / s
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q
