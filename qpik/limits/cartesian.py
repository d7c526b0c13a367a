"""Cartesian velocity, acceleration and jerk of the end effector as rows on the next command.

The validator differences the end-effector pose of consecutive commands:
``v[k] = (p[k] − p[k−1])/dt`` (m/s) and ``ω[k] = log(R[k] R[k−1]ᵀ)/dt`` (rad/s), then
``a = Δv/dt``, ``jerk = Δa/dt``. With the pose p₀, R₀ at the zero-jerk prediction q₀ and its
Jacobian J = [J_p; J_ω], the next command q₀ + Δ has, to first order in Δ (|Δ| ≤ J_max dt³,
so the neglected terms are ~1e-12 m),

    v'   = (p₀ − p_k)/dt + J_p Δ/dt
    a'   = (v' − v_k)/dt
    jerk = (a' − a_k)/dt

(and the same for ω with log(R₀ R_kᵀ) and J_ω). All three are linear in the same J_p Δ: each
axis gives rows ``ℓ ≤ (Fᵀ J Δ)_axis ≤ u`` in some frame F.

The norm limits ‖v‖ ≤ V, ‖a‖ ≤ A, ‖jerk‖ ≤ J (translation and rotation each) are met through
boxes inside their balls. Velocity: in a frame per group whose first axis is the direction
of the last command's velocity (:func:`row_frames`; kept while the velocity is ~0), the box
(0.95, 0.22, 0.22)·V (0.95² + 2·0.22² < 1): motion along its own direction may use 95 % of
the speed limit. Acceleration and jerk: the inscribed cube (L/√3 per axis, × CUBE_SHARE) in the base frame,
intersected into one row per axis — kept in the base frame because a cube turned under an
acceleration that sits in a corner of the old one would contradict the jerk rows. So 12
rows (:data:`CARTESIAN_ROWS`): 6 velocity rows in the row frames, 6 acceleration/jerk rows. The velocity rows also carry an overshoot cut
(:func:`_overshoot_cut`): an axis may only accelerate towards its velocity bound as fast as
the jerk bound can still stop the acceleration before it.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from qpik.geometry import relative_rotation_log
from qpik.robot import Robot

SQRT3 = np.sqrt(3.0)
#: the acceleration/jerk cube's share of the inscribed one: its corners touch the norm limit,
#: and the rows' linearisation (up to ~0.13 % of the rotation jerk bound, see
#: tests/conftest.py) would put a corner just outside, where the certified stop
#: (qpik.limits.certified_stop), which checks the exact norms, refuses the command
CUBE_SHARE = 0.995
#: the velocity box's half-widths along and across the direction of motion (× the norm limit)
VELOCITY_ALONG, VELOCITY_ACROSS = 0.95, 0.22
MOVING = 1e-9  # m/s or rad/s: slower, the row frame of the previous tick is kept
CARTESIAN_ROWS = 12  # 6 velocity rows in the row frames, 6 acceleration/jerk rows in the base frame


class CartesianHistory:
    """The end-effector signal of the commands so far, as the validator differences it."""

    def __init__(self, pose: np.ndarray):
        self.position = pose[:3, 3].copy()
        self.rotation = pose[:3, :3].copy()
        self.velocity = np.zeros(6)  # [linear (m/s), angular (rad/s)]
        self.acceleration = np.zeros(6)

    @property
    def pose(self) -> np.ndarray:
        out = np.eye(4)
        out[:3, :3], out[:3, 3] = self.rotation, self.position
        return out

    def push(self, pose: np.ndarray, dt: float) -> None:
        """Append the pose of a new command."""
        self.velocity, self.acceleration = self.velocity.copy(), self.acceleration.copy()
        _push(np.ascontiguousarray(pose, dtype=float), self.position, self.rotation, self.velocity,
              self.acceleration, dt)


class CartesianRows:
    """Builds the 6 rows (3 linear, 3 angular) ``lower ≤ Fᵀ J Δ ≤ upper`` from the safe limits:
    per-axis half-widths of the boxes (module doc) in the row frames."""

    def __init__(self, robot: Robot, dt: float = 1e-3):
        c = robot.safe_cartesian_limits
        self.dt = dt
        widths = np.array([VELOCITY_ALONG, VELOCITY_ACROSS, VELOCITY_ACROSS])
        self.velocity = np.concatenate([widths * c.translation_velocity_max, widths * c.rotation_velocity_max])
        self.acceleration = np.repeat([c.translation_acceleration_max, c.rotation_acceleration_max], 3) / SQRT3 * CUBE_SHARE
        self.jerk = np.repeat([c.translation_jerk_max, c.rotation_jerk_max], 3) / SQRT3 * CUBE_SHARE
        self.frames = np.stack([np.eye(3), np.eye(3)])  # row frames (translation, rotation), columns = axes

    def bounds(self, history: CartesianHistory, pose0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(F, lower, upper): the rows ``lower ≤ F J Δ ≤ upper`` (m and rad, 12) given the
        prediction's pose ``pose0``; F (12×6): the row frames transposed, then the identity."""
        lower, upper = np.empty(CARTESIAN_ROWS), np.empty(CARTESIAN_ROWS)
        row_frames(history.velocity, self.frames)
        _row_bounds(np.ascontiguousarray(pose0, dtype=float), history.position, history.rotation, history.velocity,
                    history.acceleration, self.frames, self.velocity, self.acceleration, self.jerk, self.dt,
                    lower, upper)
        F = np.zeros((CARTESIAN_ROWS, 6))
        F[:3, :3], F[3:6, 3:], F[6:] = self.frames[0].T, self.frames[1].T, np.eye(6)
        return F, lower, upper


