"""qpik.offline: N sampled poses mean one C² curve, so the result does not depend on the
sampling; the IK chain uses the redundancy and other branches before giving up. Every
trajectory produced here goes through the validator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import qpik
from qpik import paths
from qpik.check import check_trajectory
from qpik.offline import PathUnreachable, optimize_path
from qpik.offline.curve import CartesianCurve, GeometricCurve, unwrapped_rotvecs
from qpik.offline.joint_path import JointPath
from qpik.offline.seed import POTENTIAL_START, ik, ik_chain, limit_potential, seed_bounds

Q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])  # the start configuration
RADIUS = 0.1
TOL, ROT_TOL = 1e-4, math.radians(0.05)


def spacing(kind: str, n: int, seed: int = 0) -> np.ndarray:
    """n increasing values in [0, 1]: even, a smooth ramp (dense at both ends), or random gaps."""
    if kind == "even":
        return np.linspace(0.0, 1.0, n)
    if kind == "ramp":
        return 0.5 - 0.5 * np.cos(np.pi * np.linspace(0.0, 1.0, n))
    gaps = np.random.default_rng(seed).uniform(0.2, 1.8, n - 1)
    return np.concatenate([[0.0], np.cumsum(gaps) / gaps.sum()])


def vertical_circle(robot, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The issue's 0.1 m circle in the x–z plane through fk(Q0) at fractions u of a turn, and its centre."""
    T0 = robot.fk(Q0)
    poses = np.repeat(T0[None], len(u), axis=0)
    a = 2 * np.pi * np.asarray(u)
    poses[:, 0, 3] += RADIUS * np.sin(a)
    poses[:, 2, 3] += RADIUS * (1 - np.cos(a))
    return poses, T0[:3, 3] + [0.0, 0.0, RADIUS]


