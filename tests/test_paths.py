"""Cartesian path generators: smooth (finite differences), at rest where promised, reachable."""

from __future__ import annotations

import numpy as np
import pytest

from qpik.errors import InvalidTarget
from qpik.geometry import pose_error, so3_log
from qpik.paths import (
    HOME,
    circle,
    figure_eight,
    home_configuration,
    home_pose,
    line,
    smooth_step,
    smooth_step_derivatives,
    step,
)
from qpik.robot import Robot

DT = 1e-3


def derivatives(times: np.ndarray, poses: np.ndarray):
    """Backward-difference velocity, acceleration, jerk of the positions (rows 1.., 2.., 3..)."""
    p = poses[:, :3, 3]
    v = np.diff(p, axis=0) / DT
    a = np.diff(v, axis=0) / DT
    j = np.diff(a, axis=0) / DT
    return v, a, j


def test_smooth_step_values_and_derivatives():
    x = np.linspace(0, 1, 2001)
    s, ds, dds, ddds = smooth_step_derivatives(x)
    assert s[0] == 0 and s[-1] == 1 and np.all(np.diff(s) > 0)
    for d in (ds, dds, ddds):
        assert abs(d[0]) < 1e-12 and abs(d[-1]) < 1e-9
    h = x[1] - x[0]
    np.testing.assert_allclose(np.gradient(s, h)[1:-1], ds[1:-1], atol=1e-5)
    np.testing.assert_allclose(np.gradient(ds, h)[1:-1], dds[1:-1], atol=1e-4)
    np.testing.assert_allclose(np.gradient(dds, h)[1:-1], ddds[1:-1], atol=1e-3)
    assert smooth_step(-1.0) == 0 and smooth_step(2.0) == 1
    assert ds.max() == pytest.approx(35 / 16)  # peak at x = 1/2


def test_home(fr3, panda):
    np.testing.assert_array_equal(home_configuration(fr3), [0, -np.pi / 4, 0, -3 * np.pi / 4, 0, np.pi / 2, np.pi / 4])
    for robot in (fr3, panda):
        T = home_pose(robot)
        np.testing.assert_allclose(T, robot.fk(HOME))
        assert T[2, 2] == pytest.approx(-1.0)  # flange pointing down


def generated(robot: Robot):
    P = home_pose(robot)
    return {
        "circle": circle(P),
        "circle_yz": circle(P, radius=0.1, period=1.5, duration=6.0, ramp=1.5, plane="yz"),
        "figure_eight": figure_eight(P),
        "line": line(P),
    }


@pytest.mark.parametrize("kind", ["circle", "circle_yz", "figure_eight", "line"])
def test_generators_are_smooth_and_rest_to_rest(fr3, kind):
    t, poses = generated(fr3)[kind]
    assert t[0] == 0 and np.allclose(np.diff(t), DT)
    assert poses.shape == (len(t), 4, 4)
    # orientation held fixed
    R0 = poses[0, :3, :3]
    assert max(np.linalg.norm(so3_log(R @ R0.T)) for R in poses[:, :3, :3]) < 1e-12
    v, a, j = derivatives(t, poses)
    # start and end at rest at the centre / start: velocity and acceleration ~0
    for edge in (0, -1):
        assert np.linalg.norm(v[edge]) < 1e-6 and np.linalg.norm(a[edge]) < 1e-3
    np.testing.assert_allclose(poses[0], home_pose(fr3), atol=1e-15)
    # smooth: jerk bounded and continuous (no sample-to-sample jump beyond O(dt))
    assert np.max(np.linalg.norm(j, axis=1)) < 50.0
    assert np.max(np.linalg.norm(np.diff(j, axis=0), axis=1)) < 0.5
    # and comfortably inside both robots' Cartesian limits
    for robot in (fr3, Robot.load("panda")):
        c = robot.cartesian_limits
        assert np.max(np.linalg.norm(v, axis=1)) < 0.5 * c.translation_velocity_max
        assert np.max(np.linalg.norm(a, axis=1)) < 0.5 * c.translation_acceleration_max


