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

**From a moving arm** (a target that jumps in one tick while the arm moves): the move is
superposed on the certified stop's plan, the brake b(t) the controller keeps verified after
every command (:mod:`qpik.limits.certified_stop`), which ends at rest at q_b:
q(t) = b(t) + s(t − d) Δ with Δ = q_goal − q_b (s = 0 before its start). The controller
follows b itself, exactly, while the move is planned (the d ticks of the stages), so the plan's
first d commands are the commands it emits; s is timed as above on the line q_b + s Δ and
the sum is checked and slowed (s only) the same way, from the arm's state (joint and Cartesian
velocity and acceleration) at the jump. The brake takes out the velocity the arm had while s
already drives it towards the goal, instead of the reference's straight line, which first has
to turn the flange's motion round at the Cartesian bounds. After the d ticks b eases from the
certified stop's caps to a share of the acceleration limits (BRAKE_SHARE, raised per joint
where the brake would outlast the move or leave the joint range), its acceleration brought
down, and at rest, at the stop's jerk caps scaled so that |M(q)| J keeps TORQUE_RATE_SHARE of
the recommended torque rate (M at the jump: unscaled, b's jerk alone made the arm exceed it,
the QP kept its torque rows and the arm left the plan — by 1.6 mm on a recorded FR3 case, and
where the reference then unlocked the plan was lost: 0.60 s to a target it now reaches in
0.37 s). The timing of s knows the brake: while joint i's brake acts, the move's s̈ leaves it
SHARE − shareᵢ of its bound where both push the same way (:func:`_brake_aware_acceleration`),
so the first timing usually passes its check instead of being slowed down once or twice.

The streaming controller follows the plan as it follows a :class:`qpik.preview.Preview` (the
plan's commands as its posture, the plan's pose as the aim): every row and the certified stop
are unchanged, so a plan that meets a limit the check above did not see costs lag, never a
limit. Units: rad, rad/s, rad/s², rad/s³, s; poses 4×4 in the base frame.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Generator
from typing import TYPE_CHECKING, Any

import numba
import numpy as np

from qpik.geometry import relative_rotation_log
from qpik.limits.certified_stop import REST_ACCELERATION, REST_VELOCITY, MAX_TICKS, _rotation_step, brake_step
from qpik.limits.chain import advance_trig, chain_pose, chain_pose_trig
from qpik.limits.kernels import velocity_bound
from qpik.preview import P_SHARE, PREVIEW_ROWS, _write_table
from qpik.tick_kernel import C_ACCELERATION, C_JERK, R_VELOCITY

if TYPE_CHECKING:
    from qpik.stream import StreamingIK

SHARE = 0.9  # of every joint and Cartesian bound the plan may use (the rest is the rows' room)
TORQUE_RATE_SHARE = 0.75  # of the recommended torque rate the M·Δ·s⃛ estimate may use
GOAL_ITERATIONS = 30
GOAL_CHUNK = 10  # Gauss–Newton iterations per planning tick (_goal_stages)
GOAL_TOLERANCE = (1e-7, 1e-6)  # m, rad: the goal's pose error when the IK has converged
GOAL_ROOM = 0.01  # rad: a goal joint stays this far inside the controller's range
LIMIT_ZONE = 0.3  # rad: inside this distance from a position limit the goal is pushed out
GRID = 250  # phase-plane samples of s
SPEED_STRIDE = 5  # the end effector's speed bound is evaluated on cells of this many of them
CLEARANCE_STRIDE = 10  # every this many commands of the move are checked for distances
MAX_DURATION = 10.0  # s: a longer move is not planned
MAX_SLOWDOWNS = 6
#: a move whose worst ratio to SHARE of a bound exceeds 1 by at most this passes: the phase plane
#: puts s̈ exactly on its bound, and rounding made such a move fail by 1e-10 and be slowed down
#: or dropped (measured, ``benchmarks/moving_jumps.py`` seed 5, FR3 case 6: no plan); 1e-6 of
#: SHARE is far inside the 10 % the rows keep
RATIO_TOLERANCE = 1e-6
#: a slow-down that leaves the check's factor above this power of the previous one ends the search
#: (no plan, the line takes over): slowing s by f takes a factor the move causes to 1/1.01, so
#: what stays is the brake's own at its switch (measured, FR3 seed 5 case 8 of
#: ``benchmarks/moving_jumps.py``: 1.0057 → 1.0056 → … over six slow-downs of 1.0–1.7 ms each)
STALLED = 0.75
TRIG_STEP = 3e-3  # rad: a joint step up to this carries the sines and cosines of _ratios forward exactly
TRIG_RESYNC = 64  # commands: _ratios recomputes them this often all the same (rounding does not accumulate)
#: from a moving arm: the ticks of the brake before the move's own timing starts when the first
#: timing passes — the jump's (goal and brake), the bounds', the timing's and its check's, each
#: ~0.2–0.6 ms of work beside the controller's own tick (measured pinned, ``benchmarks/planning_ticks.py``:
#: with the four in two ticks a planning tick took up to 1.9 ms, more than the 1 ms period); each
#: slow-down adds two (its timing's and its check's), a brake raised to outlast the move one
PLANNING_SHIFT = 4
BRAKE_SHARE = 0.2  # of the acceleration limits: the brake under a move from a moving arm, after the planning ticks
#: … raised per joint, up to this, where the brake would outlast the move (MoveStart.balanced_share),
#: with this room on the velocity each joint's brake must take out in the move's time
BRAKE_SHARE_MAX, BALANCE_ROOM = 0.5, 1.1
#: of the acceleration limits: the eased brake of a joint moving away from the goal (MoveStart.aim).
#: Measured on ``benchmarks/moving_jumps.py`` seeds 5 and 13 (development seeds), the sum of the
#: times to the target over 0.2 (BRAKE_SHARE) / 0.3 / 0.35 / 0.4 / 0.5 / 0.8: FR3 21.71 / 21.33 /
#: 21.32 / 21.56 / 21.72 / 22.95 s, Panda 21.26 / 21.10 / 21.12 / 21.17 / 21.32 / 22.34 s (an FR3
#: case whose joint 1 at 2 rad/s, 0.9 rad from its goal, braked at 0.2: a 1.9 rad move, 1.34 s, where the line took 0.93)
REVERSAL_SHARE = 0.3
#: the brake's own ratios (the room it leaves the move where it alone uses more than SHARE of a
#: bound) are evaluated over this many commands after the planning ticks, beyond them SHARE: the
#: excess is at the switch to the eased caps and while the arm is still fast, and a 1.4 s brake's
#: ratios cost its planning tick 0.56 ms (measured, FR3) — a shorter window only makes the check stricter
BRAKE_RATIO_TICKS = 250
#: the longest delay (ticks) of a moving plan's move behind its brake's switch (:func:`_switch_delay`)
SWITCH_DELAY_MAX = 30
SWITCH_RAMP_MAX = 200  # ticks: the brake's switch ramp is looked for this far after the shift


