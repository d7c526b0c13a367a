"""StreamingIK keeps its distances: targets inside the body, below the table and behind a box
are approached as close as the margins allow, every stream passes every FCI condition (the
validator with the scene), and the distances are checked again with coal."""

from __future__ import annotations

import numpy as np
import pytest
from coal_reference import scene_distances, self_distances

from qpik.check import check_trajectory
from qpik.paths import HOME
from qpik.robot import Robot
from qpik.scene import Scene
from qpik.stream import Status, StreamingIK

PROBES = {"base": (0.0, 0.0, 0.05), "beside": (0.05, 0.0, 0.15), "behind": (-0.2, 0.0, 0.3),
          "below_table": (0.15, 0.0, -0.1)}
HOLD = 2500  # ticks the target is held (2.5 s: the arm reaches the body after ~0.8 s)
LINEARISATION = 5e-4  # m: how far below its margin a distance may dip (the rows are first order)


def _stream(robot, scene, target, ticks=HOLD):
    ik = StreamingIK(robot, HOME, scene=scene)
    commands, statuses, reasons = [], [], []
    for _ in range(ticks):
        c = ik.step(target)
        commands.append(c.q)
        statuses.append(c.status)
        reasons.append(c.reason)
    ik.stop()
    while not ik.at_rest:
        commands.append(ik.step(None).q)
    commands += [commands[-1]] * 2
    return np.array(commands), statuses, reasons


def _check_distances(robot, scene, q, following=None):
    """Every distance above its margin (less the rows' linearisation) until the first tick in
    ``following`` (a command of the certified stop, which guarantees half the margin and may
    leave a pair inside its margin; the rows then keep it from closing further), above half
    of it from there on."""
    from qpik.limits.stop_distance import FLOOR_SHARE

    d, pairs = robot.self_collision_distance(q)
    ds, spairs = scene.smallest_distance(robot, q)
    rows = np.ones(len(q), bool)
    if following is not None and np.any(following):
        rows[int(np.argmax(following)):] = False
    for dist, names, margin in ((d, pairs, robot.margins.self_collision), (ds, spairs, robot.margins.scene)):
        floor = np.where(rows, margin - LINEARISATION, FLOOR_SHARE * margin)
        bad = np.flatnonzero(dist <= floor)
        assert not bad.size, f"{names[bad[0]]} at {dist[bad[0]] * 1e3:.2f} mm (tick {bad[0]})"
    k, ks = int(np.argmin(d)), int(np.argmin(ds))
    for tick in {k, ks, len(q) - 1}:  # the closest moments, again with coal on Pinocchio's frames
        share = 1.0 if rows[tick] else FLOOR_SHARE
        slack = LINEARISATION if rows[tick] else 0.0
        assert self_distances(robot, q[tick]).min() > share * robot.margins.self_collision - slack - 1e-6
        assert scene_distances(robot, scene, q[tick]).min() > share * robot.margins.scene - slack - 1e-6


@pytest.mark.parametrize("probe", sorted(PROBES))
@pytest.mark.parametrize("name, tool", [("fr3", "hand"), ("panda", "hand"), ("fr3", "flange"), ("panda", "flange")])
def test_targets_into_the_body_and_below_the_table_keep_every_distance(name, tool, probe):
    robot = Robot.load(name, tool=tool)
    scene = Scene.default()
    target = robot.fk(HOME).copy()
    target[:3, 3] = PROBES[probe]
    q, statuses, reasons = _stream(robot, scene, target)
    report = check_trajectory(robot, q, HOME, scene=scene)
    assert report.ok, report.table()
    _check_distances(robot, scene, q, following=np.array([s == Status.FALLBACK for s in statuses]))
    # the only fallback allowed: a command the certified stop refused (near the body or the
    # plane the stop after a command may come closer than half a margin, or the check runs out
    # of its work budget; the tick follows the last verified stop instead). Measured: 0–6 % of
    # the ticks on most probes, 8 % (FR3) and 30 % (Panda) with the hand below the table.
    fallback = [r for s, r in zip(statuses, reasons) if s == Status.FALLBACK]
    assert all("following the certified stop" in r for r in fallback)
    assert len(fallback) <= 0.4 * HOLD
    assert statuses[HOLD - 1] in (Status.LIMITED, Status.UNREACHABLE, Status.FALLBACK)  # held as close as allowed
    assert any("keeping distance:" in r for r in reasons) or statuses[HOLD - 1] == Status.UNREACHABLE


