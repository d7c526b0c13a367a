"""Jerk-limited braking of one joint: the stopping envelope behind recursive feasibility.

A joint state is (p, v, a): position (rad), velocity (rad/s), acceleration (rad/s²) of the
commanded signal. The *brake* is the fastest stop with |jerk| ≤ J and |acc| ≤ A:

1. jerk −J until the acceleration reaches −a_m  (duration t1 = (a + a_m)/J),
2. hold −a_m                                     (duration t2 ≥ 0),
3. jerk +J until acceleration and velocity are 0 (duration t3 = a_m/J),

with a_m = A when the state is fast enough to need it, else a_m = √(J v + a²/2) (t2 = 0).
Velocity balance: a_m t2 = v + a²/(2J) − a_m²/J.

A state is *brakeable* towards the upper limit when this brake stops at or before the
position limit P, never exceeds the velocity cap, and (FR3) stays under the velocity curve
``v ≤ −c + √(k (P_c − p))`` all along its path. The lower side is the mirror image
(p, v, a, limits) → (−p, −v, −a, −limits). If every state the controller produces is
brakeable, a limit-respecting stop exists from it, so the per-tick problem stays feasible.

All functions are vectorised over joints (numpy arrays of equal shape).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BrakeSide:
    """Limits of one side (upper, or mirrored lower) of each joint, for the brake analysis.

    position: limit P (rad); cap: |v| bound (rad/s); curve_offset c (rad/s), curve_gain k
    (rad/s²), curve_reference P_c (rad) of the position-dependent bound (k = 0: no curve)."""

    position: np.ndarray
    cap: np.ndarray
    curve_offset: np.ndarray
    curve_gain: np.ndarray
    curve_reference: np.ndarray

    def __post_init__(self):
        has_curve = self.curve_gain > 0
        object.__setattr__(self, "has_curve", has_curve)
        # a side without a curve gets one so far away that it never binds
        object.__setattr__(self, "_gain", np.where(has_curve, self.curve_gain, 1.0))
        object.__setattr__(self, "_reference", np.where(has_curve, self.curve_reference, 1e12))


def curve_velocity(side: BrakeSide, p: np.ndarray) -> np.ndarray:
    """Velocity allowed by the side's bound at position p: min(cap, −c + √(k (P_c − p)))."""
    return np.minimum(side.cap, np.sqrt(np.maximum(0.0, side._gain * (side._reference - p))) - side.curve_offset)