def goal_configuration(ik: "StreamingIK", target: np.ndarray, q_from: np.ndarray | None = None) -> np.ndarray | None:
    """The IK goal of ``target`` for the controller ``ik`` from ``q_from`` (default its current
    q; module doc, 1)."""
    return _run(_goal_stages(ik, target, q_from))


def _goal_stages(ik: "StreamingIK", target: np.ndarray,
                 q_from: np.ndarray | None = None) -> Generator[None, None, np.ndarray | None]:
    """:func:`goal_configuration` as stages of at most GOAL_CHUNK Gauss–Newton iterations each
    (~0.15 ms), so that a goal that does not converge (up to 2 × GOAL_ITERATIONS: ~0.5 ms each
    GOAL_ITERATIONS, measured pinned: the jump's tick took 1.0–1.1 ms where the target was out
    of reach) spreads over ticks. Minimise ½‖q − q_p‖² s.t. fk(q) = target; if that converges
    outside the range, a second pass from the solution clamped into it: every joint that was
    outside (or that a step would take past its range end, less GOAL_ROOM) is held there and the
    task solved with the others (its Jacobian column zeroed). None when neither converges within
    GOAL_ITERATIONS (converged goals took 4–29 iterations over 800 random 0.1–0.8 m targets
    from random starts, 4–7 on the moving jumps of ``benchmarks/moving_jumps.py``)."""
    b, chain = ik.bounds, ik.certified.chain
    q = np.array(ik.state.q if q_from is None else q_from, dtype=float)
    posture, target = ik.posture.copy(), np.ascontiguousarray(target, dtype=float)
    low, high = b.position_min + GOAL_ROOM, b.position_max - GOAL_ROOM
    held = np.zeros(7, dtype=np.bool_)
    for clamp in (False, True):
        done = 0
        while True:
            q, status = _goal_pass(q, posture, target, b.position_min, b.position_max, low, high, held, clamp,
                                   chain.placements, chain.axes, chain.frame, GOAL_CHUNK)
            done += GOAL_CHUNK
            if status != 0 or done >= GOAL_ITERATIONS:
                break
            yield
        if status != 1:
            return None
        if np.all(q > b.position_min) and np.all(q < b.position_max):
            return q
        if clamp:
            return None
        held[:] = (q < low) | (q > high)
        q = np.clip(q, low, high)
    return None


@numba.njit(cache=True)
def _goal_pass(q, posture, target, q_min, q_max, low, high, held, clamp, placements, axes, frame, iterations):
    """Up to ``iterations`` Gauss–Newton steps of :func:`_goal_stages`'s pass (``clamp``: with held
    joints, ``held`` updated in place); returns (q, status): 1 converged, −1 diverged (not
    finite), 0 neither yet."""
    pose, J = np.empty((4, 4)), np.empty((6, 7))
    e = np.empty(6)
    for _ in range(iterations):
        _pose_jacobian(q, placements, axes, frame, pose, J)
        e[:3] = target[:3, 3] - pose[:3, 3]
        e[3:] = relative_rotation_log(np.ascontiguousarray(target[:3, :3]), np.ascontiguousarray(pose[:3, :3]))
        if (math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2) < GOAL_TOLERANCE[0]
                and math.sqrt(e[3] ** 2 + e[4] ** 2 + e[5] ** 2) < GOAL_TOLERANCE[1]):
            return q, 1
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
            return q, -1
    return q, 0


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
    move = _run(_move_stages(ik, MoveStart.at_rest(q0), q1))
    return None if move is None else move[0]


