"""qpik.offline time-optimal mode: fixed joint path, jerk-limited 1-D timing. Every trajectory
produced here goes through the validator."""

from __future__ import annotations

import math

import numpy as np
import pytest

import qpik
from qpik import paths
from qpik.check import check_trajectory
from qpik.offline import PathUnreachable, optimize_path
from qpik.offline.compliance import check_safe
from qpik.offline.joint_path import CubicSpline, JointPath
from qpik.offline.path_derivatives import path_derivatives
from qpik.offline.time_optimal import optimize_time_optimal

DT = 1e-3


def line(robot, length=0.2):
    _, poses = paths.line(paths.home_pose(robot), displacement=(0.0, length, 0.0), duration=4.0)
    return poses[::40]


def eight(robot):
    _, poses = paths.figure_eight(paths.home_pose(robot), width=0.2, height=0.15, plane="yz")
    return poses


def assert_accepted(robot, res, q0):
    """The validator accepts the commands, the result says so, and they end at rest."""
    report = check_trajectory(robot, res.q, q0)
    assert report.ok, report.table()
    assert res.ok, res.message
    assert res.max_position_deviation <= 1e-4 and res.max_orientation_deviation <= math.radians(0.05)
    assert np.array_equal(res.q[-3:], np.repeat(res.q[-1:], 3, axis=0))
    assert res.duration == pytest.approx(len(res.q) * DT)


# ---------------------------------------------------------------------------- building blocks
def test_spline_reproduces_a_cubic_and_its_derivatives():
    x = np.sort(np.random.default_rng(3).uniform(0, 1, 12))
    coef = np.array([[0.3, -1.0], [2.0, 0.5], [-4.0, 1.0], [5.0, -2.0]])  # y = Σ c_k x^k, two columns
    y = np.stack([np.polyval(coef[::-1, i], x) for i in range(2)], axis=1)
    spline = CubicSpline(x, y)
    at = np.linspace(x[0], x[-1], 57)
    got = spline(at)
    for order in range(4):
        want = np.stack([np.polyval(np.polyder(coef[::-1, i], order), at) for i in range(2)], axis=1)
        assert np.allclose(got[order], want, atol=1e-8), order


def test_joint_path_stays_on_the_cartesian_path_between_samples(fr3):
    path = JointPath(fr3, eight(fr3), paths.home_configuration(fr3), samples=200)
    s = np.linspace(0.0, 1.0, 3001)
    dev_p, dev_r = path.path_deviation(s, path(s)[0])
    assert dev_p.max() < 1e-5 and dev_r.max() < math.radians(1e-3)  # ≪ 0.1 mm / 0.05°


def test_chain_rule_coefficients_match_pinocchio(robot):
    path = JointPath(robot, line(robot), paths.home_configuration(robot), samples=50)
    s = np.linspace(0.05, 0.95, 7) + 0.003  # off the spline knots (multiples of 0.02), where q‴ jumps
    d = path_derivatives(robot, path, s)
    rng = np.random.default_rng(4)
    for k in range(len(s)):
        J = robot.jacobian(d.q[k])
        assert np.allclose(d.p1[k], J[:3] @ d.dq[k], atol=1e-12)
        assert np.allclose(d.w1[k], J[3:] @ d.dq[k], atol=1e-12)
        sd, sdd = rng.uniform(0.2, 2.0), rng.uniform(-5.0, 5.0)
        tau = robot.inverse_dynamics(d.q[k], d.dq[k] * sd, d.dq[k] * sdd + d.ddq[k] * sd**2)
        assert np.allclose(d.m[k] * sdd + d.c[k] * sd**2, tau, atol=1e-9)
    # p″ and p‴ along s: central differences of the exact lower derivative
    h = 1e-5
    lo, hi = path_derivatives(robot, path, s - h), path_derivatives(robot, path, s + h)
    assert np.allclose((hi.p1 - lo.p1) / (2 * h), d.p2, atol=1e-5)
    assert np.allclose((hi.p2 - lo.p2) / (2 * h), d.p3, atol=1e-4)
    assert np.allclose((hi.w1 - lo.w1) / (2 * h), d.w2, atol=1e-5)


