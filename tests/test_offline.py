"""qpik.offline: whole-path optimisation. Every trajectory produced here goes through the validator."""

from __future__ import annotations

import math

import numpy as np
import pytest

import qpik
from qpik import paths
from qpik.check import check_trajectory
from qpik.offline import InvalidTiming, PathUnreachable, optimize_path
from qpik.offline.api import block_layout, bucket
from qpik.offline.integration import advance, differences, fit_jerks, reconstruct
from qpik.offline.symbolic import fk_function


def short_line(robot, length=0.1, duration=1.0):
    t, poses = paths.line(paths.home_pose(robot), displacement=(0.0, length, 0.0), duration=duration)
    return t[::5], poses[::5]


def test_symbolic_fk_equals_pinocchio_fk(robot):
    rng = np.random.default_rng(1)
    for tool in ("flange", "hand"):
        r = qpik.Robot.load(robot.name, tool=tool)
        fk = fk_function(r)
        for _ in range(50):
            q = rng.uniform(r.joint_limits.position_min, r.joint_limits.position_max)
            p, R = fk(q)
            T = r.fk(q)
            assert np.max(np.abs(np.array(p).ravel() - T[:3, 3])) < 1e-12
            assert np.max(np.abs(np.array(R) - T[:3, :3])) < 1e-12


def test_block_formula_is_the_tick_integration_the_robot_differences():
    rng = np.random.default_rng(2)
    q0 = rng.normal(size=7)
    jerks = rng.normal(scale=100.0, size=(4, 7))
    ticks = np.array([10, 7, 13, 10])
    q = reconstruct(q0, jerks, ticks, 1e-3, hold=0)
    state = (q0, np.zeros(7), np.zeros(7))
    for n in range(4):
        state = advance(*state, jerks[n], 1e-3, ticks[n])
        assert np.allclose(state[0], q[np.sum(ticks[:n + 1]) - 1], atol=1e-12)
    _, _, dddq = differences(q0, q, 1e-3)
    assert np.allclose(dddq, np.repeat(jerks, ticks, axis=0), atol=1e-3)  # rounding of triple differences


def test_jerk_fit_passes_through_the_knots_from_rest_to_rest():
    rng = np.random.default_rng(3)
    ticks = np.array([40] * 19 + [23])
    s = np.concatenate([[0.0], np.cumsum(ticks)]) / ticks.sum()
    # a smooth rest-to-rest motion (velocity, acceleration and jerk zero at both ends), 0.78 s
    knots = np.outer(35 * s**4 - 84 * s**5 + 70 * s**6 - 20 * s**7, rng.normal(size=7)) + rng.normal(size=7)
    jerks, states = fit_jerks(knots[0], knots, ticks, 1e-3)
    q = reconstruct(knots[0], jerks, ticks, 1e-3, hold=0)
    ends = np.cumsum(ticks) - 1
    assert np.allclose(states[1:, :7], q[ends], atol=1e-12)  # the states are the reconstruction's
    assert np.max(np.abs(q[ends] - knots[1:])) < 1e-3 * np.ptp(knots, axis=0).max()  # least squares, close
    assert np.max(np.abs(states[-1, 7:])) < 1e-12  # dq = ddq = 0 at the end: at rest
    dq, ddq, _ = differences(knots[0], q, 1e-3)
    assert np.max(np.abs(dq[-1])) < 1e-9 and np.max(np.abs(ddq[-1])) < 1e-9


def test_problem_sizes_are_filled_by_blocks_of_at_most_the_requested_length():
    sizes = [bucket(n) for n in range(1, 700)]
    assert sorted(set(sizes))[:9] == [10, 14, 20, 28, 40, 57, 80, 113, 160]
    for n, size in zip(range(1, 700), sizes):
        assert size >= n and (size <= 10 or size < 1.5 * n)
    for ticks in list(range(1, 3000, 7)) + [4000, 8000, 16000]:
        for per_block in (20, 50, 100):
            size, M, needed = block_layout(ticks, per_block)
            assert M <= per_block and needed <= size and (needed - 1) * M < ticks <= needed * M
            assert size - needed <= max(1, 0.45 * needed) or ticks < size  # few rest blocks (√2 steps)
    assert block_layout(8000, 50) == (160, 50, 160) and block_layout(4000, 50) == (80, 50, 80)


