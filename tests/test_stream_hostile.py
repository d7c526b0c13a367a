"""Property-based hostile target streams: whatever the caller sends, the robot accepts.

Each example is a 2 000-tick stream built from segments — holds, jumps of up to 0.5 m, poses
out of reach, the singular stretched pose, 180° orientation flips, noisy teleoperation,
smooth drifts, invalid targets (NaN, wrong shape, non-orthonormal) — with a stop() at a
random moment and lost packets (2 ms periods), from a random start configuration (sometimes
with one joint 5 mrad inside a spec limit, within the safety margin; start configurations in
contact with the arm itself or the mounting plane are discarded: the robot cannot be there).
The controller keeps self-collision and the default scene (the mounting plane). The
validator, with that scene, must find zero violations of any necessary, collision or start
condition in the 1 kHz command sequence the robot saw,
StreamingIK must keep its own (safe) limits (conftest.assert_stream_ok), and the motion must
end at rest after stop().

Two sets of examples (``QPIK_HOSTILE_EXAMPLES``, default 200, half each):

* the fixed corpus (``derandomize=True``): the same streams every run, a floor; its stream
  content comes from one numpy seed per example (not shrinkable);
* fresh streams drawn by hypothesis from a seed chosen per run — ``QPIK_HYPOTHESIS_SEED``, or
  the time; pytest prints it in its header and every failure repeats it, so setting
  ``QPIK_HYPOTHESIS_SEED`` replays the run. Their content (segments with kinds and
  parameters, start offsets, lost ticks) is drawn from hypothesis strategies, so a failing
  stream shrinks.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, seed, settings
from hypothesis import strategies as st

from conftest import assert_stream_ok, hypothesis_seed
from qpik.paths import home_configuration
from qpik.playback import playback
from qpik.robot import Robot
from qpik.scene import Scene
from qpik.stream import StreamingIK

TICKS = 2000
SCENE = Scene.default()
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
FIXED = EXAMPLES - EXAMPLES // 2  # the fixed corpus; the rest are fresh


def _share(total: int, shard: int) -> int:
    return total // SHARDS + (1 if shard < total % SHARDS else 0)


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
    """The fixed corpus: FIXED streams in all, split over SHARDS shards (half of them per robot)."""
    examples = _share(FIXED, shard)
    if examples == 0:
        pytest.skip("QPIK_HOSTILE_EXAMPLES leaves this shard empty")

    @settings(max_examples=examples, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow])
    @given(hostile_streams(shard))
    def check(params):
        _check_stream(*params)

    check()


# ---------------------------------------------------------------------- fresh, shrinkable streams
@st.composite
def segments(draw) -> tuple:
    """One segment: (kind, length in ticks, parameters), every parameter drawn by hypothesis."""
    kind = draw(st.sampled_from(SEGMENTS))
    length = draw(st.integers(1, TICKS))
    unit = st.floats(-1.0, 1.0, allow_nan=False)
    if kind == "jump":
        params = tuple(0.5 * draw(unit) for _ in range(3))
    elif kind == "unreachable":
        direction = [draw(unit) for _ in range(3)]
        params = (*direction, draw(st.floats(1.2, 3.0)))
    elif kind == "teleop":  # a random walk: step size (m) and the walk's seed
        params = (draw(st.floats(0.0, 0.004)), draw(st.integers(0, 2**16)))
    elif kind == "drift":
        params = tuple(0.5 * draw(unit) for _ in range(3))
    elif kind == "invalid":  # which bad inputs, cycled
        params = tuple(draw(st.lists(st.integers(0, 4), min_size=1, max_size=5)))
    else:
        params = ()
    return kind, length, params


@st.composite
def fresh_streams(draw, shard: int):
    name = sorted(ROBOTS)[shard % 2]
    offsets = tuple(draw(st.floats(-0.4, 0.4, allow_nan=False)) for _ in range(7))
    edge = draw(st.one_of(st.none(), st.tuples(st.integers(0, 6), st.sampled_from([-1, 1]))))
    parts = draw(st.lists(segments(), min_size=1, max_size=6))
    stop_at = draw(st.one_of(st.none(), st.integers(0, TICKS - 1)))
    lost = draw(st.lists(st.integers(2, TICKS - 1), max_size=20, unique=True))
    return name, offsets, edge, parts, stop_at, lost


@pytest.fixture
def no_local_constants(monkeypatch):
    """Hypothesis (≥ 6.131) sometimes draws a "local constant" — a literal from the source of
    whichever local modules are imported at that moment — instead of a random value, so what
    a seed generates depended on which tests had run before in the same process: a
    fresh-stream failure of 2026-12-20 did not recur under its seed alone (the same seed drew
    other streams after tests/test_stamped.py had run). The seed replays only with that pool
    held fixed: empty here. Private API, hence the guard: without it nothing is patched."""
    from hypothesis.internal.conjecture import providers

    if hasattr(providers, "_get_local_constants") and hasattr(providers, "Constants"):
        monkeypatch.setattr(providers, "_get_local_constants", lambda: providers.Constants())
        if hasattr(providers, "CONSTANTS_CACHE"):
            providers.CONSTANTS_CACHE.cache.clear()
    yield
    if hasattr(providers, "CONSTANTS_CACHE"):
        providers.CONSTANTS_CACHE.cache.clear()


@pytest.mark.parametrize("shard", range(SHARDS))
def test_fresh_hostile_streams_are_always_accepted(shard, no_local_constants):
    """EXAMPLES − FIXED fresh streams, drawn from this run's seed (printed in pytest's header)."""
    examples = _share(EXAMPLES - FIXED, shard)
    if examples == 0:
        pytest.skip("QPIK_HOSTILE_EXAMPLES leaves this shard empty")
    run_seed = hypothesis_seed()

    @seed(run_seed + shard)
    @settings(max_examples=examples, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
    @given(fresh_streams(shard))
    def check(params):
        _check_fresh_stream(*params, replay=f"QPIK_HYPOTHESIS_SEED={run_seed}")

    check()


def test_a_fresh_stream_once_failed_on_the_robots_extrapolation_near_the_elbow_cut():
    """Found by the fresh streams (CI run of 2026-12-20): a lost packet at tick 1667 while
    joint 4 rode its 0.05 rad margin from q_elbow_flip; the robot's constant-acceleration
    extrapolation came 1e-7 rad inside the margin (the spec's elbow condition passed). The
    margin is qpik's claim on its own commands, so the claim check now leaves the robot's
    extrapolated ticks out of it (tests/conftest.py); the stream is kept as a regression."""
    _check_fresh_stream("panda", (0.216020060286512, 0.0, -0.11174454919489185, 0.10545098540898412, 0.0,
                                  -0.39999999999999997, -0.25181378286572775), None,
                        [("drift", 522, (-0.08674243924682223, 0.11018679225948869, 0.195)),
                         ("unreachable", 1, (1e-05, 0.0, 0.2315383908097257, 2.35546875))],
                        None, [312, 469, 839, 1555, 1667])


def _fresh_segment(kind: str, length: int, params: tuple, base: np.ndarray) -> list:
    pose = base.copy()
    if kind == "jump":
        pose[:3, 3] += params
    elif kind == "unreachable":
        direction = np.array(params[:3]) + [1e-3, 0.0, 0.0]  # never the zero vector
        pose[:3, 3] = direction / np.linalg.norm(direction) * params[3]
    elif kind == "teleop":
        steps = np.random.default_rng(params[1]).normal(0.0, 1.0, (length, 3)) * params[0]
        out = []
        for p in base[:3, 3] + np.cumsum(steps, axis=0):
            T = base.copy()
            T[:3, 3] = p
            out.append(T)
        return out
    elif kind == "drift":
        out = []
        for k in range(length):
            T = base.copy()
            T[:3, 3] += np.array(params) * k * 1e-3
            out.append(T)
        return out
    elif kind == "invalid":
        bad = [np.full((4, 4), np.nan), np.eye(3), base * 1.5, "garbage", None]
        return [bad[params[k % len(params)]] for k in range(length)]
    else:
        return _segment(kind, base, length, np.random.default_rng(0))  # hold, singular, flip: no randomness
    return [pose] * length


def _check_fresh_stream(name, offsets, edge, parts, stop_at, lost, replay=""):
    robot = ROBOTS[name]
    q0 = _start(robot, np.array(offsets), edge)
    base = robot.fk(q0)
    targets = []
    for kind, length, params in parts:
        targets += _fresh_segment(kind, length, params, base)
    targets = (targets + [targets[-1]] * TICKS)[:TICKS]  # 2000 ticks: cut, or the last target held
    run = playback(StreamingIK(robot, q0, scene=SCENE), targets, stop_at=stop_at, lost=lost)
    try:
        assert_stream_ok(robot, run, q0, scene=SCENE)
    except AssertionError as exc:
        raise AssertionError(f"{name} {[p[:2] for p in parts]} stop_at={stop_at} lost={len(lost)} edge={edge} "
                             f"(replay: {replay})\n{exc}") from None


def _start(robot: Robot, offsets: np.ndarray, edge, scene: Scene = SCENE) -> np.ndarray:
    """home + offsets inside the safe limits (5 cm), optionally one joint 5 mrad inside a spec
    limit (inside the safety margin), joint 4 at least 0.1 rad below q_elbow_flip; a start in
    contact with the arm itself or ``scene`` is discarded (hypothesis ``assume``)."""
    lim = robot.safe_joint_limits
    q0 = np.clip(home_configuration(robot) + offsets, lim.position_min + 0.05, lim.position_max - 0.05)
    if edge is not None:
        joint, side = edge
        q0[joint] = robot.joint_limits.position_max[joint] - 0.005 if side > 0 else robot.joint_limits.position_min[joint] + 0.005
    q0[3] = min(q0[3], robot.q_elbow_flip - 0.1)
    if robot.self_collision_distance(q0)[0] <= robot.margins.self_collision or \
            scene.smallest_distance(robot, q0)[0] <= robot.margins.scene:
        assume(False)  # the arm cannot start inside itself or the table
    return q0


def _check_stream(name, seed, kinds, stop_at, n_lost, edge, with_scene: bool = True):
    """One fixed-corpus stream; ``with_scene=False``: no scene (and no check of the start
    against it), for recorded streams that start below the mounting plane."""
    robot = ROBOTS[name]
    rng = np.random.default_rng(seed)
    scene = SCENE if with_scene else Scene.empty()
    q0 = _start(robot, rng.uniform(-0.4, 0.4, 7), edge, scene)
    base = robot.fk(q0)
    cuts = np.sort(rng.choice(np.arange(1, TICKS), size=len(kinds) - 1, replace=False)) if len(kinds) > 1 else []
    bounds = [0, *cuts, TICKS]
    targets = []
    for kind, a, b in zip(kinds, bounds[:-1], bounds[1:]):
        targets += _segment(kind, base, int(b - a), rng)
    lost = rng.choice(np.arange(2, TICKS), size=n_lost, replace=False)
    run = playback(StreamingIK(robot, q0, scene=scene), targets, stop_at=stop_at, lost=lost)
    try:
        assert_stream_ok(robot, run, q0, scene=scene)
    except AssertionError as exc:
        raise AssertionError(f"{name} seed={seed} {kinds} stop_at={stop_at} lost={len(lost)} edge={edge}\n{exc}") from None
