"""The validator's collision conditions: self-collision (necessary, the robot's own error) and
scene collision (only with a scene; counted in ok, no robot error name)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from qpik.check import CONDITIONS, check_trajectory
from qpik.io import save_joint_trajectory
from qpik.paths import HOME, smooth_step
from qpik.robot import Robot
from qpik.scene import Scene

ROOT = Path(__file__).resolve().parent.parent
DT = 1e-3
INTO_LINK2 = HOME + np.array([0.0, 0.0, 0.0, -0.5, -0.5, -0.5, -0.5])  # the hand 5 mm into link 2's capsule
BELOW_TABLE = HOME + np.array([0.0, 1.6, 0.0, 0.0, 0.0, 0.0, 0.0])  # bent forward: the hand under z = 0


def septic(q_a, q_b, duration=3.0):
    t = np.arange(1, int(round(duration / DT)) + 1) * DT
    q = q_a + (q_b - q_a) * smooth_step(t / duration)[:, None]
    return np.vstack([q, q[-1], q[-1]])


def _others_pass(report, *names):
    return all(c.passed for c in report.conditions if c.name not in names and c.kind != "recommended")


def test_self_collision_is_checked_always_and_names_the_robots_error():
    robot = Robot.load("fr3", tool="hand")
    q = septic(HOME, INTO_LINK2)
    report = check_trajectory(robot, q, HOME)
    c = report["self_collision"]
    assert not c.passed and not report.ok and c.kind == "necessary"
    assert c.error == CONDITIONS["self_collision"][1] == "self_collision_avoidance_violation"
    assert c.pair == ("link2", "hand") and c.distance < 0
    d, _ = robot.self_collision_distance(q)
    assert c.first_tick == int(np.flatnonzero(d <= 0)[0]) and c.distance == pytest.approx(d.min())
    assert _others_pass(report, "self_collision")
    assert "scene_collision" not in [x.name for x in report.conditions]  # no scene given
    assert "link2-hand" in report.table() and report.self_collision_distance.shape == (len(q),)
    # the flange tool has no hand capsules: the same motion is free (link7 clears link 2)
    assert check_trajectory(Robot.load("fr3"), q, HOME)["self_collision"].passed


def test_scene_collision_counts_in_ok_without_a_robot_error():
    robot = Robot.load("panda", tool="hand")
    q = septic(HOME, BELOW_TABLE, 4.0)
    assert check_trajectory(robot, q, HOME).ok  # the robot itself would run it
    report = check_trajectory(robot, q, HOME, scene=Scene.default())
    c = report["scene_collision"]
    assert not c.passed and not report.ok and c.kind == "scene" and "no robot error" in c.error
    assert c.pair[1] == "mounting_plane" and c.distance < 0
    d, _ = Scene.default().smallest_distance(robot, q)
    assert c.first_tick == int(np.flatnonzero(d <= 0)[0])
    assert json.loads(json.dumps(report.to_dict()))["ok"] is False


def test_a_free_motion_passes_both():
    robot = Robot.load("fr3", tool="hand")
    q = septic(HOME, HOME + np.array([0.3, -0.2, 0.2, 0.3, 0.2, -0.2, 0.5]))
    report = check_trajectory(robot, q, HOME, scene=Scene.load(ROOT / "configs" / "scenes" / "table.toml"))
    assert report.ok and report["self_collision"].passed and report["scene_collision"].passed
    assert report["self_collision"].distance > 0.05


def test_cli_check_with_a_scene(tmp_path):
    path = save_joint_trajectory(tmp_path / "down.csv", HOME, septic(HOME, BELOW_TABLE, 4.0))
    run = lambda *extra: subprocess.run([sys.executable, "-m", "qpik", "check", str(path), "--robot", "fr3",  # noqa: E731
                                         "--tool", "hand", *extra], capture_output=True, text=True, cwd=ROOT)
    without = run()
    assert without.returncode == 0, without.stdout + without.stderr
    with_scene = run("--scene", "configs/scenes/table.toml")
    assert with_scene.returncode == 1 and "scene_collision" in with_scene.stdout and "table" in with_scene.stdout