class MoveStart:
    """Where a move starts: the arm's joint state ``q``, ``velocity``, ``acceleration`` (7,;
    zeros from rest) and, from a moving arm, the brake the move is superposed on (module doc):
    ``caps`` (A; J) (2, 7) of the certified stop's plan, which the controller follows for the
    first ``shift`` ticks (the planning ticks, at least PLANNING_SHIFT); after them the brake
    eases to ``share`` of the acceleration limits (per joint: BRAKE_SHARE, raised where the
    brake would outlast the move, :meth:`balanced_share`, and doubled, up to BRAKE_SHARE_MAX,
    where it would leave the joint range; it gives the move room; past that the kept caps) at
    the jerk caps ``eased_jerk`` (module doc). The move's check counts only the commands after
    the first ``shift``, whose backward differences need no state before the start: from rest
    they start from zeros, from a moving arm they are the controller's own."""

    def __init__(self, q, velocity, acceleration, caps=None, shift=0):
        self.q = np.array(q, dtype=float)
        self.velocity, self.acceleration = np.array(velocity, dtype=float), np.array(acceleration, dtype=float)
        self.caps, self.shift = caps, shift
        self.share = np.full(len(self.q), BRAKE_SHARE)  # of the acceleration limits, per joint, after shift
        self.eased_jerk = None  # the jerk caps of the eased brake (base())

    @property
    def moving(self) -> bool:
        return self.caps is not None

    @classmethod
    def at_rest(cls, q0: np.ndarray) -> "MoveStart":
        return cls(q0, np.zeros(7), np.zeros(7))

    @classmethod
    def from_motion(cls, ik: "StreamingIK", shift: int) -> "MoveStart":
        """From ``ik``'s state and the brake its certified stop keeps (module doc)."""
        s = ik.state
        return cls(s.q, s.v, s.a, ik.certified.caps.copy(), shift)

    def balanced_share(self, ik: "StreamingIK", duration: float) -> np.ndarray:
        """The eased brake's share (per joint, of the acceleration limits) that takes out each
        joint's velocity within ``duration`` (s, the move's): |vᵢ| / (Aᵢ · duration) ×
        BALANCE_ROOM, within [``share``, BRAKE_SHARE_MAX]. A plan ends when the later of its
        brake and its move does, and at BRAKE_SHARE a fast joint's brake outlasts the move
        (measured: FR3 joint 1 at 2 rad/s, a 1.1 s brake under a 0.9 s move)."""
        need = np.abs(self.velocity) / (ik.bounds.acceleration * max(duration, ik.dt)) * BALANCE_ROOM
        return np.maximum(self.share, np.minimum(need, BRAKE_SHARE_MAX))

    def aim(self, goal: np.ndarray) -> None:
        """Raise the eased brake's share to REVERSAL_SHARE for the joints whose velocity points
        away from ``goal``: their brake and the move push the same way, and a gentle brake
        carries them further away first (its rest beyond the goal by vᵢ²/(2 shareᵢ Aᵢ), which the
        move must then cover at its own velocity bound)."""
        away = self.velocity * (goal - self.q) < 0.0
        self.share[away] = np.maximum(self.share[away], REVERSAL_SHARE)

    def base(self, ik: "StreamingIK") -> np.ndarray:
        """The commands (m+1, 7) the move is superposed on, row 0 = q, ending at rest: q itself
        from rest; from a moving arm the kept brake for ``shift`` ticks, then the eased one
        (measured: at BRAKE_SHARE a joint near its range end made the eased brake leave the range,
        and the kept caps, full acceleration, left the move no room — six slow-downs of 1–2 ms
        each and no plan on a Panda case of ``benchmarks/moving_jumps.py`` seed 5)."""
        if not self.moving:
            return self.q[None]
        A, J = self.caps
        b = ik.bounds
        if self.eased_jerk is None:
            mass = np.abs(ik.kin.mass_matrix(self.q)) @ J
            rate = TORQUE_RATE_SHARE * ik.robot.safe_joint_limits.torque_rate_max
            self.eased_jerk = J * min(1.0, float(np.min(rate / np.maximum(mass, 1e-12))))
        while True:
            eased = np.minimum(A, self.share * b.acceleration)
            base = _brake(self.q.copy(), self.velocity.copy(), self.acceleration.copy(), A, J, eased,
                          self.eased_jerk, self.shift, ik.dt)
            outside = np.any(base < b.position_min, axis=0) | np.any(base > b.position_max, axis=0)
            if not np.any(outside):
                return base
            if np.all(self.share[outside] >= BRAKE_SHARE_MAX):
                break
            self.share[outside] = np.minimum(2.0 * self.share[outside], BRAKE_SHARE_MAX)
        return _brake(self.q.copy(), self.velocity.copy(), self.acceleration.copy(), A, J, A, J, self.shift, ik.dt)

    @staticmethod
    def commands(base: np.ndarray, s: np.ndarray, delta: np.ndarray, shift: int) -> np.ndarray:
        """b(k) + s(k − shift) Δ at every tick k (module doc), as long as the longer of the two."""
        n = max(len(base), shift + len(s))
        out = np.empty((n, 7))
        m = min(len(base), n)
        out[:m] = base[:m]
        out[m:] = base[-1]
        out[shift:shift + len(s)] += s[:, None] * delta
        out[shift + len(s):] += delta
        return out


@numba.njit(cache=True)
def _brake(q, v, a, A, J, eased, eased_jerk, shift, dt):
    """The commands (m+1, 7) of the brake from (q, v, a) until rest (the certified stop's rest
    thresholds; at most MAX_TICKS), row 0 = q: ``shift`` ticks with caps (A, J) — what the
    controller emits when it follows its certified stop (``CertifiedStop.follow``) — then with
    the acceleration caps ``eased`` and the jerk caps ``eased_jerk`` (≤ J), reached at that
    jerk: a joint braking harder than its eased cap keeps the cap max(eased, |a| − J̃ dt) until
    it is there (the brake clips its
    acceleration to the cap in one tick, so a cap dropped at once made a jerk of up to
    (|a| − eased)/dt: measured 1.6× the safe jerk bound on a recorded case, a command the
    controller's rows refused, which took the arm 1.5 mm off the plan)."""
    out = np.empty((MAX_TICKS + 1, q.shape[0]))
    out[0] = q
    caps = A.copy()
    n = 0
    while n < MAX_TICKS:
        if n >= shift and np.all(np.abs(v) <= REST_VELOCITY) and np.all(np.abs(a) <= REST_ACCELERATION):
            break
        if n >= shift:
            for i in range(q.shape[0]):
                caps[i] = max(eased[i], min(A[i], abs(a[i]) - eased_jerk[i] * dt))
        brake_step(q, v, a, caps, eased_jerk if n >= shift else J, dt)
        n += 1
        out[n] = q
    return out[:n + 1].copy()


