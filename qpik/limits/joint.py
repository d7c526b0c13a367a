"""Joint position, velocity, acceleration and jerk limits as intervals on the next command.

The robot differences the commanded signal at dt: with the last command's state
(q, v, a) and the zero-jerk prediction q₀ = q + v dt + a dt², the next command is
q' = q₀ + Δ and

    a' = a + Δ/dt²,   v' = v + a dt + Δ/dt,   jerk = Δ/dt³.

Every per-joint limit is therefore an interval on Δ (rad):

* jerk          |Δ| ≤ J dt³
* acceleration  (−A − a) dt² ≤ Δ ≤ (A − a) dt²
* velocity      (lo − v − a dt) dt ≤ Δ ≤ (hi − v − a dt) dt, with lo/hi the velocity bounds
                at the previous position q and at every position q' can reach this tick
                (the bounds are monotone in q, so the reachable interval's end is enough)
* position      q_min ≤ q₀ + Δ ≤ q_max

plus the stopping envelope (:mod:`qpik.limits.braking`) on the resulting state. Joint 3 also
carries the Cartesian table's elbow limits, and joint 4's position range is cut at
``q_elbow_flip`` (minus a margin) on the side where the motion started.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qpik.limits.braking import BrakeSide, brake_jerk, brakeable
from qpik.robot import Robot

ELBOW_JOINT = 2  # joint 3 is the elbow signal of libfranka's Cartesian interface
FLIP_JOINT = 3  # joint 4 passes q_elbow_flip at full extension


@dataclass
class JointState:
    """Commanded state as the robot differences it: q (rad), v (rad/s), a (rad/s²)."""

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray

    def advanced(self, delta: np.ndarray, dt: float) -> "JointState":
        """State after the command q' = q + v dt + a dt² + Δ."""
        a = self.a + delta / dt**2
        v = self.v + a * dt
        return JointState(self.q + v * dt, v, a)

    def copy(self) -> "JointState":
        return JointState(self.q.copy(), self.v.copy(), self.a.copy())