def brakeable_upper(p, v, a, A, J, side: BrakeSide) -> np.ndarray:
    """True where the brake from (p, v, a) respects the upper side's limits (see module doc).

    Broadcasts: p, v, a may carry leading candidate axes over the per-joint last axis."""
    a = np.clip(a, -A, A)
    inv2J = 0.5 / J
    s = v + a * np.abs(a) * inv2J  # velocity once the acceleration is ramped to zero
    tol = 1e-12
    ok = v <= curve_velocity(side, p) + tol

    # s < 0: the brake ends moving down; the upward excursion is bounded by v⁺ t*, where
    # t* is the first zero of v + a t + J t²/2 (the fastest the velocity can turn round).
    vp = np.maximum(v, 0.0)
    t_star = np.maximum(0.0, (-a - np.sqrt(np.maximum(a * a - 2.0 * J * vp, 0.0))) / J)
    peak_down = p + vp * t_star
    ok_down = (peak_down <= side.position) & (vp <= curve_velocity(side, peak_down) + tol)

    # s ≥ 0: the three-phase brake.
    a_m = np.maximum(np.minimum(A, np.sqrt(np.maximum(J * v + 0.5 * a * a, 0.0))), -a)
    a_m_safe = np.maximum(a_m, 1e-12)
    t2 = np.maximum(0.0, (v + a * a * inv2J - a_m * a_m / J) / a_m_safe)
    t1 = (a + a_m) / J
    v1 = v + t1 * (a - 0.5 * J * t1)
    p1 = p + t1 * (v + t1 * (0.5 * a - J * t1 / 6.0))
    v2 = v1 - a_m * t2
    p2 = p1 + t2 * (v1 - 0.5 * a_m * t2)
    t3 = a_m / J
    p3 = p2 + t3 * (v2 - t3 * (0.5 * a_m - J * t3 / 6.0))
    v_peak = v + np.maximum(a, 0.0) ** 2 * inv2J

    ok_up = (p3 <= side.position) & (v_peak <= side.cap + tol)
    ok_up &= v_peak <= curve_velocity(side, np.maximum(p, p1)) + tol  # phase 1
    ok_up &= v2 <= curve_velocity(side, p3) + tol  # phase 3
    # phase 2: the parabola p(v) = p1 + (v1² − v²)/(2 a_m) must stay left of the curve
    # p_c(v) = P_c − (v + c)²/k for v in [v2, v1]: h(v) = p_c(v) − p(v) ≥ 0, a quadratic in v,
    # so its minimum over the interval is at an end or at its vertex v* = (c/k)/(1/(2 a_m) − 1/k).
    k, c = side._gain, side.curve_offset
    inv2am = 0.5 / a_m_safe
    alpha = inv2am - 1.0 / k
    v_crit = np.clip(np.where(alpha > 0, (c / k) / np.where(alpha > 0, alpha, 1.0), v1), v2, v1)
    vv = np.stack(np.broadcast_arrays(v1, v2, v_crit))
    h = side._reference - (vv + c) ** 2 / k - (p1 + (v1 * v1 - vv * vv) * inv2am)
    ok_up &= (h.min(axis=0) >= 0.0) | (t2 <= 0.0) | ~side.has_curve

    return ok & np.where(s < 0.0, ok_down, ok_up)


def brakeable(p, v, a, A, J, upper: BrakeSide, lower_mirrored: BrakeSide) -> np.ndarray:
    """Brakeable with respect to both sides of each joint."""
    return brakeable_upper(p, v, a, A, J, upper) & brakeable_upper(-p, -v, -a, A, J, lower_mirrored)


def brake_jerk(v, a, A, J, dt) -> np.ndarray:
    """Jerk (rad/s³) of the discrete brake for one tick from (v, a).

    The acceleration follows the switching curve a_ref(v) = −sign(v) min(A, √(2 J |v|)) (on
    it, ramping the acceleration to zero at jerk J ends exactly at zero velocity) as closely
    as the jerk bound allows; when (v, a) can be zeroed in two ticks it does so exactly
    (deadbeat), after which the command holds still.
    """
    v, a = np.asarray(v, float), np.asarray(a, float)
    v_next = v + a * dt
    a_ref = -np.sign(v_next) * np.minimum(A, np.sqrt(2.0 * J * np.abs(v_next)))
    a_new = np.clip(np.clip(a_ref, a - J * dt, a + J * dt), -A, A)
    jerk = (a_new - a) / dt
    # deadbeat: a1 = −v/dt, then a2 = 0 gives v1 = v2 = 0
    j1 = (-v / dt - a) / dt
    j2 = v / dt**2
    deadbeat = (np.abs(j1) <= J) & (np.abs(j2) <= J) & (np.abs(v / dt) <= A)
    return np.where(deadbeat, j1, jerk)


def stop_time_estimate(v, a, A, J) -> np.ndarray:
    """Duration (s) of the continuous brake from (v, a) in the direction it ends moving."""
    sign = np.where(v + a * np.abs(a) / (2.0 * J) >= 0.0, 1.0, -1.0)
    v, a = sign * np.asarray(v, float), sign * np.clip(a, -A, A)
    a_m = np.maximum(np.minimum(A, np.sqrt(np.maximum(J * v + a * a / 2.0, 0.0))), -a)
    t2 = np.maximum(0.0, (v + a * a / (2.0 * J) - a_m * a_m / J) / np.maximum(a_m, 1e-12))
    return (a + a_m) / J + t2 + a_m / J
