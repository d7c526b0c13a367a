"""StreamingIK: tracking, hostile input and stops — every command stream goes through the validator."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import qpik
from conftest import assert_stream_ok
from qpik.check import check_trajectory
from qpik.geometry import pose_error
from qpik.paths import circle, home_configuration, home_pose
from qpik.playback import playback
from qpik.stream import Status, StreamingIK
from qpik.timing import time_optimal_joint_move


@pytest.mark.parametrize("name", ["fr3", "panda"])
def test_smooth_circle_is_tracked_to_a_tenth_of_a_millimetre(name, request):
    """Horizontal 0.15 m circle, 2 s period, radius ramped in over 2 s; fk(cmd.q) at tick k
    against the target handed in at tick k."""
    robot = request.getfixturevalue(name)
    q0 = home_configuration(robot)
    times, poses = circle(home_pose(robot), radius=0.15, period=2.0, duration=6.0, ramp=2.0)
    ik = StreamingIK(robot, q0)
    run = playback(ik, poses)
    after_ramp = times > 2.0
    pos = np.array([c.position_error for c in run.outputs[: len(poses)]])[after_ramp]
    rot = np.array([c.orientation_error for c in run.outputs[: len(poses)]])[after_ramp]
    assert pos.max() <= 1e-4
    assert np.degrees(rot.max()) <= 0.05
    # the reported error is fk(cmd.q) against the target of the same tick
    k = len(poses) - 1
    err = pose_error(poses[k], robot.fk(run.outputs[k].q))
    assert np.linalg.norm(err[:3]) == pytest.approx(run.outputs[k].position_error, abs=1e-12)
    assert_stream_ok(robot, run)


@pytest.mark.parametrize("name", ["fr3", "panda"])
def test_a_fast_circle_is_followed_without_the_null_space_swinging(name, request):
    """The 0.1 m horizontal circle in 1.2 s (peak 0.52 m/s, 2.7 m/s² centripetal; the offline
    fixed mode tracks it within 0.1 mm on both robots), from 5 starts 1e-9 rad apart: the
    lag of a one-step controller near its limits is chaotic (one start says 2.3 mm, its
    neighbours up to 55 mm), so the claim is on the median of the worst errors: under 12 mm
    (FR3) / 30 mm (Panda); these 5 starts give 6.8 / 4.2 mm, 16 others gave 3.7 / 4.0 mm. With
    the posture sprung back at the full bandwidth while the flange moves
    (Weights(posture_return=1)) the Panda's null space swings joints 1, 3, 5, 7 up to their
    velocity limits: median 62 mm here (116 mm over 16 starts). The FR3's circle does not
    tell the two laws apart once the reference feeds the target's acceleration forward
    (6.6 mm here, 14 mm over 16 starts): the Panda's half is the one that catches it."""
    robot = request.getfixturevalue(name)
    q0 = home_configuration(robot)
    times, poses = circle(home_pose(robot), radius=0.1, period=1.2, duration=6.0, ramp=1.5, plane="xy")
    rng = np.random.default_rng(7)
    worst = []
    for _ in range(5):
        run = playback(StreamingIK(robot, q0 + 1e-9 * rng.normal(size=7)), poses)
        worst.append(max(c.position_error for c in run.outputs[:len(poses)]))
        assert_stream_ok(robot, run)
    assert np.median(worst) < {"fr3": 12e-3, "panda": 30e-3}[name], np.round(np.array(worst) * 1e3, 2)


@pytest.mark.parametrize("name", ["fr3", "panda"])
def test_target_step_of_30_cm_is_reached_within_limits(name, request):
    robot = request.getfixturevalue(name)
    q0 = home_configuration(robot)
    start = home_pose(robot)
    goal = start.copy()
    goal[1, 3] += 0.3
    ik = StreamingIK(robot, q0)
    run = playback(ik, [start] * 50 + [goal] * 4000)
    errors = np.array([c.position_error for c in run.outputs[50:4050]])
    reached = np.flatnonzero(errors <= 1e-3)
    assert reached.size, f"never within 1 mm; closest {errors.min():.4f} m"
    assert np.all(errors[reached[0]:] <= 1e-3), "left the 1 mm ball again"
    qpik_time = (reached[0] + 1) * ik.dt
    optimal = time_optimal_joint_move(robot, q0, run.outputs[4049].q)
    assert 0 < optimal < qpik_time < 10 * optimal, (qpik_time, optimal)
    assert_stream_ok(robot, run)