def _move_stages(ik: "StreamingIK", start: MoveStart, q1: np.ndarray, base: np.ndarray | None = None,
                 tick: int = 1, clearance: bool = False) -> Generator[None, None, tuple[np.ndarray, np.ndarray] | None]:
    """:func:`synchronised_move` as stages, returning the commands and the end effector's pose
    at each (n+1, 4, 4), one stage per tick of a streaming controller (each ~0.1–0.4 ms pinned;
    ``benchmarks/planning_ticks.py``): the phase-plane bounds (on ``base``, ``start.base(ik)``
    if not given); per attempt, the timing; the check of the first half of its commands; the
    check of the second half (a failed half is the attempt's last stage); with ``clearance``,
    each half's every CLEARANCE_STRIDE-th command is also checked for distances once it passes
    (None if one is too close: module doc, 3). ``tick`` is the planning tick of the bounds'
    stage (JumpPlan.stages: the goal's came first).

    From a moving ``start`` the controller follows the kept brake while it plans, so an attempt
    timed in tick t is superposed on the brake kept for ``start.shift`` = t + 2 ticks (its
    plan is returned in tick t + 2); each slow-down thus costs two or three ticks more of it.
    The brake's own ratios (over BRAKE_RATIO_TICKS after the shift, ~0.1 ms) are computed again
    for every shift: its switch to the eased caps moves with it, from deeper in the kept brake
    (measured: the ratios of the first shift moved by the shift's change put 0.9 as the room at
    the new switch, where the brake alone used 0.93–0.97 of a bound, so every slow-down failed
    there and the plan was dropped — 22 of 400 moving jumps of seeds 30–39). Δ is recomputed
    exactly, and the move starts behind the brake's switch by :func:`_switch_delay`. A command outside the joint range, or a slow-down
    that leaves a half's factor above its previous factor to the power STALLED, ends the
    search. When the first timing's move ends before the brake does, that attempt is spent
    raising the brake's share (:meth:`MoveStart.balanced_share`) instead: the plan would end
    with the brake (measured on a fresh seed of ``benchmarks/moving_jumps.py``: the FR3's 90th
    percentile of the time to the target over ruckig's from 1.58 to 1.34×)."""
    b, dt = ik.bounds, ik.dt
    chain = ik.certified.chain
    base = start.base(ik) if base is None else base
    timing = _timing_bounds(ik, base[-1], q1)
    if timing is None:
        return None
    speed, accel, jerk, s_grid, delta = timing
    slow = 1.0
    balanced = not start.moving
    brake, brake_shift = None, -1  # the brake's own ratios (from a moving arm) and the shift they are for
    last = [math.inf, math.inf]  # the previous failed check's factor, per half of the commands
    # ``tick``: the planning tick that computes the bounds (JumpPlan.stages: the goal's ticks came before)
    for _ in range(MAX_SLOWDOWNS):
        yield
        tick += 1  # the timing's tick; its check's is the next, the plan is returned in the one after
        if start.moving and start.shift != tick + 2:
            start.shift = tick + 2
            base = start.base(ik)
            delta = q1 - base[-1]
        if start.moving:
            forward, backward = _brake_aware_acceleration(ik, s_grid, speed / slow, delta, base, start, slow)
        else:
            forward = backward = accel / slow**2
        s = _timing(s_grid, speed / slow, forward, backward, jerk / slow**3, dt)
        if s is None or len(s) * dt > MAX_DURATION:
            return None
        if not balanced:  # a brake that outlasts the move: braked harder from the next tick on (once)
            balanced = True
            if len(base) > start.shift + len(s):
                share = start.balanced_share(ik, (len(s) - 1) * dt)
                if np.any(share > start.share):
                    start.share = share
                    continue
        yield
        tick += 1
        if start.moving:
            if brake is None or brake_shift != start.shift:
                brake = _tick_ratios(ik, base[:start.shift + BRAKE_RATIO_TICKS + 1], chain)[0]
                brake_shift = start.shift
            room = _room(brake)
            s = np.concatenate([np.zeros(_switch_delay(ik, start, base, s, delta, room)), s])
        else:
            room = None
        q = start.commands(base, s, delta, start.shift)
        if start.moving and (np.any(q < b.position_min) or np.any(q > b.position_max)):
            return None
        middle = len(q) // 2  # the check's second half (and its clearance) runs in the next tick
        half = 0
        ratio, first = _worst_ratios(ik, q, chain, start, room, 0, middle)
        factor = _factor(ratio)
        if factor <= 1.0 + RATIO_TOLERANCE:
            if clearance and not _clear(ik, q[0:middle:CLEARANCE_STRIDE]):
                return None
            yield
            tick += 1
            half = 1
            ratio, second = _worst_ratios(ik, q, chain, start, room, middle, len(q))
            factor = _factor(ratio)
            if factor <= 1.0 + RATIO_TOLERANCE:
                if clearance and not _clear(ik, q[middle + (-middle) % CLEARANCE_STRIDE::CLEARANCE_STRIDE]):
                    return None
                return q, np.concatenate([first, second])
        if factor > last[half] ** STALLED:  # the slow-down did not help: the excess is not the move's
            return None
        last[half] = factor
        slow *= factor * 1.01
    return None


def _factor(ratio: np.ndarray) -> float:
    """The slow-down of s that brings worst ratios (velocity, acceleration, jerk) to 1."""
    return max(ratio[0], math.sqrt(ratio[1]), ratio[2] ** (1.0 / 3.0))


def _timing_bounds(ik: "StreamingIK", q0: np.ndarray, q1: np.ndarray):
    """The phase-plane bounds of the line q0 + s (q1 − q0) (module doc, 2): (ṡ_max on the grid,
    s̈_max, s⃛_max, the grid, Δ); None when q1 is q0."""
    b = ik.bounds
    delta = q1 - q0
    span = np.maximum(np.abs(delta), 1e-12)
    if np.max(np.abs(delta)) < 1e-9:
        return None
    s_grid = np.linspace(0.0, 1.0, GRID)
    lower, upper = _velocity_bounds(ik, q0 + s_grid[:, None] * delta)
    along = np.where(delta > 0, upper, -lower)  # (GRID, 7): the bound in the direction of motion
    speed = SHARE * np.minimum(np.min(along / span, axis=1), _cartesian_speed_bound(ik, q0, delta, s_grid))
    accel = SHARE * np.min(b.acceleration / span)
    mass = np.maximum(np.abs(ik.kin.mass_matrix(q0) @ delta), np.abs(ik.kin.mass_matrix(q1) @ delta))
    jerk = min(SHARE * np.min(b.jerk / span),
               TORQUE_RATE_SHARE * np.min(ik.robot.safe_joint_limits.torque_rate_max / np.maximum(mass, 1e-12)))
    return speed, accel, jerk, s_grid, delta


