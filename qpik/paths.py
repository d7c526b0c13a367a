"""Cartesian target generators: sampled end-effector paths ``(times, poses)``.

Every generator returns ``times`` (N,) in s, ``times[k] = k·dt`` (default dt = 1 ms), and
``poses`` (N, 4, 4), homogeneous transforms in the base frame. Orientation is held fixed;
only the position moves. All but :func:`step` start (and, where stated, end) at rest with
zero velocity, acceleration and jerk, using the septic rest-to-rest timing law
:func:`smooth_step`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Sequence

import numpy as np

from qpik.errors import ConfigError
from qpik.geometry import so3_exp, validate_pose

if TYPE_CHECKING:
    from qpik.robot import Robot

#: q_home = [0, −π/4, 0, −3π/4, 0, π/2, π/4] (rad), libfranka's usual ready pose
HOME = np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4])
_AXES = {"x": 0, "y": 1, "z": 2}


def home_configuration(robot: "Robot") -> np.ndarray:
    """The ready pose q_home (rad); raises ConfigError if it is outside ``robot``'s limits."""
    jl = robot.joint_limits
    if np.any(HOME <= jl.position_min) or np.any(HOME >= jl.position_max):
        raise ConfigError(f"{robot.name}: home configuration {HOME.tolist()} is outside the joint limits")
    return HOME.copy()


def home_pose(robot: "Robot") -> np.ndarray:
    """End-effector pose (4×4, base frame) of ``robot.ee_frame`` at :func:`home_configuration`."""
    return robot.fk(home_configuration(robot)).copy()


# ---------------------------------------------------------------------- timing law
def smooth_step(x):
    """Septic rest-to-rest law s(x) = 35x⁴ − 84x⁵ + 70x⁶ − 20x⁷ on x ∈ [0, 1] (clipped
    outside): s(0) = 0, s(1) = 1, and s', s'', s''' vanish at both ends."""
    return smooth_step_derivatives(x)[0]


