"""The Cartesian reference: a jerk-limited pose that chases the caller's raw target.

The streaming QP tracks this reference exactly, so what the caller sends only ever reaches
the joints through a smooth, bounded signal. Each of the six axes (x, y, z of the position
and of the rotation vector, base frame) is a triple integrator with

    |v| ≤ velocity, |a| ≤ acceleration, |jerk| ≤ jerk      (per axis: m or rad, per s^n).

*Locked*: when landing exactly on the target at the next tick needs a jerk, acceleration and
velocity inside those bounds, the reference does so (deadbeat: a smooth target is followed
with zero lag). *Approaching* otherwise (a jump, an unreachable pose, noise): a cascade aims
the relative approach speed at ``min(velocity, √(2 b |e|), k_p |e|)`` (b = half the
acceleration bound), the acceleration at the velocity error (anticipating the jerk ramp) and
the jerk at the acceleration error, each clipped to its bound.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qpik.geometry import so3_exp, so3_log
from qpik.robot import Robot

SQRT3 = np.sqrt(3.0)


@dataclass(frozen=True)
class ReferenceLimits:
    """Per-axis bounds of the reference: [translation ×3 (m/s^n), rotation ×3 (rad/s^n)]."""

    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    position_gain: float = 20.0  # 1/s, linear zone of the approach law
    velocity_gain: float = 60.0  # 1/s, acceleration per velocity error

    @classmethod
    def for_robot(cls, robot: Robot, velocity_fraction: float = 0.5, acceleration_fraction: float = 0.5,
                  jerk_fraction: float = 0.05) -> "ReferenceLimits":
        """Fractions of the robot's safe Cartesian limits, split per axis (norm ≤ √3 · axis bound)."""
        c = robot.safe_cartesian_limits

        def axes(trans: float, rot: float, fraction: float) -> np.ndarray:
            return np.repeat([trans * fraction / SQRT3, rot * fraction / SQRT3], 3)

        return cls(axes(c.translation_velocity_max, c.rotation_velocity_max, velocity_fraction),
                   axes(c.translation_acceleration_max, c.rotation_acceleration_max, acceleration_fraction),
                   axes(c.translation_jerk_max, c.rotation_jerk_max, jerk_fraction))


class CartesianReference:
    """Jerk-limited reference pose; ``update(target)`` advances it by one tick of ``dt``."""

    def __init__(self, pose: np.ndarray, limits: ReferenceLimits, dt: float = 1e-3):
        self.limits, self.dt = limits, dt
        self.position = pose[:3, 3].copy()
        self.rotation = pose[:3, :3].copy()
        self.velocity = np.zeros(6)
        self.acceleration = np.zeros(6)
        self._last_target: np.ndarray | None = None
        self.locked = True

    @property
    def pose(self) -> np.ndarray:
        out = np.eye(4)
        out[:3, :3], out[:3, 3] = self.rotation, self.position
        return out

    def reset(self, pose: np.ndarray) -> None:
        """Restart at rest at ``pose``."""
        self.__init__(pose, self.limits, self.dt)

    def error_to(self, target: np.ndarray) -> np.ndarray:
        return np.concatenate([target[:3, 3] - self.position, so3_log(target[:3, :3] @ self.rotation.T)])

    def update(self, target: np.ndarray) -> np.ndarray:
        """Advance one tick towards ``target`` (4×4, already validated); returns the new pose."""
        lim, dt = self.limits, self.dt
        e = self.error_to(target)
        target_velocity = np.zeros(6)
        if self._last_target is not None:
            step = np.concatenate([target[:3, 3] - self._last_target[:3, 3],
                                   so3_log(target[:3, :3] @ self._last_target[:3, :3].T)]) / dt
            if np.all(np.abs(step) <= lim.velocity):
                target_velocity = step
        self._last_target = target

        v, a = self.velocity, self.acceleration
        jerk = (e - v * dt - a * dt * dt) / dt**3  # lands exactly on the target next tick
        a_next = a + jerk * dt
        self.locked = bool(np.all(np.abs(jerk) <= lim.jerk) and np.all(np.abs(a_next) <= lim.acceleration)
                           and np.all(np.abs(a_next * dt + v) <= lim.velocity))
        if not self.locked:
            braking = 0.5 * lim.acceleration
            speed = np.minimum.reduce([lim.velocity, np.sqrt(2.0 * braking * np.abs(e)), lim.position_gain * np.abs(e)])
            v_des = np.clip(target_velocity + np.sign(e) * speed, -lim.velocity, lim.velocity)
            v_coast = v + a * np.abs(a) / (2.0 * lim.jerk)  # velocity once a is ramped to 0
            a_des = np.clip(lim.velocity_gain * (v_des - v_coast), -lim.acceleration, lim.acceleration)
            jerk = np.clip((a_des - a) / dt, -lim.jerk, lim.jerk)
            a_next = np.clip(a + jerk * dt, -lim.acceleration, lim.acceleration)
        v_next = v + a_next * dt
        self.acceleration, self.velocity = a_next, v_next
        if self.locked:
            self.position = target[:3, 3].copy()
            self.rotation = target[:3, :3].copy()
        else:
            self.position = self.position + v_next[:3] * dt
            self.rotation = so3_exp(v_next[3:] * dt) @ self.rotation
        return self.pose