@pytest.mark.parametrize("name", ["fr3", "panda"])
def test_issue_paths_track_within_0_1_mm_and_are_accepted(name):
    # the issue's fixed-mode targets: the 8 s figure-eight and the 4 s line, both robots
    robot = qpik.Robot.load(name)
    q0 = paths.home_configuration(robot)
    for t, poses in (paths.figure_eight(paths.home_pose(robot), duration=8.0),
                     paths.line(paths.home_pose(robot), duration=4.0)):
        res = optimize_path(robot, poses, q0, times=t, verbose=False)
        assert res.ok, res.message
        assert check_trajectory(robot, res.q, q0).ok
        assert res.max_position_deviation <= 1e-4 and res.max_orientation_deviation <= math.radians(0.05)
        assert not res.excess and res.solves == 1  # no refinement re-solve needed


def test_stream_seed_gives_an_accepted_trajectory(fr3):
    t, poses = short_line(fr3)
    q0 = paths.home_configuration(fr3)
    res = optimize_path(fr3, poses, q0, times=t, q_init="stream", verbose=False)
    assert res.ok, res.message
    assert check_trajectory(fr3, res.q, q0).ok
    with pytest.raises(ValueError, match="stream"):
        optimize_path(fr3, poses, q0, times=t, q_init="streaming", verbose=False)


def test_fixed_line_tracks_within_tolerance_and_is_accepted(robot):
    t, poses = short_line(robot)
    q0 = paths.home_configuration(robot)
    res = optimize_path(robot, poses, q0, times=t, verbose=False)
    assert res.success, res.message
    assert check_trajectory(robot, res.q, q0).ok
    assert res.report.ok and res.ok
    assert res.max_position_deviation <= 1e-4 and res.max_orientation_deviation <= math.radians(0.05)
    assert np.allclose(res.q[-3:], res.q[-1], atol=0.0)  # ends at rest: last three commands identical
    assert res.duration >= t[-1] - t[0]
    assert not res.excess


def test_solver_is_built_once_and_reused(fr3):
    t, poses = short_line(fr3, length=0.05)
    q0 = paths.home_configuration(fr3)
    optimize_path(fr3, poses, q0, times=t, verbose=False)
    again = optimize_path(fr3, poses, q0, times=t, verbose=False)
    assert again.build_time == 0.0 and again.ok


def test_too_fast_timing_stays_compliant_and_names_the_limit(fr3):
    t, poses = paths.line(paths.home_pose(fr3), displacement=(0.0, 0.3, 0.0), duration=0.3)
    q0 = paths.home_configuration(fr3)
    res = optimize_path(fr3, poses[::5], q0, times=t[::5], verbose=False)  # suggest is on by default
    assert check_trajectory(fr3, res.q, q0).ok
    assert res.max_position_deviation > 1e-4 and not res.ok
    assert res.active_limits and "limited by" in res.message
    assert any(word in res.active_limits[0] for word in ("acceleration", "jerk", "velocity"))
    # a uniformly slowed timing that was verified to be followed within the tolerance is suggested
    suggested = res.suggested_times
    assert suggested is not None and suggested[-1] > t[-1] and "suggested_times" in res.message
    ratio = (suggested[1:] - suggested[0]) / (t[::5][1:] - t[0])
    assert np.allclose(ratio, ratio[0])
    again = optimize_path(fr3, poses[::5], q0, times=suggested, suggest=False, verbose=False)
    assert again.ok and check_trajectory(fr3, again.q, q0).ok


