"""A jumped target approached in joint space: its IK goal and a synchronised time-optimal move.

A target that jumps while the arm is at rest is a point-to-point move, and the fastest way
there is not the straight Cartesian line the reference draws (a line at half the per-axis
acceleration bound, issue 10: 0.3 m steps took 1.1–2.1× the time-optimal joint move) but a
joint-space move. :class:`JumpPlan` is that move, built once, on the tick the target jumps:

1. **Goal** (:func:`goal_configuration`): the configuration nearest the controller's posture
   (weighted, with a push out of the zone next to each position limit) whose end-effector
   pose is the target — Gauss–Newton steps on ``min ½‖q − q_p‖²  s.t.  fk(q) = T``,
   q ← q + J⁺e + (I − J⁺J)(q_p − q + push) (e: 6-D pose error, m and rad, base frame);
   a solution outside the controller's range is repaired by a second pass with the joints
   that were outside clamped inside and held (the task solved with the others). None when it
   does not converge (out of reach within the range, singular).
2. **Timing** (:func:`synchronised_move`): every joint on one normalised path
   q(s) = q₀ + s Δ, s ∈ [0, 1], Δ = q_goal − q₀, time-parametrised by a phase-plane pass
   (forward and backward: ṡ² ≤ ṡ²_max(s), |s̈| ≤ Ã) with
   ṡ_max(s) = share · minᵢ vᵢ(q(s))/|Δᵢ| (the FR3's position-dependent velocity bounds
   included), Ã = share · minᵢ Aᵢ/|Δᵢ|, then the acceleration's corners rounded by a moving
   average of w = ⌈2Ã/(J̃ dt)⌉ ticks, J̃ = min(share · minᵢ Jᵢ/|Δᵢ|, the torque-rate bound
   ¾ minᵢ τ̇_max,ᵢ/|(M Δ)ᵢ|) (1/s³), so the jerk stays within J̃. The 1 kHz commands are then
   checked against the joint bounds, the end effector's speed (norm, against the reference's
   locked bound) and its acceleration and jerk per base axis (against the Cartesian rows'
   cube, L/√3 per axis); the whole move is slowed by the worst ratio (its n-th root for the
   n-th derivative) until it passes. While the move is followed, the reference's locked
   acceleration and jerk are the cube's corners (its norm bound L/√3 would refuse a move the
   rows admit), and restored when it is dropped.
3. **Clearance**: every 10th configuration of the move keeps the self-collision and scene
   margins, else no plan (a straight approach keeps the distance rows' shape instead).

The streaming controller follows the plan as it follows a :class:`qpik.preview.Preview` (the
plan's commands as its posture, the plan's pose as the aim): every row and the certified stop
are unchanged, so a plan that meets a limit the check above did not see costs lag, never a
limit. Units: rad, rad/s, rad/s², rad/s³, s; poses 4×4 in the base frame.
"""

from __future__ import annotations

import math
from collections.abc import Generator
from typing import TYPE_CHECKING, Any

import numba
import numpy as np

from qpik.geometry import relative_rotation_log
from qpik.limits.certified_stop import _rotation_step
from qpik.limits.chain import chain_pose
from qpik.limits.kernels import velocity_bound
from qpik.preview import P_SHARE, PREVIEW_ROWS, _write_table
from qpik.tick_kernel import C_ACCELERATION, C_JERK, R_VELOCITY

if TYPE_CHECKING:
    from qpik.stream import StreamingIK

SHARE = 0.9  # of every joint and Cartesian bound the plan may use (the rest is the rows' room)
TORQUE_RATE_SHARE = 0.75  # of the recommended torque rate the M·Δ·s⃛ estimate may use
GOAL_ITERATIONS = 30
GOAL_TOLERANCE = (1e-7, 1e-6)  # m, rad: the goal's pose error when the IK has converged
GOAL_ROOM = 0.01  # rad: a goal joint stays this far inside the controller's range
LIMIT_ZONE = 0.3  # rad: inside this distance from a position limit the goal is pushed out
GRID = 250  # phase-plane samples of s
CLEARANCE_STRIDE = 10  # every this many commands of the move are checked for distances
MAX_DURATION = 10.0  # s: a longer move is not planned
MAX_SLOWDOWNS = 6