def _cartesian_speed_bound(ik: "StreamingIK", q0: np.ndarray, delta: np.ndarray, s_grid: np.ndarray) -> np.ndarray:
    """ṡ_max(s) (1/s) of the end effector's speed on the line q0 + s Δ: the reference's locked
    speed bounds (m/s, rad/s) over the end effector's chord speed per unit of s (m, rad) between
    poses every SPEED_STRIDE grid points, each grid point given its cell's. The chord
    underestimates the speed where the path curves within a cell; the check of the timed move
    sees what it misses (before, only that check saw the Cartesian speed, and slowed the whole
    move by its worst ratio)."""
    table, chain = ik.cartesian_table, ik.certified.chain
    samples = np.unique(np.append(np.arange(0, len(s_grid), SPEED_STRIDE), len(s_grid) - 1))
    Q = np.ascontiguousarray(q0 + s_grid[samples, None] * delta)
    cells = _chord_bound(Q, s_grid[samples], table[R_VELOCITY, 0], table[R_VELOCITY, 3], chain.placements,
                         chain.axes, chain.frame)
    which = np.clip(np.searchsorted(samples, np.arange(len(s_grid)), side="right") - 1, 0, len(cells) - 1)
    return cells[which]


@numba.njit(cache=True)
def _chord_bound(Q, s, v_max, w_max, placements, axes, frame):
    """Per cell between consecutive rows of Q (at path parameters s): min(v_max/‖Δp‖, w_max/‖Δθ‖)·Δs
    (1/s), Δp and Δθ the end effector's translation and rotation (base frame) over the cell."""
    pose, before = np.empty((4, 4)), np.empty((4, 4))
    step = np.empty(6)
    out = np.empty(Q.shape[0] - 1)
    chain_pose(Q[0], placements, axes, frame, before)
    for k in range(1, Q.shape[0]):
        chain_pose(Q[k], placements, axes, frame, pose)
        ds = s[k] - s[k - 1]
        linear = math.sqrt((pose[0, 3] - before[0, 3]) ** 2 + (pose[1, 3] - before[1, 3]) ** 2
                           + (pose[2, 3] - before[2, 3]) ** 2)
        _rotation_step(pose, before[:3, :3], step)
        angular = math.sqrt(step[3] ** 2 + step[4] ** 2 + step[5] ** 2)
        out[k - 1] = min(v_max * ds / max(linear, 1e-15), w_max * ds / max(angular, 1e-15))
        before[:, :] = pose
    return out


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


def _timing(s_grid: np.ndarray, speed: np.ndarray, forward: float | np.ndarray, backward: float | np.ndarray,
            jerk: float, dt: float) -> np.ndarray | None:
    """s at every tick (n+1,), 0 → 1 from rest to rest: the phase-plane profile under ṡ ≤ speed(s),
    s̈ ≤ forward and −s̈ ≤ backward (1/s², one bound or one per grid cell), its acceleration
    smoothed to |s⃛| ≤ jerk by a moving average.

    Between grid points u = ṡ² is linear in s, so s̈ = (u₊ − u)/(2 Δs) is constant there: each
    cell lasts 2 Δs/(ṡ + ṡ₊) and s is sampled on it exactly (a quadratic in time). The
    sampled s̈ is piecewise constant with |s̈| ≤ accel, so the moving average of w ticks has
    |s⃛| ≤ 2 accel/(w dt) ≤ jerk."""
    ds = s_grid[1] - s_grid[0]
    cells = len(s_grid) - 1
    forward, backward = (np.broadcast_to(np.asarray(x, dtype=float), (cells,)) for x in (forward, backward))
    u, t_grid = _profile(s_grid, speed, forward, backward)
    if u is None:
        return None
    rate = np.sqrt(u)
    n = int(math.ceil(t_grid[-1] / dt))
    t = np.minimum(np.arange(n + 1) * dt, t_grid[-1])
    i = np.clip(np.searchsorted(t_grid, t, side="right") - 1, 0, len(s_grid) - 2)
    tau = t - t_grid[i]
    s = s_grid[i] + rate[i] * tau + 0.5 * (u[i + 1] - u[i]) / (2.0 * ds) * tau**2
    s = np.minimum(s, 1.0)
    s[-1] = 1.0
    width = max(1, int(math.ceil(2.0 * max(np.max(forward), np.max(backward)) / (jerk * dt))))
    padded = np.concatenate([np.zeros(width), s, np.ones(width)])
    smooth = np.convolve(padded, np.ones(width) / width, mode="valid")
    smooth[smooth < 1e-15] = 0.0  # the average of equal entries is not always bit-exact
    smooth[smooth > 1.0 - 1e-12] = 1.0
    first = int(np.argmax(smooth > 0.0)) - 1
    last = len(smooth) - int(np.argmax(smooth[::-1] < 1.0))
    return smooth[max(first, 0):last + 1]


