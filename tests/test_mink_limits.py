"""qpik's limits dropped into mink's own solve_ik loop: the robot accepts what comes out."""

from __future__ import annotations

import mink
import numpy as np
import pytest

from qpik.check import check_trajectory
from qpik.mink_limits import CartesianMotionLimit, CommandHistory, JointMotionLimit
from qpik.paths import home_configuration, home_pose
from qpik.sim import mink_configuration


def _run_mink(robot, limits_for, ticks=1500, gain=1.0):
    q0 = home_configuration(robot)
    configuration = mink_configuration(robot)
    configuration.update(q0)
    task = mink.FrameTask("flange", "site", position_cost=1.0, orientation_cost=0.3, gain=gain)
    goal = home_pose(robot)
    goal[1, 3] += 0.3
    task.set_target(mink.SE3.from_matrix(goal))
    posture = mink.PostureTask(configuration.model, cost=1e-3)
    posture.set_target(q0)
    history = CommandHistory(robot, q0)
    commands = []
    for _ in range(ticks):
        velocity = mink.solve_ik(configuration, [task, posture], 1e-3, "daqp", limits=limits_for(configuration, history))
        configuration.integrate_inplace(velocity, 1e-3)
        history.push(configuration.q)
        commands.append(configuration.q[:7].copy())
    return q0, np.array(commands)


def test_stock_mink_loop_breaks_the_robot_limits_on_a_30_cm_step(fr3):
    def stock(configuration, history):
        return [mink.ConfigurationLimit(configuration.model),
                mink.VelocityLimit(configuration.model, {f"joint{i + 1}": v for i, v in enumerate(fr3.joint_limits.velocity_max)})]

    q0, commands = _run_mink(fr3, stock, ticks=300)
    report = check_trajectory(fr3, commands, q0)
    assert not report["joint_jerk"].passed and not report["joint_acceleration"].passed


def test_qpik_limits_in_mink_keep_every_joint_and_cartesian_condition(fr3):
    def qpik_limits(configuration, history):
        if not hasattr(qpik_limits, "cached"):
            qpik_limits.cached = [JointMotionLimit(history), CartesianMotionLimit(history)]
        return qpik_limits.cached

    # a greedy task (gain 1: the whole error in one tick) can drive mink's unshaped QP into
    # states where the Cartesian rows and the joint box leave no common point; a gentle gain
    # is what a mink user would pick at 1 kHz (StreamingIK shapes the target instead)
    q0, commands = _run_mink(fr3, qpik_limits, ticks=3000, gain=0.02)
    report = check_trajectory(fr3, commands, q0)
    necessary = [c for c in report.conditions if c.kind == "necessary"]
    assert all(c.passed for c in necessary), report.table()
    goal = home_pose(fr3)
    goal[1, 3] += 0.3
    assert np.linalg.norm(fr3.fk(commands[-1])[:3, 3] - goal[:3, 3]) < 1e-3


def test_command_history_refuses_what_no_limit_row_can_continue_from(fr3):
    """Before: a NaN q_start, a negative dt and a pushed NaN command were taken (every limit
    row then NaN), dt = 0 raised ZeroDivisionError, and after a pushed 0.5 rad jump (500 rad/s)
    the joint box forced the next displacement to 1 rad — the runaway continued."""
    q0 = home_configuration(fr3)
    with pytest.raises(ValueError, match="q_start must hold 7 finite"):
        CommandHistory(fr3, np.full(7, np.nan))
    with pytest.raises(ValueError, match="outside the joint position limits at joint"):
        CommandHistory(fr3, q0 + np.r_[10.0, np.zeros(6)])
    for dt in (0.0, -1e-3, np.nan):
        with pytest.raises(ValueError, match="dt must be a positive"):
            CommandHistory(fr3, q0, dt=dt)
    history = CommandHistory(fr3, q0)
    with pytest.raises(ValueError, match="the command must hold 7 finite"):
        history.push(np.full(7, np.nan))
    np.testing.assert_array_equal(history.state.q, q0)  # unchanged
    configuration = mink_configuration(fr3)
    configuration.update(q0)
    limits = [JointMotionLimit(history), CartesianMotionLimit(history)]
    history.push(q0 + 1e-7)  # within every limit
    assert history.broken is None
    for limit in limits:
        limit.compute_qp_inequalities(configuration, 1e-3)
    history.push(q0 + np.r_[0.5, np.zeros(6)])
    assert "joint velocity at joint 1" in history.broken
    for limit in limits:
        with pytest.raises(ValueError, match="broke a spec limit"):
            limit.compute_qp_inequalities(configuration, 1e-3)
