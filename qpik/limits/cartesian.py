"""Cartesian velocity, acceleration and jerk of the end effector as rows on the next command.

The validator differences the end-effector pose of consecutive commands:
``v[k] = (p[k] − p[k−1])/dt`` (m/s) and ``ω[k] = log(R[k] R[k−1]ᵀ)/dt`` (rad/s), then
``a = Δv/dt``, ``jerk = Δa/dt``. With the pose p₀, R₀ at the zero-jerk prediction q₀ and its
Jacobian J = [J_p; J_ω], the next command q₀ + Δ has, to first order in Δ (|Δ| ≤ J_max dt³,
so the neglected terms are ~1e-12 m),

    v'   = (p₀ − p_k)/dt + J_p Δ/dt
    a'   = (v' − v_k)/dt
    jerk = (a' − a_k)/dt

(and the same for ω with log(R₀ R_kᵀ) and J_ω). All three are linear in the same J_p Δ, so
each axis contributes ONE row ``ℓ ≤ (J Δ)_axis ≤ u`` whose bounds intersect the velocity,
acceleration and jerk bounds. The norm limits are met through their inscribed cube
(per-axis bound = norm limit/√3), a polyhedral inner approximation.
"""

from __future__ import annotations

import numpy as np

from qpik.geometry import so3_log
from qpik.robot import Robot

SQRT3 = np.sqrt(3.0)


class CartesianHistory:
    """The end-effector signal of the commands so far, as the validator differences it."""

    def __init__(self, pose: np.ndarray):
        self.position = pose[:3, 3].copy()
        self.rotation = pose[:3, :3].copy()
        self.velocity = np.zeros(6)  # [linear (m/s), angular (rad/s)]
        self.acceleration = np.zeros(6)

    @property
    def pose(self) -> np.ndarray:
        out = np.eye(4)
        out[:3, :3], out[:3, 3] = self.rotation, self.position
        return out

    def push(self, pose: np.ndarray, dt: float) -> None:
        """Append the pose of a new command."""
        v = np.concatenate([pose[:3, 3] - self.position, so3_log(pose[:3, :3] @ self.rotation.T)]) / dt
        self.acceleration = (v - self.velocity) / dt
        self.velocity = v
        self.position = pose[:3, 3].copy()
        self.rotation = pose[:3, :3].copy()


class CartesianRows:
    """Builds the 6 rows (3 linear, 3 angular) ``lower ≤ J Δ ≤ upper`` from the safe limits."""

    def __init__(self, robot: Robot, dt: float = 1e-3):
        c = robot.safe_cartesian_limits
        self.dt = dt
        self.velocity = np.repeat([c.translation_velocity_max, c.rotation_velocity_max], 3) / SQRT3
        self.acceleration = np.repeat([c.translation_acceleration_max, c.rotation_acceleration_max], 3) / SQRT3
        self.jerk = np.repeat([c.translation_jerk_max, c.rotation_jerk_max], 3) / SQRT3

    def bounds(self, history: CartesianHistory, pose0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) on J Δ (m and rad) given the prediction's pose ``pose0``."""
        dt = self.dt
        free = np.concatenate([pose0[:3, 3] - history.position, so3_log(pose0[:3, :3] @ history.rotation.T)])
        # v' = (free + JΔ)/dt; a' = (v' − v_k)/dt; j' = (a' − a_k)/dt
        base_a = history.velocity * dt
        base_j = history.velocity * dt + history.acceleration * dt * dt
        lower = np.maximum.reduce([-self.velocity * dt - free,
                                   -self.acceleration * dt * dt + base_a - free,
                                   -self.jerk * dt**3 + base_j - free])
        upper = np.minimum.reduce([self.velocity * dt - free,
                                   self.acceleration * dt * dt + base_a - free,
                                   self.jerk * dt**3 + base_j - free])
        return lower, upper