def _profile(s_grid: np.ndarray, speed: np.ndarray, forward: np.ndarray,
             backward: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
    """The phase-plane pass of :func:`_timing`: (ṡ² on the grid, the time at each grid point (s));
    (None, …) when ṡ is zero inside (a speed bound of zero)."""
    ds = s_grid[1] - s_grid[0]
    u = np.maximum(_phase_plane(speed**2, np.ascontiguousarray(forward), np.ascontiguousarray(backward), ds), 0.0)
    rate = np.sqrt(u)
    if np.any(rate[1:] + rate[:-1] <= 0.0):
        return None, s_grid
    return u, np.concatenate([[0.0], np.cumsum(2.0 * ds / (rate[1:] + rate[:-1]))])


def _brake_aware_acceleration(ik: "StreamingIK", s_grid: np.ndarray, speed: np.ndarray, delta: np.ndarray,
                              base: np.ndarray, start: MoveStart, slow: float) -> tuple[np.ndarray, np.ndarray]:
    """(s̈_max, −s̈_min) per grid cell (1/s²) of a move superposed on the brake ``base`` (module doc),
    slowed by ``slow``: each joint may use SHARE of its acceleration bound Aᵢ, less the brake's
    share where the two push the same way — joint i's brake accelerates against its velocity vᵢ
    until it rests at Tᵢ, the move along sign(Δᵢ) while s̈ > 0 and against it while s̈ < 0 — so
    on a cell the move reaches before Tᵢ (timed by a first pass with every such joint reduced)
    s̈ ≤ (SHARE − shareᵢ) Aᵢ/|Δᵢ| when sign(vᵢ) = −sign(Δᵢ), −s̈ ≤ the same when sign(vᵢ) =
    sign(Δᵢ), and SHARE Aᵢ/|Δᵢ| otherwise. Measured on ``benchmarks/moving_jumps.py`` seed 13:
    with SHARE Aᵢ throughout nearly every move needed one or two slow-downs (a planning tick
    each), its first check 1.22× over (0.9 + 0.2 of a bound); with the reduced bound throughout,
    moves were up to 13 % slower where the brake is over or pushes the other way; with the
    brake's acceleration tick by tick instead of its share (its switch and its stop included),
    the moves of two seeds were 0.4–2.7 % slower in all."""
    b, dt, k0 = ik.bounds, ik.dt, start.shift
    span = np.maximum(np.abs(delta), 1e-12)
    scale = b.acceleration / span / slow**2
    full = SHARE * scale
    reduced = (SHARE - start.share) * scale
    rests = _rest_ticks(base, k0) * dt  # Tᵢ (s)
    way = np.sign(base[min(k0 + 1, len(base) - 1)] - base[k0]) * np.sign(delta)  # −1: the brake pushes along Δ
    along, against = np.where(way < 0, reduced, full), np.where(way > 0, reduced, full)
    cells = len(s_grid) - 1
    u, t_grid = _profile(s_grid, speed, np.full(cells, along.min()), np.full(cells, against.min()))
    if u is None:
        return np.full(cells, full.min()), np.full(cells, full.min())
    braking = t_grid[:-1, None] < rests[None, :]  # (cells, 7)
    forward, backward = np.where(braking, along, full).min(axis=1), np.where(braking, against, full).min(axis=1)
    # the first pass (every braking joint reduced throughout) is slower than the move these bounds
    # time, which reaches a cell sooner, while the brake still acts: the cells the second pass
    # reaches before Tᵢ are braking too (measured: a Panda move decelerated joint 2 at 0.6 of its
    # bound, with its brake at 0.37, 18 ms before that brake rested — the check 1.073× over)
    u, t_fast = _profile(s_grid, speed, forward, backward)
    if u is None:
        return forward, backward
    braking |= t_fast[:-1, None] < rests[None, :]
    return np.where(braking, along, full).min(axis=1), np.where(braking, against, full).min(axis=1)


def _switch_delay(ik: "StreamingIK", start: MoveStart, base: np.ndarray, s: np.ndarray, delta: np.ndarray,
                  room: np.ndarray) -> int:
    """The ticks (≥ 0) by which the move s (its first command at ``base``'s command k0 =
    ``start.shift``) must start later so that its commands pass the check (:func:`_worst_ratios`,
    ``room``: its room per command of ``base``) while the brake's acceleration comes down from
    the certified stop's caps to its eased ones after k0 (at the eased jerk, ~10–30 ms from up to
    the full bound). The move's timing leaves a braking joint SHARE − shareᵢ, which is its room
    once the brake is at its eased cap, not during that ramp, and does not see the end effector's
    acceleration there. Measured: with four planning ticks of the kept brake (0.92 of joint 4's
    bound at the switch) a recorded FR3 move used 0.996 of it 17 ms in and the end effector
    exceeded the brake's own acceleration ratio 5 ms in (the check 1.106× over, no plan after a
    slow-down). The first d from 0 up whose commands over the ramp pass; if none up to
    SWITCH_DELAY_MAX does, the one that comes closest (the check then slows the move down)."""
    A, dt, k0 = ik.bounds.acceleration, ik.dt, start.shift
    if k0 < 3 or len(base) < k0 + 2:
        return 0
    end = min(len(base), k0 + SWITCH_RAMP_MAX)
    brake = np.abs(base[k0:end] - 2.0 * base[k0 - 1:end - 1] + base[k0 - 2:end - 2]) / dt**2 / A  # at k0, k0+1, …
    eased = brake <= start.share * (1.0 + RATIO_TOLERANCE)
    ramp = int(np.max(np.where(eased.any(axis=0), np.argmax(eased, axis=0), len(brake))))
    if ramp == 0:
        return 0
    window = ramp + 3
    segment = np.empty((window + 3, 7))
    m = min(len(base), k0 + window) - (k0 - 3)
    segment[:m] = base[k0 - 3:k0 - 3 + m]
    segment[m:] = base[-1]
    limit = np.full((window, 3), SHARE)
    inside = max(0, min(window, len(room) - k0))
    limit[:inside] = room[k0:k0 + inside]
    chain = ik.certified.chain
    best, least = 0, math.inf
    for d in range(SWITCH_DELAY_MAX + 1):
        q = segment.copy()
        n = min(window - d, len(s))
        if n > 0:
            q[3 + d:3 + d + n] += s[:n, None] * delta
            q[3 + d + n:] += s[n - 1] * delta if n < len(s) else delta
        worst = float(np.max(_tick_ratios(ik, q, chain)[0][3:] / limit))
        if worst <= 1.0 + RATIO_TOLERANCE:
            return d
        if worst < least:
            best, least = d, worst
    return best
    accel = np.abs(base[k0:] - 2.0 * base[k0 - 1:-1] + base[k0 - 2:-2]) / dt**2  # at commands k0, k0+1, …
    over = np.maximum(accel - eased, 0.0)
    down = np.argmax(over <= 1e-9, axis=0)  # per joint: the first tick at its eased cap
    ramp = int(down.max())
    if ramp == 0:
        return out
    over[np.arange(len(over))[:, None] >= down[None, :]] = 0.0
    first = np.floor(t_grid[:-1] / dt).astype(int)
    last = np.ceil(t_grid[1:] / dt).astype(int)
    for c in np.flatnonzero(first < ramp):
        out[c] = over[first[c]:min(last[c], ramp) + 1].max(axis=0)
    return out


@numba.njit(cache=True)
def _rest_ticks(base, k0):
    """Per joint: the ticks after command ``k0`` of ``base`` (m+1, 7) until its last step."""
    rests = np.zeros(base.shape[1])
    for i in range(base.shape[1]):
        for k in range(base.shape[0] - 1, k0, -1):
            if base[k, i] != base[k - 1, i]:
                rests[i] = k - k0
                break
    return rests


def _room(brake: np.ndarray) -> np.ndarray:
    """The room per command (n, 3: velocity, acceleration, jerk; of the bounds, ≥ SHARE) that
    :func:`_worst_ratios` leaves a move superposed on a brake whose own ratios
    (:func:`_tick_ratios`) are ``brake``: the brake's own where it uses more than SHARE."""
    return np.maximum(SHARE, brake)


def _worst_ratios(ik: "StreamingIK", q: np.ndarray, chain, start: MoveStart, room: np.ndarray | None,
                  lo: int = 0, hi: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The move's worst share (velocity, acceleration, jerk) of SHARE × its bounds, on the
    validator's 1 kHz backward differences: joints (the position-dependent velocity bounds at
    each command) and end effector — its speed against the reference's locked bound, its
    acceleration and jerk per base axis against the Cartesian rows' cube (what the QP keeps:
    a norm bound of L/√3 would cost a move along one axis √3 more than the rows ask); the
    differences start from ``start``'s velocities and accelerations. The commands the
    controller emits itself (the first ``start.shift``) do not count, and where the brake
    alone (under a move from a moving arm; ``room``: :func:`_room`) uses more than SHARE of a
    bound at a tick, the move may use as much as it does there: the arm is already doing that.
    Also returns the end effector's poses at the commands (:func:`_tick_ratios`). Only commands
    ``lo`` to ``hi`` (default all) are checked and posed: the differences of command lo need the
    three before it, which are evaluated but not counted."""
    hi = len(q) if hi is None else hi
    before = min(lo, 3)
    moved, poses = _tick_ratios(ik, q[lo - before:hi], chain)
    moved, poses = moved[before:], poses[before:]
    limit = np.full(moved.shape, SHARE)
    if room is not None and len(room) > lo:
        inside = min(len(room), hi) - lo
        limit[:inside] = room[lo:lo + inside]
    counted = max(start.shift + 1 - lo, 0)
    return np.max((moved / limit)[counted:], axis=0, initial=0.0), poses


def _tick_ratios(ik: "StreamingIK", q: np.ndarray, chain) -> tuple[np.ndarray, np.ndarray]:
    """Per command (n, 3): its largest ratio of velocity, acceleration and jerk to the bounds of
    :func:`_worst_ratios`, differenced from rest before q[0] (row 0: zeros); and the end
    effector's pose (n, 4, 4) at each command."""
    b = ik.bounds
    lower, upper = _velocity_bounds(ik, q)
    table = ik.cartesian_table
    limits = np.array([table[R_VELOCITY, 0], table[R_VELOCITY, 3]])
    poses = np.empty((q.shape[0], 4, 4))
    ratios = _ratios(q, lower, upper, b.acceleration, b.jerk, chain.placements, chain.axes, chain.frame, limits,
                     table[C_ACCELERATION], table[C_JERK], ik.dt, poses)
    return ratios, poses


