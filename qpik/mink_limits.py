"""qpik's limits as ``mink.Limit`` subclasses, for mink users who run their own ``solve_ik``.

mink solves for a displacement Δq = q' − q with constraints ``G Δq ≤ h``. qpik's limits are
stateful — acceleration and jerk are differences of the command history — so they share a
:class:`CommandHistory` that the caller updates with every command it sends::

    history = CommandHistory(robot, q_start)
    limits = [JointMotionLimit(history), CartesianMotionLimit(history)]
    while running:
        velocity = mink.solve_ik(configuration, tasks, dt, "daqp", limits=limits)
        configuration.integrate_inplace(velocity, dt)
        history.push(configuration.q)          # the command actually sent

Relation to qpik's own variable: Δq = Δ + (v + a dt) dt, with Δ the deviation from the
zero-jerk prediction (see :mod:`qpik.limits.joint`), so every interval on Δ shifts by the
prediction. The same :class:`~qpik.limits.joint.JointMotionBounds` (joint intervals,
velocity-overshoot cut, braking envelope) and :class:`~qpik.limits.cartesian.CartesianRows`
as in :class:`qpik.StreamingIK` are used; mink's ``dt`` must equal the history's. An exact
solver (daqp) meets the bounds exactly; a tolerance-based one (osqp) only to its tolerance —
:class:`qpik.StreamingIK` additionally clips, which mink's loop does not.
"""

from __future__ import annotations

import mink
import numpy as np

from qpik.limits.cartesian import CartesianHistory, CartesianRows
from qpik.limits.joint import JointMotionBounds, JointState
from qpik.robot import Robot


class CommandHistory:
    """The commanded signal so far (joint state and end-effector signal), as the robot differences it."""

    def __init__(self, robot: Robot, q_start, dt: float = 1e-3, frame: str | None = None):
        q_start = np.asarray(q_start, dtype=float)
        self.robot, self.dt = robot, dt
        self.frame = frame or robot.ee_frame
        self.bounds = JointMotionBounds(robot, q_start, dt)
        self.state = JointState(q_start.copy(), np.zeros(7), np.zeros(7))
        self.cartesian = CartesianHistory(robot.fk(q_start, self.frame))

    @property
    def free_displacement(self) -> np.ndarray:
        """Δq of the zero-jerk prediction: (v + a dt) dt (rad)."""
        s = self.state
        return (s.v + s.a * self.dt) * self.dt

    def push(self, q) -> None:
        """Record the next command q (rad) that was sent."""
        q = np.asarray(q, dtype=float)[:7]
        s, dt = self.state, self.dt
        v = (q - s.q) / dt
        self.state = JointState(q.copy(), v, (v - s.v) / dt)
        self.cartesian.push(self.robot.fk(q, self.frame), dt)

    def _check_dt(self, dt: float) -> None:
        if abs(dt - self.dt) > 1e-12:
            raise ValueError(f"mink dt = {dt} s but the command history runs at {self.dt} s")


class JointMotionLimit(mink.Limit):
    """Joint position, velocity (FR3: position-dependent), acceleration and jerk limits plus
    the braking envelope, as the box ``lo + f ≤ Δq ≤ hi + f`` (f = free displacement), each
    row divided by one tick of the jerk limit (J dt³) for the solver's sake."""

    def __init__(self, history: CommandHistory):
        self.history = history

    def interval(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) on Δq (rad)."""
        h = self.history
        b, s = h.bounds, h.state
        lower, upper, _, _ = b.box(s)
        free = h.free_displacement
        return lower + free, upper + free

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float) -> mink.Constraint:
        self.history._check_dt(dt)
        lower, upper = self.interval()
        # rows scaled to one tick of the jerk limit, so a solver's tolerance is relative to it
        scale = 1.0 / (self.history.bounds.jerk * dt**3)
        G = np.zeros((14, configuration.nv))
        G[:7, :7], G[7:, :7] = np.diag(scale), -np.diag(scale)
        return mink.Constraint(G=G, h=np.concatenate([upper * scale, -lower * scale]))


class CartesianMotionLimit(mink.Limit):
    """End-effector translation/rotation velocity, acceleration and jerk (per axis of the row
    frames, boxes inside each norm limit: :mod:`qpik.limits.cartesian`) as rows
    ``c_lo + F J f ≤ F J Δq ≤ c_hi + F J f``."""

    def __init__(self, history: CommandHistory):
        self.history = history
        self.rows = CartesianRows(history.robot, history.dt)

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float) -> mink.Constraint:
        h = self.history
        h._check_dt(dt)
        s = h.state
        free = h.free_displacement
        q0 = s.q + free  # the zero-jerk prediction
        J = h.robot.jacobian(q0, h.frame)
        F, c_lo, c_hi = self.rows.bounds(h.cartesian, h.robot.fk(q0, h.frame))
        FJ = F @ J
        shift = FJ @ free  # the rows bound F J Δ, with Δ = Δq − f
        scale = 1.0 / (np.tile(self.rows.jerk, 2) * dt**3)  # rows in units of one tick of the jerk limit
        G = np.zeros((2 * len(c_lo), configuration.nv))
        rows = len(c_lo)
        G[:rows, :7], G[rows:, :7] = scale[:, None] * FJ, -scale[:, None] * FJ
        return mink.Constraint(G=G, h=np.concatenate([(c_hi + shift) * scale, -(c_lo + shift) * scale]))
