"""Fast, feasible timed Cartesian paths for judging the streaming controller against the
offline optimum (benchmarks/stream_vs_offline.py) and in tests.

Each generator returns ``(times (N,), poses (N, 4, 4))`` at 1 kHz around a centre pose, from
rest to rest. They are chosen to load different limits: speed, acceleration, orientation
rates, a shuttle's repeated reversals, a random smooth curve, a path near a joint limit.
"""

from __future__ import annotations

import math

import numpy as np

from qpik.geometry import so3_exp
from qpik.paths import circle, figure_eight, smooth_step


def _ramp(t: np.ndarray, duration: float, ramp: float) -> np.ndarray:
    return smooth_step(t / ramp) * smooth_step((duration - t) / ramp)


def figure_eight_roll(center: np.ndarray, period: float = 3.0, cycles: int = 2, ramp: float = 1.0,
                      roll_deg: float = 20.0, dt: float = 1e-3):
    """Figure-eight in the y–z plane, 0.2 × 0.15 m, ``period`` s per loop, with a ±roll about
    x in phase with the loop; amplitude ramped in/out over ``ramp`` s."""
    duration = cycles * period + 2 * ramp
    t = np.arange(int(round(duration / dt)) + 1) * dt
    r = _ramp(t, duration, ramp)
    phi = 2 * math.pi * (t - ramp) / period
    poses = np.repeat(center[None], len(t), axis=0)
    poses[:, 1, 3] += r * 0.1 * np.sin(phi)
    poses[:, 2, 3] += r * 0.075 * np.sin(2 * phi)
    for k, angle in enumerate(r * math.radians(roll_deg) * np.sin(phi)):
        poses[k, :3, :3] = so3_exp(np.array([angle, 0.0, 0.0])) @ center[:3, :3]
    return t, poses


def shuttle(center: np.ndarray, distance: float = 0.4, leg: float = 0.8, legs: int = 4, axis: int = 1,
            dt: float = 1e-3):
    """Back and forth ``distance`` m along ``axis``, septic rest-to-rest ``leg`` s each way."""
    t_leg = np.arange(int(round(leg / dt))) * dt
    s = smooth_step(t_leg / leg)
    offsets = [np.zeros(1)]
    for k in range(legs):
        offsets.append(distance * (s if k % 2 == 0 else 1.0 - s))
    off = np.concatenate(offsets + [np.full(1, 0.0 if legs % 2 == 0 else distance)])
    t = np.arange(len(off)) * dt
    poses = np.repeat(center[None], len(t), axis=0)
    poses[:, axis, 3] += off - 0.5 * distance
    # start at the centre: a smooth half leg to -distance/2 first
    lead_t = np.arange(int(round(leg / dt))) * dt
    lead = np.repeat(center[None], len(lead_t), axis=0)
    lead[:, axis, 3] -= 0.5 * distance * smooth_step(lead_t / leg)
    poses = np.concatenate([lead, poses])
    return np.arange(len(poses)) * dt, poses


def yaw_sweep(center: np.ndarray, amplitude_deg: float = 30.0, period: float = 2.0, cycles: int = 2,
              ramp: float = 1.0, dt: float = 1e-3):
    """Rotation about the base z axis through the flange, ±amplitude, position fixed."""
    duration = cycles * period + 2 * ramp
    t = np.arange(int(round(duration / dt)) + 1) * dt
    angle = _ramp(t, duration, ramp) * math.radians(amplitude_deg) * np.sin(2 * math.pi * (t - ramp) / period)
    poses = np.repeat(center[None], len(t), axis=0)
    for k, a in enumerate(angle):
        poses[k, :3, :3] = so3_exp(np.array([0.0, 0.0, a])) @ center[:3, :3]
    return t, poses


def random_smooth(center: np.ndarray, seed: int, duration: float = 6.0, ramp: float = 1.0, amplitude: float = 0.12,
                  rotation: float = 0.4, dt: float = 1e-3):
    """A random smooth curve: three random sinusoids per axis (periods 1.5–4 s, position
    amplitudes up to ``amplitude`` m, rotation up to ``rotation`` rad), ramped in/out."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(duration / dt)) + 1) * dt
    r = _ramp(t, duration, ramp)
    off = np.zeros((len(t), 6))
    for axis in range(6):
        for _ in range(3):
            period = rng.uniform(1.5, 4.0)
            amp = (amplitude if axis < 3 else rotation) * rng.uniform(0.2, 1.0) / 3
            off[:, axis] += amp * np.sin(2 * math.pi * t / period + rng.uniform(0, 2 * math.pi))
    off = (off - off[0]) * r[:, None]
    poses = np.repeat(center[None], len(t), axis=0)
    poses[:, :3, 3] += off[:, :3]
    for k in range(len(t)):
        poses[k, :3, :3] = so3_exp(off[k, 3:]) @ center[:3, :3]
    return t, poses


def fast_circle(center: np.ndarray, radius: float = 0.1, period: float = 1.2, duration: float = 6.0,
                ramp: float = 1.5, plane: str = "xy", dt: float = 1e-3):
    """A fast horizontal circle (peak ≈ 0.52 m/s, 2.7 m/s² centripetal at the defaults)."""
    return circle(center, radius=radius, period=period, duration=duration, ramp=ramp, plane=plane, dt=dt)


def fast_figure_eight(center: np.ndarray, duration: float = 4.0, dt: float = 1e-3):
    """The README's figure-eight (0.2 × 0.15 m, y–z) in ``duration`` s, rest to rest."""
    return figure_eight(center, duration=duration, dt=dt)


def suite(robot, center: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The named set of paths the benchmark and tests use (home pose centre)."""
    return {
        "figure-eight 3 s loops, ±20° roll": figure_eight_roll(center),
        "shuttle 0.4 m, 0.8 s legs": shuttle(center),
        "yaw sweep ±30°, 2 s": yaw_sweep(center),
        "circle r 0.1 m, 1.2 s": fast_circle(center),
        "figure-eight in 4 s": fast_figure_eight(center, duration=4.0),
        "random smooth #1": random_smooth(center, 1),
        "random smooth #2": random_smooth(center, 2),
    }