class JointMotionBounds:
    """Per-joint intervals on Δ and the braking filter, from one robot's safe limits.

    ``elbow_flip_margin`` (rad): joint 4 keeps this distance from ``q_elbow_flip`` on the
    side of ``q_start``; it never gets a range tighter than the start position allows.
    ``brake_jerk_fraction`` scales the jerk the stopping envelope assumes (≤ 1): a gentler
    brake keeps the recommended torque-rate limit at the price of a wider envelope."""

    def __init__(self, robot: Robot, q_start: np.ndarray, dt: float = 1e-3, elbow_flip_margin: float = 0.05,
                 brake_jerk_fraction: float = 1.0):
        s = robot.safe_joint_limits
        c = robot.safe_cartesian_limits
        self.robot, self.dt = robot, dt
        self.acceleration = s.acceleration_max.copy()
        self.jerk = s.jerk_max.copy()
        velocity_cap = s.velocity_max.copy()
        self.acceleration[ELBOW_JOINT] = min(self.acceleration[ELBOW_JOINT], c.elbow_acceleration_max)
        self.jerk[ELBOW_JOINT] = min(self.jerk[ELBOW_JOINT], c.elbow_jerk_max)
        velocity_cap[ELBOW_JOINT] = min(velocity_cap[ELBOW_JOINT], c.elbow_velocity_max)
        self.velocity_cap = velocity_cap
        self.brake_jerk_limit = self.jerk * brake_jerk_fraction
        self.position_min = s.position_min.copy()
        self.position_max = s.position_max.copy()
        self.flip_side = 1.0 if q_start[FLIP_JOINT] > robot.q_elbow_flip else -1.0
        if self.flip_side < 0:
            self.position_max[FLIP_JOINT] = max(min(self.position_max[FLIP_JOINT], robot.q_elbow_flip - elbow_flip_margin),
                                                q_start[FLIP_JOINT])
        else:
            self.position_min[FLIP_JOINT] = min(max(self.position_min[FLIP_JOINT], robot.q_elbow_flip + elbow_flip_margin),
                                                q_start[FLIP_JOINT])
        self.upper_side, self.lower_side = self._brake_sides(robot)

    def _brake_sides(self, robot: Robot) -> tuple[BrakeSide, BrakeSide]:
        model = robot.velocity_model
        if model.kind == "position_dependent":
            shrink = robot.joint_limits.velocity_max - robot.safe_joint_limits.velocity_max
            offset, gain = model.offset + shrink, model.gain
            up_ref, low_ref = model.upper_reference, model.lower_reference
        else:
            offset = gain = up_ref = low_ref = np.zeros(7)
        upper = BrakeSide(self.position_max, self.velocity_cap, offset, gain, np.asarray(up_ref))
        lower = BrakeSide(-self.position_min, self.velocity_cap, offset, gain, -np.asarray(low_ref))
        return upper, lower

    def velocity_bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Safe velocity bounds (rad/s) at q, with joint 3's elbow cap."""
        lo, hi = self.robot.velocity_bounds(q, safe=True)
        return np.maximum(lo, -self.velocity_cap), np.minimum(hi, self.velocity_cap)

    def intervals(self, state: JointState) -> tuple[np.ndarray, np.ndarray, bool]:
        """(lower, upper, consistent): the interval on Δ (rad) satisfying every joint limit.

        If the limits contradict each other (only possible from a state this controller did
        not produce, e.g. a robot-reported state after lost packets), they are relaxed in the
        order position, velocity, acceleration — jerk is never relaxed — and ``consistent``
        is False."""
        dt = self.dt
        q, v, a = state.q, state.v, state.a
        q0 = q + v * dt + a * dt * dt
        reach = self.jerk * dt**3
        lo_prev, hi_prev = self.velocity_bounds(q)
        lo_new, _ = self.velocity_bounds(q0 - reach)
        _, hi_new = self.velocity_bounds(q0 + reach)
        free = v + a * dt
        candidates = [
            ((-self.acceleration - a) * dt * dt, (self.acceleration - a) * dt * dt),
            ((np.maximum(lo_prev, lo_new) - free) * dt, (np.minimum(hi_prev, hi_new) - free) * dt),
            (self.position_min - q0, self.position_max - q0),
        ]
        lower, upper = -reach.copy(), reach.copy()
        consistent = True
        for lo, hi in candidates:
            new_lower, new_upper = np.maximum(lower, lo), np.minimum(upper, hi)
            empty = new_lower > new_upper
            consistent &= not empty.any()
            lower = np.where(empty, lower, new_lower)
            upper = np.where(empty, upper, new_upper)
        return lower, upper, bool(consistent)

    def brakeable(self, state: JointState) -> np.ndarray:
        """Per joint: a stop within acceleration and (brake) jerk limits exists from ``state``."""
        return brakeable(state.q, state.v, state.a, self.acceleration, self.brake_jerk_limit,
                         self.upper_side, self.lower_side)

    def brake_delta(self, state: JointState) -> np.ndarray:
        """Δ (rad) of one tick of the brake from ``state`` (see :func:`brake_jerk`)."""
        return brake_jerk(state.v, state.a, self.acceleration, self.brake_jerk_limit, self.dt) * self.dt**3

    def filter(self, state: JointState, delta: np.ndarray, lower: np.ndarray, upper: np.ndarray,
               iterations: int = 3) -> tuple[np.ndarray, np.ndarray]:
        """Make a proposed Δ safe, independently of how exactly the QP solved it.

        Clips to [lower, upper], then keeps the next state brakeable: joints whose proposal
        is not are moved towards the brake's Δ (brakeable by construction) by bisection on
        the monotone predicate, keeping the last verified-brakeable point. Returns the safe Δ
        and the mask of joints the envelope restricted."""
        delta = np.clip(delta, lower, upper)
        ok = self.brakeable(state.advanced(delta, self.dt))
        if ok.all():
            return delta, ~ok
        restricted = ~ok
        safe = np.clip(self.brake_delta(state), lower, upper)
        unsafe = delta.copy()
        for _ in range(iterations):
            trial = np.where(restricted, 0.5 * (safe + unsafe), delta)
            trial_ok = self.brakeable(state.advanced(trial, self.dt))
            safe = np.where(restricted & trial_ok, trial, safe)
            unsafe = np.where(restricted & ~trial_ok, trial, unsafe)
        return np.where(restricted, safe, delta), restricted