def circle_distance(robot, q: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Distance (m) of fk(q[k]) from the exact circle (not from any sampling of it)."""
    p = robot.kinematics.fk_many(q, robot.ee_frame)[0] - centre
    return np.hypot(np.hypot(p[:, 0], p[:, 2]) - RADIUS, p[:, 1])


def random_path(robot, u: np.ndarray, seed: int) -> np.ndarray:
    """A smooth random path from fk(Q0): three sine harmonics per axis (≤ 6 cm each) and a rotation
    of up to 0.3 rad about a random axis and back."""
    rng = np.random.default_rng(seed)
    amplitude, rotation = rng.uniform(-0.06, 0.06, (3, 3)), rng.uniform(-0.3, 0.3, 3)
    T0 = robot.fk(Q0)
    poses = np.repeat(T0[None], len(u), axis=0)
    poses[:, :3, 3] += sum(amplitude[:, k] * np.sin((k + 1) * np.pi * u)[:, None] for k in range(3))
    poses[:, :3, :3] = Rotation.from_rotvec(np.outer(np.sin(np.pi * u), rotation)).as_matrix() @ T0[:3, :3]
    return poses


def accepted(robot, res) -> None:
    assert res.ok, res.message
    assert check_trajectory(robot, res.q, res.q_start).ok
    assert res.max_position_deviation <= TOL and res.max_orientation_deviation <= ROT_TOL


# ---------------------------------------------------------------------------- the curve
def test_curve_passes_through_the_poses_and_is_c2():
    u = spacing("random", 30, seed=4)
    poses = random_path(qpik.Robot.load("fr3"), u, seed=2)
    curve = CartesianCurve(poses, u)
    assert np.allclose(curve(u), poses, atol=1e-12)
    for d in (1, 2):  # the first two derivatives are continuous at the knots
        left, right = curve._p(u[1:-1] - 1e-9, d), curve._p(u[1:-1] + 1e-9, d)
        assert np.max(np.abs(left - right)) < 1e-5 * max(1.0, np.abs(left).max())
    jump = np.abs(curve._p(u[1:-1] - 1e-9, 3) - curve._p(u[1:-1] + 1e-9, 3)).max()
    assert jump > 1e-3  # the third is not: this is the cubic, C², not a smoother one


def test_rotation_vectors_are_unwrapped_through_pi():
    angles = np.linspace(0.0, 1.5 * np.pi, 40)  # about z, through π
    R = Rotation.from_rotvec(np.outer(angles, [0.0, 0.0, 1.0])).as_matrix()
    r = unwrapped_rotvecs(R)
    assert np.allclose(r[:, 2], angles, atol=1e-9)
    poses = np.repeat(np.eye(4)[None], 40, axis=0)
    poses[:, :3, :3] = R
    poses[:, 0, 3] = np.linspace(0, 0.1, 40)
    curve = CartesianCurve(poses, angles)
    mid = (angles[1:] + angles[:-1]) / 2
    expected = Rotation.from_rotvec(np.outer(mid, [0.0, 0.0, 1.0])).as_matrix()
    assert np.abs(curve.rotations(mid) - expected).max() < 1e-6


def test_a_full_turn_back_to_the_start_orientation_stays_unwrapped():
    """A sample at exactly the start orientation after a turn (2π, 4π) has no rotation axis of
    its own: it was unwrapped to 0, so the curve snapped back through a whole turn between two
    samples (its rotation rate 76x the real one); it takes the predecessor's axis now."""
    angles = np.linspace(0.0, 4 * np.pi, 41)  # hits 2π and 4π exactly
    R = Rotation.from_rotvec(np.outer(angles, [0.0, 0.0, 1.0])).as_matrix()
    assert np.allclose(unwrapped_rotvecs(R)[:, 2], angles, atol=1e-9)


def test_geometric_curve_is_the_same_for_every_sampling():
    robot = qpik.Robot.load("fr3")
    s = np.linspace(0.0, 1.0, 501)
    reference = GeometricCurve(vertical_circle(robot, spacing("even", 1000))[0])(s)
    for kind, n in (("even", 50), ("ramp", 101), ("random", 60)):
        other = GeometricCurve(vertical_circle(robot, spacing(kind, n))[0])(s)
        assert np.abs(other[:, :3, 3] - reference[:, :3, 3]).max() < 1e-6, (kind, n)


# ---------------------------------------------------------------------------- sampling invariance
@pytest.mark.parametrize("name", ["fr3", "panda"])
def test_time_optimal_duration_does_not_depend_on_the_sampling(name):
    robot = qpik.Robot.load(name)
    durations = {}
    for kind, n in (("even", 50), ("even", 101), ("even", 201), ("even", 401), ("even", 1000),
                    ("ramp", 401), ("random", 201)):
        poses, centre = vertical_circle(robot, spacing(kind, n))
        res = optimize_path(robot, poses, Q0, mode="time_optimal", verbose=False)
        accepted(robot, res)
        assert circle_distance(robot, res.q, centre).max() <= TOL  # from the exact circle, too
        durations[(kind, n)] = res.duration
    values = np.array(list(durations.values()))
    assert values.max() <= 1.02 * values.min(), durations


@pytest.mark.parametrize("seed", [13, 14])  # 11 and 12 pass too (README), with slower solves
def test_time_optimal_duration_on_random_paths_does_not_depend_on_the_sampling(fr3, seed):
    # 150+ samples: at 80 even samples (curve 20-40 µm off the dense one) durations were measured
    # 3-13 % longer on these paths: the samples locate the curve but not yet its curvature
    durations = []
    for kind, n in (("even", 160), ("random", 150), ("ramp", 600)):
        res = optimize_path(fr3, random_path(fr3, spacing(kind, n, seed), seed), Q0, mode="time_optimal",
                            verbose=False)
        accepted(fr3, res)
        durations.append(res.duration)
    assert max(durations) <= 1.02 * min(durations), durations


def test_fixed_mode_result_does_not_depend_on_the_sampling(fr3):
    duration = 3.0  # one turn of the circle with a rest-to-rest law in time
    results = []
    for kind, n in (("even", 50), ("even", 1000), ("random", 120), ("ramp", 300)):
        t = duration * spacing(kind, n, seed=5)
        poses, centre = vertical_circle(fr3, paths.smooth_step(t / duration))
        res = optimize_path(fr3, poses, Q0, times=t, verbose=False)
        accepted(fr3, res)
        exact, _ = vertical_circle(fr3, paths.smooth_step(res.t / duration))
        assert np.linalg.norm(fr3.kinematics.fk_many(res.q, fr3.ee_frame)[0] - exact[:, :3, 3], axis=1).max() <= TOL
        results.append(res)
    p = [fr3.kinematics.fk_many(r.q, fr3.ee_frame)[0] for r in results]
    assert all(len(x) == len(p[0]) for x in p)
    assert max(np.linalg.norm(x - p[0], axis=1).max() for x in p[1:]) <= TOL


# ---------------------------------------------------------------------------- the IK chain
def base_side_circle(robot):
    """The issue's 0.15 m horizontal circle through the base's side of the home pose (x from −0.3 m to
    0 relative to the home flange), period 2 s, radius ramped in and out over 2 s, 8 s, 801 samples."""
    centre = paths.home_pose(robot)
    centre[0, 3] -= 0.15
    t, poses = paths.circle(centre, radius=0.15, period=2.0, duration=8.0, ramp=2.0, plane="xy", dt=0.01)
    sl = robot.safe_joint_limits
    q0, err = ik(robot, poses[0], paths.home_configuration(robot), sl.position_min, sl.position_max)
    assert err < 1e-9
    return t, poses, q0


@pytest.mark.parametrize("name", ["fr3", "panda"])
def test_chain_reaches_the_base_side_circle_continuously_within_the_limits(name):
    robot = qpik.Robot.load(name)
    _, poses, q0 = base_side_circle(robot)
    path = JointPath(robot, poses, q0, samples=400)  # raised PathUnreachable at sample ~104 before
    lower, upper = seed_bounds(robot, q0)
    q = path(np.linspace(0.0, 1.0, 8001))[0]
    assert np.all(q >= lower - 1e-9) and np.all(q <= upper + 1e-9)
    denser = JointPath(robot, poses, q0, samples=1600)  # four times the samples, the same joint path
    # (0.013–0.014 rad measured: the null-space flow's step error; 0.18 before the chain was a
    # flow in the path fraction; another branch is ~π away)
    assert np.abs(denser.q_samples[::4] - path.q_samples).max() < 0.03
    dev_p, dev_r = path.path_deviation(path.s_samples, path.q_samples)
    assert dev_p.max() < 1e-6 and dev_r.max() < 1e-6


def test_fixed_mode_follows_the_base_side_circle(fr3):
    t, poses, q0 = base_side_circle(fr3)
    accepted(fr3, optimize_path(fr3, poses, q0, times=t, verbose=False))


def test_limit_potential_gradient_and_curvature_match_finite_differences(fr3):
    lower, upper = seed_bounds(fr3, Q0)
    mid, half = (lower + upper) / 2, (upper - lower) / 2

    def H(q):
        x = np.abs((q - mid) / half)
        return float(np.sum(np.where(x > POTENTIAL_START, (x - POTENTIAL_START) ** 3 / (1 - x), 0.0)))

    rng = np.random.default_rng(3)
    for _ in range(20):
        q = mid + half * rng.uniform(-0.97, 0.97, 7)
        grad, hess = limit_potential(q, lower, upper)
        h = 1e-6
        fd = np.array([(H(q + h * e) - H(q - h * e)) / (2 * h) for e in np.eye(7)])
        fd2 = np.array([(H(q + h * e) - 2 * H(q) + H(q - h * e)) / h**2 for e in np.eye(7)])
        assert np.allclose(grad, fd, rtol=1e-4, atol=1e-6)
        assert np.allclose(hess, fd2, rtol=1e-3, atol=1e-2)
        assert np.all(grad * (q - mid) >= 0)  # it points away from the middle: descending it moves inwards


def test_truly_unreachable_sample_is_named(fr3):
    lower, upper = seed_bounds(fr3, Q0)
    T = fr3.fk(Q0)
    poses = np.repeat(T[None], 30, axis=0)
    poses[:, 0, 3] += np.linspace(0.0, 1.2, 30)  # 1.2 m further out: beyond the reach of the arm
    with pytest.raises(PathUnreachable, match=r"path sample \d+ .*no IK solution within the joint limits"):
        ik_chain(fr3, poses, Q0, lower, upper, 1e-9)


@pytest.mark.parametrize("name", ["fr3", "panda"])
def test_chain_from_a_start_in_the_limit_potential_is_smooth_and_the_same_at_every_sample_count(name):
    # joint 4 at x ≈ −0.69 of its range: inside the potential's zone, so the chain's null space
    # drifts. It used to drift 40 SQP iterations per sample whatever the step: a step 30–84× the
    # median one, and 0.79–0.90 rad between the chains at 200 and 800 samples
    robot = qpik.Robot.load(name)
    q0 = paths.home_configuration(robot).copy()
    q0[3] = -2.6
    poses = np.repeat(robot.fk(q0)[None], 20, axis=0)
    poses[:, 1, 3] += np.linspace(0.0, 0.05, 20)
    coarse, dense = JointPath(robot, poses, q0, 200), JointPath(robot, poses, q0, 800)
    steps = np.linalg.norm(np.diff(dense.q_samples, axis=0), axis=1)
    assert steps.max() < 1.5 * np.median(steps)
    assert np.abs(coarse.q_samples - dense.q_samples[::4]).max() < 0.01
