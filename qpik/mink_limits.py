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
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        q_start = _joints(q_start, "q_start")
        lim = robot.joint_limits
        outside = np.flatnonzero((q_start <= lim.position_min) | (q_start >= lim.position_max))
        if outside.size:
            raise ValueError(f"q_start is outside the joint position limits at joint(s) {(outside + 1).tolist()}")
        self.robot, self.dt = robot, dt
        self.frame = frame or robot.ee_frame
        self.bounds = JointMotionBounds(robot, q_start, dt)
        self.state = JointState(q_start.copy(), np.zeros(7), np.zeros(7))
        self.cartesian = CartesianHistory(robot.fk(q_start, self.frame))
        self.broken: str | None = None  # the first spec limit a pushed command broke

    @property
    def free_displacement(self) -> np.ndarray:
        """Δq of the zero-jerk prediction: (v + a dt) dt (rad)."""
        s = self.state
        return (s.v + s.a * self.dt) * self.dt

    def push(self, q) -> None:
        """Record the next command q (rad; the first 7 entries, so a MuJoCo configuration
        with finger joints may be passed) that was sent; ValueError, the history unchanged,
        if q is not finite. A command that breaks a spec joint limit as the robot differences
        it (position, velocity, acceleration, jerk) is recorded and named in :attr:`broken`:
        the robot would have aborted, and the limits refuse to continue from there."""
        q = _joints(q, "the command")
        s, dt = self.state, self.dt
        v = (q - s.q) / dt
        a = (v - s.v) / dt
        if self.broken is None:
            self.broken = _spec_breach(self.robot, q, v, a, (a - s.a) / dt)
        self.state = JointState(q.copy(), v, a)
        self.cartesian.push(self.robot.fk(q, self.frame), dt)

    def _check_continuable(self) -> None:
        if self.broken is not None:
            raise ValueError(f"the commands pushed so far broke a spec limit ({self.broken}): the robot "
                             "would have aborted, and no limit row can continue from that state")

    def _check_dt(self, dt: float) -> None:
        if abs(dt - self.dt) > 1e-12:
            raise ValueError(f"mink dt = {dt} s but the command history runs at {self.dt} s")


def _spec_breach(robot: Robot, q, v, a, jerk) -> str | None:
    """The first spec joint limit (position, velocity, acceleration, jerk) the command q with
    backward differences v, a, jerk breaks, as text; None if none."""
    lim = robot.joint_limits
    outside = np.flatnonzero((q < lim.position_min) | (q > lim.position_max))
    if outside.size:
        return f"joint position at joint {int(outside[0]) + 1}"
    for name, value, limit in (("velocity", v, lim.velocity_max), ("acceleration", a, lim.acceleration_max),
                               ("jerk", jerk, lim.jerk_max)):
        over = np.flatnonzero(np.abs(value) > limit)
        if over.size:
            i = int(over[0])
            return f"joint {name} at joint {i + 1}: |{value[i]:.4g}| > {limit[i]:.4g}"
    return None


def _joints(q, name: str) -> np.ndarray:
    """The first 7 entries of q as finite joint angles (rad); ValueError otherwise."""
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.size < 7 or not np.all(np.isfinite(q[:7])):
        raise ValueError(f"{name} must hold 7 finite joint angles (rad), got {q!r}")
    return q[:7].copy()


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
        self.history._check_continuable()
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
        h._check_continuable()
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