def test_figure_eight_at_a_quarter_of_its_duration_stays_compliant(fr3):
    # 2 s: the Cartesian rotation acceleration between knots needs re-solves beyond max_refinements
    t, poses = paths.figure_eight(paths.home_pose(fr3), duration=2.0)
    q0 = paths.home_configuration(fr3)
    res = optimize_path(fr3, poses, q0, times=t, suggest=False, verbose=False)
    assert check_trajectory(fr3, res.q, q0).ok and res.report.ok
    assert not res.excess and not res.ok and res.suggested_times is None
    assert res.max_position_deviation > 1e-3 and "exact tracking is limited by: joint acceleration" in res.message


@pytest.mark.parametrize("name, duration", [("fr3", 2.0), ("panda", 1.0)])
def test_infeasible_timing_comes_back_compliant_with_a_timing_that_can_be_followed(name, duration):
    robot = qpik.Robot.load(name)
    t, poses = paths.figure_eight(paths.home_pose(robot), duration=duration)
    t, poses = t[::4], poses[::4]
    q0 = paths.home_configuration(robot)
    res = optimize_path(robot, poses, q0, times=t, verbose=False)
    assert not res.ok and res.report.ok and check_trajectory(robot, res.q, q0).ok and not res.excess
    suggested = res.suggested_times
    assert suggested is not None and suggested[-1] > t[-1] and "suggested_times" in res.message
    assert np.allclose(np.diff(suggested) / np.diff(t), (suggested[-1] - suggested[0]) / (t[-1] - t[0]))
    again = optimize_path(robot, poses, q0, times=suggested, verbose=False)
    assert again.ok and check_trajectory(robot, again.q, q0).ok
    assert again.max_position_deviation <= 1e-4 and again.suggested_times is None


def test_bad_input_is_rejected_at_the_boundary(fr3):
    t, poses = short_line(fr3)
    q0 = paths.home_configuration(fr3)
    bad = poses.copy()
    bad[3, :3, :3] *= 2.0
    with pytest.raises(qpik.InvalidTarget, match="path sample 3"):
        optimize_path(fr3, bad, q0, times=t, verbose=False)
    with pytest.raises(InvalidTiming):
        optimize_path(fr3, poses, q0, verbose=False)
    t2 = t.copy()
    t2[5] = t2[4]
    with pytest.raises(InvalidTiming, match="sample 5"):
        optimize_path(fr3, poses, q0, times=t2, verbose=False)
    with pytest.raises(PathUnreachable, match="does not start"):
        optimize_path(fr3, poses, q0 + 0.1, times=t, verbose=False)
    with pytest.raises(InvalidTiming, match="in seconds"):  # 10⁴ s (times in ms): killed at 24 GB before
        optimize_path(fr3, poses, q0, times=t * 1e4 / t[-1], verbose=False)
    with pytest.raises(InvalidTiming, match="in seconds"):  # 1 ms: a RuntimeError from SuperLU before
        optimize_path(fr3, poses, q0, times=t * 1e-3 / t[-1], verbose=False)
    with pytest.raises(ValueError, match="mode"):
        optimize_path(fr3, poses, q0, times=t, mode="fast", verbose=False)


def test_path_leaving_the_workspace_names_the_sample(fr3):
    t, poses = paths.line(paths.home_pose(fr3), displacement=(1.5, 0.0, 0.0), duration=2.0)
    with pytest.raises(PathUnreachable, match="path sample"):
        optimize_path(fr3, poses[::20], paths.home_configuration(fr3), times=t[::20], verbose=False)


def test_solver_not_converging_gives_ok_false_with_reason(fr3):
    t, poses = short_line(fr3)
    q0 = paths.home_configuration(fr3)
    res = optimize_path(fr3, poses, q0, times=t, max_iterations=1, verbose=False)
    assert not res.success and not res.ok
    assert "did not succeed" in res.message


def test_progress_line_on_stderr_unless_quiet(fr3, capsys):
    t, poses = short_line(fr3, length=0.05)
    q0 = paths.home_configuration(fr3)
    optimize_path(fr3, poses, q0, times=t, verbose=True)
    assert "iteration" in capsys.readouterr().err
    optimize_path(fr3, poses, q0, times=t, verbose=False)
    assert capsys.readouterr().err == ""


