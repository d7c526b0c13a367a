"""The target streams every streaming peer is fed: 1 kHz sequences of 4×4 base-frame poses.

All streams start at the robot's home pose (``qpik.paths.home_pose``: ``fk(q_home)``) so every
controller starts at rest where the target is; orientation is held at the home orientation
unless said otherwise.

* ``circle``: ``qpik.paths.circle`` about the home position, horizontal (xy), radius 0.15 m,
  period 2 s, radius ramped in over 2 s and out over the last 2 s: 6 s (quick: 4 s, no
  full-radius phase).
* ``step``: ``qpik.paths.step``: hold 0.1 s, then the target jumps 0.3 m sideways (+y) and stays: 2 s.
* ``out_of_reach``: the target moves rest-to-rest (``qpik.paths.smooth_step``, duration/3)
  1.0 m forward (+x), far beyond the arm's ≈0.85 m reach, holds duration/6, comes back in
  duration/3 and holds: 3 s.
* ``teleop``: a noisy hand-held-device-like stream: a smooth band-limited motion (sum of
  sinusoids 0.2–1.5 Hz, ≈±5 cm per axis, ≈±10° per axis, faded in over 0.5 s) plus white
  noise of 1 mm / 0.3° per axis and tick, and three dropouts (at 30 %, 53 %, 77 % of the
  stream) where the target freezes for 30 ms and then jumps to where it should be: 3 s.
  Seeded, hence identical for every peer and every run.

``--quick`` shortens the streams (see :func:`make_streams`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qpik import paths
from qpik.geometry import so3_exp
from qpik.robot import Robot

DT = 1e-3  # s, the FCI control period
CIRCLE_RADIUS = 0.15  # m
CIRCLE_PERIOD = 2.0  # s
CIRCLE_RAMP = 2.0  # s
STEP_OFFSET = (0.0, 0.3, 0.0)  # m
STEP_AT = 0.1  # s
REACH_OFFSET = np.array([1.0, 0.0, 0.0])  # m
TELEOP_SEED = 6
DROPOUT_TICKS = 30


@dataclass(frozen=True)
class Stream:
    """A named target stream: poses (N, 4, 4) at 1 kHz, starting at rest at ``q_start``."""

    name: str
    robot_name: str
    q_start: np.ndarray
    poses: np.ndarray
    description: str

    @property
    def duration(self) -> float:
        """Length in s (N ticks of 1 ms)."""
        return len(self.poses) * DT


def _hold(pose: np.ndarray, n: int) -> np.ndarray:
    return np.repeat(pose[None], n, axis=0)


def out_of_reach_stream(start: np.ndarray, duration: float) -> np.ndarray:
    """Out by REACH_OFFSET over duration/3, hold duration/6, back over duration/3, hold."""
    n = int(round(duration / DT))
    t = np.arange(n) * DT
    move, hold = duration / 3, duration / 6
    s = paths.smooth_step(t / move) - paths.smooth_step((t - move - hold) / move)
    poses = _hold(start, n)
    poses[:, :3, 3] += s[:, None] * REACH_OFFSET
    return poses


def teleop_stream(start: np.ndarray, duration: float, seed: int = TELEOP_SEED) -> np.ndarray:
    """Band-limited motion + white noise + three dropouts (see the module docstring)."""
    rng = np.random.default_rng(seed)
    n = int(round(duration / DT))
    t = np.arange(n) * DT
    freqs = rng.uniform(0.2, 1.5, size=(6, 4))  # Hz, four sinusoids per axis
    phases = rng.uniform(0, 2 * np.pi, size=(6, 4))
    amplitude = np.array([0.05, 0.05, 0.05, np.deg2rad(10), np.deg2rad(10), np.deg2rad(10)])
    fade = paths.smooth_step(t / 0.5)
    waves = np.sin(2 * np.pi * freqs[:, :, None] * t + phases[:, :, None]) - np.sin(phases)[:, :, None]
    smooth = (amplitude[:, None] * fade * waves.mean(axis=1)).T  # (n, 6)
    noise = np.concatenate([rng.normal(0, 1e-3, (n, 3)), rng.normal(0, np.deg2rad(0.3), (n, 3))], axis=1)
    offsets = smooth + noise * fade[:, None]
    for fraction in (0.3, 0.53, 0.77):
        k = int(fraction * n)
        offsets[k:k + DROPOUT_TICKS] = offsets[k]
    poses = _hold(start, n)
    poses[:, :3, 3] += offsets[:, :3]
    for k in range(n):
        poses[k, :3, :3] = so3_exp(offsets[k, 3:]) @ start[:3, :3]
    return poses


def make_streams(robot: Robot, quick: bool = False) -> list[Stream]:
    """The four streams for ``robot``; ``quick`` shortens them (circle 4 s, the others × 0.4)."""
    q0 = paths.home_configuration(robot)
    home = paths.home_pose(robot)
    f = 0.4 if quick else 1.0
    _, circle = paths.circle(home, radius=CIRCLE_RADIUS, period=CIRCLE_PERIOD, duration=4.0 if quick else 6.0,
                             ramp=CIRCLE_RAMP)
    _, step = paths.step(home, offset=STEP_OFFSET, at_time=STEP_AT, duration=2.0 * f)
    return [
        Stream("circle", robot.name, q0, circle, "0.15 m horizontal circle, 2 s period, radius ramped in/out over 2 s"),
        Stream("step", robot.name, q0, step, "0.3 m target step (+y) at t = 0.1 s"),
        Stream("out_of_reach", robot.name, q0, out_of_reach_stream(home, 3.0 * f),
               "target 1.0 m forward (beyond reach) and back"),
        Stream("teleop", robot.name, q0, teleop_stream(home, 3.0 * f), "noisy teleop-like stream with dropouts"),
    ]
