"""Property-based hostile target streams: whatever the caller sends, the robot accepts.

Each example is a 2 000-tick stream built from random segments — holds, jumps of up to
0.5 m, poses out of reach, the singular stretched pose, 180° orientation flips, noisy
teleoperation, smooth drifts, invalid targets (NaN, wrong shape, non-orthonormal) — with a
stop() at a random moment and lost packets (2 ms periods), from a random start
configuration (sometimes with one joint 5 mrad inside a spec limit, within the safety
margin; start configurations in contact with the arm itself or the mounting plane are
discarded: the robot cannot be there). The controller keeps self-collision and the default
scene (the mounting plane); the validator, with that scene, must find zero violations of any
necessary, collision, start or end condition in the 1 kHz command sequence the robot saw,
and the motion must end at rest after stop().
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from qpik.check import check_trajectory
from qpik.paths import home_configuration
from qpik.playback import playback
from qpik.robot import Robot
from qpik.scene import Scene
from qpik.stream import StreamingIK

TICKS = 2000
ROBOTS = {name: Robot.load(name) for name in ("fr3", "panda")}

SEGMENTS = ["hold", "jump", "unreachable", "singular", "flip", "teleop", "drift", "invalid"]


def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _segment(kind: str, base: np.ndarray, length: int, rng: np.random.Generator) -> list:
    pose = base.copy()
    if kind == "hold":
        return [pose] * length
    if kind == "jump":
        pose[:3, 3] += rng.uniform(-0.5, 0.5, 3)
        return [pose] * length
    if kind == "unreachable":
        direction = rng.normal(size=3)
        pose[:3, 3] = direction / np.linalg.norm(direction) * rng.uniform(1.2, 3.0)
        return [pose] * length
    if kind == "singular":  # fully stretched straight up: every arm joint aligned
        pose[:3, :3] = np.eye(3)
        pose[:3, 3] = [0.0, 0.0, 0.333 + 0.316 + 0.384 + 0.088 + 0.107]
        return [pose] * length
    if kind == "flip":
        pose[:3, :3] = pose[:3, :3] @ _rot_z(np.pi)
        return [pose] * length
    if kind == "teleop":
        out, p = [], pose[:3, 3].copy()
        for _ in range(length):
            p = p + rng.normal(0.0, 0.002, 3)
            T = pose.copy()
            T[:3, 3] = p
            out.append(T)
        return out
    if kind == "drift":
        velocity = rng.uniform(-0.5, 0.5, 3)
        out = []
        for k in range(length):
            T = pose.copy()
            T[:3, 3] += velocity * k * 1e-3
            out.append(T)
        return out
    bad = [np.full((4, 4), np.nan), np.eye(3), pose * 1.5, "garbage", None]
    return [bad[rng.integers(len(bad))] for _ in range(length)]


SHARDS = 8  # separate test items so pytest-xdist can spread the examples over both cores
EXAMPLES = int(os.environ.get("QPIK_HOSTILE_EXAMPLES", "200"))


@st.composite
def hostile_streams(draw, shard: int):
    name = sorted(ROBOTS)[shard % 2]
    seed = draw(st.integers(shard * 10**8, (shard + 1) * 10**8 - 1))
    kinds = draw(st.lists(st.sampled_from(SEGMENTS), min_size=1, max_size=6))
    stop_at = draw(st.one_of(st.none(), st.integers(0, TICKS - 1)))
    n_lost = draw(st.integers(0, 20))
    edge = draw(st.one_of(st.none(), st.tuples(st.integers(0, 6), st.sampled_from([-1, 1]))))
    return name, seed, kinds, stop_at, n_lost, edge


@pytest.mark.parametrize("shard", range(SHARDS))
def test_hostile_streams_are_always_accepted(shard):
    """EXAMPLES streams in all, split over SHARDS shards (half of them per robot)."""
    examples = EXAMPLES // SHARDS + (1 if shard < EXAMPLES % SHARDS else 0)
    if examples == 0:
        pytest.skip("QPIK_HOSTILE_EXAMPLES leaves this shard empty")

    @settings(max_examples=examples, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow])
    @given(hostile_streams(shard))
    def check(params):
        _check_stream(*params)

    check()


def _check_stream(name, seed, kinds, stop_at, n_lost, edge, with_scene: bool = True):
    robot = ROBOTS[name]
    rng = np.random.default_rng(seed)
    lim = robot.safe_joint_limits
    q0 = np.clip(home_configuration(robot) + rng.uniform(-0.4, 0.4, 7), lim.position_min + 0.05, lim.position_max - 0.05)
    if edge is not None:  # start one joint 5 mrad inside a spec limit (inside the safety margin)
        joint, side = edge
        q0[joint] = robot.joint_limits.position_max[joint] - 0.005 if side > 0 else robot.joint_limits.position_min[joint] + 0.005
    q0[3] = min(q0[3], robot.q_elbow_flip - 0.1)
    scene = Scene.default() if with_scene else Scene.empty()
    if robot.self_collision_distance(q0)[0] <= robot.margins.self_collision or \
            (with_scene and scene.smallest_distance(robot, q0)[0] <= robot.margins.scene):
        assume(False)  # the arm cannot start inside itself or the table
    base = robot.fk(q0)
    cuts = np.sort(rng.choice(np.arange(1, TICKS), size=len(kinds) - 1, replace=False)) if len(kinds) > 1 else []
    bounds = [0, *cuts, TICKS]
    targets = []
    for kind, a, b in zip(kinds, bounds[:-1], bounds[1:]):
        targets += _segment(kind, base, int(b - a), rng)
    lost = rng.choice(np.arange(2, TICKS), size=n_lost, replace=False)
    run = playback(StreamingIK(robot, q0, scene=scene), targets, stop_at=stop_at, lost=lost)
    report = check_trajectory(robot, run.commands, q0, scene=scene)
    assert report.ok, f"{name} {kinds} stop_at={stop_at} lost={len(lost)} edge={edge}\n{report.table()}"
    assert run.reached_rest
