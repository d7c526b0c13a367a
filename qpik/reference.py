"""The Cartesian reference: a jerk-limited pose that chases the caller's raw target.

The streaming QP tracks this reference exactly, so what the caller sends only ever reaches
the joints through a smooth, bounded signal. Each of the six axes (x, y, z of the position
and of the rotation vector, base frame) is a triple integrator with

    |v| ≤ velocity, |a| ≤ acceleration, |jerk| ≤ jerk      (per axis: m or rad, per s^n).

*Locked*: when landing exactly on the target at the next tick needs a jerk, acceleration and
velocity inside those bounds (the locked norm bounds to stay locked, the per-axis approach
bounds to land), and staying on it the tick after (the target moving on at its
last velocity and acceleration) needs a jerk inside the bound too, the reference does so (deadbeat: a smooth
target is followed with zero lag). *Approaching* otherwise (a jump, an unreachable pose, noise), within the gentler approach
bounds: a cascade aims the relative approach speed at ``min(velocity, √(2 b |e|), k_p |e|)``
(b = half the approach acceleration bound), the acceleration at the target's own acceleration
(its 1 kHz second difference, when within the bound; 0 after a jump) plus the velocity error
(anticipating the jerk ramp), and the jerk at the acceleration error, each clipped to its
bound: without the target's acceleration in it, a reference chasing a curving target lags
it by the acceleration the velocity loop needs (the FR3's 4 s figure-eight: 5.5 → 2.4 mm). *Catching up*: when the target
moves smoothly (a velocity within the bound on this tick and the last, its change within the
acceleration bound) but the reference is more than ``CATCH_UP_DISTANCE`` (1 mm / 0.01 rad) off
it — the arm fell behind at a joint limit and the reference was re-seeded on the arm — the
same cascade runs with the locked bounds per axis (speed/√3, acceleration, jerk) instead of
the gentle approach bounds, and may re-lock within them: the approach bounds are for jumps,
and with them a fast path once lost is never caught again (the 1.2 s circle of
``benchmarks/stream_vs_offline.py`` lagged 58.8 mm, 16.9 mm with catching up). Inside the
1 mm the gentle bounds take over again: catching up in the last millimetre of a slowing,
jittery stamped stream (a 30 Hz policy thread) made the arm ring around the target.
"""

from __future__ import annotations

from dataclasses import dataclass

import math

import numba
import numpy as np

from qpik.geometry import relative_rotation_log, rotation_product, so3_exp_kernel
from qpik.robot import Robot

SQRT3 = np.sqrt(3.0)
CATCH_UP_DISTANCE = (1e-3, 1e-2)  # m, rad: a moving target this far off is caught up with the locked bounds
#: m/s, rad/s: a target whose 1 kHz difference is slower is still, not moving (a held pose that a
#: stamped stream recomputes every tick differs by ~1e-16 between ticks, i.e. moves at ~1e-13: taken
#: for motion, a jump from a resting arm was caught up with the locked bounds and overshot by 21 mm)
STILL_SPEED = (1e-6, 1e-6)
LOCKED_SPEED = 0.9  # share of the speed limit a locked reference may use (the rows allow 0.95 along the motion)