# ---------------------------------------------------------------------------- time-optimal results
def test_time_optimal_line_is_accepted_and_pushes_a_limit(robot):
    q0 = paths.home_configuration(robot)
    res = optimize_path(robot, line(robot), q0, mode="time_optimal", knots=30, verbose=False)
    assert res.mode == "time_optimal" and res.success
    assert_accepted(robot, res, q0)
    assert check_safe(robot, q0, res.q, DT, elbow_below=True) == []
    # time-optimal: some necessary condition is within 10 % of its spec limit somewhere
    report = check_trajectory(robot, res.q, q0)
    rates = [c.worst_ratio for c in report.conditions if c.kind == "necessary" and c.name != "joint_position"
             and c.name != "elbow_flip"]
    assert max(rates) > 0.9
    assert res.active_limits and "path sample" in res.active_limits[0]


def test_figure_eight_within_five_percent_of_toppra(fr3):
    try:
        import toppra
    except ImportError:  # a test dependency (pyproject's `test` extra): missing it is a failure, not a skip
        pytest.fail("toppra is not installed: pip install -e '.[test]'")
    q0 = paths.home_configuration(fr3)
    poses = eight(fr3)
    res = optimize_path(fr3, poses, q0, mode="time_optimal", timing_margin=0.01, verbose=False)
    assert_accepted(fr3, res, q0)
    # TOPP-RA (velocity + acceleration only) on the same joint path, same safe limits
    path = JointPath(fr3, poses, q0)
    safe = fr3.safe_joint_limits
    v, a = np.array(safe.velocity_max), np.array(safe.acceleration_max)
    constraints = [toppra.constraint.JointVelocityConstraint(np.stack([-v, v], axis=1)),
                   toppra.constraint.JointAccelerationConstraint(np.stack([-a, a], axis=1))]
    algorithm = toppra.algorithm.TOPPRA(constraints, toppra.SplineInterpolator(path.s_samples, path.q_samples),
                                        gridpoints=np.linspace(0, 1, 2 * len(path.s_samples) + 1),
                                        parametrizer="ParametrizeConstAccel")
    reference = algorithm.compute_trajectory(0.0, 0.0).duration
    assert res.duration <= 1.05 * reference, (res.duration, reference)


def test_between_node_excess_is_removed_by_tightening_or_uniform_slow_down(fr3):
    q0 = paths.home_configuration(fr3)
    poses = eight(fr3)
    # no margin: the nodes sit on the limits and the ticks between them exceed some
    refined = optimize_time_optimal(fr3, poses, q0, margin=0.0, max_refinements=3, verbose=False)
    assert refined.solves > 1
    assert_accepted(fr3, refined, q0)
    slowed = optimize_time_optimal(fr3, poses, q0, margin=0.0, max_refinements=0, verbose=False)
    assert "slowed uniformly" in slowed.message
    assert_accepted(fr3, slowed, q0)
    assert check_safe(fr3, q0, slowed.q, DT, elbow_below=True) == []


def test_time_optimal_timing_not_found_names_sample_and_limit(fr3):
    q0 = paths.home_configuration(fr3)
    res = optimize_path(fr3, line(fr3), q0, mode="time_optimal", knots=30, max_iterations=3, verbose=False)
    assert not res.ok and not res.success
    assert "no timing found" in res.message and "path sample" in res.message
    assert any(word in res.message for word in ("velocity", "acceleration", "jerk", "torque"))


def test_path_leaving_the_workspace_names_the_sample(fr3):
    poses = line(fr3, length=2.0)  # 2 m from the home pose: beyond the arm's reach
    with pytest.raises(PathUnreachable, match="path sample"):
        optimize_path(fr3, poses, paths.home_configuration(fr3), mode="time_optimal", verbose=False)


def test_bad_arguments_are_rejected(fr3):
    q0 = paths.home_configuration(fr3)
    with pytest.raises(ValueError, match="q_init"):
        optimize_path(fr3, line(fr3), q0, mode="time_optimal", q_init=np.zeros((3, 7)), verbose=False)
    with pytest.raises(ValueError, match="fixed-mode seed"):
        optimize_path(fr3, line(fr3), q0, mode="time_optimal", q_init="stream", verbose=False)
    with pytest.raises(ValueError, match="knots"):
        optimize_path(fr3, line(fr3), q0, mode="time_optimal", knots=2, verbose=False)


def test_progress_on_stderr_unless_quiet(fr3, capsys):
    q0 = paths.home_configuration(fr3)
    optimize_path(fr3, line(fr3), q0, mode="time_optimal", knots=30, verbose=True)
    assert "iterations" in capsys.readouterr().err
    optimize_path(fr3, line(fr3), q0, mode="time_optimal", knots=30, verbose=False)
    assert capsys.readouterr().err == ""