def test_invalid_targets_are_rejected_without_raising(fr3):
    q0 = home_configuration(fr3)
    good = home_pose(fr3)
    skewed = good.copy()
    skewed[:3, :3] *= 1.01
    reflected = good.copy()
    reflected[:3, 0] *= -1
    bad_targets = [np.full((4, 4), np.nan), np.eye(3), "not a pose", None, skewed, reflected,
                   np.where(np.eye(4) > 0, np.inf, 0.0)]
    ik = StreamingIK(fr3, q0)
    run = playback(ik, [good] + bad_targets)
    for cmd in run.outputs[1:len(bad_targets) + 1]:
        assert cmd.status == Status.INVALID_TARGET
        assert cmd.reason
    assert "target is None" in run.outputs[4].reason  # not "shape ()": None was read as a 0-d NaN
    assert_stream_ok(fr3, run)
    for t in bad_targets:
        with pytest.raises(qpik.InvalidTarget):
            qpik.validate_pose(t)
    assert isinstance(qpik.InvalidTarget("x"), ValueError)


def test_bad_start_configuration_raises(fr3):
    with pytest.raises(ValueError, match="outside the joint position limits"):
        StreamingIK(fr3, np.zeros(7))  # joint 4 = 0 is beyond its upper limit
    with pytest.raises(ValueError, match="7 finite"):
        StreamingIK(fr3, np.full(7, np.nan))


def test_bad_constructor_options_raise(fr3):
    """Before: a NaN posture was taken (every tick then fell back to the stop: the arm never
    moved), a 3-vector raised numpy's broadcast error, an elbow_flip_margin of NaN, −1 or 10 rad
    was taken, a scene given as a path string raised AttributeError, and dt = NaN passed."""
    q0 = home_configuration(fr3)
    with pytest.raises(ValueError, match="posture must be 7 finite"):
        StreamingIK(fr3, q0, posture=np.full(7, np.nan))
    with pytest.raises(ValueError, match="posture must be 7 finite"):
        StreamingIK(fr3, q0, posture=np.zeros(3))
    for margin in (np.nan, -1.0, 10.0):
        with pytest.raises(ValueError, match="elbow_flip_margin must be in"):
            StreamingIK(fr3, q0, elbow_flip_margin=margin)
    with pytest.raises(TypeError, match="scene must be a qpik.Scene"):
        StreamingIK(fr3, q0, scene="configs/scenes/table.toml")
    with pytest.raises(ValueError, match="dt must be a positive"):
        StreamingIK(fr3, q0, dt=np.nan)


def test_stop_brings_the_arm_to_rest_with_three_identical_commands(fr3):
    q0 = home_configuration(fr3)
    start = home_pose(fr3)
    goal = start.copy()
    goal[:3, 3] += [0.2, -0.2, -0.1]
    ik = StreamingIK(fr3, q0)
    run = playback(ik, [goal] * 400, stop_at=250)  # stop mid-motion, at speed
    speeds = np.abs(np.diff(run.commands[:250], axis=0)).max()
    assert speeds > 1e-4, "the stop should happen at speed"
    assert run.stop_ticks > 10
    statuses = [c.status for c in run.outputs]
    assert Status.STOPPING in statuses and statuses[-1] == Status.AT_REST
    assert_stream_ok(fr3, run)


def test_elbow_flip_request_is_refused_and_joint_4_keeps_its_side(fr3):
    q0 = home_configuration(fr3)
    target = home_pose(fr3)
    target[0, 3] += 0.5  # stretches the arm towards full extension
    ik = StreamingIK(fr3, q0)
    run = playback(ik, [target] * 1500, elbow=(0.0, +1.0))
    assert "refused" in run.outputs[0].reason
    q4 = run.commands[:, 3]
    margin = fr3.q_elbow_flip - q4  # joint 4 starts below q_elbow_flip
    assert margin.min() >= 0.05 - 1e-12, f"joint 4 came {margin.min():.4f} rad from q_elbow_flip (README: 0.05)"
    assert margin.min() <= 0.05 + 1e-3, f"the stretch never reached the 0.05 rad margin ({margin.min():.4f}): pins nothing"
    assert_stream_ok(fr3, run)  # the validator's elbow_flip and every other condition, and the margin again


