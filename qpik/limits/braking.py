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

The checks and the brake are compiled in :mod:`qpik.limits.kernels`; :func:`brakeable_upper`
and :func:`brake_jerk` broadcast them over numpy arrays.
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


def brakeable_upper(p, v, a, A, J, side: BrakeSide) -> np.ndarray:
    """True where the brake from (p, v, a) respects the upper side's limits (see module doc).

    Broadcasts its arguments (e.g. leading candidate axes over the per-joint last axis); the
    checks themselves are :func:`qpik.limits.kernels.brakeable_upper_scalar`."""
    from qpik.limits.kernels import brakeable_upper_array

    args = np.broadcast_arrays(np.asarray(p, float), np.asarray(v, float), np.asarray(a, float),
                               np.asarray(A, float), np.asarray(J, float), side.position, side.cap,
                               side.curve_offset, side._gain, side.curve_reference, side.has_curve)
    shape = args[0].shape
    flat = [np.ascontiguousarray(x).ravel() for x in args]
    out = np.empty(flat[0].shape, dtype=np.bool_)
    return brakeable_upper_array(*flat, out).reshape(shape)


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
    from qpik.limits.kernels import brake_jerk_array

    args = np.broadcast_arrays(np.asarray(v, float), np.asarray(a, float), np.asarray(A, float), np.asarray(J, float))
    shape = args[0].shape
    flat = [np.ascontiguousarray(x).ravel() for x in args]
    return brake_jerk_array(*flat, float(dt), np.empty(flat[0].shape)).reshape(shape)
