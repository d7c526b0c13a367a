"""Compiled (numba) per-tick kernels: the braking predicate, the brake and the joint box.

The math is documented where it is used — :mod:`qpik.limits.braking` (the three-phase brake
and its checks) and :mod:`qpik.limits.joint` (intervals on Δ, the velocity-overshoot cut,
the envelope search). This module is their one implementation: scalar loops compiled
with numba, because at 1 kHz the ~400 tiny numpy calls they took cost more than the QP.
``cache=True`` stores the machine code next to this file after the first call.
"""

from __future__ import annotations

import math

import numba

TOL = 1e-12


@numba.njit(cache=True)
def curve(p, cap, offset, gain, reference, has_curve):
    """Velocity a side allows at position p: min(cap, −c + √(k (P_c − p))), or cap."""
    if not has_curve:
        return cap
    return min(cap, math.sqrt(max(0.0, gain * (reference - p))) - offset)


@numba.njit(cache=True)
def brakeable_upper_scalar(p, v, a, A, J, P, cap, offset, gain, reference, has_curve):
    """The brake from (p, v, a) respects position limit P, cap and curve (see braking.py)."""
    a = min(max(a, -A), A)
    inv2J = 0.5 / J
    s = v + a * abs(a) * inv2J
    if v > curve(p, cap, offset, gain, reference, has_curve) + TOL:
        return False
    if s < 0.0:
        vp = max(v, 0.0)
        t_star = max(0.0, (-a - math.sqrt(max(a * a - 2.0 * J * vp, 0.0))) / J)
        peak = p + vp * t_star
        return peak <= P and vp <= curve(peak, cap, offset, gain, reference, has_curve) + TOL
    a_m = max(min(A, math.sqrt(max(J * v + 0.5 * a * a, 0.0))), -a)
    a_m_safe = max(a_m, 1e-12)
    t2 = max(0.0, (v + a * a * inv2J - a_m * a_m / J) / a_m_safe)
    t1 = (a + a_m) / J
    v1 = v + t1 * (a - 0.5 * J * t1)
    p1 = p + t1 * (v + t1 * (0.5 * a - J * t1 / 6.0))
    v2 = v1 - a_m * t2
    p2 = p1 + t2 * (v1 - 0.5 * a_m * t2)
    t3 = a_m / J
    p3 = p2 + t3 * (v2 - t3 * (0.5 * a_m - J * t3 / 6.0))
    v_peak = v + max(a, 0.0) ** 2 * inv2J
    if p3 > P or v_peak > cap + TOL:
        return False
    if v_peak > curve(max(p, p1), cap, offset, gain, reference, has_curve) + TOL:  # phase 1
        return False
    if v2 > curve(p3, cap, offset, gain, reference, has_curve) + TOL:  # phase 3
        return False
    if has_curve and t2 > 0.0:  # phase 2: the parabola left of the curve, min of a quadratic h(v)
        inv2am = 0.5 / a_m_safe
        alpha = inv2am - 1.0 / gain
        v_crit = (offset / gain) / alpha if alpha > 0.0 else v1
        v_crit = min(max(v_crit, v2), v1)
        for vv in (v1, v2, v_crit):
            h = reference - (vv + offset) ** 2 / gain - (p1 + (v1 * v1 - vv * vv) * inv2am)
            if h < 0.0:
                return False
    return True


@numba.njit(cache=True)
def brakeable_upper_array(p, v, a, A, J, P, cap, offset, gain, reference, has_curve, out):
    """Element-wise :func:`brakeable_upper_scalar` over equally shaped flat arrays."""
    for i in range(p.shape[0]):
        out[i] = brakeable_upper_scalar(p[i], v[i], a[i], A[i], J[i], P[i], cap[i], offset[i], gain[i],
                                        reference[i], has_curve[i])
    return out


@numba.njit(cache=True)
def brake_jerk_scalar(v, a, A, J, dt):
    """Jerk (rad/s³) of one tick of the discrete brake from (v, a) (see braking.brake_jerk)."""
    j1 = (-v / dt - a) / dt  # deadbeat: a1 = −v/dt, then a2 = 0 gives v1 = v2 = 0
    j2 = v / (dt * dt)
    if abs(j1) <= J and abs(j2) <= J and abs(v / dt) <= A:
        return j1
    v_next = v + a * dt
    sign = 1.0 if v_next > 0.0 else (-1.0 if v_next < 0.0 else 0.0)
    a_ref = -sign * min(A, math.sqrt(2.0 * J * abs(v_next)))
    a_new = min(max(min(max(a_ref, a - J * dt), a + J * dt), -A), A)
    return (a_new - a) / dt


@numba.njit(cache=True)
def brake_jerk_array(v, a, A, J, dt, out):
    """Element-wise :func:`brake_jerk_scalar` over equally shaped flat arrays."""
    for i in range(v.shape[0]):
        out[i] = brake_jerk_scalar(v[i], a[i], A[i], J[i], dt)
    return out