def test_elbow_q3_request_moves_joint_3_in_the_null_space(fr3):
    q0 = home_configuration(fr3)
    target = home_pose(fr3)
    ik = StreamingIK(fr3, q0)
    run = playback(ik, [target] * 3000, elbow=(0.3, -1.0))
    outputs = run.outputs
    assert outputs[2999].q[2] == pytest.approx(0.3, abs=0.05)
    assert outputs[2999].position_error < 1e-4
    assert_stream_ok(fr3, run)


def test_other_qpsolvers_backend_gives_the_same_commands(fr3):
    q0 = home_configuration(fr3)
    _, poses = circle(home_pose(fr3), radius=0.1, period=2.0, duration=2.0, ramp=1.0)
    runs = [playback(StreamingIK(fr3, q0, solver=name), poses) for name in ("daqp", "osqp", "qpsolvers:daqp")]
    for run in runs[1:]:
        # the same commands; the stop after the path may end one tick apart (its at-rest
        # test crosses its threshold on a 1e-9 difference)
        n = min(len(run.commands), len(runs[0].commands))
        assert n >= len(poses) and abs(len(run.commands) - len(runs[0].commands)) <= 1
        assert np.max(np.abs(run.commands[:n] - runs[0].commands[:n])) < 1e-8
    for run in runs:
        assert_stream_ok(fr3, run)


def test_unknown_solver_is_a_clear_error(fr3):
    with pytest.raises(ValueError, match="not installed"):
        StreamingIK(fr3, home_configuration(fr3), solver="no_such_solver")


def test_unreachable_target_is_reported(fr3):
    q0 = home_configuration(fr3)
    far = home_pose(fr3)
    far[0, 3] += 1.5
    ik = StreamingIK(fr3, q0)
    run = playback(ik, [far] * 2500)
    assert Status.UNREACHABLE.value in run.statuses
    assert_stream_ok(fr3, run)


