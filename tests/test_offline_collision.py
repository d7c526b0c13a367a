"""optimize_path reports a path that cannot be followed without self-collision: ok=False,
naming the command, the path sample and the pair (the NLP itself has no distance rows)."""

from __future__ import annotations

import numpy as np

from qpik.paths import HOME, smooth_step
from qpik.robot import Robot

INTO_LINK2 = HOME + np.array([0.0, 0.0, 0.0, -0.5, -0.5, -0.5, -0.5])  # the hand 5 mm into link 2's capsule


def test_a_path_into_the_base_is_refused_with_the_pair_and_sample():
    import qpik

    robot = Robot.load("fr3", tool="hand")
    times = np.linspace(0.0, 3.0, 301)
    joints = HOME + (INTO_LINK2 - HOME) * smooth_step(times / 3.0)[:, None]
    poses = np.array([robot.fk(q) for q in joints])  # the Cartesian path of a joint motion into link 2
    result = qpik.optimize_path(robot, poses, HOME, times=times)
    assert not result.ok
    assert not result.report["self_collision"].passed
    assert "self collision: contact from command" in result.message and "link2-hand" in result.message
    assert "path sample" in result.message
    timed = qpik.optimize_path(robot, poses, HOME, mode="time_optimal")
    assert not timed.ok and "self collision: contact from command" in timed.message and "link2-hand" in timed.message
