"""Fixed mode keeps self-collision and scene distances (rows of its NLP at the knots, every
1 kHz command checked after the solve); a path that cannot be followed without contact is
refused with ok=False naming the pair and the path sample. Time-optimal mode checks its joint
path's distances at every 1 kHz command (ok=False naming the pair and the sample) and moves a
path in contact away through the null space (qpik.offline.clearance, distance rows in the
null-space stage)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import qpik
from qpik import paths
from qpik.offline.distance_rows import SLOTS, DistanceModel, distance_rows_expression
from qpik.paths import HOME, smooth_step
from qpik.robot import Robot

INTO_LINK2 = HOME + np.array([0.0, 0.0, 0.0, -0.5, -0.5, -0.5, -0.5])  # the hand 5 mm into link 2's capsule


def test_a_path_into_the_base_is_refused_with_the_pair_and_sample():
    robot = Robot.load("fr3", tool="hand")
    times = np.linspace(0.0, 3.0, 301)
    joints = HOME + (INTO_LINK2 - HOME) * smooth_step(times / 3.0)[:, None]
    poses = np.array([robot.fk(q) for q in joints])  # the Cartesian path of a joint motion into link 2
    result = qpik.optimize_path(robot, poses, HOME, times=times, verbose=False)
    # fixed mode keeps the margin (no contact) and refuses the path: the deviation is limited by the pair
    assert not result.ok and result.report.ok
    assert robot.self_collision_distance(result.q)[0].min() >= robot.margins.self_collision - 1e-4
    assert "exact tracking is limited by: distance link2-hand" in result.message and "path sample" in result.message
    assert result.suggested_times is None  # a slower timing does not help a path into the body
    timed = qpik.optimize_path(robot, poses, HOME, mode="time_optimal", scene=qpik.Scene.default(), verbose=False)
    assert not timed.ok and "self collision: contact from command" in timed.message and "link2-hand" in timed.message
    assert "distance margin not kept by the joint path" in timed.message and "path sample" in timed.message
    # ... and returns no commands: a trajectory into the body is never handed out, even with ok=False
    assert len(timed.q) == 0 and timed.report is None
    assert "no trajectory is returned: the best one found breaks self_collision" in timed.message


def test_time_optimal_keeps_the_default_scene_on_an_ordinary_path():
    robot = Robot.load("fr3", tool="hand")
    _, poses = paths.line(paths.home_pose(robot), displacement=(0.1, 0.1, -0.1), duration=2.0)
    q0 = paths.home_configuration(robot)
    scene = qpik.Scene.default()
    res = qpik.optimize_path(robot, poses[::10], q0, mode="time_optimal", scene=scene, verbose=False)
    assert res.ok and qpik.check_trajectory(robot, res.q, q0, scene=scene).ok
    assert robot.self_collision_distance(res.q)[0].min() >= robot.margins.self_collision
    assert scene.smallest_distance(robot, res.q)[0].min() >= robot.margins.scene


@pytest.mark.parametrize("tool", ["flange", "hand"])
def test_distance_rows_are_lower_bounds_exact_where_their_normal_was_taken(tool):
    robot = Robot.load("fr3", tool=tool)
    scene = (qpik.Scene.default().add_box((0.4, 0.1, 0.3), (0.05, 0.1, 0.2), rotation=_rot_z(0.4), name="box")
             .add_sphere((0.3, -0.3, 0.5), 0.05).add_capsule((-0.3, 0.2, 0.1), (-0.2, 0.3, 0.6), 0.03))
    model = DistanceModel.build(robot, scene)
    C = model.n_capsules
    capsules = tuple(range(C))
    q = ca.SX.sym("q", 7)
    p = ca.SX.sym("p", SLOTS * (5 + 2 * C))
    rows = ca.Function("rows", [q, p], [ca.vertcat(*distance_rows_expression(robot, q, p, SLOTS, capsules))])
    rng = np.random.default_rng(3)
    sl = robot.safe_joint_limits
    checked = 0
    for _ in range(10):
        q0 = rng.uniform(sl.position_min, sl.position_max)
        q1 = q0 + rng.normal(scale=0.1, size=7)
        d0, d1 = model.distances(q0)[0], model.distances(q1)[0]
        for i in range(0, len(model.pairs), SLOTS):
            pairs = list(range(i, min(i + SLOTS, len(model.pairs))))
            par = np.concatenate([model.slot(k, q0, 0.0, capsules) for k in pairs]
                                 + [DistanceModel.inactive(C)] * (SLOTS - len(pairs)))
            margins = np.array([model.pairs[k].margin for k in pairs])
            for qq, d in ((q0, d0), (q1, d1)):
                r = np.array(rows(qq, par)).reshape(SLOTS, 4)[:len(pairs)].min(axis=1)
                bound = r + margins  # the projection bound on the distance
                assert np.all(bound <= d[pairs] + 1e-9)
                if qq is q0:  # where the normal was taken the bound is the distance (separated pairs)
                    clear = d[pairs] > 1e-6
                    assert np.allclose(bound[clear], d[pairs][clear], atol=1e-9)
                    checked += int(clear.sum())
    assert checked > 100


def test_a_box_in_the_seeds_way_is_avoided_through_the_null_space():
    robot = Robot.load("fr3")
    t, poses = paths.line(paths.home_pose(robot), displacement=(-0.15, 0.0, 0.0), duration=3.0)
    t, poses = t[::10], poses[::10]
    q0 = paths.home_configuration(robot)
    scene = qpik.Scene.default().add_box((-0.30, 0.0, 0.62), (0.04, 0.03, 0.1), name="post")
    assert scene.smallest_distance(robot, q0)[0] > robot.margins.scene  # the start is clear …
    plain = qpik.optimize_path(robot, poses, q0, times=t, verbose=False)
    assert plain.ok and not qpik.check_trajectory(robot, plain.q, q0, scene=scene).ok  # … the seed's way is not
    res = qpik.optimize_path(robot, poses, q0, times=t, scene=scene, verbose=False)
    assert res.report.ok and qpik.check_trajectory(robot, res.q, q0, scene=scene).ok
    assert scene.smallest_distance(robot, res.q)[0].min() >= robot.margins.scene - 1e-4
    assert res.ok and res.max_position_deviation <= 1e-4  # around it through the null space, on the path
    assert "distance link4-post" not in res.message
    # time-optimal: the IK chain's joint path runs into the post; it is moved away through the null space
    timed = qpik.optimize_path(robot, poses, q0, mode="time_optimal", scene=scene, verbose=False)
    assert timed.ok and "clearance: the joint path moved" in timed.message
    assert qpik.check_trajectory(robot, timed.q, q0, scene=scene).ok
    assert scene.smallest_distance(robot, timed.q)[0].min() >= robot.margins.scene - 1e-4
    assert robot.self_collision_distance(timed.q)[0].min() >= robot.margins.self_collision - 1e-4
    assert timed.max_position_deviation <= 1e-4


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
