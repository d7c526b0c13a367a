"""The certified stop: no command is emitted unless a verified way to rest follows it.

Recursive feasibility by construction, instead of margins that usually suffice. Every tick:

1. the QP proposes the next command c (state q, v, a as the robot differences it);
2. the stop that would follow c is simulated tick by tick — every joint braking with the
   discrete jerk-limited brake :func:`qpik.limits.kernels.brake_jerk_scalar` under its own
   caps (A_i, J_i) — and every command of it, c included, is checked with the validator's
   1 kHz backward differences against every necessary condition at the SAFE limits:
   joint position (the controller's own range: elbow-flip cut included), velocity (the FR3's
   position-dependent bounds at the previous and the new position), acceleration, jerk,
   joint 3's elbow limits, and the end effector's translation and rotation velocity,
   acceleration and jerk (norms, with the Cartesian history of the commands already sent),
   and, with distance rows, every capsule pair's distance (:mod:`qpik.limits.stop_distance`);
3. if c and its stop pass, c is emitted and the caps (A, J) are kept: that stop is now the
   plan. If not, the commands between the plan's next one p (one :func:`brake_step` with the
   kept caps from the previous command) and c are tried, c_λ = p + λ (c − p) for λ in
   :data:`BLEND` (largest first), each with its own stop verified the same way: the brake
   with the kept caps (the plan continued: for λ → 0 it is the plan itself); the first that
   passes is emitted (``recover``). If none does (or no QP solution exists), the controller
   emits p.

Induction: the plan kept at tick k was verified from the state of tick k, so its command for
tick k+1 passes every check, and the rest of it — the same brake with the same caps from the
new state, computed with the same arithmetic — is again a verified plan. At the start the arm
is at rest inside the limits: "stay" is the plan. So every emitted command meets every
checked condition, whatever the QP, its solvers or the target do.

The caps make the brake Cartesian-friendly: for a duration T and a ramp τ = T/5,
A_i = clip(max(|v_i|/T, |a_i|), floor, A_max,i), J_i = clip(A_i/τ, floor, J_max,i): every joint
decelerates in proportion to its speed, so q̈ ≈ −q̇/T and the flange's acceleration is
≈ −ẋ/T + J̇q̇ rather than a sum of full-limit joint brakes. The first duration tried is
T* = max(‖ẋ‖/(½ A_t), ‖ω‖/(½ A_r)) (the last command's Cartesian velocity against half the
translation / rotation acceleration limits; clipped to 10 ms … 1 s), then multiples of it
(:data:`LADDER`, starting from the one that verified last): shorter brakes harder (it keeps
position limits), longer gentler (it keeps Cartesian ones); the first that verifies is kept.
After a stop fails on a distance only shorter ones are tried (a longer one drifts further); a
stop whose nominal length T (1 + 1/RAMP) exceeds the work left is skipped.
Why blend: the three commands — previous, p and c — share the previous state, and one tick
is linear in its jerk (a = a⁻ + j dt, v = v⁻ + a dt, q = q⁻ + v dt), so c_λ is the command of
the jerk j_p + λ (j_c − j_p). Following p outright swings the jerk from the QP's to the
brake's and back when the next tick's QP command passes: a refused tick between two
accepted ones is a jerk pulse of the full limit, i.e. a torque-rate pulse
(M_ii · 5000 rad/s³ ≫ the recommended 1000 Nm/s on joints 1–4; ``make demo`` showed 5.2×
the recommended torque rate next to the body and the table before the blend).
The check costs one compiled FK per tick of the stop: ~T* long, so proportional to speed.
Its work per tick is capped (:data:`WORK_BUDGET` simulated ticks over all stops tried in the
tick, the QP's command's and the blends', and
:data:`qpik.limits.stop_distance.EVALUATION_BUDGET` exact distance evaluations, likewise):
past the cap the command is refused and the kept plan followed — never unverified, only
more cautious — so a tick's time stays bounded near obstacles and at high joint speeds.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from qpik.geometry import so3_log_kernel
from qpik.limits.chain import Chain, advance_trig, chain_pose_trig
from qpik.limits.kernels import brake_jerk_scalar, brakeable_upper_scalar, velocity_bound
from qpik.limits.stop_distance import EVALUATION_BUDGET, StopDistances, distance_failure

#: braking durations tried, as multiples of T* (module doc); the ramp is τ = T/RAMP
LADDER = np.array([1.0, 0.4, 2.5, 0.15, 6.0])
RAMP = 5.0
CARTESIAN_SHARE = 0.5  # T*: the flange's speed over this share of the Cartesian acceleration limit
DURATION_MIN, DURATION_MAX = 0.01, 1.0  # s: T* is clipped to these
CAP_FLOOR = 0.02  # the caps' floor, as a share of the joint's acceleration / jerk limit
MAX_TICKS = 2000  # a stop still moving after this many ticks (2 s at 1 kHz) is not certified
REST_VELOCITY, REST_ACCELERATION = 1e-9, 1e-6  # rad/s, rad/s²: the stop is over below both
ROUNDING = 1e-9  # relative allowance on each bound for the last digits of the arithmetic

#: what failed, by code (index); 0 is success
FAILURES = ("", "joint position", "joint velocity", "joint acceleration", "joint jerk",
            "Cartesian translation velocity", "Cartesian translation acceleration", "Cartesian translation jerk",
            "Cartesian rotation velocity", "Cartesian rotation acceleration", "Cartesian rotation jerk",
            "not at rest within the horizon", "distance", "over the per-tick work budget")
DISTANCE, BUDGET = 12, 13  # failure codes: a pair below its floor (qpik.limits.stop_distance); too much work
#: simulated stop ticks per tick, every stop tried together (~0.4 µs each): past it the
#: command is refused — the kept plan is followed instead, which is safe, just cautious
WORK_BUDGET = 700
#: the shares λ of the way from the plan's next command to a refused QP command that are
#: tried, largest first, each with the kept caps (module doc). Fuzzer seeds 7000–7039
#: (115k ticks): the plan followed on 2049 ticks without blends, 1012 with these (1250 with
#: 0.75, 0.5, 0.25, 0.1; 1210 with those and the ladder after the kept caps)
BLEND = (0.8, 0.6, 0.4, 0.2, 0.1, 0.05)


class CertifiedStop:
    """The stop check of one controller and the plan it keeps.

    ``bounds`` (:class:`qpik.limits.joint.JointMotionBounds`): the joint range, caps and
    velocity-bound sides; ``cartesian`` (:class:`qpik.robot.CartesianLimits`, the safe ones);
    ``kinematics`` and ``frame_id``: the chain whose end effector is checked; ``reserve``: the
    share of the limits of the second escalation level (the reserve tier's); ``distance_rows``
    (:class:`qpik.limits.distance.DistanceRows` or None): the pairs the stop keeps apart."""

    def __init__(self, bounds, cartesian, kinematics, frame_id: int, dt: float, reserve: float, distance_rows=None):
        self.dt = dt
        self.chain = Chain(kinematics, frame_id)
        self.joint = np.ascontiguousarray(np.stack([bounds.position_min, bounds.position_max, bounds.velocity_cap,
                                                    bounds.acceleration, bounds.jerk]))
        self.sides = bounds.sides
        self.has_curve = bounds.has_curve
        self.cartesian = np.array([cartesian.translation_velocity_max, cartesian.translation_acceleration_max,
                                   cartesian.translation_jerk_max, cartesian.rotation_velocity_max,
                                   cartesian.rotation_acceleration_max, cartesian.rotation_jerk_max])
        self.caps = np.stack([CAP_FLOOR * bounds.acceleration, CAP_FLOOR * bounds.jerk])  # the plan: (A, J), (2, 7)
        # a joint whose caps do not stop it inside its range gets the envelope's, then the
        # reserve tier's, then the full limits (each level: (A; J), (2, 7))
        self.escalation = np.ascontiguousarray(np.stack([
            np.stack([bounds.envelope_deceleration, bounds.envelope_jerk]),
            np.stack([reserve * bounds.acceleration, reserve * bounds.jerk]),
            np.stack([bounds.acceleration, bounds.jerk])]))
        self.entry = 0  # the ladder entry that verified last
        self._candidate_caps = np.empty((2, 7))
        self._scratch = np.empty((10, 7))
        self._trajectory = np.empty((MAX_TICKS + 1, 7))  # the stop's joint positions, one row per tick
        self.distances = StopDistances(distance_rows) if distance_rows is not None else None
        d = self.distances
        if d is None:  # no pairs: empty tables of the right types
            self._distance_arguments = (False, np.zeros((4, 7)), np.zeros(1, dtype=np.int64), np.zeros((1, 8)),
                                        np.zeros((0, 3), dtype=np.int64), np.zeros((1, 7)),
                                        np.zeros(0), np.zeros(1, dtype=np.int64),
                                        np.zeros((1, 16)), np.empty((9, 4, 4)), np.empty((1, 3)),
                                        np.empty((1, 3)), np.empty((5, 7)))
        else:
            self._distance_arguments = (True, d.dh, d.cap_frame, d.cap_geometry, d.pairs, d.lever, d.pair_margin,
                                        d.kinds, d.params, d.frames, d.w0, d.w1, d.work)
        self.pair = -1  # the pair of the last distance failure
        self.rescued = False  # the plan is a stop verified at the spec limits (:meth:`rescue`)
        self.budget = np.array([WORK_BUDGET, EVALUATION_BUDGET], dtype=np.int64)  # left in this tick
        self.check_work = self.recover_work = 0  # simulated stop ticks of this tick's check and recovery
        self._plan = np.empty((3, 7))  # the plan's next command (q; v; a)
        self._candidate = np.empty((3, 7))

    def check(self, q, v, a, q_prev, a_prev, history) -> tuple[int, int]:
        """Verify the command (q, v, a) — after the previous command q_prev with acceleration
        a_prev and the Cartesian ``history`` of the commands so far — and the stop after it,
        the first check of a tick (it gets the tick's whole work budget). On success the stop
        becomes the plan. Returns (failure code, tick of the failure: 0 is the command itself)
        of the last ladder entry tried; (0, n) on success."""
        self.budget[:] = WORK_BUDGET, EVALUATION_BUDGET
        self.recover_work = 0
        result = self._certify(q, v, a, q_prev, a_prev, history)
        self.check_work = WORK_BUDGET - int(self.budget[0])
        return result

    def _certify(self, q, v, a, q_prev, a_prev, history) -> tuple[int, int]:
        h = history
        code, tick, entry, self.pair = certify(q, v, a, q_prev, a_prev, h.position, h.rotation, h.velocity,
                                               h.acceleration, self.dt, self.joint, self.sides, self.has_curve,
                                               self.escalation, self.cartesian, self.chain.placements, self.chain.axes,
                                               self.chain.frame, LADDER, self.entry, self._candidate_caps,
                                               self._scratch, self._trajectory, self.budget, *self._distance_arguments)
        if code == 0:
            self.caps[:] = self._candidate_caps
            self.entry = entry
            self.rescued = False
        return code, tick

    def rescue(self, spec_stop: "CertifiedStop", q, v, a, q_prev, a_prev, history) -> bool:
        """After a lost packet, when no stop verifies from the robot's extrapolation (q, v, a) at
        the safe limits: a stop verified by ``spec_stop`` (the same check at the robot's spec
        limits, inside the safety margins) becomes the plan. The robot's constant-acceleration
        extrapolation of a joint braking hard next to a range end can leave no stop within the
        safe jerk (FR3 joint 6 inside its zero-velocity zone above q_min: braking at 9.8 rad/s²
        when the packet was lost, it must shed 9.8 rad/s² within the next tick, which 4900 rad/s³
        does not quite do and 5000 does); the validator judges at the spec. Returns whether one
        verified (``rescued`` stays True until a command verifies at the safe limits again)."""
        if spec_stop.check(q, v, a, q_prev, a_prev, history)[0]:
            return False
        self.caps[:] = spec_stop.caps
        self.rescued = True
        return True

    def recover(self, q, v, a, q_prev, v_prev, a_prev, history) -> float:
        """After :meth:`check` refused the command (q, v, a), which followed (q_prev, v_prev,
        a_prev): try c_λ = p + λ (c − p) for λ in :data:`BLEND` (module doc), each with the
        kept caps, within what is left of the tick's budget. Writes the first
        that verifies into (q, v, a), its stop becoming the plan, and returns λ; returns 0.0
        (q, v, a untouched) when none does."""
        p = self._plan
        p[0], p[1], p[2] = q_prev, v_prev, a_prev
        brake_step(p[0], p[1], p[2], self.caps[0], self.caps[1], self.dt)
        h = history
        left = int(self.budget[0])
        share = self._blend(q, v, a, q_prev, a_prev, h)
        self.recover_work = left - int(self.budget[0])
        return share

    def _blend(self, q, v, a, q_prev, a_prev, h) -> float:
        p, c = self._plan, self._candidate
        for share in BLEND:
            c[0], c[1], c[2] = p[0] + share * (q - p[0]), p[1] + share * (v - p[1]), p[2] + share * (a - p[2])
            code, _, _ = certify_with_caps(c[0], c[1], c[2], q_prev, a_prev, h.position, h.rotation, h.velocity,
                                           h.acceleration, self.dt, self.joint, self.sides, self.has_curve,
                                           self.cartesian, self.chain.placements, self.chain.axes, self.chain.frame,
                                           self.caps, self._scratch, self._trajectory, self.budget,
                                           *self._distance_arguments)
            if code == 0:
                q[:], v[:], a[:] = c[0], c[1], c[2]
                return share
            if code == BUDGET:
                break
        return 0.0

    def warm_up(self, q, v, a, position, rotation, velocity, acceleration) -> None:
        """Compile (or load) the kernels with step()'s argument layouts, on copies: the plan
        kept is untouched."""
        certify(q.copy(), v.copy(), a.copy(), q.copy(), a.copy(), position.copy(), rotation.copy(), velocity.copy(),
                acceleration.copy(), self.dt, self.joint, self.sides, self.has_curve, self.escalation, self.cartesian,
                self.chain.placements, self.chain.axes, self.chain.frame, LADDER, 0, self._candidate_caps.copy(),
                self._scratch.copy(), self._trajectory.copy(), self.budget.copy(), *self._distance_arguments)
        certify_with_caps(q.copy(), v.copy(), a.copy(), q.copy(), a.copy(), position.copy(), rotation.copy(),
                          velocity.copy(), acceleration.copy(), self.dt, self.joint, self.sides, self.has_curve,
                          self.cartesian, self.chain.placements, self.chain.axes, self.chain.frame, self.caps.copy(),
                          self._scratch.copy(), self._trajectory.copy(), self.budget.copy(), *self._distance_arguments)
        brake_step(q.copy(), v.copy(), a.copy(), self.caps[0].copy(), self.caps[1].copy(), self.dt)

    def describe(self, code: int) -> str:
        """What failed, by code (the pair's names for a distance)."""
        if code == DISTANCE and self.distances is not None and self.pair >= 0:
            return f"distance {self.distances.names[self.pair]} below its margin"
        return FAILURES[code]

    def follow(self, q, v, a) -> None:
        """One tick of the plan from (q, v, a), in place."""
        brake_step(q, v, a, self.caps[0], self.caps[1], self.dt)


@numba.njit(cache=True)
def brake_step(q, v, a, A, J, dt):
    """One tick of the joints' brake with caps A (rad/s²), J (rad/s³), in place:
    a' = a + j dt, v' = v + a' dt, q' = q + v' dt with j = brake_jerk(v, a, A, J)."""
    for i in range(q.shape[0]):
        a[i] += brake_jerk_scalar(v[i], a[i], A[i], J[i], dt) * dt
        v[i] += a[i] * dt
        q[i] += v[i] * dt


@numba.njit(cache=True)
def stop_caps(q, v, a, T, A_max, J_max, cap, sides, has_curve, escalation, out):
    """The caps (A; J) of the stop of duration T (s), ramp T/RAMP (module doc) into ``out``
    (2, 7); a joint that would not stop inside its range and under its velocity bounds (the
    braking predicate of :mod:`qpik.limits.braking`, both sides) under them takes the first
    ``escalation`` level
    (levels × 2 × 7) under which it does."""
    for i in range(v.shape[0]):
        A = min(max(max(abs(v[i]) / T, abs(a[i])), CAP_FLOOR * A_max[i]), A_max[i])
        J = min(max(A * RAMP / T, CAP_FLOOR * J_max[i]), J_max[i])
        for level in range(escalation.shape[0] + 1):
            if level > 0:
                A, J = max(A, escalation[level - 1, 0, i]), max(J, escalation[level - 1, 1, i])
            if _brakeable(i, q[i], v[i], a[i], A, J, cap[i], sides, has_curve):
                break
        out[0, i], out[1, i] = A, J


@numba.njit(cache=True)
def _brakeable(i, q, v, a, A, J, cap, sides, has_curve):
    """Joint i's brake from (q, v, a) with caps (A, J) stops inside both sides of its range,
    under its velocity cap and (FR3) curve."""
    up = brakeable_upper_scalar(q, v, a, A, J, sides[0, 0, i], cap, sides[1, 0, i], sides[2, 0, i], sides[3, 0, i],
                                has_curve[0, i])
    return up and brakeable_upper_scalar(-q, -v, -a, A, J, sides[0, 1, i], cap, sides[1, 1, i], sides[2, 1, i],
                                         sides[3, 1, i], has_curve[1, i])


@numba.njit(cache=True)
def _joint_failure(q, v, a, q_prev, a_prev, dt, joint, side_offset, side_gain, side_reference, has_curve, lo_prev,
                   hi_prev):
    """The first failing joint condition of one command (module doc), 0 if none. ``lo_prev``,
    ``hi_prev``: the velocity bounds at the previous position, replaced by those at q. A joint
    outside its range (a start inside the safety margin) may stay or move back, never further."""
    cap = joint[2]
    slack = 1.0 + ROUNDING
    for i in range(q.shape[0]):
        if not ((joint[0, i] < q[i] or q[i] >= q_prev[i]) and (q[i] < joint[1, i] or q[i] <= q_prev[i])):
            return 1
        lo_new = velocity_bound(1, i, q[i], cap, side_offset, side_gain, side_reference, has_curve)
        hi_new = velocity_bound(0, i, q[i], cap, side_offset, side_gain, side_reference, has_curve)
        lo, hi = max(lo_prev[i], lo_new), min(hi_prev[i], hi_new)
        lo_prev[i], hi_prev[i] = lo_new, hi_new
        if v[i] > hi * slack + 1e-15 or v[i] < lo * slack - 1e-15:
            return 2
        if abs(a[i]) > joint[3, i] * slack:
            return 3
        if abs(a[i] - a_prev[i]) > joint[4, i] * dt * slack:
            return 4
    return 0


@numba.njit(cache=True)
def _rotation_step(pose, rotation, out):
    """log(R Rₖᵀ) (rad, base frame) of the pose's rotation R against ``rotation`` into out[3:6],
    written out without allocation; the robust log only near π."""
    c00 = pose[0, 0] * rotation[0, 0] + pose[0, 1] * rotation[0, 1] + pose[0, 2] * rotation[0, 2]
    c11 = pose[1, 0] * rotation[1, 0] + pose[1, 1] * rotation[1, 1] + pose[1, 2] * rotation[1, 2]
    c22 = pose[2, 0] * rotation[2, 0] + pose[2, 1] * rotation[2, 1] + pose[2, 2] * rotation[2, 2]
    c21 = pose[2, 0] * rotation[1, 0] + pose[2, 1] * rotation[1, 1] + pose[2, 2] * rotation[1, 2]
    c12 = pose[1, 0] * rotation[2, 0] + pose[1, 1] * rotation[2, 1] + pose[1, 2] * rotation[2, 2]
    c02 = pose[0, 0] * rotation[2, 0] + pose[0, 1] * rotation[2, 1] + pose[0, 2] * rotation[2, 2]
    c20 = pose[2, 0] * rotation[0, 0] + pose[2, 1] * rotation[0, 1] + pose[2, 2] * rotation[0, 2]
    c10 = pose[1, 0] * rotation[0, 0] + pose[1, 1] * rotation[0, 1] + pose[1, 2] * rotation[0, 2]
    c01 = pose[0, 0] * rotation[1, 0] + pose[0, 1] * rotation[1, 1] + pose[0, 2] * rotation[1, 2]
    sx, sy, sz = 0.5 * (c21 - c12), 0.5 * (c02 - c20), 0.5 * (c10 - c01)
    sine2 = sx * sx + sy * sy + sz * sz
    cosine = 0.5 * (c00 + c11 + c22 - 1.0)
    if cosine > 0.0 and sine2 < 1e-4:  # angle < 0.01 rad: angle/sin(angle) by its series (error < 1e-17)
        scale = 1.0 + sine2 * (1.0 / 6.0 + sine2 * (3.0 / 40.0 + sine2 * 5.0 / 112.0))
        out[3], out[4], out[5] = sx * scale, sy * scale, sz * scale
        return
    sine = math.sqrt(sine2)
    angle = math.atan2(sine, cosine)
    if math.pi - angle < 1e-3:
        C = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                C[i, j] = pose[i, 0] * rotation[j, 0] + pose[i, 1] * rotation[j, 1] + pose[i, 2] * rotation[j, 2]
        out[3:6] = so3_log_kernel(C)
        return
    scale = 1.0 + angle * angle / 6.0 if angle < 1e-4 else angle / sine
    out[3], out[4], out[5] = sx * scale, sy * scale, sz * scale


@numba.njit(cache=True)
def _cartesian_failure(pose, position, rotation, velocity, acceleration, dt, limits, v):
    """Push ``pose`` onto the Cartesian history (in place, as the validator differences it;
    ``v`` (6,) is scratch) and return the first failing Cartesian condition, 0 if none."""
    for r in range(3):
        v[r] = pose[r, 3] - position[r]
    _rotation_step(pose, rotation, v)
    slack = (1.0 + ROUNDING) ** 2  # squared norms against squared limits: no square roots
    rate = 1.0 / dt  # products, not quotients: ~3× cheaper, and the last-digit difference is inside ROUNDING
    for g in range(2):
        sv = sa = sj = 0.0
        for r in range(3 * g, 3 * g + 3):
            vel = v[r] * rate
            acc = (vel - velocity[r]) * rate
            jerk = (acc - acceleration[r]) * rate
            sv += vel * vel
            sa += acc * acc
            sj += jerk * jerk
            acceleration[r] = acc
            velocity[r] = vel
        if sv > limits[3 * g] ** 2 * slack:
            return 5 + 3 * g
        if sa > limits[3 * g + 1] ** 2 * slack:
            return 6 + 3 * g
        if sj > limits[3 * g + 2] ** 2 * slack:
            return 7 + 3 * g
    for r in range(3):
        position[r] = pose[r, 3]
        for c in range(3):
            rotation[r, c] = pose[r, c]
    return 0


@numba.njit(cache=True)
def _stop_failure(q, v, a, q_prev, a_prev, position, rotation, velocity, acceleration, caps, dt, joint, sides,
                  has_curve, cartesian, placements, axes, frame, scratch, pose, cart, trajectory, limit):
    """Check the command (q, v, a) and the brake with ``caps`` after it, on copies (scratch
    (10, 7); pose (4, 4); cart (4, 6): the Cartesian history's copy and scratch); the joint
    positions go to ``trajectory`` (row k: tick k); at most ``limit`` ticks are simulated.
    Returns (failure code, tick)."""
    qk, vk, ak, qp, ap, sin, cos, step, lo, hi = (scratch[0], scratch[1], scratch[2], scratch[3], scratch[4],
                                                  scratch[5], scratch[6], scratch[7], scratch[8], scratch[9])
    n = q.shape[0]
    cap = joint[2]
    side_offset, side_gain, side_reference = sides[1], sides[2], sides[3]
    for i in range(n):
        qk[i], vk[i], ak[i], qp[i], ap[i] = q[i], v[i], a[i], q_prev[i], a_prev[i]
        sin[i], cos[i] = math.sin(q[i]), math.cos(q[i])
        lo[i] = velocity_bound(1, i, q_prev[i], cap, side_offset, side_gain, side_reference, has_curve)
        hi[i] = velocity_bound(0, i, q_prev[i], cap, side_offset, side_gain, side_reference, has_curve)
    P, V, Acc, tmp = cart[0, :3], cart[1], cart[2], cart[3]
    P[:] = position
    V[:] = velocity
    Acc[:] = acceleration
    R = pose[:3, :3].copy()
    R[:, :] = rotation
    for tick in range(MAX_TICKS + 1):
        if tick > limit:
            return BUDGET, tick
        trajectory[tick] = qk
        code = _joint_failure(qk, vk, ak, qp, ap, dt, joint, side_offset, side_gain, side_reference, has_curve, lo, hi)
        if code:
            return code, tick
        chain_pose_trig(sin, cos, placements, axes, frame, pose)
        code = _cartesian_failure(pose, P, R, V, Acc, dt, cartesian, tmp)
        if code:
            return code, tick
        resting = True
        for i in range(n):
            if abs(vk[i]) > REST_VELOCITY or abs(ak[i]) > REST_ACCELERATION:
                resting = False
                break
        if resting:
            return 0, tick
        for i in range(n):
            qp[i], ap[i] = qk[i], ak[i]
        brake_step(qk, vk, ak, caps[0], caps[1], dt)
        for i in range(n):
            step[i] = qk[i] - qp[i]
        advance_trig(sin, cos, step)
    return 11, MAX_TICKS


@numba.njit(cache=True)
def certify(q, v, a, q_prev, a_prev, position, rotation, velocity, acceleration, dt, joint, sides, has_curve,
            escalation, cartesian, placements, axes, frame, ladder, first, caps_out, scratch, trajectory, budget,
            has_distances, dh, cap_frame, cap_geometry, pairs, lever, pair_margin, kinds, params, frames,
            w0, w1, work_d):
    """Try the durations T* · ladder[k] from k = ``first`` on (module doc); the caps of the first
    stop that verifies go to ``caps_out``. ``budget`` (simulated ticks, exact distance
    evaluations) left in this tick: what is used is taken from it. Returns (failure code,
    tick, entry, pair): code 0 on success; pair ≥ 0 names the pair of a distance failure."""
    code, tick, pair = BUDGET, 0, -1  # nothing tried (every entry too long for the budget) is a refusal
    pose, cart = np.empty((4, 4)), np.empty((4, 6))
    speed = math.sqrt(velocity[0] ** 2 + velocity[1] ** 2 + velocity[2] ** 2)
    spin = math.sqrt(velocity[3] ** 2 + velocity[4] ** 2 + velocity[5] ** 2)
    T_star = max(speed / (CARTESIAN_SHARE * cartesian[1]), spin / (CARTESIAN_SHARE * cartesian[4]))
    T_star = min(max(T_star, DURATION_MIN), DURATION_MAX)
    work = WORK_BUDGET - budget[0]  # the budget's arithmetic below counts from the tick's start
    evaluations = EVALUATION_BUDGET - budget[1]
    drift_limit = np.inf  # after a distance failure only shorter stops are tried (they drift less)
    for k in range(ladder.shape[0]):
        entry = (first + k) % ladder.shape[0]
        if ladder[entry] >= drift_limit:
            continue
        if T_star * ladder[entry] * (1.0 + 1.0 / RAMP) > (WORK_BUDGET - work) * dt:
            continue  # its nominal length T (1 + 1/RAMP) would not fit in the work left: try the others
        stop_caps(q, v, a, T_star * ladder[entry], joint[3], joint[4], joint[2], sides, has_curve, escalation, caps_out)
        code, tick = _stop_failure(q, v, a, q_prev, a_prev, position, rotation, velocity, acceleration, caps_out, dt,
                                   joint, sides, has_curve, cartesian, placements, axes, frame, scratch, pose, cart,
                                   trajectory, WORK_BUDGET - work)
        work += tick + 1
        budget[0] = max(WORK_BUDGET - work, 0)
        if code == 0 and has_distances:
            at, pair, used = distance_failure(trajectory, tick + 1, q_prev, dh, cap_frame, cap_geometry, pairs,
                                              lever, pair_margin, kinds, params, frames, w0, w1, work_d,
                                              EVALUATION_BUDGET - evaluations)
            evaluations += used
            budget[1] = EVALUATION_BUDGET - evaluations
            if at == -2:
                code, tick = BUDGET, 0
            elif at >= 0:
                code, tick = DISTANCE, at
        if code == 0:
            return 0, tick, entry, -1
        if tick == 0 or code == BUDGET or work >= WORK_BUDGET:  # the command itself fails, or out of budget
            return code, tick, entry, pair
        if code == DISTANCE:
            drift_limit = ladder[entry]
    return code, tick, first, pair


@numba.njit(cache=True)
def certify_with_caps(q, v, a, q_prev, a_prev, position, rotation, velocity, acceleration, dt, joint, sides, has_curve,
                      cartesian, placements, axes, frame, caps, scratch, trajectory, budget,
                      has_distances, dh, cap_frame, cap_geometry, pairs, lever, pair_margin, kinds, params, frames,
                      w0, w1, work_d):
    """The command (q, v, a) and the brake with the given ``caps`` after it (no ladder), within
    ``budget`` (as :func:`certify`, used work taken from it). Returns (failure code, tick, pair)."""
    if budget[0] <= 0:
        return BUDGET, 0, -1
    pose, cart = np.empty((4, 4)), np.empty((4, 6))
    code, tick = _stop_failure(q, v, a, q_prev, a_prev, position, rotation, velocity, acceleration, caps, dt,
                               joint, sides, has_curve, cartesian, placements, axes, frame, scratch, pose, cart,
                               trajectory, budget[0] - 1)
    budget[0] = max(budget[0] - (tick + 1), 0)
    pair = -1
    if code == 0 and has_distances:
        at, pair, used = distance_failure(trajectory, tick + 1, q_prev, dh, cap_frame, cap_geometry, pairs,
                                          lever, pair_margin, kinds, params, frames, w0, w1, work_d, budget[1])
        budget[1] -= used
        if at == -2:
            code, tick = BUDGET, 0
        elif at >= 0:
            code, tick = DISTANCE, at
    return code, tick, pair