def smooth_step_derivatives(x) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(s, s', s'', s''') of :func:`smooth_step` with respect to x (all 0 outside (0, 1), s = 1 beyond 1):

    s'   = 140x³ − 420x⁴ + 420x⁵ − 140x⁶ = 140 x³ (1 − x)³
    s''  = 420x² − 1680x³ + 2100x⁴ − 840x⁵
    s''' = 840x − 5040x² + 8400x³ − 4200x⁴
    """
    x = np.asarray(x, dtype=float)
    inside = (x > 0) & (x < 1)
    y = np.clip(x, 0.0, 1.0)
    s = y**4 * (35 - 84 * y + 70 * y**2 - 20 * y**3)
    ds = np.where(inside, 140 * y**3 * (1 - y) ** 3, 0.0)
    dds = np.where(inside, 420 * y**2 - 1680 * y**3 + 2100 * y**4 - 840 * y**5, 0.0)
    ddds = np.where(inside, 840 * y - 5040 * y**2 + 8400 * y**3 - 4200 * y**4, 0.0)
    return s, ds, dds, ddds


# ---------------------------------------------------------------------- helpers
def _times(duration: float, dt: float) -> np.ndarray:
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be finite and > 0 s, got {duration}")
    if not (math.isfinite(dt) and 0 < dt <= duration):
        raise ValueError(f"dt must be finite, > 0 and <= duration, got {dt}")
    return np.arange(int(round(duration / dt)) + 1) * dt


def _plane(plane: str) -> tuple[int, int]:
    if len(plane) != 2 or plane[0] not in _AXES or plane[1] not in _AXES or plane[0] == plane[1]:
        raise ValueError(f"plane must be two different axes of 'xyz' such as 'xy' or 'yz', got {plane!r}")
    return _AXES[plane[0]], _AXES[plane[1]]


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be finite and > 0, got {value}")
    return value


def _poses(pose: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """``pose`` translated by each row of offsets (N, 3), orientation unchanged."""
    out = np.repeat(pose[None], len(offsets), axis=0)
    out[:, :3, 3] += offsets
    return out


# ---------------------------------------------------------------------- generators
def circle(center_pose, radius: float = 0.15, period: float = 2.0, duration: float = 10.0, ramp: float = 2.0,
           plane: str = "xy", dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Circle about ``center_pose``'s position in ``plane`` (first axis → second axis), angle
    φ(t) = 2π t / period, orientation fixed. The radius r(t) = radius · s(t/ramp) · s((duration−t)/ramp)
    ramps in from 0 over the first ``ramp`` s and back to 0 over the last ``ramp`` s, so the
    path starts and ends at rest at the centre::

        p(t) = c + r(t) (cos φ(t) e₁ + sin φ(t) e₂)

    Peak speed ≈ 2π radius / period (m/s), centripetal acceleration ≈ radius (2π/period)² (m/s²).
    Needs duration ≥ 2·ramp."""
    center = validate_pose(center_pose)
    radius, period, ramp = _positive("radius", radius), _positive("period", period), _positive("ramp", ramp)
    if duration < 2 * ramp:
        raise ValueError(f"duration ({duration} s) must be at least 2·ramp ({2 * ramp} s)")
    i, j = _plane(plane)
    t = _times(duration, dt)
    r = radius * smooth_step(t / ramp) * smooth_step((duration - t) / ramp)
    phi = 2 * math.pi * t / period
    offsets = np.zeros((len(t), 3))
    offsets[:, i] = r * np.cos(phi)
    offsets[:, j] = r * np.sin(phi)
    return t, _poses(center, offsets)


def figure_eight(center_pose, width: float = 0.2, height: float = 0.15, duration: float = 8.0, plane: str = "yz",
                 dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """One 2:1 Lissajous figure-eight through ``center_pose``'s position, orientation fixed::

        φ(t) = 2π s(t / duration),   p = c + (width/2) sin φ e₁ + (height/2) sin 2φ e₂

    (e₁, e₂ the axes of ``plane``: width along the first, height along the second). Starts and
    ends at rest at the centre; peak path parameter rate 2π·35/16 / duration (rad/s)."""
    center = validate_pose(center_pose)
    width, height = _positive("width", width), _positive("height", height)
    i, j = _plane(plane)
    t = _times(duration, dt)
    phi = 2 * math.pi * smooth_step(t / duration)
    offsets = np.zeros((len(t), 3))
    offsets[:, i] = 0.5 * width * np.sin(phi)
    offsets[:, j] = 0.5 * height * np.sin(2 * phi)
    return t, _poses(center, offsets)


def line(start_pose, displacement: Sequence[float] = (0.0, 0.5, 0.0), duration: float = 4.0,
         dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Straight line p(t) = p₀ + displacement · s(t / duration) (m), orientation fixed, rest to
    rest. Peak speed 35/16 · |displacement| / duration (m/s). From :func:`home_pose` the
    default 0.5 m along +y stays inside the workspace of both the FR3 and the Panda (flange
    and hand; checked by tests/test_paths.py with an IK at samples along the line)."""
    start = validate_pose(start_pose)
    d = np.asarray(displacement, dtype=float)
    if d.shape != (3,) or not np.all(np.isfinite(d)):
        raise ValueError(f"displacement must be 3 finite numbers (m), got {displacement!r}")
    t = _times(duration, dt)
    return t, _poses(start, smooth_step(t / duration)[:, None] * d)


def step(pose, offset: Sequence[float], at_time: float, duration: float,
         dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Hostile input: hold ``pose`` until ``at_time`` (s), then jump by ``offset`` and hold until
    ``duration``. ``offset`` is 3 numbers (translation, m) or 6 (translation, then a rotation
    vector in rad applied in the base frame: R ← exp([w]×) R)."""
    base = validate_pose(pose)
    off = np.asarray(offset, dtype=float)
    if off.shape not in ((3,), (6,)) or not np.all(np.isfinite(off)):
        raise ValueError(f"offset must be 3 or 6 finite numbers, got {offset!r}")
    t = _times(duration, dt)
    if not (0 <= at_time <= duration):
        raise ValueError(f"at_time must lie in [0, duration], got {at_time}")
    jumped = base.copy()
    jumped[:3, 3] += off[:3]
    if off.shape == (6,):
        jumped[:3, :3] = so3_exp(off[3:]) @ base[:3, :3]
    poses = np.repeat(base[None], len(t), axis=0)
    poses[t >= at_time] = jumped
    return t, poses


def resample(times, poses, dt: float = 1e-3, jump_speed: tuple[float, float] | None = None) -> np.ndarray:
    """Poses at every ``dt`` from times[0] to times[-1]: positions by a natural cubic spline,
    orientations by a cubic spline of the rotation vector relative to the first sample,
    w_k = log(R_0ᵀ R_k), unwrapped across ±π so it stays continuous; R(t) = R_0 exp(w(t))
    passes through every sample. A path sampled at e.g.
    100 Hz thus reaches the streaming controller with continuous velocity and acceleration.

    ``jump_speed = (v, ω)`` (m/s, rad/s; e.g. the robot's Cartesian velocity limits): a sample
    interval the flange would have to cross faster than that, |Δp|/Δt > v or |Δθ|/Δt > ω, is a
    *jump*, not motion: the file says "be here, then there". The path is cut there; each piece
    is splined on its own (a piece of one sample is held), and across a jump the pose before it
    is held until the sample after it is due, where the target jumps (the streaming controller's
    jump handling takes over). One spline through a step instead rings: a 0.3 m step sampled at
    100 Hz became a target running 32 mm the wrong way before the step and 32 mm past it after."""
    from scipy.interpolate import CubicSpline

    from qpik.geometry import so3_log

    times = np.asarray(times, dtype=float)
    poses = np.asarray(poses, dtype=float)
    ticks = np.arange(times[0], times[-1] + 0.5 * dt, dt)
    if len(times) < 2:
        return np.repeat(poses[:1], len(ticks), axis=0)
    R0 = poses[0, :3, :3]
    rotvec = np.zeros((len(poses), 3))
    for k in range(1, len(poses)):
        w = so3_log(R0.T @ poses[k, :3, :3])
        angle = np.linalg.norm(w)
        if angle > 1e-9:  # the same rotation written with the angle 2π away, if closer to w_{k-1}
            alt = w - 2.0 * np.pi * w / angle
            if np.linalg.norm(alt - rotvec[k - 1]) < np.linalg.norm(w - rotvec[k - 1]):
                w = alt
        rotvec[k] = w
    starts = [0] + [int(k) + 1 for k in jump_intervals(times, poses, jump_speed)] if jump_speed is not None else [0]
    bounds = starts + [len(times)]
    positions, vectors = np.empty((len(ticks), 3)), np.empty((len(ticks), 3))
    piece_of_tick = np.searchsorted(times[starts], ticks + 1e-9 * dt, side="right") - 1
    for piece, (first, stop) in enumerate(zip(bounds[:-1], bounds[1:])):
        mine = piece_of_tick == piece
        t = np.minimum(ticks[mine], times[stop - 1])  # after its last sample a piece holds it (a jump follows)
        if stop - first == 1:
            positions[mine], vectors[mine] = poses[first, :3, 3], rotvec[first]
            continue
        positions[mine] = CubicSpline(times[first:stop], poses[first:stop, :3, 3], bc_type="natural")(t)
        vectors[mine] = CubicSpline(times[first:stop], rotvec[first:stop], bc_type="natural")(t)
    out = np.repeat(np.eye(4)[None], len(ticks), axis=0)
    out[:, :3, 3] = positions
    for k in range(len(ticks)):
        out[k, :3, :3] = R0 @ so3_exp(vectors[k])
    return out


def jump_intervals(times, poses, jump_speed: tuple[float, float]) -> np.ndarray:
    """Indices k of the sample intervals [t_k, t_{k+1}] crossed faster than ``jump_speed``
    = (v m/s, ω rad/s): |p_{k+1} − p_k| > v Δt or the rotation angle between them > ω Δt."""
    times = np.asarray(times, dtype=float)
    poses = np.asarray(poses, dtype=float)
    gap = np.diff(times)
    step = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    relative = np.einsum("kji,kjl->kil", poses[:-1, :3, :3], poses[1:, :3, :3])  # R_kᵀ R_{k+1}
    turn = np.arccos(np.clip((np.trace(relative, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))
    return np.flatnonzero((step > jump_speed[0] * gap) | (turn > jump_speed[1] * gap))


def ramped_figure_eight_at(center_pose, t, width: float = 0.2, height: float = 0.16, period: float = 3.0,
                           ramp: float = 1.0, duration: float = 5.0, plane: str = "yz") -> np.ndarray:
    """Poses (…, 4, 4) at times ``t`` (s) of a figure-eight run at constant pace between speed ramps::

        p = c + (width/2) sin φ e₁ + (height/2) sin 2φ e₂,   φ̇ = (2π/period)·r(t)

    r rises from 0 to 1 over ``ramp`` s by :func:`smooth_step`, stays 1, and falls back to 0
    over the last ``ramp`` s of ``duration``: starts and ends at rest at ``φ`` = 0 and
    ω(duration − ramp). φ is r's exact integral (∫₀ˣ s = 7x⁵ − 14x⁶ + 10x⁷ − 2.5x⁸).
    Before 0 and after ``duration`` the path rests at its ends."""
    center = validate_pose(center_pose)
    if not 0 < 2 * ramp <= duration:
        raise ValueError(f"need 0 < 2·ramp ≤ duration, got ramp {ramp!r}, duration {duration!r}")
    i, j = _plane(plane)
    w = 2 * math.pi / _positive("period", period)
    t = np.clip(np.asarray(t, dtype=float), 0.0, duration)

    def integral(x):  # ∫₀ˣ smooth_step
        return x**5 * (7 - 14 * x + 10 * x**2 - 2.5 * x**3)

    rise, fall = np.clip(t / ramp, 0, 1), np.clip((duration - t) / ramp, 0, 1)
    phi = np.where(t < ramp, ramp * integral(rise),
                   np.where(t > duration - ramp, (duration - ramp) - ramp * integral(fall), t - ramp / 2)) * w
    offsets = np.zeros(t.shape + (3,))
    offsets[..., i] = 0.5 * width * np.sin(phi)
    offsets[..., j] = 0.5 * height * np.sin(2 * phi)
    out = np.broadcast_to(center, t.shape + (4, 4)).copy()
    out[..., :3, 3] += offsets
    return out
