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
from qpik.limits.kernels import joint_box, velocity_bound
from qpik.robot import Robot

ELBOW_JOINT = 2  # joint 3 is the elbow signal of libfranka's Cartesian interface
FLIP_JOINT = 3  # joint 4 passes q_elbow_flip at full extension
ENVELOPE_GRID = 32  # candidate points when a side's end of the interval has to be cut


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


#: the share of the spec limits the spec-level bounds use (``spec=True``): the certified stop's
#: check allows 1e-9 of rounding on each bound, which at the spec itself the validator refuses
SPEC_ROOM = 1.0 - 1e-6


class JointMotionBounds:
    """Per-joint intervals on Δ, including the stopping envelope, from one robot's safe limits
    (``spec``: its spec limits, for the rescue stop of :mod:`qpik.limits.certified_stop`).

    ``elbow_flip_margin`` (rad): joint 4 keeps this distance from ``q_elbow_flip`` on the
    side of ``q_start``; it never gets a range tighter than the start position allows.
    The stopping envelope assumes a gentler brake than the limits allow:
    ``envelope_deceleration_fraction`` of the acceleration limit and ``envelope_jerk_fraction``
    of the jerk limit. The reserve between the two lets the QP brake a joint while keeping the
    Cartesian and torque-rate rows, and absorbs the discretisation of the brake."""

    def __init__(self, robot: Robot, q_start: np.ndarray, dt: float = 1e-3, elbow_flip_margin: float = 0.05,
                 envelope_deceleration_fraction: float = 0.5, envelope_jerk_fraction: float = 0.2, spec: bool = False):
        s = robot.joint_limits if spec else robot.safe_joint_limits
        c = robot.cartesian_limits if spec else robot.safe_cartesian_limits
        self.robot, self.dt, self.spec = robot, dt, spec
        room = SPEC_ROOM if spec else 1.0  # the spec bounds just inside, so rounding stays inside too
        self.acceleration = s.acceleration_max * room
        self.jerk = s.jerk_max * room
        velocity_cap = s.velocity_max * room
        self.acceleration[ELBOW_JOINT] = min(self.acceleration[ELBOW_JOINT], c.elbow_acceleration_max)
        self.jerk[ELBOW_JOINT] = min(self.jerk[ELBOW_JOINT], c.elbow_jerk_max)
        velocity_cap[ELBOW_JOINT] = min(velocity_cap[ELBOW_JOINT], c.elbow_velocity_max)
        self.velocity_cap = velocity_cap
        self.reach = self.jerk * dt**3  # the furthest one tick of jerk moves a joint (rad)
        self.envelope_deceleration = self.acceleration * envelope_deceleration_fraction
        self.envelope_jerk = self.jerk * envelope_jerk_fraction
        self.position_min = s.position_min + (1.0 - room) * (s.position_max - s.position_min)
        self.position_max = s.position_max - (1.0 - room) * (s.position_max - s.position_min)
        self.flip_side = 1.0 if q_start[FLIP_JOINT] > robot.q_elbow_flip else -1.0
        if self.flip_side < 0:
            self.position_max[FLIP_JOINT] = max(min(self.position_max[FLIP_JOINT], robot.q_elbow_flip - elbow_flip_margin),
                                                q_start[FLIP_JOINT])
        else:
            self.position_min[FLIP_JOINT] = min(max(self.position_min[FLIP_JOINT], robot.q_elbow_flip + elbow_flip_margin),
                                                q_start[FLIP_JOINT])
        self.upper_side, self.lower_side = self._brake_sides(robot)
        u, l = self.upper_side, self.lower_side
        # the kernels' form of the two sides: (4, 2, 7) position, curve offset, gain, reference
        # (row 0 upper, row 1 mirrored lower) and (2, 7) has_curve
        self.sides = np.ascontiguousarray(np.stack([np.stack([x, y]) for x, y in (
            (u.position, l.position), (u.curve_offset, l.curve_offset), (u._gain, l._gain),
            (u.curve_reference, l.curve_reference))]))
        self.has_curve = np.ascontiguousarray(np.stack([u.has_curve, l.has_curve]))
        upper_table, lower_table = _cached_table(self)
        self.tables = np.ascontiguousarray(np.concatenate([upper_table, lower_table]))  # (2L, 7): upper, lower
        # compile (or load from numba's cache) now, not inside the first 1 ms tick
        self.box(JointState(np.asarray(q_start, dtype=float).copy(), np.zeros(7), np.zeros(7)))

    def _brake_sides(self, robot: Robot) -> tuple[BrakeSide, BrakeSide]:
        model = robot.velocity_model
        if model.kind == "position_dependent":
            shrink = robot.joint_limits.velocity_max * ((1.0 - SPEC_ROOM) if self.spec else 0.0) + (
                0.0 if self.spec else robot.joint_limits.velocity_max - robot.safe_joint_limits.velocity_max)
            offset, gain = model.offset + shrink, model.gain
            up_ref, low_ref = model.upper_reference, model.lower_reference
        else:
            offset = gain = up_ref = low_ref = np.zeros(7)
        upper = BrakeSide(self.position_max, self.velocity_cap, offset, gain, np.asarray(up_ref))
        lower = BrakeSide(-self.position_min, self.velocity_cap, offset, gain, -np.asarray(low_ref))
        return upper, lower

    def velocity_bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Safe velocity bounds (rad/s) at q (7,) as the box kernel evaluates them (with joint
        3's elbow cap); equal to ``robot.velocity_bounds(q, safe=True)`` within that cap."""
        sides = (self.velocity_cap, self.sides[1], self.sides[2], self.sides[3], self.has_curve)
        lo = np.array([velocity_bound(1, i, q[i], *sides) for i in range(7)])
        hi = np.array([velocity_bound(0, i, q[i], *sides) for i in range(7)])
        return lo, hi

    def box(self, state: JointState) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """(lower, upper, restricted, consistent): the interval on Δ (rad) of every joint.

        1. The joint limits as intervals (module doc). If they contradict each other (only
           from a state this controller did not produce, e.g. robot-reported after lost
           packets), they are relaxed in the order position, velocity, acceleration — jerk is
           never relaxed — and ``consistent`` is False.
        2. The velocity-overshoot cut: the velocity must still be holdable under the cap while
           the acceleration is ramped to zero at the envelope's jerk J, v' + max(a', 0)²/(2J)
           ≤ cap; with x = a' (Δ = (x − a) dt², v' = v + x dt) that is
           x ≤ J (−dt + √(dt² + 2 (cap − v)/J)) when cap ≥ v, else x ≤ (cap − v)/dt; mirrored.
        3. The stopping envelope: raising Δ makes the upper side harder and the lower side
           easier to brake for (the predicate is monotone in Δ, position, velocity and
           acceleration). Sides whose reachable next states lie inside the precomputed
           always-brakeable table need no check; a side whose end of the interval is not
           brakeable is cut at the furthest verified-brakeable point of a grid between the
           interval's two ends; ``restricted`` marks those joints.
        """
        lower, upper, restricted = np.empty(7), np.empty(7), np.empty(7, dtype=np.bool_)
        consistent = joint_box(state.q, state.v, state.a, self.dt, self.reach, self.acceleration, self.position_min,
                               self.position_max, self.velocity_cap, self.envelope_deceleration, self.envelope_jerk,
                               self.sides[0], self.sides[1], self.sides[2], self.sides[3], self.has_curve,
                               self.tables, ENVELOPE_GRID, lower, upper, restricted)
        return lower, upper, restricted, bool(consistent)

    def brakeable(self, state: JointState) -> np.ndarray:
        """Per joint: a stop within the envelope's deceleration and jerk exists from ``state``."""
        return brakeable(state.q, state.v, state.a, self.envelope_deceleration, self.envelope_jerk,
                         self.upper_side, self.lower_side)

    def brake_delta(self, state: JointState) -> np.ndarray:
        """Δ (rad) of one tick of the brake from ``state`` (see :func:`brake_jerk`)."""
        return brake_jerk(state.v, state.a, self.envelope_deceleration, self.envelope_jerk, self.dt) * self.dt**3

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