def test_a_box_on_the_straight_path_is_gone_around_or_stopped_at():
    robot = Robot.load("fr3", tool="hand")
    start = robot.fk(HOME)
    target = start.copy()
    target[:3, 3] = (0.55, 0.0, 0.2)
    middle = 0.5 * (start[:3, 3] + target[:3, 3])
    scene = Scene.default().add_box(middle, (0.05, 0.15, 0.03), name="box")
    q, statuses, reasons = _stream(robot, scene, target, ticks=3000)
    report = check_trajectory(robot, q, HOME, scene=scene)
    assert report.ok, report.table()
    _check_distances(robot, scene, q)
    assert any("-box" in r for r in reasons)


@pytest.mark.parametrize("name", ["fr3", "panda"])
def test_a_reachable_target_outside_the_obstacles_is_still_reached(name):
    robot = Robot.load(name, tool="hand")
    scene = Scene.default().add_box((0.5, 0.3, 0.075), (0.075, 0.075, 0.075), name="box")
    target = robot.fk(HOME).copy()
    target[:3, 3] += (0.1, -0.15, -0.25)
    ik = StreamingIK(robot, HOME, scene=scene)
    errors = [ik.step(target).position_error for _ in range(3000)]
    assert errors[-1] < 1e-3
    assert ik.step(target).status == Status.TRACKING


def test_self_collision_rows_can_be_switched_off_and_follow_the_tool():
    robot = Robot.load("fr3", tool="hand")
    assert StreamingIK(robot, HOME)._distance is not None  # on by default: it is what the robot checks
    assert StreamingIK(robot, HOME, self_collision=False)._distance is None
    assert len(StreamingIK(robot, HOME, self_collision=False, scene=Scene.default())._distance) == 10


@pytest.mark.parametrize("probe", ["base", "below_table"])
def test_certified_distances_keep_the_probes_too(probe):
    """With ``certify_distances`` the stop after every command is also checked against every
    pair (half its margin): the probes stay accepted, their distances kept, and the command
    stream is the controller's, not a frozen arm (it still gets within 2 cm of the margin)."""
    robot = Robot.load("fr3", tool="hand")
    scene = Scene.default()
    target = robot.fk(HOME).copy()
    target[:3, 3] = PROBES[probe]
    ik = StreamingIK(robot, HOME, scene=scene, certify_distances=True)
    assert ik.certified.distances is not None
    commands, reasons = [], []
    for _ in range(2000):
        c = ik.step(target)
        commands.append(c.q)
        reasons.append(c.reason)
    ik.stop()
    while not ik.at_rest:
        commands.append(ik.step(None).q)
    q = np.array(commands + [commands[-1]] * 2)
    report = check_trajectory(robot, q, HOME, scene=scene)
    assert report.ok, report.table()
    _check_distances(robot, scene, q)
    d = min(robot.self_collision_distance(q)[0].min(), scene.smallest_distance(robot, q)[0].min())
    assert d < robot.margins.self_collision + 0.02


@pytest.mark.parametrize("seed", [41001, 41002, 41006, 41011, 41031, 41036])
def test_hostile_streams_among_random_obstacles_are_accepted(seed):
    """Streams of ``benchmarks/fuzz.py --obstacles`` (a random robot, tool and start, 1–3 random
    spheres, boxes and capsules, half of them next to the start pose, and hostile targets):
    every command passes every condition of the validator with that scene, the scene's
    collision condition included; the distances are checked again with coal. The seeds are
    ones on which a controller that keeps only the mounting plane hits a random obstacle
    (measured: 9 of the first 40 seeds, these among them)."""
    from benchmarks.fuzz import make_stream, run_stream

    stream = make_stream(seed, ["fr3", "panda"], obstacles=True)
    assert len(stream["scene"]) >= 2  # the mounting plane and at least one random obstacle
    robot = Robot.load(stream["robot"], tool=stream["tool"])
    commands, _, _ = run_stream(stream, robot)
    report = check_trajectory(robot, commands, stream["q_start"], scene=stream["scene"])
    assert report.ok, report.table()
    assert min(scene_distances(robot, stream["scene"], q).min() for q in commands[::25]) > 0.0