def goal_configuration(ik: "StreamingIK", target: np.ndarray) -> np.ndarray | None:
    """The IK goal of ``target`` for the controller ``ik`` from its current q (module doc, 1)."""
    b, chain = ik.bounds, ik.certified.chain
    q = _solve_goal(ik.state.q.copy(), ik.posture.copy(), np.ascontiguousarray(target, dtype=float), b.position_min,
                    b.position_max, chain.placements, chain.axes, chain.frame)
    return q if np.all(np.isfinite(q)) else None


@numba.njit(cache=True)
def _solve_goal(q, posture, target, q_min, q_max, placements, axes, frame):
    """Gauss–Newton on min ½‖q − q_p‖² s.t. fk(q) = target (module doc, 1). If it converges
    outside the range, a second pass from that solution clamped into the range: every joint
    that was outside (or that a step would take past its range end, less GOAL_ROOM) is held
    there and the task solved with the others (its Jacobian column zeroed). NaNs when neither
    converges within GOAL_ITERATIONS."""
    low, high = q_min + GOAL_ROOM, q_max - GOAL_ROOM
    held = np.zeros(7, dtype=np.bool_)
    q, converged = _goal_pass(q, posture, target, q_min, q_max, low, high, held, False, placements, axes, frame)
    if converged and np.all(q > q_min) and np.all(q < q_max):
        return q
    if not converged:
        return np.full(7, np.nan)
    for i in range(7):
        held[i] = q[i] < low[i] or q[i] > high[i]
        q[i] = min(max(q[i], low[i]), high[i])
    q, converged = _goal_pass(q, posture, target, q_min, q_max, low, high, held, True, placements, axes, frame)
    return q if converged else np.full(7, np.nan)


@numba.njit(cache=True)
def _goal_pass(q, posture, target, q_min, q_max, low, high, held, clamp, placements, axes, frame):
    """One Gauss–Newton pass of :func:`_solve_goal` (``clamp``: with held joints); returns
    (q, converged)."""
    pose, J = np.empty((4, 4)), np.empty((6, 7))
    e = np.empty(6)
    for _ in range(GOAL_ITERATIONS):
        _pose_jacobian(q, placements, axes, frame, pose, J)
        e[:3] = target[:3, 3] - pose[:3, 3]
        e[3:] = relative_rotation_log(np.ascontiguousarray(target[:3, :3]), np.ascontiguousarray(pose[:3, :3]))
        if (math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2) < GOAL_TOLERANCE[0]
                and math.sqrt(e[3] ** 2 + e[4] ** 2 + e[5] ** 2) < GOAL_TOLERANCE[1]):
            return q, True
        for i in range(7):
            if held[i]:
                J[:, i] = 0.0
        J_pinv = np.linalg.pinv(J, rcond=1e-4)
        push = np.maximum(LIMIT_ZONE - (q - q_min), 0.0) - np.maximum(LIMIT_ZONE - (q_max - q), 0.0)
        step = J_pinv @ e + (np.eye(7) - J_pinv @ J) @ (posture - q + push)
        for i in range(7):
            if held[i]:
                step[i] = 0.0
            elif clamp and (q[i] + step[i] < low[i] or q[i] + step[i] > high[i]):
                held[i] = True
                step[i] = min(max(q[i] + step[i], low[i]), high[i]) - q[i]
        q = q + step
        if not np.all(np.isfinite(q)):
            return q, False
    return q, False