def test_shapes_of_the_paths(fr3):
    P = home_pose(fr3)
    c = P[:3, 3]
    _, poses = circle(P, radius=0.15, period=2.0, duration=10.0, ramp=2.0)
    p = poses[:, :3, 3] - c
    r = np.linalg.norm(p[:, :2], axis=1)
    assert np.max(np.abs(p[:, 2])) == 0  # horizontal
    assert r[:2000].max() < 0.15 and np.allclose(r[2000:8001], 0.15)
    _, poses = figure_eight(P, width=0.2, height=0.15, plane="yz")
    p = poses[:, :3, 3] - c
    assert np.max(np.abs(p[:, 0])) == 0
    assert np.ptp(p[:, 1]) == pytest.approx(0.2, abs=1e-6) and np.ptp(p[:, 2]) == pytest.approx(0.15, abs=1e-6)
    np.testing.assert_allclose(p[-1], 0, atol=1e-12)
    _, poses = line(P, displacement=(0.0, 0.5, 0.0), duration=4.0)
    np.testing.assert_allclose(poses[-1, :3, 3] - c, [0, 0.5, 0], atol=1e-15)
    d = poses[:, :3, 3] - c
    assert np.allclose(d[:, [0, 2]], 0) and np.all(np.diff(d[:, 1]) >= 0)


def test_step_jumps_once(fr3):
    P = home_pose(fr3)
    t, poses = step(P, offset=[0.0, 0.0, 0.05], at_time=0.5, duration=1.0)
    z = poses[:, 2, 3]
    jumps = np.flatnonzero(np.abs(np.diff(z)) > 0)
    assert len(jumps) == 1 and t[jumps[0] + 1] == pytest.approx(0.5)
    assert z[-1] - z[0] == pytest.approx(0.05)
    _, rotated = step(P, offset=[0, 0, 0, 0, 0, 0.2], at_time=0.2, duration=0.4)
    np.testing.assert_allclose(pose_error(rotated[-1], P)[3:], [0, 0, 0.2], atol=1e-12)


@pytest.mark.parametrize("call, error", [
    (lambda P: circle(P, radius=-1.0), ValueError),
    (lambda P: circle(P, duration=3.0, ramp=2.0), ValueError),
    (lambda P: circle(P, plane="xx"), ValueError),
    (lambda P: figure_eight(P, duration=0.0), ValueError),
    (lambda P: line(P, displacement=(0, 1)), ValueError),
    (lambda P: step(P, offset=[0, 0], at_time=0.1, duration=1.0), ValueError),
    (lambda P: line(P[:3]), InvalidTarget),
    (lambda P: circle(P * 2), InvalidTarget),
])
def test_bad_arguments(fr3, call, error):
    with pytest.raises(error):
        call(home_pose(fr3))


def ik(robot: Robot, target: np.ndarray, q0: np.ndarray, iterations: int = 100) -> np.ndarray:
    """Damped least squares on the 6-D pose error, joints clipped 0.02 rad inside the limits."""
    lo, hi = robot.joint_limits.position_min + 0.02, robot.joint_limits.position_max - 0.02
    q = q0.copy()
    for _ in range(iterations):
        e = pose_error(target, robot.fk(q))
        if np.linalg.norm(e) < 1e-10:
            break
        J = robot.jacobian(q)
        q = np.clip(q + J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), e), lo, hi)
    return q


@pytest.mark.parametrize("name", ["fr3", "panda"])
@pytest.mark.parametrize("tool", ["flange", "hand"])
def test_default_line_from_home_is_reachable(name, tool):
    """IK along the default line (0.5 m along +y from the home pose, fixed orientation) converges
    at 41 samples with every joint inside the limits: the line lies in the workspace."""
    robot = Robot.load(name, tool=tool)
    t, poses = line(home_pose(robot))
    q = home_configuration(robot)
    jl = robot.joint_limits
    for T in poses[::100]:
        q = ik(robot, T, q)
        assert np.linalg.norm(pose_error(T, robot.fk(q))) < 1e-8
        assert np.all(q > jl.position_min) and np.all(q < jl.position_max)
        assert q[3] < robot.q_elbow_flip  # same elbow branch as home