@dataclass(frozen=True)
class ReferenceLimits:
    """Per-axis bounds of the reference: [translation ×3 (m/s^n), rotation ×3 (rad/s^n)].

    ``velocity``, ``acceleration``, ``jerk``: what the reference may do while it is locked on
    a target that moves smoothly, as bounds on the NORM of each group (entries 0–2 the
    translation's, 3–5 the rotation's, equal within a group): by default what the QP's
    Cartesian rows admit in any direction (:mod:`qpik.limits.cartesian`: 0.9 of the speed
    limit, a bit inside the rows' 0.95 along the motion; the inscribed cube's L/√3 for
    acceleration and jerk), so a target that moves within them is followed exactly.
    ``approach_*``: the gentler bounds of the approach after a jump (or towards a target
    that moves too fast): the joints must be able to follow the approach, or the arm falls
    behind the reference and it is re-seeded, which slows the approach down."""

    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    approach_velocity: np.ndarray
    approach_acceleration: np.ndarray
    approach_jerk: np.ndarray
    position_gain: float = 20.0  # 1/s, linear zone of the approach law
    velocity_gain: float = 60.0  # 1/s, acceleration per velocity error

    @classmethod
    def for_robot(cls, robot: Robot, velocity_fraction: float = 1.0, acceleration_fraction: float = 1.0,
                  jerk_fraction: float = 1.0, approach_fractions: tuple[float, float, float] = (0.5, 0.5, 0.05)
                  ) -> "ReferenceLimits":
        """Fractions of the locked norm bounds above (``velocity_fraction`` × 0.9 of the safe
        speed limit, ``acceleration/jerk_fraction`` × limit/√3) and the approach bounds, per
        axis: ``approach_fractions`` (velocity, acceleration, jerk) × limit/√3."""
        c = robot.safe_cartesian_limits

        def axes(trans: float, rot: float, fraction: float) -> np.ndarray:
            return np.repeat([trans * fraction / SQRT3, rot * fraction / SQRT3], 3)

        v, a, j = ((c.translation_velocity_max, c.rotation_velocity_max),
                   (c.translation_acceleration_max, c.rotation_acceleration_max),
                   (c.translation_jerk_max, c.rotation_jerk_max))
        av, aa, aj = approach_fractions
        locked_speed = np.repeat([v[0], v[1]], 3) * LOCKED_SPEED * velocity_fraction
        return cls(locked_speed, axes(*a, acceleration_fraction), axes(*j, jerk_fraction),
                   axes(*v, av), axes(*a, aa), axes(*j, aj))


class CartesianReference:
    """Jerk-limited reference pose; ``update(target)`` advances it by one tick of ``dt``."""

    def __init__(self, pose: np.ndarray, limits: ReferenceLimits, dt: float = 1e-3):
        self.limits, self.dt = limits, dt
        self.position = pose[:3, 3].copy()
        self.rotation = pose[:3, :3].copy()
        self.velocity = np.zeros(6)
        self.acceleration = np.zeros(6)
        self.last_target = np.eye(4)  # the target of the previous update (valid once has_last)
        self.target_velocity = np.zeros(6)  # its velocity estimate (0 when it jumped)
        self.has_last = False
        self.locked = True

    @property
    def pose(self) -> np.ndarray:
        out = np.eye(4)
        out[:3, :3], out[:3, 3] = self.rotation, self.position
        return out

    def update(self, target: np.ndarray) -> np.ndarray:
        """Advance one tick towards ``target`` (4×4, already validated); returns the new pose."""
        lim = self.limits
        target = np.ascontiguousarray(target, dtype=float)
        self.locked = bool(_reference_step(self.position, self.rotation, self.velocity, self.acceleration,
                                           self.last_target if self.has_last else target, self.target_velocity,
                                           self.has_last, self.locked, target,
                                           lim.velocity, lim.acceleration, lim.jerk, lim.approach_velocity,
                                           lim.approach_acceleration, lim.approach_jerk, lim.position_gain,
                                           lim.velocity_gain, self.dt))
        self.last_target[:, :] = target  # a copy: the caller may reuse its array
        self.has_last = True
        return self.pose


@numba.njit(cache=True)
def _within_norms(x, bound):
    """‖x[0:3]‖ ≤ bound[0] and ‖x[3:6]‖ ≤ bound[3]."""
    return x[0] ** 2 + x[1] ** 2 + x[2] ** 2 <= bound[0] ** 2 and x[3] ** 2 + x[4] ** 2 + x[5] ** 2 <= bound[3] ** 2


@numba.njit(cache=True)
def _moves(x):
    """‖x[0:3]‖ > STILL_SPEED[0] or ‖x[3:6]‖ > STILL_SPEED[1] (x: a velocity, m/s and rad/s)."""
    return x[0] ** 2 + x[1] ** 2 + x[2] ** 2 > STILL_SPEED[0] ** 2 or \
        x[3] ** 2 + x[4] ** 2 + x[5] ** 2 > STILL_SPEED[1] ** 2


