"""StreamingIK's compiled tick: one call before the QP, one after it, one after the new pose.

A 1 kHz controller written in Python spends its time in the interpreter, not in arithmetic:
composed from small numpy calls the tick cost ~150 Python-level calls (~100 µs). Here the
per-tick math is composed in compiled code instead. It is *not* re-implemented: the kernels
of the modules that own and document it are called —

* :func:`qpik.limits.kernels.joint_box`: the intervals on Δ (rad) of every joint, with the
  stopping envelope (:mod:`qpik.limits.joint`);
* :func:`qpik.limits.cartesian._row_bounds`: the Cartesian velocity/acceleration/jerk rows
  on J Δ (m, rad);
* :func:`qpik.reference._reference_step`: the jerk-limited reference chasing the target;
* :func:`qpik.limits.torque.torque_rows`: the soft torque and torque-rate rows;
* :func:`qpik.qp.fill_tick_problem`: the scaled QP arrays;
* :func:`qpik.limits.kernels.brake_jerk_scalar`: the joints' brake.

Per tick (module doc of :mod:`qpik.stream` for the control law): Pinocchio evaluates the
pose, Jacobian, inertia and bias torque at the zero-jerk prediction q₀ = q + (v + a dt) dt,
:func:`prepare_tick` builds the QP, the solver runs, :func:`finish_tick` clips the solution
into the exact joint intervals and advances the command state (q, v, a) in place, Pinocchio
evaluates the new command's pose and torque, and :func:`record_tick` appends that pose to
the Cartesian history the validator differences.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from qpik.geometry import pose_distance, relative_rotation_log
from qpik.limits.cartesian import CARTESIAN_ROWS, _push, _row_bounds, row_frames
from qpik.limits.kernels import brake_jerk_scalar, joint_box
from qpik.limits.torque import torque_rows
from qpik.preview import P_A, P_JERK, P_Q, P_SHARE, P_V
from qpik.qp import fill_tick_problem, smallest_singular_value
from qpik.reference import _reference_step

TRACK, BRAKE = 0, 1  # prepare_tick modes
# status bits returned by prepare_tick
INCONSISTENT = 1  # the joint limits contradicted each other at this state; relaxed (joint.py)
RESTRICTED = 2  # the stopping envelope cut at least one joint's interval
CARTESIAN_CONTRADICT = 4  # Cartesian rows contradicted each other; their midpoint was kept
LOCKED = 8  # the reference landed on the target (deadbeat)
RESEEDED = 16  # the arm had fallen behind the reference; it was re-seeded from the arm

RETURN_LEVER = 0.1  # m: the flange's angular speed counts as its linear speed at this radius (posture return)
LIMIT_PUSH = 10.0  # the limit zone's push per rad of depth (the posture's full pull, J_POSTURE_RETURN = 1: 1 per rad)
# rows of the per-joint parameter table ``joint`` (each (7,))
(J_REACH, J_ACCELERATION, J_POSITION_MIN, J_POSITION_MAX, J_VELOCITY_CAP, J_ENVELOPE_DECELERATION,
 J_ENVELOPE_JERK, J_JERK, J_SCALE, J_POSTURE, J_POSTURE_WEIGHT, J_TORQUE_MAX, J_TORQUE_RATE_MAX,
 J_RATE_SCALE, J_POSTURE_RETURN) = range(15)
N_JOINT_ROWS = 15
# entries of the scalar parameter vector ``tuning``
(T_DT, T_SCALE_REF, T_REF_POSITION_GAIN, T_REF_VELOCITY_GAIN, T_RESEED_POSITION, T_RESEED_ORIENTATION,
 T_POSTURE, T_SINGULAR_DAMPING, T_SINGULAR_THRESHOLD, T_POSTURE_BANDWIDTH, T_TORQUE_SLACK_REPORTED,
 T_LIMIT_ZONE, T_RETURN_SPEED, T_PREVIEW) = range(14)
N_TUNING = 14
# rows of ``cartesian`` ((9, 6): per axis [x, y, z, rx, ry, rz]): the QP rows' bounds, the
# reference's locked bounds and its approach bounds
(C_VELOCITY, C_ACCELERATION, C_JERK, R_VELOCITY, R_ACCELERATION, R_JERK, R_APPROACH_VELOCITY,
 R_APPROACH_ACCELERATION, R_APPROACH_JERK) = range(9)


@numba.njit(cache=True)
def hold_target(target, held, previous, distance):
    """Copy the validated 4×4 ``target`` into ``held`` (the controller keeps its own copy: a
    caller may reuse its array), what ``held`` was into ``previous``; return whether any entry
    moved by more than ``distance``."""
    moved = False
    for r in range(4):
        for c in range(4):
            moved = moved or abs(target[r, c] - held[r, c]) > distance
            previous[r, c] = held[r, c]
            held[r, c] = target[r, c]
    return moved


@numba.njit(cache=True)
def _clipped_norms(x, bound, out):
    """out = x with each group (linear, angular) scaled down to norm ≤ bound[3g]."""
    for g in range(2):
        norm = math.sqrt(x[3 * g] ** 2 + x[3 * g + 1] ** 2 + x[3 * g + 2] ** 2)
        scale = min(1.0, bound[3 * g] / norm) if norm > 0.0 else 1.0
        for i in range(3 * g, 3 * g + 3):
            out[i] = x[i] * scale


@numba.njit(cache=True)
def predict(q, v, a, dt, q0, v0):
    """Zero-jerk prediction: q₀ = q + (v + a dt) dt (rad), v₀ = v + a dt (rad/s), written to q0, v0."""
    for i in range(q.shape[0]):
        v0[i] = v[i] + a[i] * dt
        q0[i] = q[i] + v0[i] * dt


@numba.njit(cache=True)
def prepare_tick(mode, q, v, a, pose0, J, M, tau_free, torque_prev, target,
                 ref_position, ref_rotation, ref_velocity, ref_acceleration, ref_last_target, ref_target_velocity,
                 ref_has_last, ref_locked,
                 hist_position, hist_rotation, hist_velocity, hist_acceleration,
                 joint, sides, has_curve, tables, grid, cartesian, frames, task_weights, tuning, enforce_torque,
                 preview, P, qv, A, lo, hi, lower, upper, restricted):
    """Build this tick's QP in the preallocated arrays P, qv, A, lo, hi (see :mod:`qpik.qp`);
    write the joint intervals on Δ (rad) to lower/upper and the envelope-cut joints to
    ``restricted``. Returns the status bits (module constants).

    ``mode`` TRACK: if the last command's pose is further from the reference than the
    re-seed tolerance (m, rad), the reference restarts there with the command's Cartesian
    velocity and acceleration (scaled down to its locked norm bounds); then it moves one tick towards
    ``target``; the task is its pose error e = [p_ref − p₀; log(R_ref R₀ᵀ)] (m, rad) at
    the prediction; the posture proposal is the third-order null-space law
    jerk = −3ω a − 3ω² v − ω³ (r (q − q_posture) − LIMIT_PUSH · depth) (clipped to the jerk
    box) × dt³: velocity and acceleration damped at the bandwidth ω (rad/s), the position
    pulled back to the posture with the fraction r (J_POSTURE_RETURN: 1 is the critically
    damped pull, smaller returns slowly) while the flange moves — r rises linearly to 1 as the
    last command's flange speed |v| + RETURN_LEVER·|ω| falls from T_RETURN_SPEED (m/s) to 0,
    so a held target settles at the full bandwidth — and pushed LIMIT_PUSH × how deep q is inside the
    zone (tuning T_LIMIT_ZONE, rad) next to a position limit (signed: away from it), weighted
    w_posture + w_singular (1 − σ_min/σ_0)² below σ_0 (σ_min of J_p, m/rad). With tuning
    T_PREVIEW set, the posture is the previewed joint trajectory instead (:mod:`qpik.preview`;
    ``preview`` (PREVIEW_ROWS, 7): its state before this tick, the jerk of its next command and
    the share s of it): jerk = s (j* − 3ω (a − a*) − 3ω² (v − v*) − ω³ (q − q*)) + (1 − s) × the
    law above.
    ``mode`` BRAKE: no task; the proposal is one tick of the joints' brake, weight 1.
    ``pose0``, ``J`` (6×7, base frame), ``M`` (upper triangle), ``tau_free`` (Nm): Pinocchio
    at the prediction; ``torque_prev`` (Nm): the last command's torque."""
    n = q.shape[0]
    dt = tuning[T_DT]
    flags = 0
    if mode == TRACK:
        pos_gap, rot_gap = pose_distance(ref_position, ref_rotation, hist_position, hist_rotation)
        if pos_gap > tuning[T_RESEED_POSITION] or rot_gap > tuning[T_RESEED_ORIENTATION]:
            flags |= RESEEDED
            ref_locked = False  # the arm fell behind: the reference lands again within the approach bounds
            ref_position[:] = hist_position
            ref_rotation[:, :] = hist_rotation
            _clipped_norms(hist_velocity, cartesian[R_VELOCITY], ref_velocity)
            _clipped_norms(hist_acceleration, cartesian[R_ACCELERATION], ref_acceleration)
    if not joint_box(q, v, a, dt, joint[J_REACH], joint[J_ACCELERATION], joint[J_POSITION_MIN],
                     joint[J_POSITION_MAX], joint[J_VELOCITY_CAP], joint[J_ENVELOPE_DECELERATION],
                     joint[J_ENVELOPE_JERK], sides[0], sides[1], sides[2], sides[3], has_curve, tables, grid,
                     lower, upper, restricted):
        flags |= INCONSISTENT
    for i in range(n):
        if restricted[i]:
            flags |= RESTRICTED
    c_lo, c_hi = np.empty(CARTESIAN_ROWS), np.empty(CARTESIAN_ROWS)
    row_frames(hist_velocity, frames)
    _row_bounds(pose0, hist_position, hist_rotation, hist_velocity, hist_acceleration, frames, cartesian[C_VELOCITY],
                cartesian[C_ACCELERATION], cartesian[C_JERK], dt, c_lo, c_hi)
    Jc = np.empty((CARTESIAN_ROWS, n))  # the rows' Jacobian: velocity rows in the row frames (Fᵀ J), then J
    Jc[6:] = J
    for g in range(2):
        for c in range(3):
            for j in range(n):
                acc = 0.0
                for r in range(3):
                    acc += frames[g, r, c] * J[3 * g + r, j]
                Jc[3 * g + c, j] = acc
    for i in range(CARTESIAN_ROWS):
        if c_lo[i] > c_hi[i]:
            flags |= CARTESIAN_CONTRADICT
            c_lo[i] = c_hi[i] = 0.5 * (c_lo[i] + c_hi[i])
    e = np.zeros(6)
    W = np.zeros(6)
    delta_des = np.empty(n)
    damping = np.empty(n)
    if mode == TRACK:
        last = ref_last_target if ref_has_last else target
        if _reference_step(ref_position, ref_rotation, ref_velocity, ref_acceleration, last, ref_target_velocity,
                           ref_has_last, ref_locked, target,
                           cartesian[R_VELOCITY], cartesian[R_ACCELERATION], cartesian[R_JERK],
                           cartesian[R_APPROACH_VELOCITY], cartesian[R_APPROACH_ACCELERATION],
                           cartesian[R_APPROACH_JERK],
                           tuning[T_REF_POSITION_GAIN], tuning[T_REF_VELOCITY_GAIN], dt):
            flags |= LOCKED
        ref_last_target[:, :] = target
        e[:3] = ref_position - pose0[:3, 3]
        e[3:] = relative_rotation_log(ref_rotation, pose0[:3, :3])
        W[:] = task_weights
        sigma = smallest_singular_value(J[:3])
        weight = tuning[T_POSTURE]
        if sigma < tuning[T_SINGULAR_THRESHOLD]:
            weight += tuning[T_SINGULAR_DAMPING] * (1.0 - sigma / tuning[T_SINGULAR_THRESHOLD]) ** 2
        wb = tuning[T_POSTURE_BANDWIDTH]
        zone = tuning[T_LIMIT_ZONE]
        speed = (math.sqrt(hist_velocity[0]**2 + hist_velocity[1]**2 + hist_velocity[2]**2)
                 + RETURN_LEVER * math.sqrt(hist_velocity[3]**2 + hist_velocity[4]**2 + hist_velocity[5]**2))
        moving = min(1.0, speed / tuning[T_RETURN_SPEED])
        previewed = tuning[T_PREVIEW] > 0.0
        for i in range(n):
            share = preview[P_SHARE, i] if previewed else 0.0
            # the posture target, pushed out of the zone next to each position limit (joint 4's
            # limit includes the elbow-flip cut) LIMIT_PUSH times as hard as the posture pulls
            depth = (max(0.0, joint[J_POSITION_MIN, i] + zone - q[i])
                     - max(0.0, q[i] - (joint[J_POSITION_MAX, i] - zone)))
            pull = 1.0 - moving * (1.0 - joint[J_POSTURE_RETURN, i])
            offset = pull * (q[i] - joint[J_POSTURE, i]) - LIMIT_PUSH * depth
            jerk = -3.0 * wb * a[i] - 3.0 * wb * wb * v[i] - wb**3 * offset
            if share > 0.0:  # track the previewed joint trajectory (qpik.preview), faded off the path
                follow = (preview[P_JERK, i] - 3.0 * wb * (a[i] - preview[P_A, i])
                          - 3.0 * wb * wb * (v[i] - preview[P_V, i]) - wb**3 * (q[i] - preview[P_Q, i]))
                jerk = share * follow + (1.0 - share) * jerk
            delta_des[i] = min(max(jerk, -joint[J_JERK, i]), joint[J_JERK, i]) * dt**3
            damping[i] = weight * joint[J_POSTURE_WEIGHT, i]
    else:
        for i in range(n):
            delta_des[i] = brake_jerk_scalar(v[i], a[i], joint[J_ENVELOPE_DECELERATION, i],
                                             joint[J_ENVELOPE_JERK, i], dt) * dt**3
            damping[i] = joint[J_POSTURE_WEIGHT, i]
    rows, t_lo, t_hi = np.zeros((n, n)), np.zeros(n), np.zeros(n)
    if enforce_torque:
        torque_rows(M, tau_free, torque_prev, joint[J_TORQUE_MAX], joint[J_TORQUE_RATE_MAX], dt, rows, t_lo, t_hi)
    fill_tick_problem(P, qv, A, lo, hi, J, Jc, e, W, joint[J_SCALE], tuning[T_SCALE_REF], damping, delta_des, lower,
                      upper, c_lo, c_hi, rows, t_lo, t_hi, joint[J_RATE_SCALE], enforce_torque)
    return flags


