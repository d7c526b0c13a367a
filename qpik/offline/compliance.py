"""Every tick of a finished 1 kHz command stream against qpik's *safe* limits.

The validator (:func:`qpik.check.check_trajectory`) judges against the spec; this check
judges against the margined limits the optimiser enforces, so the optimiser can tighten
its knot constraints where the reconstruction between knots touched them. Signals are
the robot's backward differences of the commands (see
:func:`qpik.offline.integration.differences`); Cartesian ones are finite differences of
FK (position, m) and of ``log(R_k R_{k−1}ᵀ)`` (rad).
"""

from __future__ import annotations

import math

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numba
import numpy as np

from qpik.geometry import so3_log_kernel
from qpik.offline.integration import differences

if TYPE_CHECKING:
    from qpik.robot import Robot


#: relative excess ignored as floating-point rounding of the differenced signals
ROUNDING = 1e-9


@dataclass(frozen=True)
class Excess:
    """One condition exceeded at one tick: ``value`` beyond ``limit`` (same unit)."""

    tick: int
    condition: str
    joint: int | None  # 1-based joint number, None for Cartesian conditions
    value: float
    limit: float

    @property
    def ratio(self) -> float:
        """``value / limit``; infinite when the limit is zero (an FR3 velocity bound at the end
        of a joint's range, a start within 5 mrad of it: any motion that way exceeds it —
        measured, the fuzzer's seed 9080 at 2.8e-11 rad/s beyond 0, which raised
        ZeroDivisionError in fixed mode's tightening)."""
        return self.value / self.limit if self.limit > 0 else math.inf

    def __str__(self) -> str:
        where = f" joint {self.joint}" if self.joint else ""
        return f"{self.condition}{where} at tick {self.tick}: {self.value:.6g} beyond {self.limit:.6g}"


def joint_limit_table(robot: "Robot") -> dict[str, np.ndarray]:
    """Safe per-joint acceleration/jerk/velocity caps, joint 3 also within the safe elbow limits."""
    sl, cl = robot.safe_joint_limits, robot.safe_cartesian_limits
    acc, jerk, vel = sl.acceleration_max.copy(), sl.jerk_max.copy(), sl.velocity_max.copy()
    acc[2] = min(acc[2], cl.elbow_acceleration_max)
    jerk[2] = min(jerk[2], cl.elbow_jerk_max)
    vel[2] = min(vel[2], cl.elbow_velocity_max)
    return {"acceleration": acc, "jerk": jerk, "velocity": vel}


def position_range(robot: "Robot", q_start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The joint position range (rad) the optimiser keeps: the safe position limits, widened
    per joint and side to include ``q_start`` — an arm that starts between a safe and a spec
    limit (the validator's, necessary) is there already, and a path from it must not be refused
    for that at its first sample; it is never allowed further out than where it started."""
    sl = robot.safe_joint_limits
    return np.minimum(sl.position_min, q_start), np.maximum(sl.position_max, q_start)


@numba.njit(cache=True)
def rotation_logs(R_from: np.ndarray, R_to: np.ndarray) -> np.ndarray:
    """Rotation vectors ``log(R_to[k] R_from[k]ᵀ)`` (N×3, rad, base frame) of two N×3×3 stacks."""
    out = np.empty((len(R_from), 3))
    for k in range(len(R_from)):
        out[k] = so3_log_kernel(np.ascontiguousarray(R_to[k]) @ np.ascontiguousarray(R_from[k]).T)
    return out


def cartesian_signals(robot: "Robot", q_start: np.ndarray, q: np.ndarray, dt: float,
                      fk: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """Norms (N,) of the end effector's translation/rotation velocity, acceleration and jerk.
    ``fk``: positions ((N+1)×3) and rotations ((N+1)×3×3) of ``[q_start, q]`` if already known."""
    if fk is None:
        fk = robot.kinematics.fk_many(np.vstack([np.asarray(q_start, dtype=float)[None], q]), robot.ee_frame)
    pos = np.vstack([np.repeat(fk[0][:1], 2, axis=0), fk[0]])  # at rest at q_start before the first command
    rot = np.concatenate([np.repeat(fk[1][:1], 2, axis=0), fk[1]])
    v = np.diff(pos, axis=0) / dt
    w = rotation_logs(rot[:-1], rot[1:]) / dt
    out = {}
    for name, sig in (("translation", v), ("rotation", w)):
        acc = np.diff(sig, axis=0) / dt
        jerk = np.diff(acc, axis=0) / dt
        out[f"{name} velocity"] = np.linalg.norm(sig[2:], axis=1)
        out[f"{name} acceleration"] = np.linalg.norm(acc[1:], axis=1)
        out[f"{name} jerk"] = np.linalg.norm(jerk, axis=1)
    return out


def check_safe(robot: "Robot", q_start: np.ndarray, q: np.ndarray, dt: float, elbow_below: bool,
               fk: tuple[np.ndarray, np.ndarray] | None = None) -> list[Excess]:
    """Every tick at which the commands ``q`` (N×7) exceed a safe limit, worst first per condition
    (``fk``: see :func:`cartesian_signals`)."""
    cl = robot.safe_cartesian_limits
    caps = joint_limit_table(robot)
    dq, ddq, dddq = differences(q_start, q, dt)
    prev = np.vstack([q_start, q[:-1]])
    found: list[Excess] = []

    def add(condition: str, value: np.ndarray, limit: np.ndarray, joint_wise: bool = True) -> None:
        over = value - limit - ROUNDING * np.abs(limit)
        for idx in np.argwhere(over > 0):
            k = int(idx[0])
            j = int(idx[1]) + 1 if joint_wise else None
            lim = limit[tuple(idx)] if np.ndim(limit) else limit
            found.append(Excess(k, condition, j, float(value[tuple(idx)]), float(lim)))

    lowest, highest = position_range(robot, q_start)
    add("joint position", q, np.broadcast_to(highest, q.shape))
    add("joint position", -q, np.broadcast_to(-lowest, q.shape))
    for at in (q, prev):  # FR3 bounds are checked at the previous commanded position by the robot
        lower, upper = robot.velocity_bounds(at, safe=True)
        add("joint velocity", dq, np.minimum(upper, caps["velocity"]))
        add("joint velocity", -dq, np.minimum(-lower, caps["velocity"]))
    add("joint acceleration", np.abs(ddq), np.broadcast_to(caps["acceleration"], q.shape))
    add("joint jerk", np.abs(dddq), np.broadcast_to(caps["jerk"], q.shape))
    flip = robot.q_elbow_flip
    side = q[:, 3] - flip if elbow_below else flip - q[:, 3]
    for k in np.flatnonzero(side >= 0):
        found.append(Excess(int(k), "elbow side (joint 4 crosses q_elbow_flip)", 4, float(q[k, 3]), flip))
    cart = cartesian_signals(robot, q_start, q, dt, fk)
    limits = {"translation velocity": cl.translation_velocity_max, "rotation velocity": cl.rotation_velocity_max,
              "translation acceleration": cl.translation_acceleration_max,
              "rotation acceleration": cl.rotation_acceleration_max,
              "translation jerk": cl.translation_jerk_max, "rotation jerk": cl.rotation_jerk_max}
    for name, value in cart.items():
        for k in np.flatnonzero(value > limits[name] * (1 + ROUNDING)):
            found.append(Excess(int(k), f"Cartesian {name}", None, float(value[k]), limits[name]))
    return found
