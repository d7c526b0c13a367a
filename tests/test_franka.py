"""qpik.franka: the pylibfranka bridge, run against tests/fake_franka.py (no robot here).

The fake records the 1 kHz desired positions the robot executed (extrapolated cycles after
lost packets included); the validator judges that sequence against the spec."""

import sys
from types import SimpleNamespace

import numpy as np
import pytest

from qpik import InvalidTarget
from qpik.check import check_trajectory
from qpik.cli import main
from qpik.franka import FrankaUnavailable, PathSampler, load_pylibfranka, run_path
from qpik.geometry import so3_exp
from qpik.io import save_cartesian_path
from qpik.paths import figure_eight, home_configuration, home_pose

from conftest import assert_stream_ok
from fake_franka import DT, ControlException, FakeFranka, JointPositions

IP = "172.16.0.2"


@pytest.fixture(scope="module")
def path(fr3):
    return figure_eight(home_pose(fr3), width=0.1, height=0.08, duration=1.5)


# ---------------------------------------------------------------------------- PathSampler
def test_path_sampler_interpolates_position_and_geodesic_rotation():
    a, b = np.eye(4), np.eye(4)
    b[:3, 3] = [0.2, -0.4, 0.6]
    b[:3, :3] = so3_exp(np.array([0.0, 0.0, 1.2]))
    sampler = PathSampler([1.0, 3.0], [a, b])
    mid = sampler(2.5)
    np.testing.assert_allclose(mid[:3, 3], 0.75 * b[:3, 3], atol=1e-12)
    np.testing.assert_allclose(mid[:3, :3], so3_exp(np.array([0.0, 0.0, 0.9])), atol=1e-12)
    np.testing.assert_array_equal(sampler(0.0), a)
    np.testing.assert_array_equal(sampler(7.0), b)
    assert (sampler.start, sampler.end) == (1.0, 3.0)


def test_path_sampler_holds_then_jumps_across_a_sample_interval_faster_than_the_limits():
    """The bridge reads a file as qpik stream does: 0.3 m in 10 ms (30 m/s) is a jump, held at
    the pose before it until the sample after it is due; 3 mm in 10 ms (0.3 m/s) is motion."""
    poses = [np.eye(4) for _ in range(4)]
    for T, x in zip(poses, (0.0, 0.003, 0.303, 0.306)):
        T[0, 3] = x
    times = [0.0, 0.01, 0.02, 0.03]
    sampler = PathSampler(times, poses, jump_speed=(3.0, 2.5))
    assert sampler(0.005)[0, 3] == pytest.approx(0.0015)
    assert sampler(0.0199)[0, 3] == 0.003 and sampler(0.02)[0, 3] == pytest.approx(0.303)
    assert PathSampler(times, poses)(0.015)[0, 3] == pytest.approx(0.153)  # without: a 30 m/s ramp


def test_path_sampler_rejects_bad_paths():
    with pytest.raises(ValueError, match="strictly increasing"):
        PathSampler([0.0, 0.0], [np.eye(4)] * 2)
    with pytest.raises(ValueError, match="shape"):
        PathSampler([0.0, 1.0], [np.eye(4)])
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(InvalidTarget, match="orthonormal"):
        PathSampler([0.0, 1.0], [np.eye(4), bad])


# ---------------------------------------------------------------------------- the fake itself
def test_fake_extrapolates_lost_cycles_at_constant_acceleration(fr3):
    q0 = home_configuration(fr3)
    fake = FakeFranka(fr3, q0, drop_probability=1.0, max_consecutive_drops=1)
    control = fake.Robot(IP).start_joint_position_control(fake.ControllerMode.JointImpedance)
    state, period = control.readOnce()
    assert period.to_sec() == 0.0 and np.allclose(state.q_d, q0)
    step = np.full(7, 1e-7)
    control.writeOnce(JointPositions(q0 + step))
    state, period = control.readOnce()  # cycle 0 commanded, cycle 1 lost and extrapolated
    dq0 = step / DT
    ddq0 = dq0 / DT
    assert period.to_sec() == pytest.approx(2 * DT)
    np.testing.assert_allclose(state.ddq_d, ddq0)
    np.testing.assert_allclose(state.dq_d, dq0 + ddq0 * DT)
    np.testing.assert_allclose(state.q_d, q0 + step + (dq0 + ddq0 * DT) * DT)
    assert fake.extrapolated_cycles == 1 and len(fake.seen) == 2


def test_fake_refuses_to_finish_while_moving(fr3):
    q0 = home_configuration(fr3)
    fake = FakeFranka(fr3, q0)
    control = fake.Robot(IP).start_joint_position_control(fake.ControllerMode.JointImpedance)
    control.readOnce()
    moving = JointPositions(q0 + 1e-7)
    moving.motion_finished = True
    with pytest.raises(ControlException, match="still moving"):
        control.writeOnce(moving)