def test_cli_optimize_writes_an_accepted_trajectory(fr3, tmp_path, capsys):
    from qpik.cli import main
    from qpik.io import load_joint_trajectory, save_cartesian_path

    t, poses = short_line(fr3)
    src = save_cartesian_path(tmp_path / "path.csv", t, poses)
    out = tmp_path / "traj.csv"
    code = main(["optimize", str(src), "--robot", "fr3", "--out", str(out), "--quiet"])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "validator: ok" in text and "deviation" in text
    traj = load_joint_trajectory(out)
    assert check_trajectory(fr3, traj.commands, traj.q_start).ok


def test_cli_optimize_suggests_a_timing_it_can_follow(fr3, tmp_path, capsys):
    from qpik.cli import main
    from qpik.io import load_cartesian_path, load_joint_trajectory, save_cartesian_path

    t, poses = paths.line(paths.home_pose(fr3), displacement=(0.0, 0.3, 0.0), duration=0.3)
    src = save_cartesian_path(tmp_path / "fast.csv", t[::5], poses[::5])
    suggested = tmp_path / "suggested.csv"
    out = tmp_path / "traj.csv"
    assert main(["optimize", str(src), "--out", str(out), "--quiet", "--suggest", str(suggested)]) == 1
    assert "suggested timing" in capsys.readouterr().out and suggested.exists()
    t_new, poses_new = load_cartesian_path(suggested)
    assert t_new[-1] > t[-1] and np.allclose(poses_new[:, :3, 3], poses[::5][:, :3, 3], atol=1e-9)
    assert main(["optimize", str(suggested), "--out", str(out), "--quiet"]) == 0
    traj = load_joint_trajectory(out)
    assert check_trajectory(fr3, traj.commands, traj.q_start).ok


def test_a_start_between_the_safe_and_the_spec_limit_is_planned_from_in_fixed_mode(fr3):
    """The arm can stand between qpik's safe limit and the spec's (the validator's, necessary):
    joint 6 here 4 mrad below its safe lower limit. Fixed mode follows a path that moves it
    inwards (before: it could not leave the start, ok=False), and no command goes further out
    than the start; time-optimal mode, whose joint path must stay inside the safe limits,
    says so at once instead of failing at the path's first sample after the IK chain."""
    sl = fr3.safe_joint_limits
    q0 = paths.home_configuration(fr3).copy()
    q0[5] = sl.position_min[5] - 0.004
    assert q0[5] > fr3.joint_limits.position_min[5]
    t = np.linspace(0.0, 2.0, 201)
    u = t / t[-1]
    qs = q0 + np.outer(u * u * (3 - 2 * u), [0.0, 0.0, 0.0, 0.0, 0.0, 0.3, 0.0])  # joint 6 inwards, from rest
    poses = np.array([fr3.fk(q) for q in qs])
    res = optimize_path(fr3, poses, q0, times=t, verbose=False)
    assert res.ok, res.message
    assert check_trajectory(fr3, res.q, q0).ok
    assert res.q[:, 5].min() >= q0[5] - 1e-9
    fast = optimize_path(fr3, poses, q0, mode="time_optimal", verbose=False)
    assert not fast.ok and "joint 6" in fast.message and "fixed mode plans from such a start" in fast.message


def _random_offline_call(seed: int):
    """The inputs of the development script's random offline call ``seed``: a random robot and
    tool, a random start (a third next to a limit, ``benchmarks.fuzz.random_start``), a random
    smooth path from there sampled unevenly, fixed or time-optimal mode, with or without the
    fuzzer's scene."""
    from benchmarks.fast_paths import random_smooth
    from benchmarks.fuzz import SCENE, random_start

    rng = np.random.default_rng(seed)
    name = ["fr3", "panda"][rng.integers(2)]
    tool = "hand" if rng.random() < 0.5 else "flange"
    robot = qpik.Robot.load(name, tool=tool)
    q0 = random_start(robot, rng)
    t, poses = random_smooth(robot.fk(q0), seed, duration=rng.uniform(2, 6), amplitude=rng.uniform(0.03, 0.15),
                             rotation=rng.uniform(0, 0.4))
    idx = np.unique(np.concatenate([[0, len(t) - 1], rng.choice(len(t), size=int(rng.integers(20, 600)),
                                                                replace=False)]))
    mode = "fixed" if rng.random() < 0.5 else "time_optimal"
    scene = SCENE if rng.random() < 0.5 else None
    return robot, q0, t[idx], poses[idx], mode, scene