@numba.njit(cache=True)
def _ratios(q, lower, upper, acceleration, jerk, placements, axes, frame, speed, cube_acceleration, cube_jerk, dt,
            poses):
    """Per command (n, 3): (velocity, acceleration, jerk), the largest ratio of each to its
    bound over the joints and the end effector: translation and rotation speed (norms) against
    ``speed`` (2,), acceleration and jerk per base axis against ``cube_acceleration`` and
    ``cube_jerk`` (6,: per axis, translation then rotation). The differences start from rest.
    The end effector's pose at each command goes to ``poses`` (n, 4, 4); the joints' sines and
    cosines are carried from command to command by angle addition (:func:`advance_trig`, exact
    to rounding for steps ≤ TRIG_STEP rad) and recomputed every TRIG_RESYNC commands and after
    a larger step (measured: 0.18 ms for a 625-command move with its poses, 0.24 ms without
    them when each pose was evaluated directly; ratios within 5e-10 of the direct evaluation's)."""
    n = q.shape[0]
    worst = np.zeros((n, 3))
    sin, cos, dq = np.empty(7), np.empty(7), np.empty(7)
    for i in range(7):
        sin[i], cos[i] = math.sin(q[0, i]), math.cos(q[0, i])
    pose = poses[0]
    chain_pose_trig(sin, cos, placements, axes, frame, pose)
    position, rotation = pose[:3, 3].copy(), pose[:3, :3].copy()
    step, velocity, accel, jk = np.empty(6), np.zeros(6), np.zeros(6), np.zeros(6)
    v_prev, a_prev = np.zeros(7), np.zeros(7)
    for k in range(1, n):
        w = worst[k]
        exact = k % TRIG_RESYNC == 0
        for i in range(7):
            dq[i] = q[k, i] - q[k - 1, i]
            exact = exact or abs(dq[i]) > TRIG_STEP
            v = dq[i] / dt
            a = (v - v_prev[i]) / dt
            # the bounds at the previous and the new position, as the certified stop checks them
            bound = min(upper[k - 1, i], upper[k, i]) if v > 0.0 else max(lower[k - 1, i], lower[k, i])
            if v != 0.0:  # a zero bound (a joint at the end of the FR3's curve) admits no motion its way
                w[0] = max(w[0], v / bound if bound != 0.0 else math.inf)
            w[1] = max(w[1], abs(a) / acceleration[i])
            w[2] = max(w[2], abs(a - a_prev[i]) / dt / jerk[i])
            v_prev[i], a_prev[i] = v, a
        if exact:
            for i in range(7):
                sin[i], cos[i] = math.sin(q[k, i]), math.cos(q[k, i])
        else:
            advance_trig(sin, cos, dq)
        pose = poses[k]
        chain_pose_trig(sin, cos, placements, axes, frame, pose)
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
            w[0] = max(w[0], math.sqrt(sv) / speed[g])
            for r in range(3 * g, 3 * g + 3):
                w[1] = max(w[1], abs(accel[r]) / cube_acceleration[r])
                w[2] = max(w[2], abs(jk[r]) / cube_jerk[r])
        position[:] = pose[:3, 3]
        rotation[:, :] = pose[:3, :3]
    return worst