@numba.njit(cache=True)
def _pose_jacobian(q, placements, axes, frame, pose, J):
    """⁰T_frame(q) into ``pose`` and its 6×7 Jacobian [linear; angular] (base frame) into J:
    column i = [zᵢ × (p − oᵢ); zᵢ] for joint i's origin oᵢ and axis zᵢ."""
    T = np.eye(4)
    origins, zs = np.empty((7, 3)), np.empty((7, 3))
    step, rot = np.eye(4), np.eye(4)
    for i in range(7):
        for r in range(3):
            for c in range(4):
                step[r, c] = placements[i, 4 * r + c]
        T = T @ step
        u = axes[i]
        for r in range(3):
            origins[i, r] = T[r, 3]
            zs[i, r] = T[r, 0] * u[0] + T[r, 1] * u[1] + T[r, 2] * u[2]
        s, c1 = math.sin(q[i]), 1.0 - math.cos(q[i])
        ux, uy, uz = u[0], u[1], u[2]
        rot[0, 0], rot[0, 1], rot[0, 2] = 1.0 - c1 * (uy * uy + uz * uz), c1 * ux * uy - s * uz, c1 * ux * uz + s * uy
        rot[1, 0], rot[1, 1], rot[1, 2] = c1 * ux * uy + s * uz, 1.0 - c1 * (ux * ux + uz * uz), c1 * uy * uz - s * ux
        rot[2, 0], rot[2, 1], rot[2, 2] = c1 * ux * uz - s * uy, c1 * uy * uz + s * ux, 1.0 - c1 * (ux * ux + uy * uy)
        T = T @ rot
    pose[:, :] = T @ frame
    for i in range(7):
        z, d = zs[i], pose[:3, 3] - origins[i]
        J[0, i], J[1, i], J[2, i] = z[1] * d[2] - z[2] * d[1], z[2] * d[0] - z[0] * d[2], z[0] * d[1] - z[1] * d[0]
        J[3, i], J[4, i], J[5, i] = z[0], z[1], z[2]


def synchronised_move(ik: "StreamingIK", q0: np.ndarray, q1: np.ndarray) -> np.ndarray | None:
    """The 1 kHz commands (n+1, 7) of the move from rest at q0 to rest at q1, row 0 = q0
    (module doc, 2); None when it would last more than MAX_DURATION."""
    return _run(_move_stages(ik, q0, q1))


def _move_stages(ik: "StreamingIK", q0: np.ndarray, q1: np.ndarray) -> Generator[None, None, np.ndarray | None]:
    """:func:`synchronised_move` as stages: it yields before every timing and its verification
    (~0.3–0.4 ms each), so that a streaming controller spreads the work over ticks."""
    yield
    b, dt = ik.bounds, ik.dt
    delta = q1 - q0
    span = np.maximum(np.abs(delta), 1e-12)
    if np.max(np.abs(delta)) < 1e-9:
        return None
    s_grid = np.linspace(0.0, 1.0, GRID)
    lower, upper = _velocity_bounds(ik, q0 + s_grid[:, None] * delta)
    along = np.where(delta > 0, upper, -lower)  # (GRID, 7): the bound in the direction of motion
    speed = SHARE * np.min(along / span, axis=1)
    accel = SHARE * np.min(b.acceleration / span)
    mass = np.maximum(np.abs(ik.kin.mass_matrix(q0) @ delta), np.abs(ik.kin.mass_matrix(q1) @ delta))
    jerk = min(SHARE * np.min(b.jerk / span),
               TORQUE_RATE_SHARE * np.min(ik.robot.safe_joint_limits.torque_rate_max / np.maximum(mass, 1e-12)))
    chain = ik.certified.chain
    slow = 1.0
    for attempt in range(MAX_SLOWDOWNS):
        if attempt:
            yield
        s = _timing(s_grid, speed / slow, accel / slow**2, jerk / slow**3, dt)
        if s is None or len(s) * dt > MAX_DURATION:
            return None
        q = q0 + s[:, None] * delta
        ratio = _worst_ratios(ik, q, chain)
        factor = max(ratio[0], math.sqrt(ratio[1]), ratio[2] ** (1.0 / 3.0))
        if factor <= 1.0:
            return q
        slow *= factor * 1.01
    return None


def _run(stages: Generator[None, None, Any]) -> Any:
    """Run a staged computation to its end; its result."""
    while True:
        try:
            next(stages)
        except StopIteration as done:
            return done.value


