"""qpik.sim: the MuJoCo model agrees with the Robot's kinematics and dynamics, and the
simulated joint impedance controller tracks joint commands."""

import mujoco
import numpy as np
import pytest

from conftest import assert_stream_ok
from qpik import Robot
from qpik.sim import (SOFT_DAMPING, SOFT_STIFFNESS, Simulator, ViewerUnavailable, build_model, launch_viewer,
                      mink_configuration, site_pose)

ROBOTS = [("fr3", "flange"), ("fr3", "hand"), ("panda", "flange"), ("panda", "hand")]
HOME = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])


def random_q(robot, rng, n):
    return rng.uniform(robot.joint_limits.position_min, robot.joint_limits.position_max, size=(n, 7))


@pytest.mark.parametrize("name,tool", ROBOTS)
def test_site_poses_equal_robot_fk(name, tool):
    robot = Robot.load(name, tool=tool)
    model = build_model(robot)
    data = mujoco.MjData(model)
    for q in random_q(robot, np.random.default_rng(1), 30):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        for frame in robot.tools:
            np.testing.assert_allclose(site_pose(model, data, frame), robot.fk(q, frame), atol=1e-14, rtol=0)


@pytest.mark.parametrize("name,tool", ROBOTS)
def test_mass_matrix_and_gravity_equal_pinocchio(name, tool):
    """Inertials (with the hand's payload when the hand is the tool) are the Robot's."""
    robot = Robot.load(name, tool=tool)
    model = build_model(robot)
    data = mujoco.MjData(model)
    mass = np.zeros((7, 7))
    for q in random_q(robot, np.random.default_rng(2), 10):
        data.qpos[:], data.qvel[:] = q, 0.0
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, mass)
        np.testing.assert_allclose(mass, robot.kinematics.mass_matrix(q), atol=1e-14, rtol=0)  # README's figures
        np.testing.assert_allclose(data.qfrc_bias, robot.kinematics.gravity(q), atol=1e-13, rtol=0)


def test_model_names_ranges_and_timestep():
    robot = Robot.load("fr3")
    model = build_model(robot)
    assert model.opt.timestep == 1e-3
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)]
    assert names == [f"joint{i}" for i in range(1, 8)]
    np.testing.assert_array_equal(model.jnt_range[:, 0], robot.joint_limits.position_min)
    np.testing.assert_array_equal(model.jnt_range[:, 1], robot.joint_limits.position_max)
    assert np.all(model.jnt_limited == 1)
    assert np.all(model.dof_damping == 0) and np.all(model.dof_armature == 0)


@pytest.mark.parametrize("name", ["fr3", "panda"])
def test_mink_flange_pose_equals_robot_fk(name):
    robot = Robot.load(name)
    configuration = mink_configuration(robot)
    for q in random_q(robot, np.random.default_rng(3), 10):
        configuration.update(q)
        T = configuration.get_transform_frame_to_world("flange", "site").as_matrix()
        np.testing.assert_allclose(T, robot.fk(q, "flange"), atol=1e-9, rtol=0)


def test_simulator_holds_still_under_gravity():
    robot = Robot.load("fr3")
    sim = Simulator(robot, HOME)
    for _ in range(200):
        state = sim.step(HOME, np.zeros(7))
    np.testing.assert_allclose(state.q, HOME, atol=1e-9)
    np.testing.assert_allclose(state.dq, 0.0, atol=1e-9)
    np.testing.assert_allclose(state.tau, robot.kinematics.gravity(HOME), atol=1e-6)


def smooth_motion(n, amplitude=0.3, frequency=0.5):
    """q0 + A (1 − cos ωt) on every joint: starts at rest, peak acceleration A ω² ≈ 3 rad/s²."""
    t = 1e-3 * np.arange(1, n + 1)[:, None]
    w = 2 * np.pi * frequency
    return HOME + amplitude * (1 - np.cos(w * t)), amplitude * w * np.sin(w * t) * np.ones(7)


@pytest.mark.parametrize("gains,tolerance", [(None, 1.7e-3), ((SOFT_STIFFNESS, SOFT_DAMPING), 8.5e-3)])  # README
def test_simulator_tracks_a_smooth_joint_motion(gains, tolerance):
    robot = Robot.load("fr3")
    stiffness, damping = gains or (None, None)
    sim = Simulator(robot, HOME, stiffness=stiffness, damping=damping)
    q_c, dq_c = smooth_motion(2000)
    for a, b in zip(q_c, dq_c):
        sim.step(a, b)
    history = sim.history()
    assert history.q.shape == history.tau.shape == history.q_commanded.shape == (2000, 7)
    np.testing.assert_allclose(history.time[[0, -1]], [1e-3, 2.0])
    np.testing.assert_array_equal(history.q_commanded, q_c)
    error = np.abs(history.q - q_c).max()
    assert 0 < error < tolerance


def test_stiff_default_tracks_better_than_soft_gains():
    robot = Robot.load("fr3")
    q_c, dq_c = smooth_motion(1500)
    errors = []
    for stiffness, damping in [(None, None), (SOFT_STIFFNESS, SOFT_DAMPING)]:
        sim = Simulator(robot, HOME, stiffness=stiffness, damping=damping)
        for a, b in zip(q_c, dq_c):
            sim.step(a, b)
        errors.append(np.abs(sim.history().q - q_c).max())
    assert errors[0] < errors[1] / 2


