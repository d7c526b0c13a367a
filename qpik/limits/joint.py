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

from qpik.limits.braking import BrakeSide, brake_jerk, brakeable, brakeable_upper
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
    The stopping envelope assumes a gentler brake than the limits allow:
    ``envelope_deceleration_fraction`` of the acceleration limit and ``envelope_jerk_fraction``
    of the jerk limit. The reserve between the two lets the QP brake a joint while keeping the
    Cartesian and torque-rate rows, and absorbs the discretisation of the brake."""

    def __init__(self, robot: Robot, q_start: np.ndarray, dt: float = 1e-3, elbow_flip_margin: float = 0.05,
                 envelope_deceleration_fraction: float = 0.5, envelope_jerk_fraction: float = 0.2):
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
        self._reach = self.jerk * dt**3  # the furthest one tick of jerk moves a joint (rad)
        self._positions = np.empty((3, 7))  # scratch: where the velocity bounds are evaluated
        self.envelope_deceleration = self.acceleration * envelope_deceleration_fraction
        self.envelope_jerk = self.jerk * envelope_jerk_fraction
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
        self._side_sign = np.concatenate([np.ones(7), -np.ones(7)])
        self._env_dec2 = np.tile(self.envelope_deceleration, 2)
        self._env_jerk2 = np.tile(self.envelope_jerk, 2)
        u, l = self.upper_side, self.lower_side
        self._sides2 = BrakeSide(*(np.concatenate([getattr(u, f), getattr(l, f)]) for f in BrakeSide.__dataclass_fields__))
        upper_table, lower_table = _cached_table(self)
        self._tables = np.concatenate([upper_table, lower_table])  # (2L, 7): upper side, then lower
        self._joint2 = np.tile(np.arange(7), 2)
        self._side2 = np.repeat([0, 1], 7)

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
        reach = self._reach
        # bounds at the previous position and at both ends of the reachable next positions
        self._positions[0], self._positions[1], self._positions[2] = q, q0 - reach, q0 + reach
        lo_v, hi_v = self.velocity_bounds(self._positions)
        free = v + a * dt
        lo = ((-self.acceleration - a) * dt * dt, (np.maximum(lo_v[0], lo_v[1]) - free) * dt, self.position_min - q0)
        hi = ((self.acceleration - a) * dt * dt, (np.minimum(hi_v[0], hi_v[2]) - free) * dt, self.position_max - q0)
        lower = np.maximum(np.maximum(np.maximum(-reach, lo[0]), lo[1]), lo[2])
        upper = np.minimum(np.minimum(np.minimum(reach, hi[0]), hi[1]), hi[2])
        if np.all(lower <= upper):
            return lower, upper, True
        lower, upper = -reach.copy(), reach.copy()  # relax in priority order
        for lo_k, hi_k in zip(lo, hi):
            new_lower, new_upper = np.maximum(lower, lo_k), np.minimum(upper, hi_k)
            empty = new_lower > new_upper
            lower = np.where(empty, lower, new_lower)
            upper = np.where(empty, upper, new_upper)
        return lower, upper, False

    def brakeable(self, state: JointState) -> np.ndarray:
        """Per joint: a stop within the envelope's deceleration and jerk exists from ``state``."""
        return brakeable(state.q, state.v, state.a, self.envelope_deceleration, self.envelope_jerk,
                         self.upper_side, self.lower_side)

    def brake_delta(self, state: JointState) -> np.ndarray:
        """Δ (rad) of one tick of the brake from ``state`` (see :func:`brake_jerk`)."""
        return brake_jerk(state.v, state.a, self.envelope_deceleration, self.envelope_jerk, self.dt) * self.dt**3

    def envelope(self, state: JointState, lower: np.ndarray, upper: np.ndarray,
                 grid: int = 32) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Narrow [lower, upper] so that the next state stays brakeable.

        Raising Δ makes the upper side harder and the lower side easier to brake for (the
        predicate is monotone in Δ, and in position, velocity and acceleration). Sides whose
        reachable next states lie inside the precomputed always-brakeable table need no check. For
        the others, a side whose end of the interval is not brakeable is cut at the furthest
        verified-brakeable point of a ``grid`` between its two ends (one vectorised call).
        Returns (lower, upper, restricted)."""
        n = len(lower)
        near = self._near_limit(state, lower, upper)
        if not near.any():
            return lower, upper, np.zeros(n, bool)
        ends = np.concatenate([upper, lower])  # upper side at Δ = upper, lower side at Δ = lower
        good = np.concatenate([lower, upper])  # the opposite end: the most braking Δ for that side
        both = self._side_ok(state, np.stack([ends, good]))
        search = near & ~both[0]
        if not search.any():
            return lower, upper, np.zeros(n, bool)
        fractions = np.linspace(0.0, 1.0, grid + 2)[1:-1, None]
        candidates = good + fractions * (ends - good)  # (grid, 2n), from good towards the end
        cand_ok = self._side_ok(state, candidates)
        first_bad = np.where(cand_ok.all(axis=0), grid, np.argmin(cand_ok, axis=0))
        cut = np.where(first_bad > 0, candidates[np.maximum(first_bad - 1, 0), np.arange(2 * n)], good)
        new_ends = np.where(search, cut, ends)
        new_upper, new_lower = new_ends[:n], new_ends[n:]
        restricted = search[:n] | search[n:]
        # if the two sides conflict, the upper side's cut wins on that joint
        return np.minimum(new_lower, new_upper), new_upper, restricted

    def velocity_overshoot_cut(self, state: JointState, lower: np.ndarray, upper: np.ndarray):
        """Cut Δ so the velocity can still be held under the cap while the acceleration is
        ramped to zero at the envelope's jerk J: v' + max(a', 0)²/(2J) ≤ cap (and mirrored).

        With x = a' (Δ = (x − a) dt², v' = v + a dt + (x − a) dt = v + x dt) this is
        x ≤ J (−dt + √(dt² + 2 (cap − v)/J)) when cap ≥ v, else x ≤ (cap − v)/dt."""
        dt, J, cap = self.dt, self.envelope_jerk, self.velocity_cap

        def max_acc(v):
            room = cap - v
            return np.where(room >= 0, J * (-dt + np.sqrt(dt * dt + 2.0 * np.maximum(room, 0.0) / J)), room / dt)

        hi = (max_acc(state.v) - state.a) * dt * dt
        lo = -(max_acc(-state.v) + state.a) * dt * dt
        return np.maximum(lower, np.minimum(lo, upper)), np.minimum(upper, np.maximum(hi, lower))

    def _always_brakeable_table(self, levels: int = 48, samples: int = 7,
                                iterations: int = 40) -> tuple[np.ndarray, np.ndarray]:
        """For speed levels u_l = cap·l/(L−1): the furthest position towards each limit from which
        EVERY state with v + max(a, 0)²/(2J) ≤ u_l (|a| ≤ A) is brakeable, (L, 7) per side.

        The predicate is monotone in position, velocity and acceleration, so the worst states
        are the frontier v = u − a²/(2J), a ∈ [0, A]; bisection on position per level and joint."""
        u = np.linspace(0.0, 1.0, levels)[:, None] * self.velocity_cap  # (L, 7)
        a = np.linspace(0.0, 1.0, samples)[:, None, None] * self.envelope_deceleration  # (S, 1, 7)
        v = u[None] - a * a / (2.0 * self.envelope_jerk)  # (S, L, 7)
        a = np.broadcast_to(a, v.shape)
        tables = []
        for side, inner, outer in ((self.upper_side, self.position_min, self.position_max),
                                   (self.lower_side, -self.position_max, -self.position_min)):
            inner = np.broadcast_to(inner, u.shape).copy()
            outer = np.broadcast_to(outer, u.shape).copy()
            for _ in range(iterations):
                mid = 0.5 * (inner + outer)
                ok = brakeable_upper(np.broadcast_to(mid, v.shape), v, a, self.envelope_deceleration,
                                     self.envelope_jerk, side).all(axis=0)
                inner, outer = np.where(ok, mid, inner), np.where(ok, outer, mid)
            tables.append(inner)
        return tables[0], tables[1]

    def _near_limit(self, state: JointState, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """(2·7,) mask: sides whose reachable next states are not all covered by the table."""
        dt, J = self.dt, self.envelope_jerk
        levels = len(self._tables) // 2
        sign = self._side_sign
        delta = np.concatenate([upper, lower])
        a_new = sign * (np.tile(state.a, 2) + delta / dt**2)
        v_new = sign * np.tile(state.v + state.a * dt, 2) + sign * delta / dt
        speed = v_new + np.maximum(a_new, 0.0) ** 2 / (2.0 * J[self._joint2])
        level = np.ceil(np.maximum(speed, 0.0) / self.velocity_cap[self._joint2] * (levels - 1)).astype(int)
        band = self._tables[np.minimum(level, levels - 1) + self._side2 * levels, self._joint2]
        q_new = sign * (np.tile(state.q + (state.v + state.a * dt) * dt, 2) + delta)
        return (level >= levels) | (q_new > band)

    def _side_ok(self, state: JointState, deltas: np.ndarray) -> np.ndarray:
        """Upper-side check for deltas[..., :n], mirrored lower-side check for deltas[..., n:]."""
        dt = self.dt
        sign = self._side_sign
        a_new = sign * np.tile(state.a, 2) + sign * deltas / dt**2  # mirrored on the lower half
        v_new = sign * np.tile(state.v, 2) + a_new * dt
        q_new = sign * np.tile(state.q, 2) + v_new * dt
        return brakeable_upper(q_new, v_new, a_new, self._env_dec2, self._env_jerk2, self._sides2)


_TABLES: dict = {}


def _cached_table(bounds: JointMotionBounds) -> tuple[np.ndarray, np.ndarray]:
    """The always-brakeable tables depend only on the limits: compute once per set of limits."""
    key = tuple(np.concatenate([bounds.position_min, bounds.position_max, bounds.velocity_cap,
                                bounds.envelope_deceleration, bounds.envelope_jerk,
                                bounds.upper_side.curve_offset, bounds.upper_side.curve_gain,
                                bounds.upper_side.curve_reference, bounds.lower_side.curve_reference]).round(12))
    if key not in _TABLES:
        _TABLES[key] = bounds._always_brakeable_table()
    return _TABLES[key]