def _velocity_bounds(ik: "StreamingIK", Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The controller's velocity bounds (rad/s) at every row of Q (n, 7): the robot's safe,
    position-dependent ones within the controller's caps (joint 3's elbow cap), as
    :func:`qpik.limits.kernels.velocity_bound` evaluates them for the certified stop."""
    b = ik.bounds
    lower, upper = np.empty(Q.shape), np.empty(Q.shape)
    _bounds_many(np.ascontiguousarray(Q), b.velocity_cap, b.sides, b.has_curve, lower, upper)
    return lower, upper


@numba.njit(cache=True)
def _bounds_many(Q, cap, sides, has_curve, lower, upper):
    for k in range(Q.shape[0]):
        for i in range(Q.shape[1]):
            lower[k, i] = velocity_bound(1, i, Q[k, i], cap, sides[1], sides[2], sides[3], has_curve)
            upper[k, i] = velocity_bound(0, i, Q[k, i], cap, sides[1], sides[2], sides[3], has_curve)


def _timing(s_grid: np.ndarray, speed: np.ndarray, accel: float, jerk: float, dt: float) -> np.ndarray | None:
    """s at every tick (n+1,), 0 → 1 from rest to rest: the phase-plane profile under ṡ ≤ speed(s)
    and |s̈| ≤ accel, its acceleration smoothed to |s⃛| ≤ jerk by a moving average.

    Between grid points u = ṡ² is linear in s, so s̈ = (u₊ − u)/(2 Δs) is constant there: each
    cell lasts 2 Δs/(ṡ + ṡ₊) and s is sampled on it exactly (a quadratic in time). The
    sampled s̈ is piecewise constant with |s̈| ≤ accel, so the moving average of w ticks has
    |s⃛| ≤ 2 accel/(w dt) ≤ jerk."""
    ds = s_grid[1] - s_grid[0]
    u = _phase_plane(speed**2, accel, ds)  # ṡ²
    rate = np.sqrt(np.maximum(u, 0.0))
    if np.any(rate[1:] + rate[:-1] <= 0.0):
        return None
    cell = 2.0 * ds / (rate[1:] + rate[:-1])
    t_grid = np.concatenate([[0.0], np.cumsum(cell)])
    n = int(math.ceil(t_grid[-1] / dt))
    t = np.minimum(np.arange(n + 1) * dt, t_grid[-1])
    i = np.clip(np.searchsorted(t_grid, t, side="right") - 1, 0, len(cell) - 1)
    tau = t - t_grid[i]
    s = s_grid[i] + rate[i] * tau + 0.5 * (u[i + 1] - u[i]) / (2.0 * ds) * tau**2
    s = np.minimum(s, 1.0)
    s[-1] = 1.0
    width = max(1, int(math.ceil(2.0 * accel / (jerk * dt))))
    padded = np.concatenate([np.zeros(width), s, np.ones(width)])
    smooth = np.convolve(padded, np.ones(width) / width, mode="valid")
    smooth[smooth < 1e-15] = 0.0  # the average of equal entries is not always bit-exact
    smooth[smooth > 1.0 - 1e-12] = 1.0
    first = int(np.argmax(smooth > 0.0)) - 1
    last = len(smooth) - int(np.argmax(smooth[::-1] < 1.0))
    return smooth[max(first, 0):last + 1]


def _worst_ratios(ik: "StreamingIK", q: np.ndarray, chain) -> np.ndarray:
    """The move's worst share (velocity, acceleration, jerk) of SHARE × its bounds, on the
    validator's 1 kHz backward differences: joints (the position-dependent velocity bounds at
    each command) and end effector — its speed against the reference's locked bound, its
    acceleration and jerk per base axis against the Cartesian rows' cube (what the QP keeps:
    a norm bound of L/√3 would cost a move along one axis √3 more than the rows ask)."""
    b = ik.bounds
    lower, upper = _velocity_bounds(ik, q)
    table = ik.cartesian_table
    limits = np.array([table[R_VELOCITY, 0], table[R_VELOCITY, 3]])
    return _ratios(q, lower, upper, b.acceleration, b.jerk, chain.placements, chain.axes, chain.frame, limits,
                   table[C_ACCELERATION], table[C_JERK], ik.dt) / SHARE


@numba.njit(cache=True)
def _ratios(q, lower, upper, acceleration, jerk, placements, axes, frame, speed, cube_acceleration, cube_jerk, dt):
    """(velocity, acceleration, jerk): the largest ratio of each to its bound over the joints
    and the end effector: translation and rotation speed (norms) against ``speed`` (2,),
    acceleration and jerk per base axis against ``cube_acceleration`` and ``cube_jerk`` (6,:
    per axis, translation then rotation)."""
    worst = np.zeros(3)
    n = q.shape[0]
    pose = np.empty((4, 4))
    chain_pose(q[0], placements, axes, frame, pose)
    position, rotation = pose[:3, 3].copy(), pose[:3, :3].copy()
    step, velocity, accel, jk = np.empty(6), np.zeros(6), np.zeros(6), np.zeros(6)
    v_prev, a_prev = np.zeros(7), np.zeros(7)
    for k in range(1, n):
        for i in range(7):
            v = (q[k, i] - q[k - 1, i]) / dt
            a = (v - v_prev[i]) / dt
            # the bounds at the previous and the new position, as the certified stop checks them
            bound = min(upper[k - 1, i], upper[k, i]) if v > 0.0 else max(lower[k - 1, i], lower[k, i])
            worst[0] = max(worst[0], v / bound)
            worst[1] = max(worst[1], abs(a) / acceleration[i])
            worst[2] = max(worst[2], abs(a - a_prev[i]) / dt / jerk[i])
            v_prev[i], a_prev[i] = v, a
        chain_pose(q[k], placements, axes, frame, pose)
        for r in range(3):
            step[r] = pose[r, 3] - position[r]
        _rotation_step(pose, rotation, step)
        for g in range(2):
            sv = 0.0
            for r in range(3 * g, 3 * g + 3):
                vel = step[r] / dt
                acc = (vel - velocity[r]) / dt
                jk[r] = (acc - accel[r]) / dt
                sv += vel * vel
                velocity[r], accel[r] = vel, acc
            worst[0] = max(worst[0], math.sqrt(sv) / speed[g])
            for r in range(3 * g, 3 * g + 3):
                worst[1] = max(worst[1], abs(accel[r]) / cube_acceleration[r])
                worst[2] = max(worst[2], abs(jk[r]) / cube_jerk[r])
        position[:] = pose[:3, 3]
        rotation[:, :] = pose[:3, :3]
    return worst


@numba.njit(cache=True)
def _phase_plane(u, accel, ds):
    """ṡ² on the grid: from rest to rest, at most ``u`` (in place), |d(ṡ²)/ds| ≤ 2 accel."""
    u[0] = u[-1] = 0.0
    for k in range(1, u.shape[0]):  # forward: accelerate at most accel
        u[k] = min(u[k], u[k - 1] + 2.0 * accel * ds)
    for k in range(u.shape[0] - 2, -1, -1):  # backward: brake at most accel
        u[k] = min(u[k], u[k + 1] + 2.0 * accel * ds)
    return u


@numba.njit(cache=True)
def _poses(q, placements, axes, frame):
    """The end effector's pose (n, 4, 4) at every row of q (n, 7)."""
    out = np.empty((q.shape[0], 4, 4))
    for k in range(q.shape[0]):
        chain_pose(q[k], placements, axes, frame, out[k])
    return out