def test_stream_cli_runs_a_path_file_and_writes_an_accepted_trajectory(tmp_path, capsys):
    from pathlib import Path

    from qpik.cli import main

    examples = Path(__file__).resolve().parent.parent / "examples"
    out = tmp_path / "traj.csv"
    assert main(["stream", "--targets", str(examples / "fr3_step.csv"), "--robot", "fr3", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "ACCEPTED" in printed and "step time" in printed
    assert main(["check", str(out), "--robot", "fr3"]) == 0


def test_stream_and_optimize_cli_keep_a_scene(tmp_path, capsys):
    """--scene: the stream is run with the scene's rows and judged with it (the report has a
    scene_collision row); 'none' drops it."""
    from pathlib import Path

    from qpik.cli import main

    root = Path(__file__).resolve().parent.parent
    path, table = root / "examples" / "fr3_step.csv", root / "configs" / "scenes" / "table.toml"
    assert main(["stream", "--targets", str(path), "--scene", str(table), "--out", str(tmp_path / "a.csv")]) == 0
    assert "scene_collision" in capsys.readouterr().out
    assert main(["stream", "--targets", str(path), "--scene", "none", "--out", str(tmp_path / "b.csv")]) == 0
    assert "scene_collision" not in capsys.readouterr().out


def test_resampled_path_passes_through_its_samples(fr3):
    from qpik.paths import resample

    times, poses = circle(home_pose(fr3), radius=0.15, period=2.0, duration=4.0, ramp=1.0)
    dense = resample(times[::20], poses[::20])
    assert dense.shape == poses.shape
    assert np.max(np.abs(dense[::20] - poses[::20])) < 1e-12
    assert np.max(np.abs(dense[:, :3, 3] - poses[:, :3, 3])) < 1e-5


def _step_file():
    from pathlib import Path

    from qpik.io import load_cartesian_path

    return load_cartesian_path(Path(__file__).resolve().parent.parent / "examples" / "fr3_step.csv")


def _along(points, start, goal):
    """How far along start → goal each point is (0 at start, 1 at goal)."""
    d = goal - start
    return (points - start) @ d / (d @ d)


def test_a_step_sampled_at_100_hz_is_resampled_as_a_jump_not_a_ringing_spline(fr3):
    """One spline through a 0.3 m step sampled every 10 ms runs the target 32 mm the wrong way
    before the step and 32 mm past the goal after it. Cut at the interval the flange would
    cross faster than its Cartesian velocity limit, the target holds, then jumps."""
    from qpik.paths import jump_intervals, resample

    times, poses = _step_file()
    start, goal = poses[0, :3, 3], poses[-1, :3, 3]
    c = fr3.cartesian_limits
    speed = (c.translation_velocity_max, c.rotation_velocity_max)
    assert jump_intervals(times, poses, speed).tolist() == [19]
    ringing = _along(resample(times, poses)[:, :3, 3], start, goal)
    assert ringing.min() < -0.05 and ringing.max() > 1.05  # what the cut is for
    targets = resample(times, poses, jump_speed=speed)
    along = _along(targets[:, :3, 3], start, goal)
    assert along.min() >= -1e-12 and along.max() <= 1 + 1e-12
    jump = int(round((times[20] - times[0]) / 1e-3))
    assert np.all(along[:jump] == 0.0) and np.max(np.abs(targets[jump] - poses[20])) < 1e-12
    assert np.max(np.abs(targets[::10] - poses)) < 1e-12  # every sample still passed at its time


def test_a_smooth_path_sampled_unevenly_has_no_jump_and_resamples_as_before(fr3):
    """The cut only fires faster than the Cartesian velocity limit: a 0.6 m/s circle sampled at
    random 5–40 ms intervals resamples exactly as the single spline does."""
    from qpik.paths import jump_intervals, resample

    times, poses = circle(home_pose(fr3), radius=0.15, period=1.6, duration=4.0, ramp=1.0)
    rng = np.random.default_rng(3)
    keep = np.unique(np.concatenate([[0], np.cumsum(rng.integers(5, 41, size=400)), [len(times) - 1]]))
    keep = keep[keep < len(times)]
    c = fr3.cartesian_limits
    speed = (c.translation_velocity_max, c.rotation_velocity_max)
    assert len(jump_intervals(times[keep], poses[keep], speed)) == 0
    assert np.array_equal(resample(times[keep], poses[keep], jump_speed=speed), resample(times[keep], poses[keep]))


def test_stream_cli_moves_to_a_stepped_target_without_overshoot(tmp_path, capsys):
    """qpik stream on the 100 Hz step file: the jump is reported, the arm approaches it on a
    planned joint-space move and ends within 1 mm of the goal, never more than 1 mm past it
    (through one spline it ran 24 mm past the goal and 5 mm the wrong way first)."""
    from qpik.cli import main
    from qpik.io import load_joint_trajectory

    examples = Path(__file__).resolve().parent.parent / "examples"
    out = tmp_path / "traj.csv"
    assert main(["stream", "--targets", str(examples / "fr3_step.csv"), "--robot", "fr3", "--out", str(out)]) == 0
    assert "1 jump(s) in the path" in capsys.readouterr().out
    fr3 = qpik.Robot.load("fr3")
    commands = load_joint_trajectory(out).q
    _, poses = _step_file()
    start, goal = poses[0, :3, 3], poses[-1, :3, 3]
    flange = np.array([fr3.fk(q)[:3, 3] for q in commands])
    along = _along(flange, start, goal)
    assert along.min() > -1e-3 / 0.3 and along.max() < 1 + 1e-3 / 0.3
    assert np.linalg.norm(flange[-1] - goal) < 1e-3


def test_a_reused_target_buffer_filled_with_nan_does_not_reach_the_arm(fr3):
    """Callers often write each target into one array. A held target must be a copy: after
    the buffer turns NaN, the arm keeps following the last valid pose, within every limit."""
    q0 = home_configuration(fr3)
    buffer = home_pose(fr3).copy()

    def one_buffer():
        for k in range(1500):
            if k < 500:
                s = k / 499
                buffer[:3, 3] = home_pose(fr3)[:3, 3] + [0.0, 0.1 * s * s * (3 - 2 * s), 0.0]  # rest to rest
            else:
                buffer[:] = np.nan
            yield buffer

    run = playback(StreamingIK(fr3, q0), one_buffer())
    assert all(c.status == Status.INVALID_TARGET for c in run.outputs[500:1500])
    assert np.all(np.isfinite(run.commands))
    goal = home_pose(fr3)[:3, 3] + [0.0, 0.1, 0.0]
    assert np.linalg.norm(fr3.fk(run.commands[-1])[:3, 3] - goal) < 1e-4
    assert_stream_ok(fr3, run)


def test_reserve_tier_alone_gives_accepted_commands(fr3, monkeypatch):
    """With both regular solvers failing every tick, the reserve-envelope QP carries a whole
    circle: its commands are accepted and track like the regular QP's."""
    from qpik.qp import TickSolution

    q0 = home_configuration(fr3)
    _, poses = circle(home_pose(fr3), radius=0.05, period=2.0, duration=3.0, ramp=1.0)
    ik = StreamingIK(fr3, q0, self_collision=False)
    failing = lambda prob: TickSolution(None, "forced failure", 0)  # noqa: E731
    monkeypatch.setattr(ik.solver, "solve", failing)
    monkeypatch.setattr(ik.backup_solver, "solve", failing)
    run = playback(ik, list(poses))
    solved = [c for c in run.outputs if c.status != Status.AT_REST]
    assert len(solved) >= len(poses) and all("the envelope brakes at 90% of the limits" in c.reason for c in solved)
    assert Status.FALLBACK not in run.statuses
    regular = playback(StreamingIK(fr3, q0), list(poses))
    n = len(poses)
    tracked = max(c.position_error for c in regular.outputs[:n])
    assert tracked < 1e-9  # the regular QP tracks this circle exactly (5.7e-11 m measured)
    assert max(c.position_error for c in run.outputs[:n]) <= tracked + 1e-9
    assert np.max(np.abs(run.commands[:n] - regular.commands[:n])) < 1e-9  # the same commands: rows inactive
    assert_stream_ok(fr3, regular)
    assert_stream_ok(fr3, run)


@pytest.mark.parametrize("robot_name", ["fr3", "panda"])
def test_every_qp_failing_mid_motion_ends_in_the_certified_stop(robot_name, monkeypatch):
    """Every QP tier fails from tick 600 of a fast circle on: the arm follows the stop certified
    at the last good tick to rest — accepted, every Cartesian norm within the safe limits, at
    rest — and the status says so."""
    from qpik.qp import TickSolution

    robot = qpik.Robot.load(robot_name)
    q0 = home_configuration(robot)
    _, poses = circle(home_pose(robot), radius=0.1, period=1.0, duration=2.0, ramp=0.3)
    ik = StreamingIK(robot, q0)
    first = [ik.step(p) for p in poses[:600]]
    assert np.linalg.norm(ik.history.velocity[:3]) > 0.3  # fast when the solvers go
    failing = lambda prob: TickSolution(None, "forced failure", 0)  # noqa: E731
    for solver in (ik.solver, ik.backup_solver, ik._reserve_solver, ik._distance_solver):
        monkeypatch.setattr(solver, "solve", failing)
    rest = [ik.step(p) for p in poses[600:1400]]
    assert all(c.status == Status.FALLBACK and "following the certified stop" in c.reason for c in rest)
    assert ik.at_rest or np.max(np.abs(ik.state.v)) < 1e-9
    commands = np.array([c.q for c in first + rest] + [rest[-1].q] * 3)
    # the outputs declare the fallback ticks: the QP's per-axis cube is not claimed there,
    # the safe Cartesian norms are (conftest.claim_violations)
    outputs = SimpleNamespace(outputs=first + rest + [rest[-1]] * 3)
    assert_stream_ok(robot, outputs, q_start=q0, commands=commands)


def test_a_solver_returning_garbage_never_reaches_the_robot(fr3, monkeypatch):
    """A QP 'solution' drawn at random inside the joint box (so the clip keeps every joint limit,
    but nothing else) is refused by the certified stop whenever it breaks a Cartesian limit or
    leaves no verified stop: over a circle the commands stay accepted."""
    q0 = home_configuration(fr3)
    _, poses = circle(home_pose(fr3), radius=0.1, period=1.5, duration=2.0, ramp=0.5)
    ik = StreamingIK(fr3, q0, self_collision=False)
    rng = np.random.default_rng(7)
    regular = ik.solver.solve

    def garbage(problem):
        sol = regular(problem)
        if sol.z is not None and rng.random() < 0.3:
            sol.z = sol.z.copy()
            sol.z[:7] = rng.uniform(-1.0, 1.0, 7)  # scaled units: ±1 is ±one tick of the jerk limit
        return sol

    monkeypatch.setattr(ik.solver, "solve", garbage)
    run = playback(ik, list(poses))
    refused = [c for c in run.outputs if "QP command refused" in c.reason]
    assert refused, "the random commands must trip the check at least once for this test to mean anything"
    # the cube claims are the QP's own; the garbage that passed keeps what the check verifies:
    # every necessary condition at the SAFE limits
    report = check_trajectory(fr3, run.commands, q0, limits="safe")
    assert all(c.passed for c in report.conditions if c.kind == "necessary"), report.table()
    assert check_trajectory(fr3, run.commands, q0).ok


def test_a_lost_packet_that_leaves_no_safe_stop_is_followed_by_one_verified_at_the_spec_limits():
    """A fresh hostile stream (hypothesis seed 428436674, fifteenth session): the FR3 starts with
    joint 6 inside its safety margin above q_min, where the spec allows it no downward velocity
    (q̇₆,min = 0 below 0.552 rad), and the target flips its orientation. The packet lost then
    (tick 7 in the fifteenth session, while the controller braked joint 6 at 9.8 rad/s²) left
    no stop verified within the safe jerk from the robot's constant-acceleration
    extrapolation; the kept plan went on and joint 6 crossed zero by 2e-6 rad/s, which the
    robot refuses. Now a stop verified at the spec limits is followed (``CertifiedStop.rescue``),
    from the robot's position bit for bit. Since the eighteenth session the flip's joint-space
    move is planned over more ticks (holding meanwhile), so the stream's timeline moved: the
    packet lost at tick 99 (also 102, 105: joint 6 creeping up 2 mrad inside its margin) needs
    the rescue, and none of ticks 0–39 does. (Lost at ticks 22–24, no stop verifies even at the
    spec: a known limit, see the README; on the fifteenth session's timeline ticks 8–10 and 26–27.)"""
    from qpik.stream import RESCUE
    from test_stream_hostile import ROBOTS, SCENE, TICKS, _fresh_segment, _start
    robot = ROBOTS["fr3"]
    q0 = _start(robot, np.zeros(7), (5, -1))
    targets = _fresh_segment("flip", 1, (), robot.fk(q0))
    run = playback(StreamingIK(robot, q0, scene=SCENE), (targets + [targets[-1]] * TICKS)[:TICKS], lost=[99])
    assert any(RESCUE in c.reason for c in run.outputs)
    assert_stream_ok(robot, run, q0, scene=SCENE)


def test_envelope_against_cartesian_rows_is_resolved_without_a_violation():
    """Found by the hostile streams: joint 2, started inside the safety margin and pulled back
    towards its limit by an unreachable target, must brake at full jerk while the Cartesian
    jerk rows cannot all be met. Both QP solvers report infeasible there; the soft-Cartesian
    fallback keeps the commands acceptable (the joint-by-joint brake alone broke the
    Cartesian jerk limit there)."""
    from test_stream_hostile import _check_stream

    # its start is 0.28 m under the mounting plane (the wrist, joint 2 at its limit): run without the scene
    _check_stream("fr3", 220783096, ["unreachable", "unreachable", "drift", "drift"], None, 2, (1, 1), with_scene=False)


@pytest.mark.parametrize("name", ["fr3", "panda"])
def test_null_space_moves_joints_out_of_the_zone_next_to_their_limits(name, request):
    """Joint 7 started 0.1 rad inside its limit with a still target: within 3 s the posture
    term's push out of the 0.3 rad zone (Weights.limit_zone) at least doubles the joint's
    distance from the limit (the other joints' posture pulls hold it short of the zone's edge)
    while the pose is held within 0.1 mm / 1 mrad; without the zone the joint stays put."""
    from qpik.stream import Weights

    robot = request.getfixturevalue(name)
    q0 = home_configuration(robot)
    q0[6] = robot.safe_joint_limits.position_max[6] - 0.1
    target = robot.fk(q0)
    finals = {}
    for zone in (0.3, 0.0):
        ik = StreamingIK(robot, q0, posture=q0, weights=Weights(limit_zone=zone))
        run = playback(ik, [target] * 3000)
        worst = max(max(c.position_error, 0.1 * c.orientation_error) for c in run.outputs[:3000])
        assert worst < 1e-4
        assert_stream_ok(robot, run)
        finals[zone] = robot.safe_joint_limits.position_max[6] - run.commands[-1][6]
    assert finals[0.3] >= 0.2
    assert abs(finals[0.0] - 0.1) < 1e-3


@pytest.mark.parametrize("name", ["fr3", "panda"])
def test_a_staircase_at_policy_rate_settles_on_its_last_target(name, request):
    """A figure-eight sampled at 30 Hz and held between samples (no stamps: every sample is a
    jump), then its last sample held for 2 s: the arm ends on that target (0.1 mm) and
    settles — the flange of commands 4000–4500 within 10 nm of each other (an earlier
    reference setting kept it drifting at ~3 cm/s here), and the joints converge: the null
    space's return to the posture, slow while the flange moved (Weights.posture_return),
    finishes at the full bandwidth once it is still — over the last second each 100 ticks'
    largest joint step at most 0.7 of the 100 before (measured 0.52–0.54), the last ones
    below 1e-7 rad. (The amplitude depends on where the planned moves left the null space:
    this asserted the last 500 commands within 10 µrad, 5.9 µrad measured on the Panda, and
    46 µrad once moves that had been dropped were planned, sixteenth session, with the same
    decay.)"""
    from qpik.paths import ramped_figure_eight_at

    robot = request.getfixturevalue(name)
    q0, centre = home_configuration(robot), home_pose(robot)
    samples = ramped_figure_eight_at(centre, np.arange(0.0, 3.0 + 1e-9, 1 / 30), duration=3.0)
    targets = [samples[min(int(k * 30e-3 + 1e-9), len(samples) - 1)] for k in range(5000)]
    run = playback(StreamingIK(robot, q0), targets)
    assert run.outputs[4499].position_error < 1e-4
    flange = np.array([robot.kinematics.fk(q, robot.ee_frame)[:3, 3] for q in run.commands[4000:4500]])
    assert np.max(np.abs(flange - flange[-1])) < 1e-8
    steps = np.abs(np.diff(run.commands[3999:5000], axis=0)).max(axis=1).reshape(10, 100).max(axis=1)
    assert np.all(steps[1:] <= 0.7 * steps[:-1] + 1e-12)
    assert steps[-1] < 1e-7
    assert_stream_ok(robot, run)


def test_a_robot_reported_state_off_the_last_command_is_named_in_the_reason(fr3):
    """The robot's q_d is the last command bit for bit; a measured q passed for it (a common
    mix-up) is adopted as before, but now said so."""
    q0 = home_configuration(fr3)
    ik = StreamingIK(fr3, q0)
    target = home_pose(fr3)
    c = ik.step(target)
    same = ik.step(target, q_d=c.q, dq_d=c.dq, ddq_d=c.ddq, period=1e-3)
    assert "robot-reported" not in same.reason
    off = ik.step(target, q_d=same.q + 1e-3, dq_d=same.dq, ddq_d=same.ddq, period=1e-3)
    assert "robot-reported desired state is 0.001 rad" in off.reason and "not the measured q" in off.reason
