"""Recommended torque and torque-rate limits as rows on the next command.

τ_jd = M(q) ddq + C(q, dq) dq (gravity excluded, as the robot reports it). At the next
command ddq' = a + Δ/dt², so with M and the bias h = C dq evaluated at the prediction,

    τ' ≈ τ_free + (M/dt²) Δ,   τ_free = M a + h(q₀, v + a dt),

and both recommended conditions are one interval per joint:
``max(−τ_max, τ_k − τ̇_max dt) ≤ τ' ≤ min(τ_max, τ_k + τ̇_max dt)``. These are recommended,
not necessary: the QP enforces them softly (a slack with a large weight), so they never make
the problem infeasible, and the controller reports when they were relaxed.
"""

from __future__ import annotations

import numpy as np

from qpik.robot import Robot


class TorqueRows:
    def __init__(self, robot: Robot, dt: float = 1e-3):
        s = robot.safe_joint_limits
        self.kinematics = robot.kinematics
        self.dt = dt
        self.torque_max = s.torque_max
        self.torque_rate_max = s.torque_rate_max

    def rows(self, q0: np.ndarray, v: np.ndarray, a: np.ndarray, torque_prev: np.ndarray):
        """(matrix M/dt² (Nm per rad), lower, upper) so that lower ≤ matrix Δ ≤ upper."""
        dt = self.dt
        M = self.kinematics.mass_matrix(q0)
        free = self.kinematics.inverse_dynamics(q0, v + a * dt, a)  # M a + C(q₀, v + a dt)(v + a dt)
        lower = np.maximum(-self.torque_max, torque_prev - self.torque_rate_max * dt) - free
        upper = np.minimum(self.torque_max, torque_prev + self.torque_rate_max * dt) - free
        return M / dt**2, lower, upper