class JumpPlan:
    """The joint-space move to a jumped target (module doc), followed from ``start_time`` (s,
    the controller's clock at the step that built it, whose command is the move's command 1).

    ``q`` (n+1, 7): the commands, row 0 the start; ``v``, ``a``, ``jerk``: their backward
    differences (as :class:`qpik.preview.Preview`); ``poses`` (n+1, 4, 4): the end effector's
    pose at each; ``target``: the jumped-to pose."""

    def __init__(self, commands: np.ndarray, poses: np.ndarray, target: np.ndarray, start_time: float, dt: float):
        self.q = commands
        self.v = np.zeros_like(commands)
        self.v[1:] = np.diff(commands, axis=0) / dt
        self.a = np.zeros_like(commands)
        self.a[1:] = np.diff(self.v, axis=0) / dt
        self.jerk = np.zeros_like(commands)
        self.jerk[1:] = np.diff(self.a, axis=0) / dt
        self.poses, self.target, self.start_time, self.dt = poses, target.copy(), start_time, dt
        self.ticks = len(commands)

    @property
    def duration(self) -> float:
        """s from the start to the last command."""
        return (self.ticks - 1) * self.dt

    @classmethod
    def build(cls, ik: "StreamingIK", target: np.ndarray) -> "JumpPlan | None":
        """The plan from the controller's current state (at rest) to ``target``, or None when
        there is none (module doc), in one go."""
        return _run(cls.stages(ik, target))

    @classmethod
    def stages(cls, ik: "StreamingIK", target: np.ndarray) -> Generator[None, None, "JumpPlan | None"]:
        """:meth:`build` as stages of ≤ ~0.4 ms each, one per tick of the controller, which holds
        the arm meanwhile: the goal; a timing and its check (once more per slow-down, usually
        once or twice); the clearance and the poses. The plan starts at the controller's clock
        of the last stage, whose step emits its command 1 (so a jump waits 3–4 ms)."""
        q0 = ik.state.q.copy()
        goal = goal_configuration(ik, target)
        if goal is None:
            return None
        commands = yield from _move_stages(ik, q0, goal)
        if commands is None:
            return None
        yield
        if not _clear(ik, commands[::CLEARANCE_STRIDE]):
            return None
        chain = ik.certified.chain
        poses = _poses(commands, chain.placements, chain.axes, chain.frame)
        return cls(commands, poses, target, ik.time, ik.dt)

    def index(self, time: float) -> int:
        """The plan's command that the step at controller clock ``time`` (s) should emit (lost
        ticks, which the robot extrapolated, count: the clock includes their periods)."""
        return int(round((time - self.start_time) / self.dt)) + 1

    def write(self, k: int, target: np.ndarray, out: np.ndarray, aim: np.ndarray) -> None:
        """The posture table of step ``k`` into ``out`` (as :meth:`qpik.preview.Preview.write`,
        share 1) and the plan's pose of command k into ``aim``; past its end the target."""
        _write_table(k, self.q, self.v, self.a, self.jerk, out)
        out[P_SHARE] = 1.0
        aim[:, :] = self.poses[k] if k < self.ticks else target