def test_a_time_optimal_result_that_breaks_a_limit_is_not_returned():
    """Random offline call 168 (FR3 with the hand, time-optimal): the re-timed joint path never
    cleared its 1 kHz check and a 76.7 s trajectory breaking the joint and Cartesian
    acceleration and jerk limits came back (ok=False). Since the IK chain is a null-space flow
    (twelfth session) that call is timed and accepted; the guard is checked on its result with
    the report of a trajectory that breaks a limit: no commands come back."""
    import dataclasses

    from qpik.offline.api import _without_violations

    robot, q0, _, poses, mode, scene = _random_offline_call(168)
    assert mode == "time_optimal"
    res = optimize_path(robot, poses, q0, mode=mode, scene=scene, verbose=False)
    assert res.ok and check_trajectory(robot, res.q, q0, scene=scene).ok
    jumped = res.q.copy()
    jumped[len(jumped) // 2:, 0] += 0.01  # a 0.01 rad step: 10 rad/s for one tick
    bad = _without_violations(dataclasses.replace(res, report=check_trajectory(robot, jumped, q0, scene=scene)))
    assert not bad.ok and len(bad.q) == 0 and bad.report is None
    assert "no trajectory is returned: the best one found breaks joint_velocity" in bad.message
    assert _without_violations(res) is res


def test_a_failed_solve_comes_back_as_a_hold_the_robot_accepts():
    """Random offline call 114 (FR3 with the hand, fixed mode, from a start next to joint 6's
    limit, a path towards the body): IPOPT reports the NLP infeasible twice and its last
    iterate broke the Cartesian acceleration and rotation limits — and was returned. Now the
    result holds q_start instead: still ok=False, always compliant."""
    from benchmarks.fuzz import SCENE

    robot, q0, times, poses, mode, scene = _random_offline_call(114)
    assert mode == "fixed" and scene is None
    res = optimize_path(robot, poses, q0, times=times, verbose=False)
    assert not res.success and not res.ok
    assert res.report.ok and check_trajectory(robot, res.q, q0, scene=SCENE).ok
    np.testing.assert_array_equal(res.q, np.repeat(q0[None], len(res.q), axis=0))
    assert "holds q_start" in res.message


def test_a_timed_curves_own_cartesian_rates_set_the_first_suggested_timing(fr3, monkeypatch):
    """CartesianCurve.rate_slowdown is (max |dᵏx/dtᵏ| / limit_k)^(1/k): a line at 5 m/s is
    5 / v_max too fast, a full yaw turn in 1 s 2π / ω_max. The suggested-timing search starts
    there when the curve, not the seed's joint path, is what is too fast (a 180° turn between
    two samples 10 ms apart: the seed said 16x, the curve needs ~150x; before, three verifying
    solves of 17–25 s paths failed, 145 s in all), and tries no timing beyond fixed mode's
    300 s per call (it raised InvalidTiming from inside the search)."""
    import qpik.offline.api as api
    from qpik.geometry import so3_exp
    from qpik.offline.curve import CartesianCurve

    limits = fr3.safe_cartesian_limits
    home = paths.home_pose(fr3)
    t = np.linspace(0.0, 0.1, 11)
    line = np.repeat(home[None], len(t), axis=0)
    line[:, 1, 3] += 5.0 * t
    assert CartesianCurve.timed(t, line).rate_slowdown(limits) == pytest.approx(5.0 / limits.translation_velocity_max,
                                                                                 rel=1e-6)
    t = np.linspace(0.0, 1.0, 41)
    turn = np.repeat(home[None], len(t), axis=0)
    turn[:, :3, :3] = [home[:3, :3] @ so3_exp(np.array([0.0, 0.0, 2 * np.pi * x])) for x in t]
    assert CartesianCurve.timed(t, turn).rate_slowdown(limits) == pytest.approx(2 * np.pi / limits.rotation_velocity_max,
                                                                                 rel=1e-6)
    flip = np.repeat(home[None], 100, axis=0)
    flip[50:, :3, :3] = home[:3, :3] @ so3_exp(np.array([0.0, 0.0, np.pi]))
    times = np.linspace(0.0, 1.0, 100)
    tried = []

    def verify(robot, poses, q_start, candidate, mode, **kwargs):  # records the candidates, solves nothing
        tried.append(candidate[-1] - candidate[0])
        return type("Result", (), {"ok": len(tried) == 2})()

    monkeypatch.setattr(api, "optimize_path", verify)
    q0 = paths.home_configuration(fr3)
    suggested, note = api.suggested_timing(fr3, flip, q0, times, 16.3)
    curve = CartesianCurve.timed(times, flip).rate_slowdown(limits)
    assert curve > 100 and tried[0] == pytest.approx(api.SUGGESTED_MARGIN * curve)
    assert suggested is not None and suggested[-1] == pytest.approx(tried[1]) and "the curve itself" in note
    tried.clear()
    sharp = np.repeat(home[None], 1000, axis=0)  # the same turn between samples 1 ms apart: > 300 s needed
    sharp[500:, :3, :3] = flip[-1, :3, :3]
    suggested, note = api.suggested_timing(fr3, sharp, q0, np.linspace(0.0, 1.0, 1000), 16.3)
    assert suggested is None and tried == [] and "beyond fixed mode's 300 s per call" in note


def test_cli_refuses_an_output_it_cannot_write_before_it_works(fr3, tmp_path, capsys, monkeypatch):
    """An --out or --plot in a folder that does not exist: before, the whole optimisation ran
    and then a FileNotFoundError traceback ended it; now exit 2 at once, naming the argument."""
    import qpik.offline
    from qpik.cli import main
    from qpik.io import save_cartesian_path

    t, poses = short_line(fr3)
    src = save_cartesian_path(tmp_path / "path.csv", t, poses)
    monkeypatch.setattr(qpik.offline, "optimize_path", lambda *a, **k: pytest.fail("optimised before checking --out"))
    missing = tmp_path / "no-such-folder"
    for extra in (["--out", str(missing / "traj.csv")], ["--out", str(tmp_path / "t.csv"), "--plot", str(missing / "p.png")]):
        assert main(["optimize", str(src), "--quiet", *extra]) == 2
        assert f"no folder {missing} to write it in" in capsys.readouterr().err
    assert main(["view", str(src), "--out", str(missing / "v.html")]) == 2
    assert "--out" in capsys.readouterr().err


def test_a_velocity_bound_of_zero_exceeded_by_round_off_is_tightened_not_divided_by():
    """The fuzzer's --preview stream 9080 (FR3, a start within 5 mrad of a limit): fixed mode's
    1 kHz check found joint 4 moving 2.8e-11 rad/s where its velocity bound is 0, and the
    tightening divided by that limit (ZeroDivisionError out of ``optimize_path``). An excess of
    a zero bound is now infinitely over (``Excess.ratio``)."""
    from benchmarks.fuzz import make_stream
    from qpik.offline.compliance import Excess

    assert Excess(tick=0, condition="joint velocity", joint=4, value=2.8e-11, limit=-0.0).ratio == math.inf
    stream = make_stream(9080, ["fr3", "panda"], preview=True)
    robot = qpik.Robot.load(stream["robot"], tool=stream["tool"])
    times, poses = stream["plan"]
    res = optimize_path(robot, poses, stream["q_start"], times=times, scene=stream["scene"], suggest=False,
                        verbose=False)
    necessary = [c for c in res.report.conditions if c.kind != "recommended"]
    assert necessary and all(c.passed for c in necessary)