# ---------------------------------------------------------------------------- the bridge
@pytest.mark.parametrize("drop", [0.03, 0.10, 0.30])  # the README's packet-loss rates
def test_bridge_with_lost_packets_is_accepted_and_finishes_at_rest(fr3, path, drop):
    q0 = home_configuration(fr3)
    fake = FakeFranka(fr3, q0, drop_probability=drop, max_consecutive_drops=3, seed=7)
    outputs = []
    result = run_path(IP, *path, fr3, franka=fake, on_tick=lambda k, cmd: outputs.append(cmd))
    assert result.error is None, result.error
    assert result.finished and result.ok and fake.finished
    assert len(outputs) == result.ticks
    assert fake.connections == [(IP, fake.RealtimeConfig.kEnforce)]
    # lost packets happened, reported as periods of 2 ms or more, and were extrapolated
    assert fake.extrapolated_cycles > 10
    assert result.lost_cycles == fake.extrapolated_cycles
    assert result.periods.max() >= 2 * DT - 1e-12
    seen = fake.seen
    assert len(seen) == result.ticks + fake.extrapolated_cycles
    report = check_trajectory(fr3, seen, q0)
    necessary = [c for c in report.failed() if c.kind != "recommended"]
    assert report.ok, "robot would reject:\n" + report.table()
    assert not necessary
    np.testing.assert_array_equal(seen[-1], seen[-2])
    np.testing.assert_array_equal(seen[-1], seen[-3])
    # the robot's extrapolations, and qpik's outputs for the exceptions they declare (a fallback tick)
    run = SimpleNamespace(lost_ticks=np.flatnonzero(fake.side.extrapolated).tolist(), outputs=outputs)
    assert_stream_ok(fr3, run, q0, seen)
    assert sum(result.statuses.values()) == result.ticks


def test_bridge_reports_a_control_exception_mid_motion(fr3, path):
    q0 = home_configuration(fr3)
    fake = FakeFranka(fr3, q0, fail_at_cycle=400)
    result = run_path(IP, *path, fr3, franka=fake)
    assert not result.ok and not result.finished and not fake.finished
    assert result.error.startswith("ControlException: ") and "reflex" in result.error
    assert result.ticks == 400 and len(result.commands) == 400
    assert sum(result.statuses.values()) == 400


def test_bridge_never_finishes_a_motion_that_is_not_at_rest(monkeypatch, fr3, path):
    """If the controller does not reach rest after stop(), no motion_finished is sent: the
    motion is stopped with robot.stop() and the failure reported."""
    import qpik.stream

    monkeypatch.setattr(qpik.stream.StreamingIK, "at_rest", property(lambda self: False))
    fake = FakeFranka(fr3, home_configuration(fr3))
    result = run_path(IP, *path, fr3, franka=fake, max_stop_time=0.05)
    assert not result.finished and not fake.finished and fake.stopped
    assert result.error.startswith("controller not at rest 0.05 s after stop()")
    assert 1550 <= result.ticks <= 1555  # 1.5 s path, then 0.05 s of stopping, 1 ms ticks


def test_bridge_rejects_a_bad_path_before_connecting(fr3):
    fake = FakeFranka(fr3, home_configuration(fr3))
    with pytest.raises(ValueError, match="strictly increasing"):
        run_path(IP, [0.0, 0.0], [np.eye(4)] * 2, fr3, franka=fake)
    assert fake.connections == []


# ---------------------------------------------------------------------------- pylibfranka itself
def test_missing_pylibfranka_is_a_clear_error(monkeypatch, tmp_path, capsys, fr3, path):
    monkeypatch.setitem(sys.modules, "pylibfranka", None)
    with pytest.raises(FrankaUnavailable, match=r"pip install 'qpik\[franka\]'"):
        load_pylibfranka()
    csv = save_cartesian_path(tmp_path / "path.csv", *path)
    assert main(["run", "--robot-ip", IP, "--targets", str(csv)]) == 2
    assert "pylibfranka is not installed" in capsys.readouterr().err


def test_the_names_the_bridge_uses_exist_in_pylibfranka():
    franka = pytest.importorskip("pylibfranka")
    for name in ("Robot", "RealtimeConfig", "ControllerMode", "JointPositions", "Duration", "ActiveControlBase",
                 "RobotState", "ControlException", "NetworkException", "CommandException"):
        assert hasattr(franka, name), name
    assert hasattr(franka.RealtimeConfig, "kEnforce") and hasattr(franka.RealtimeConfig, "kIgnore")
    assert hasattr(franka.ControllerMode, "JointImpedance")
    assert hasattr(franka.Robot, "start_joint_position_control") and hasattr(franka.Robot, "stop")
    assert hasattr(franka.ActiveControlBase, "readOnce") and hasattr(franka.ActiveControlBase, "writeOnce")
    assert hasattr(franka.Duration, "to_sec")
    for field in ("q", "dq", "q_d", "dq_d", "ddq_d"):
        assert hasattr(franka.RobotState, field), field
    command = franka.JointPositions([0.0] * 7)
    command.motion_finished = True
    assert command.motion_finished and list(command.q) == [0.0] * 7


def test_qpik_run_drives_the_robot_through_the_cli(monkeypatch, tmp_path, capsys, fr3, path):
    fake = FakeFranka(fr3, home_configuration(fr3), drop_probability=0.01, seed=3)
    monkeypatch.setitem(sys.modules, "pylibfranka", fake)
    csv = save_cartesian_path(tmp_path / "path.csv", *path)
    status = main(["run", "--robot-ip", IP, "--targets", str(csv), "--no-realtime"])
    out = capsys.readouterr().out
    assert fake.connections == [(IP, fake.RealtimeConfig.kIgnore)]
    assert fake.finished and status == 0, out
    assert "finished at rest" in out