def test_cli_optimize_time_optimal(fr3, tmp_path, capsys):
    from qpik.cli import main
    from qpik.io import load_joint_trajectory, save_cartesian_path

    poses = line(fr3, length=0.1)
    src = save_cartesian_path(tmp_path / "path.csv", np.arange(len(poses)) * 0.04, poses)
    out = tmp_path / "traj.csv"
    code = main(["optimize", str(src), "--robot", "fr3", "--out", str(out), "--time-optimal", "--knots", "30",
                 "--quiet"])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "mode time_optimal" in text and "validator: ok" in text
    traj = load_joint_trajectory(out)
    assert check_trajectory(fr3, traj.commands, traj.q_start).ok


def test_q_init_seeds_the_joint_path(fr3):
    from qpik.offline.seed import ik_chain

    q0 = paths.home_configuration(fr3)
    poses = line(fr3)
    sl = fr3.safe_joint_limits
    q_init = ik_chain(fr3, poses, q0, sl.position_min, sl.position_max, 1e-7)
    res = optimize_path(fr3, poses, q0, mode="time_optimal", knots=30, q_init=q_init, verbose=False)
    assert_accepted(fr3, res, q0)
    assert "elbow: joint 4 stays on the start side" in res.message


def test_zero_velocity_bound_along_the_path_names_sample_and_limit(monkeypatch):
    robot = qpik.Robot.load("fr3")
    bounds = robot.velocity_bounds

    def no_positive_velocity(q, safe=False):  # a (hypothetical) robot whose bounds forbid moving up
        lower, upper = bounds(q, safe)
        return lower, upper * 0.0

    monkeypatch.setattr(robot, "velocity_bounds", no_positive_velocity)
    res = optimize_path(robot, line(robot), paths.home_configuration(robot), mode="time_optimal", knots=30,
                        verbose=False)
    assert not res.ok and len(res.q) == 0
    assert "path sample" in res.message and "joint velocity joint" in res.message


def test_cached_solver_result_does_not_depend_on_earlier_paths(fr3):
    q0 = paths.home_configuration(fr3)
    first = optimize_path(fr3, line(fr3), q0, mode="time_optimal", knots=30, verbose=False)
    _, other = paths.line(paths.home_pose(fr3), displacement=(0.1, -0.1, 0.15), duration=4.0)
    optimize_path(fr3, other[::40], q0, mode="time_optimal", knots=30, verbose=False)
    again = optimize_path(fr3, line(fr3), q0, mode="time_optimal", knots=30, verbose=False)
    assert again.iterations == first.iterations and np.array_equal(again.q, first.q)


# ---------------------------------------------------------------------------- the null-space stage
@pytest.fixture(scope="module")
def both_stages(robot):
    """A 0.4 m line timed on the IK chain's fixed joint path and with the null-space stage."""
    q0 = paths.home_configuration(robot)
    poses = line(robot, 0.4)
    fixed = optimize_time_optimal(robot, poses, q0, null_space=False, verbose=False)
    free = optimize_time_optimal(robot, poses, q0, verbose=False)
    return robot, q0, poses, fixed, free


def test_null_space_stage_is_never_longer_than_the_fixed_path_stage(both_stages, monkeypatch):
    robot, q0, poses, fixed, free = both_stages
    assert fixed.ok and free.ok, (fixed.message, free.message)
    assert free.duration <= fixed.duration
    # when the null-space NLP fails, the fixed-path result comes back unchanged
    from qpik.offline import null_space

    monkeypatch.setitem(null_space.SOLVER_OPTIONS, "ipopt", ({"ipopt.max_iter": 1},))
    monkeypatch.setattr(null_space, "_CACHE", {})
    kept = optimize_time_optimal(robot, poses, q0, verbose=False)
    assert "the fixed-path result is kept" in kept.message
    assert kept.duration == fixed.duration and np.array_equal(kept.q, fixed.q)


def test_null_space_result_is_accepted_and_on_the_curve(both_stages):
    robot, q0, poses, _, free = both_stages
    assert_accepted(robot, free, q0)
    # independently of the optimiser's own measure: distance to a dense polyline of the C² curve
    from scipy.spatial import cKDTree

    from qpik.offline.curve import GeometricCurve

    dense = GeometricCurve(poses)(np.linspace(0.0, 1.0, 200001))
    pos, rot = robot.kinematics.fk_many(free.q, robot.ee_frame)
    distance, nearest = cKDTree(dense[:, :3, 3]).query(pos)
    assert distance.max() <= 1e-4
    cos = (np.einsum("nij,nij->n", dense[nearest, :3, :3], rot) - 1) / 2
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() <= 0.05 + 1e-3  # nearest sample's rotation