@numba.njit(cache=True)
def _side_ok(sign, q, v, a, delta, dt, A, J, P, cap, offset, gain, reference, has_curve):
    """Brake check of one side (sign +1 upper, −1 mirrored lower) after the command Δ."""
    a_new = sign * (a + delta / (dt * dt))
    v_new = sign * (v + a * dt + delta / dt)
    q_new = sign * (q + (v + a * dt + delta / dt) * dt)
    return brakeable_upper_scalar(q_new, v_new, a_new, A, J, P, cap, offset, gain, reference, has_curve)


@numba.njit(cache=True)
def velocity_bound(side, i, p, cap, side_offset, side_gain, side_reference, has_curve):
    """Safe velocity bound of joint i at position p on one side (0: upper, ≥ 0; 1: lower, ≤ 0).

    The FR3 formula in the brake sides' form — the margins' shrink is inside the offset and
    the cap — equals ``robot.velocity_bounds(q, safe=True)`` (tested)."""
    if side == 0:
        return max(0.0, curve(p, cap[i], side_offset[0, i], side_gain[0, i], side_reference[0, i], has_curve[0, i]))
    return -max(0.0, curve(-p, cap[i], side_offset[1, i], side_gain[1, i], side_reference[1, i], has_curve[1, i]))


@numba.njit(cache=True)
def joint_box(q, v, a, dt, reach, acceleration, position_min, position_max,
              cap, env_dec, env_jerk, side_position, side_offset, side_gain, side_reference, has_curve,
              tables, grid, out_lower, out_upper, out_restricted):
    """The interval on Δ (rad) of every joint: limits, velocity-overshoot cut, envelope.

    side_*: (2, 7), row 0 the upper side, row 1 the mirrored lower side. tables: (2L, 7)
    always-brakeable positions per speed level (upper side, then mirrored lower). The
    velocity bounds hold at the previous position and at both ends of the positions the
    next command can reach (the bounds are monotone in q). Returns ``consistent``."""
    consistent = True
    levels = tables.shape[0] // 2
    for i in range(q.shape[0]):
        q0 = q[i] + v[i] * dt + a[i] * dt * dt
        free = v[i] + a[i] * dt
        vel_lo = max(velocity_bound(1, i, q[i], cap, side_offset, side_gain, side_reference, has_curve),
                     velocity_bound(1, i, q0 - reach[i], cap, side_offset, side_gain, side_reference, has_curve))
        vel_hi = min(velocity_bound(0, i, q[i], cap, side_offset, side_gain, side_reference, has_curve),
                     velocity_bound(0, i, q0 + reach[i], cap, side_offset, side_gain, side_reference, has_curve))
        lo_c = ((-acceleration[i] - a[i]) * dt * dt, (vel_lo - free) * dt, position_min[i] - q0)
        hi_c = ((acceleration[i] - a[i]) * dt * dt, (vel_hi - free) * dt, position_max[i] - q0)
        lower, upper = -reach[i], reach[i]
        for k in range(3):  # relaxed in this order if they contradict: acceleration, velocity, position
            new_lower, new_upper = max(lower, lo_c[k]), min(upper, hi_c[k])
            if new_lower > new_upper:
                consistent = False
            else:
                lower, upper = new_lower, new_upper
        # velocity-overshoot cut: v' + max(a', 0)²/(2J) ≤ cap, both directions
        J = env_jerk[i]
        room_up, room_down = cap[i] - v[i], cap[i] + v[i]
        max_up = J * (-dt + math.sqrt(dt * dt + 2.0 * room_up / J)) if room_up >= 0 else room_up / dt
        max_down = J * (-dt + math.sqrt(dt * dt + 2.0 * room_down / J)) if room_down >= 0 else room_down / dt
        hi_cut = (max_up - a[i]) * dt * dt
        lo_cut = -(max_down + a[i]) * dt * dt
        lower, upper = max(lower, min(lo_cut, upper)), min(upper, max(hi_cut, lower))
        # envelope: each side whose reachable next states leave the always-brakeable table
        restricted = False
        for side in range(2):
            sign = 1.0 if side == 0 else -1.0
            end = upper if side == 0 else lower
            good = lower if side == 0 else upper
            a_new = sign * (a[i] + end / (dt * dt))
            v_new = sign * (free + end / dt)
            speed = v_new + max(a_new, 0.0) ** 2 / (2.0 * J)
            level = int(math.ceil(max(speed, 0.0) / cap[i] * (levels - 1)))
            q_new = sign * (q0 + end)
            if level < levels and q_new <= tables[level + side * levels, i]:
                continue
            args = (dt, env_dec[i], J, side_position[side, i], cap[i], side_offset[side, i], side_gain[side, i],
                    side_reference[side, i], has_curve[side, i])
            if _side_ok(sign, q[i], v[i], a[i], end, *args):
                continue
            restricted = True
            cut = good
            for g in range(1, grid + 1):  # from the most braking end towards the failing one
                candidate = good + (end - good) * g / (grid + 1)
                if _side_ok(sign, q[i], v[i], a[i], candidate, *args):
                    cut = candidate
                else:
                    break
            if side == 0:
                upper = cut
            else:
                lower = cut
        out_lower[i] = min(lower, upper)  # if the sides conflict, the upper side's cut wins
        out_upper[i] = upper
        out_restricted[i] = restricted
    return consistent