def _clear(ik: "StreamingIK", Q: np.ndarray) -> bool:
    """Every configuration of Q keeps the self-collision and scene margins of ``ik``'s robot."""
    robot = ik.robot
    if ik.self_collision_checked:
        distances, _ = robot.self_collision_distance(Q)
        if np.min(distances) < robot.margins.self_collision:
            return False
    if ik.scene is not None and len(ik.scene):
        distances, _ = ik.scene.smallest_distance(robot, Q)
        if np.min(distances) < robot.margins.scene:
            return False
    return True


def jump_size(ik: "StreamingIK", target: np.ndarray) -> tuple[float, float]:
    """How far ``target`` (4×4) is from the pose of ``ik``'s last command: (m, rad)."""
    pose = ik.kin.fk(ik.state.q, ik.frame)
    turn = relative_rotation_log(np.ascontiguousarray(target[:3, :3]), np.ascontiguousarray(pose[:3, :3]))
    return float(np.linalg.norm(target[:3, 3] - pose[:3, 3])), float(np.linalg.norm(turn))


def warm_up_jump_kernels(ik: "StreamingIK") -> None:
    """Compile (or load) every kernel :meth:`JumpPlan.build` and :func:`jump_size` use, read
    only, so the first jump's tick does not pay for it (measured: loading one more cached
    overload of a kernel called with a non-contiguous slice cost the first jump's tick 6–10 ms)."""
    jump_size(ik, ik._target.copy())
    q = ik.state.q.copy()
    goal_configuration(ik, ik.kin.fk(q, ik.frame))
    lim = ik.bounds
    commands = synchronised_move(ik, q, np.clip(q + 0.01, lim.position_min, lim.position_max))
    if commands is not None:
        chain = ik.certified.chain
        poses = _poses(commands, chain.placements, chain.axes, chain.frame)
        _clear(ik, commands[::CLEARANCE_STRIDE])
        plan = JumpPlan(commands, poses, poses[-1], ik.time, ik.dt)
        plan.write(1, poses[-1], np.zeros((PREVIEW_ROWS, 7)), np.eye(4))