@numba.njit(cache=True)
def finish_tick(z, q, v, a, lower, upper, joint, tuning, enforce_torque, relaxed):
    """Apply the tick: Δ = clip(z[:7] · S, lower, upper) (rad) — the QP solution scaled back
    and clipped to the exact joint intervals, so the solver's tolerance never decides a
    limit. Then the command state advances in place: a' = a + Δ/dt², v' = v + a' dt,
    q' = q + v' dt. ``relaxed[i]``: the torque slack of joint i exceeded the reported
    threshold. Returns the number of relaxed joints."""
    n = q.shape[0]
    dt = tuning[T_DT]
    count = 0
    for i in range(n):
        delta = min(max(z[i] * joint[J_SCALE, i], lower[i]), upper[i])
        relaxed[i] = enforce_torque and abs(z[n + i]) > tuning[T_TORQUE_SLACK_REPORTED]
        count += relaxed[i]
        a[i] += delta / (dt * dt)
        v[i] += a[i] * dt
        q[i] += v[i] * dt
    return count


@numba.njit(cache=True)
def record_tick(pose, hist_position, hist_rotation, hist_velocity, hist_acceleration, dt, target, measure):
    """Push the new command's pose onto the Cartesian history (in place, see
    :func:`qpik.limits.cartesian._push`); with ``measure``, return its distance to ``target``
    (m, rad), else (NaN, NaN)."""
    _push(pose, hist_position, hist_rotation, hist_velocity, hist_acceleration, dt)
    if not measure:
        return math.nan, math.nan
    return pose_distance(np.ascontiguousarray(target[:3, 3]), np.ascontiguousarray(target[:3, :3]),
                         hist_position, hist_rotation)