def test_simulator_rejects_bad_input():
    robot = Robot.load("fr3")
    with pytest.raises(ValueError, match="q0"):
        Simulator(robot, np.zeros(6))
    with pytest.raises(ValueError, match="outside the joint position limits on joints \\[4, 6\\]"):
        Simulator(robot, np.zeros(7))
    with pytest.raises(ValueError, match="stiffness"):
        Simulator(robot, HOME, stiffness=-np.ones(7))
    sim = Simulator(robot, HOME)
    with pytest.raises(ValueError, match="q_c"):
        sim.step(np.full(7, np.nan))


def test_viewer_without_display_says_so(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    model = build_model(Robot.load("fr3"))
    with pytest.raises(ViewerUnavailable, match="no display"):
        launch_viewer(model, mujoco.MjData(model))


def test_viewer_is_synced_at_about_60_hz_of_simulated_time(monkeypatch):
    """With a display, open_viewer uses mujoco.viewer.launch_passive (replaced here by a recorder)."""
    import mujoco.viewer

    class Recorder:
        def __init__(self):
            self.syncs, self.closed = 0, False

        def sync(self):
            self.syncs += 1

        def is_running(self):
            return True

        def close(self):
            self.closed = True

    recorder = Recorder()
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(mujoco.viewer, "launch_passive", lambda model, data: recorder)
    sim = Simulator(Robot.load("fr3"), HOME)
    sim.open_viewer()
    for _ in range(170):
        sim.step(HOME)
    sim.close_viewer()
    assert recorder.syncs == 10 and recorder.closed  # every 17 steps (1/60 s rounded to 1 ms ticks)


# ---------------------------------------------------------------------------- qpik demo
@pytest.fixture(scope="module")
def short_demo():
    """The demo schedule compressed into 2 s of streaming (no files)."""
    from qpik.demo import run_demo

    return run_demo("fr3", duration=2.0, out=None, quiet=True)


def test_demo_commands_are_accepted_and_end_at_rest(short_demo):
    result = short_demo
    assert result.report.ok, result.report.table()
    # the demo logs statuses, not reasons: a `fallback` tick follows the certified stop, whose
    # commands keep the Cartesian norms (judged on every tick) but not the QP's per-axis cube
    from types import SimpleNamespace

    assert len(result.status_of_tick) == len(result.commands)
    outputs = [SimpleNamespace(reason="following the certified stop" if s == "fallback" else "")
               for s in result.status_of_tick]
    assert_stream_ok(result.robot, SimpleNamespace(outputs=outputs), result.q_start, result.commands)
    assert result.at_rest and result.ok
    assert result.stream_ticks == 2000 and len(result.commands) == 2000 + result.stop_ticks
    np.testing.assert_array_equal(result.commands[-1], result.commands[-3])
    assert "ACCEPTED" in result.summary()


def test_demo_hostile_segment_is_reported_as_such(short_demo):
    statuses = short_demo.statuses
    assert set(statuses) == {"figure-eight 1", "jump", "out of reach", "into the base", "below the table", "return",
                             "figure-eight 2", "stop"}
    assert "tracking" not in statuses["out of reach"]  # 1 m beyond the reach: never plainly tracking
    assert statuses["stop"].get("at_rest", 0) >= 1
    # the reported tracking errors are fk(command) and fk(simulated arm) against the target of
    # the same tick, over the figure-eight segments: recomputed here from the logged positions
    smooth = np.isin(short_demo.segment_of_tick, [i for i, s in enumerate(short_demo.segments) if s.smooth])
    targets = short_demo.target_positions[smooth]
    commanded = np.linalg.norm(short_demo.commanded_positions[smooth] - targets, axis=1)
    measured = np.linalg.norm(short_demo.measured_positions[smooth] - targets, axis=1)
    assert short_demo.command_position_error.max == pytest.approx(commanded.max(), abs=1e-12)
    assert short_demo.command_position_error.p50 == pytest.approx(np.percentile(commanded, 50), abs=1e-12)
    assert short_demo.measured_position_error.max == pytest.approx(measured.max(), abs=1e-12)
    # the QP runs inside step(): tick by tick solve ≤ step, so every order statistic is too
    for name in ("p50", "p99", "p999", "max"):
        assert 0 <= getattr(short_demo.solve_time, name) <= getattr(short_demo.step_time, name), name


def test_demo_with_a_targets_file_writes_plots_and_commands(tmp_path, monkeypatch, capsys):
    from qpik.cli import main
    from qpik.io import load_joint_trajectory, save_cartesian_path
    from qpik.paths import home_pose, line

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    csv = save_cartesian_path(tmp_path / "line.csv", *line(home_pose(Robot.load("fr3")), (0.0, 0.1, 0.0), duration=0.5))
    out = tmp_path / "out"
    status = main(["demo", "--targets", str(csv), "--out", str(out), "--viewer", "--quiet"])
    assert "no display" in capsys.readouterr().err
    assert status == 0
    for name in ("commands.csv", "joints.png", "position_velocity.png", "cartesian.png"):
        assert (out / name).stat().st_size > 0, name
    trajectory = load_joint_trajectory(out / "commands.csv")
    np.testing.assert_array_equal(trajectory.q_start, HOME)
    assert len(trajectory.commands) > 500


def test_demo_on_the_panda_with_the_hand_is_accepted():
    from qpik.demo import run_demo

    result = run_demo("panda", duration=1.5, tool="hand", out=None, quiet=True)
    assert result.robot.name == "panda" and result.robot.ee_frame == "hand"
    assert result.ok, result.report.table()
    assert_stream_ok(result.robot, None, result.q_start, result.commands)