@numba.njit(cache=True)
def _reference_step(position, rotation, velocity, acceleration, last_target, target_velocity_in, has_last, was_locked,
                    target, v_max, a_max, j_max, av_max, aa_max, aj_max, position_gain, velocity_gain, dt):
    """One tick of the reference (module doc), updating position (3), rotation (3, 3),
    velocity (6), acceleration (6) and the target's velocity estimate (6) in place; returns
    whether it is locked on the target."""
    e = np.empty(6)
    e[:3] = target[:3, 3] - position
    e[3:] = relative_rotation_log(target[:3, :3], rotation)
    target_velocity = np.zeros(6)
    if has_last:
        step = np.empty(6)
        step[:3] = (target[:3, 3] - last_target[:3, 3]) / dt
        step[3:] = relative_rotation_log(target[:3, :3], last_target[:3, :3]) / dt
        if _within_norms(step, v_max):
            target_velocity = step
    target_acceleration = (target_velocity - target_velocity_in) / dt
    # smoothly moving: a velocity this tick and the last (a single small jump of a held target
    # is not) and an acceleration within the bound
    moving = _within_norms(target_acceleration, a_max)
    if not moving:
        target_acceleration[:] = 0.0
    moving = moving and _moves(target_velocity) and _moves(target_velocity_in)
    far = e[0] ** 2 + e[1] ** 2 + e[2] ** 2 > CATCH_UP_DISTANCE[0] ** 2 or \
        e[3] ** 2 + e[4] ** 2 + e[5] ** 2 > CATCH_UP_DISTANCE[1] ** 2
    moving = moving and far  # catching up: a moving target this far off (module doc)
    target_velocity_in[:] = target_velocity
    jerk = (e - velocity * dt - acceleration * dt * dt) / dt**3  # lands exactly on the target next tick
    a_next = acceleration + jerk * dt
    v_land = a_next * dt + velocity
    # ... and can stay on it: the tick after, a target moving on with velocity u and
    # acceleration α needs jerk (u − v_land)/dt² + (α − a_next)/dt. Without this check a
    # landing with the wrong velocity overshoots and re-locks forever (a µm limit cycle at a
    # still target); on a smooth target that is being tracked the term is ≈ 0.
    jerk_after = (target_velocity - v_land) / (dt * dt) + (target_acceleration - a_next) / dt
    # stay locked within the locked bounds; enter the lock (land after an approach) only within
    # the approach bounds, so a landing never asks the joints for more than the approach did
    if was_locked:
        locked = _within_norms(jerk, j_max) and _within_norms(a_next, a_max) and _within_norms(v_land, v_max) \
            and _within_norms(jerk_after, j_max)
    elif moving:
        locked = np.all(np.abs(jerk) <= j_max) and np.all(np.abs(a_next) <= a_max) \
            and np.all(np.abs(v_land) <= v_max / SQRT3) and np.all(np.abs(jerk_after) <= j_max)
    else:
        locked = np.all(np.abs(jerk) <= aj_max) and np.all(np.abs(a_next) <= aa_max) \
            and np.all(np.abs(v_land) <= av_max) and np.all(np.abs(jerk_after) <= aj_max)
    if not locked:
        for i in range(6):
            if moving:
                av, aa, aj = v_max[i] / SQRT3, a_max[i], j_max[i]
            else:
                av, aa, aj = av_max[i], aa_max[i], aj_max[i]
            # the approach bounds, but never below the current motion (it was within the
            # locked bounds): the approach then sheds the excess within the locked jerk
            vm = max(av, min(abs(velocity[i]), v_max[i]))
            am = max(aa, min(abs(acceleration[i]), a_max[i]))
            jm = aj if abs(acceleration[i]) <= aa else j_max[i]
            speed = min(vm, math.sqrt(2.0 * 0.5 * aa * abs(e[i])), position_gain * abs(e[i]))
            v_des = min(max(target_velocity[i] + math.copysign(speed, e[i]) * (e[i] != 0.0), -vm), vm)
            v_coast = velocity[i] + acceleration[i] * abs(acceleration[i]) / (2.0 * jm)  # a ramped to 0
            a_des = min(max(target_acceleration[i] + velocity_gain * (v_des - v_coast), -am), am)
            jerk_i = min(max((a_des - acceleration[i]) / dt, -jm), jm)
            a_next[i] = min(max(acceleration[i] + jerk_i * dt, -am), am)
    v_next = velocity + a_next * dt
    acceleration[:] = a_next
    velocity[:] = v_next
    if locked:
        position[:] = target[:3, 3]
        rotation[:, :] = target[:3, :3]
    else:
        position += v_next[:3] * dt
        rotation[:, :] = rotation_product(so3_exp_kernel(v_next[3:] * dt), rotation)
    return locked