@numba.njit(cache=True)
def _phase_plane(u, forward, backward, ds):
    """ṡ² on the grid: from rest to rest, at most ``u`` (in place), d(ṡ²)/ds ≤ 2 forward[k] and
    −d(ṡ²)/ds ≤ 2 backward[k] on cell k (between grid points k and k + 1)."""
    u[0] = u[-1] = 0.0
    for k in range(1, u.shape[0]):  # forward: accelerate at most forward
        u[k] = min(u[k], u[k - 1] + 2.0 * forward[k - 1] * ds)
    for k in range(u.shape[0] - 2, -1, -1):  # backward: brake at most backward
        u[k] = min(u[k], u[k + 1] + 2.0 * backward[k] * ds)
    return u


class JumpPlan:
    """The joint-space move to a jumped target (module doc), followed from ``start_time`` (s,
    the controller's clock at the step whose command is the move's command 1).

    ``q`` (n+1, 7): the commands, row 0 the start; ``v``, ``a``, ``jerk``: their backward
    differences (as :class:`qpik.preview.Preview`), from rest before row 0 — from a moving
    arm the rows the controller uses come after the brake's first ticks, whose differences are
    its own; ``poses`` (n+1, 4, 4): the end effector's pose at each; ``target``: the
    jumped-to pose."""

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
        self._velocity, self._acceleration = np.empty(6), np.empty(6)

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
    def stages(cls, ik: "StreamingIK", target: np.ndarray,
               moving: bool = False) -> Generator[None, None, "JumpPlan | None"]:
        """:meth:`build` as stages of ~0.1–0.5 ms each, one per tick of the controller, which holds
        the arm meanwhile — or, ``moving``, follows its certified stop (module doc): the goal
        (GOAL_CHUNK iterations per tick) and the brake; the phase-plane bounds; a timing; the
        check and clearance of the first half of its commands; of the second (the last three
        once more per slow-down, usually none; :func:`_move_stages`). From rest the plan starts at the
        controller's clock of the last stage, whose step emits its command 1 (so a jump waits
        5–6 ms, more per slow-down); from a moving arm at the clock of the jump, whose step emitted the brake's first command: the
        brake's commands so far are the plan's (None if the ticks counted differ, e.g. after a
        lost packet)."""
        clock = ik.time
        start = MoveStart.from_motion(ik, PLANNING_SHIFT) if moving else MoveStart.at_rest(ik.state.q)
        goal_stages, goal_ticks = _goal_stages(ik, target), 1  # 1 unless the goal takes more iterations
        while True:
            try:
                next(goal_stages)
            except StopIteration as done:
                goal = done.value
                break
            goal_ticks += 1
            yield
        if goal is None:
            return None
        start.shift += goal_ticks - 1
        if moving:
            start.aim(goal)
        base = start.base(ik)
        yield
        move = yield from _move_stages(ik, start, goal, base, tick=goal_ticks, clearance=True)
        if move is None:
            return None
        commands, poses = move
        if not moving:
            return cls(commands, poses, target, ik.time, ik.dt)
        if int(round((ik.time - clock) / ik.dt)) != start.shift:
            return None
        return cls(commands, poses, target, clock, ik.dt)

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


    def hold_reference(self, k: int, reference) -> None:
        """Put ``reference`` (:class:`qpik.reference.CartesianReference`) on the plan's command
        k − 1, locked, before step k (while k − 1 is a command of the plan): its update then
        lands on the plan's pose k, which the plan's check keeps within the locked bounds. The
        reference follows the plan, not the arm: an arm a little off the plan (a torque row, a
        refused command) is led back onto it, where a reference left to itself would unlock and
        approach the plan's poses at its gentle bounds, falling further behind (a move from a
        moving arm, whose brake can meet the recommended torque rate, lagged its plan by
        0.07 rad that way)."""
        j = k - 1
        if j < 0 or j >= self.ticks:
            return
        pose = self.poses[j]
        _motion_at(self.poses, j, self.dt, self._velocity, self._acceleration)
        reference.position[:], reference.rotation[:, :] = pose[:3, 3], pose[:3, :3]
        reference.velocity[:], reference.acceleration[:] = self._velocity, self._acceleration
        reference.last_target[:, :] = pose
        reference.target_velocity[:] = self._velocity
        reference.has_last, reference.locked = True, True


@numba.njit(cache=True)
def _motion_at(poses, j, dt, velocity, acceleration):
    """The backward differences at pose j of the poses (n, 4, 4) into ``velocity`` and
    ``acceleration`` (6: [m/s; rad/s], [m/s²; rad/s²], rotation in the base frame, as the
    validator takes them), from rest before pose 0."""
    velocity[:] = 0.0
    acceleration[:] = 0.0
    if j == 0:
        return
    before = np.zeros(6)
    if j >= 2:
        _difference(poses[j - 1], poses[j - 2], dt, before)
    _difference(poses[j], poses[j - 1], dt, velocity)
    for r in range(6):
        acceleration[r] = (velocity[r] - before[r]) / dt


@numba.njit(cache=True)
def _difference(pose, previous, dt, out):
    """[Δp; log(R R₋ᵀ)]/dt of two 4×4 poses into out (6)."""
    for r in range(3):
        out[r] = (pose[r, 3] - previous[r, 3]) / dt
    _rotation_step(pose, previous[:3, :3], out)
    for r in range(3, 6):
        out[r] /= dt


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
    move = _run(_move_stages(ik, MoveStart.at_rest(q), np.clip(q + 0.01, lim.position_min, lim.position_max)))
    if move is not None:
        commands, poses = move
        _clear(ik, commands[::CLEARANCE_STRIDE])
        plan = JumpPlan(commands, poses, poses[-1], ik.time, ik.dt)
        plan.write(1, poses[-1], np.zeros((PREVIEW_ROWS, 7)), np.eye(4))
        for k in (1, 2, 3):
            plan.hold_reference(k, copy.deepcopy(ik.reference))
    _rest_ticks(MoveStart.from_motion(ik, PLANNING_SHIFT).base(ik), PLANNING_SHIFT)