@numba.njit(cache=True)
def row_frames(velocity, frames):
    """Align each group's row frame (frames[g], columns = axes) with the direction of
    ``velocity`` (6,: linear, angular): first axis v/‖v‖, the others completing a right-handed
    orthonormal basis; a group slower than MOVING keeps its frame."""
    for g in range(2):
        v = velocity[3 * g:3 * g + 3]
        norm = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        if norm <= MOVING:
            continue
        e1 = v / norm
        k = 0  # the base axis least aligned with e1 seeds the second axis
        for i in range(1, 3):
            if abs(e1[i]) < abs(e1[k]):
                k = i
        seed = np.zeros(3)
        seed[k] = 1.0
        e2 = seed - e1 * e1[k]
        e2 /= math.sqrt(e2[0] * e2[0] + e2[1] * e2[1] + e2[2] * e2[2])
        e3 = np.array([e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]])
        for r in range(3):
            frames[g, r, 0], frames[g, r, 1], frames[g, r, 2] = e1[r], e2[r], e3[r]


@numba.njit(cache=True)
def _push(pose, position, rotation, velocity, acceleration, dt):
    """History update in place: v = [Δp; log(R Rₖᵀ)]/dt, a = (v − vₖ)/dt."""
    v = np.empty(6)
    v[:3] = (pose[:3, 3] - position) / dt
    v[3:] = relative_rotation_log(pose[:3, :3], rotation) / dt
    acceleration[:] = (v - velocity) / dt
    velocity[:] = v
    position[:] = pose[:3, 3]
    rotation[:, :] = pose[:3, :3]


@numba.njit(cache=True)
def _row_bounds(pose0, position, rotation, base_velocity, base_acceleration, frames, v_max, a_max, j_max, dt, lower,
                upper):
    """The module doc's rows (12): with free = [p₀ − pₖ; log(R₀ Rₖᵀ)], v' = (free + JΔ)/dt,
    a' = (v' − vₖ)/dt, j' = (a' − aₖ)/dt. Rows 0–5 bound (Fᵀ J Δ)_axis by the velocity box of
    the row frames (free and vₖ expressed in them) and its overshoot cut at the jerk every
    direction is granted (the cube's j_max); rows 6–11 bound (J Δ)_axis by the acceleration and
    jerk cubes in the base frame, which a rotating frame cannot leave."""
    base_free = np.empty(6)
    base_free[:3] = pose0[:3, 3] - position
    base_free[3:] = relative_rotation_log(pose0[:3, :3], rotation)
    for g in range(2):
        for c in range(3):
            i = 3 * g + c
            free = velocity = 0.0
            for r in range(3):
                f = frames[g, r, c]
                free += f * base_free[3 * g + r]
                velocity += f * base_velocity[3 * g + r]
            a_up = _overshoot_cut(v_max[i] - velocity, j_max[i], dt)
            a_down = _overshoot_cut(v_max[i] + velocity, j_max[i], dt)
            lower[i] = max(-v_max[i] * dt, -a_down * dt * dt + velocity * dt) - free
            upper[i] = min(v_max[i] * dt, a_up * dt * dt + velocity * dt) - free
    for i in range(6):
        base_a = base_velocity[i] * dt
        base_j = base_a + base_acceleration[i] * dt * dt
        lower[6 + i] = max(-a_max[i] * dt * dt + base_a, -j_max[i] * dt**3 + base_j) - base_free[i]
        upper[6 + i] = min(a_max[i] * dt * dt + base_a, j_max[i] * dt**3 + base_j) - base_free[i]


@numba.njit(cache=True)
def _overshoot_cut(room, jerk, dt):
    """Largest next acceleration a' (per axis) from which the velocity can still be held under
    its bound when a' is ramped to zero at ``jerk``: v' + max(a', 0)²/(2 jerk) ≤ v_max with
    v' = v + a' dt and room = v_max − v, i.e. a' ≤ jerk (−dt + √(dt² + 2 room/jerk)); with
    no room left, a' ≤ room/dt. Without this cut a fast axis accelerating towards its
    velocity bound leaves rows that contradict each other at the next tick."""
    if room >= 0.0:
        return jerk * (-dt + math.sqrt(dt * dt + 2.0 * room / jerk))
    return room / dt