def test_null_space_stage_moves_the_redundancy_and_gains_time(both_stages):
    """On this line the joint path of the result leaves the IK chain's (same Cartesian path,
    other configurations: the null space), and the motion is faster than the fastest timing of
    the IK chain's path (the fixed-path stage) by more than 1 %."""
    robot, q0, poses, fixed, free = both_stages
    assert free.duration < 0.99 * fixed.duration
    chain = JointPath(robot, poses, q0, samples=200)
    along = chain(free.path_parameter)[0]
    assert np.abs(free.q - along).max() > 0.01  # rad
    assert "null-space stage: joint path optimised" in free.message


def _shuttle(robot, n, cycles=3.0, amplitude=0.1, uneven_seed=None):
    """x = amplitude · sin(2π cycles τ) from the home pose: 2·cycles cusps (the path turns back)."""
    tau = np.linspace(0.0, 1.0, n)
    if uneven_seed is not None:
        tau = np.concatenate([[0.0], np.sort(np.random.default_rng(uneven_seed).uniform(0, 1, n - 2)), [1.0]])
    poses = np.repeat(paths.home_pose(robot)[None], n, axis=0)
    poses[:, 0, 3] += amplitude * np.sin(2 * np.pi * cycles * tau)
    return poses


def test_a_path_that_turns_back_is_timed_piece_by_piece_and_does_not_depend_on_its_sampling(fr3):
    """A back-and-forth path (six cusps): before, no timing was found (SOLVER_RET_UNKNOWN,
    ok=False, 100 or 300 samples) and two cusps took 2.09 s; now it is cut at its cusps and
    every piece timed from rest to rest. Checked independently of qpik's deviation code: every
    command's flange stays on the x line through the home pose (within 0.1 mm / 0.05°), and the
    arm reaches both turning points (so no piece of the path is skipped)."""
    q0 = paths.home_configuration(fr3)
    home = paths.home_pose(fr3)
    durations = []
    for n, seed in ((100, None), (230, 5)):
        res = optimize_path(fr3, _shuttle(fr3, n, uneven_seed=seed), q0, mode="time_optimal")
        assert_accepted(fr3, res, q0)
        assert "6 cusp(s)" in res.message
        poses, rotations = fr3.kinematics.fk_many(res.q, fr3.ee_frame)
        assert np.abs(poses[:, 1:3] - home[1:3, 3]).max() <= 1e-4
        cosine = (np.einsum("ji,njk->nik", home[:3, :3], rotations).trace(axis1=1, axis2=2) - 1) / 2
        assert np.degrees(np.arccos(np.clip(cosine, -1, 1))).max() <= 0.05
        x = poses[:, 0] - home[0, 3]
        assert x.max() == pytest.approx(0.1, abs=1e-4) and x.min() == pytest.approx(-0.1, abs=1e-4)
        durations.append(res.duration)
    assert max(durations) <= 1.02 * min(durations), durations


def test_a_path_within_the_tolerance_of_its_start_is_refused_at_once(fr3):
    """A 1 nm path: before, the timing NLP ran for more than 20 minutes; now it is the
    zero-length case, refused at once (fixed mode, given times, still holds it)."""
    q0 = paths.home_configuration(fr3)
    poses = np.repeat(paths.home_pose(fr3)[None], 50, axis=0)
    poses[:, 0, 3] += np.linspace(0.0, 1e-9, 50)
    with pytest.raises(PathUnreachable, match="zero length: every pose is within the tolerance"):
        optimize_path(fr3, poses, q0, mode="time_optimal")


def test_three_poses_there_and_back_are_one_parabola_with_a_cusp(fr3):
    """Three poses A, B, A: the curve through them is the parabola (a cubic's not-a-knot ends
    need four poses; three raised scipy's ValueError out of optimize_path, both modes). It
    turns back at B, so time-optimal mode cuts it there and ends at rest back at A."""
    q0 = paths.home_configuration(fr3)
    poses = np.repeat(paths.home_pose(fr3)[None], 3, axis=0)
    poses[1, 1, 3] += 0.1
    res = optimize_path(fr3, poses, q0, mode="time_optimal", verbose=False)
    assert res.ok and check_trajectory(fr3, res.q, q0).ok
    assert "cut there into 2 pieces" in res.message
    reach = max(fr3.fk(q)[1, 3] for q in res.q[::10]) - poses[0, 1, 3]
    assert abs(reach - 0.1) < 1e-3
    assert np.linalg.norm(fr3.fk(res.q[-1])[:3, 3] - poses[0, :3, 3]) < 1e-4
