"""Self-collision capsules: closed-form segment distances, FK of the capsule frames, the checked
pairs (never in contact where the arm moves freely), and an independent brute-force check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qpik.collision import (capsules_world, dh_arrays, link_frames, pair_distances, point_segment,
                            segment_segment)
from qpik.paths import HOME, figure_eight, line
from qpik.robot import Robot


def _brute_segments(p0, p1, q0, q1, n=801):
    """Smallest distance over an n×n grid of points on both segments (an upper bound, tight
    to the grid spacing squared near a smooth minimum)."""
    s = np.linspace(0.0, 1.0, n)
    a = p0 + s[:, None] * (p1 - p0)
    b = q0 + s[:, None] * (q1 - q0)
    return np.min(np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2))


def _seg(*xyz):
    return np.array(xyz, dtype=float)


# ---------------------------------------------------------------------- segment–segment
def test_crossing_segments_touch():
    s, t, d = segment_segment(_seg(-1, 0, 0), _seg(1, 0, 0), _seg(0, -1, 0), _seg(0, 1, 0))
    assert d == pytest.approx(0.0, abs=1e-15) and s == pytest.approx(0.5) and t == pytest.approx(0.5)


def test_skew_segments_distance_is_the_offset():
    _, _, d = segment_segment(_seg(-1, 0, 0), _seg(1, 0, 0), _seg(0.3, -1, 0.25), _seg(0.3, 1, 0.25))
    assert d == pytest.approx(0.25, abs=1e-15)


def test_parallel_overlapping_segments_take_the_middle_of_the_overlap():
    s, t, d = segment_segment(_seg(0, 0, 0), _seg(1, 0, 0), _seg(0.5, 0.1, 0), _seg(2.5, 0.1, 0))
    assert d == pytest.approx(0.1, abs=1e-15)
    assert s == pytest.approx(0.75)  # overlap [0.5, 1] on the first segment
    assert t == pytest.approx(0.125)  # the same point on the second


def test_parallel_disjoint_and_antiparallel_segments():
    _, _, d = segment_segment(_seg(0, 0, 0), _seg(1, 0, 0), _seg(2, 0.1, 0), _seg(3, 0.1, 0))
    assert d == pytest.approx(math.hypot(1.0, 0.1), abs=1e-14)
    _, _, d = segment_segment(_seg(0, 0, 0), _seg(1, 0, 0), _seg(3, 0.2, 0), _seg(0.5, 0.2, 0))
    assert d == pytest.approx(0.2, abs=1e-14)


def test_nearly_parallel_segments_match_brute_force():
    rng = np.random.default_rng(1)
    for _ in range(50):
        p0, d1 = rng.normal(size=3), rng.normal(size=3)
        q0 = p0 + 0.1 * rng.normal(size=3)
        d2 = d1 * rng.uniform(-2, 2) + 1e-7 * rng.normal(size=3)
        _, _, d = segment_segment(p0, p0 + d1, q0, q0 + d2)
        assert d <= _brute_segments(p0, p0 + d1, q0, q0 + d2) + 1e-8 * np.linalg.norm(d2)
        assert d >= _brute_segments(p0, p0 + d1, q0, q0 + d2, n=201) - 0.02


def test_degenerate_segments_are_points():
    _, _, d = segment_segment(_seg(0, 0, 1), _seg(0, 0, 1), _seg(-1, 0, 0), _seg(1, 0, 0))
    assert d == pytest.approx(1.0)
    _, _, d = segment_segment(_seg(-1, 0, 0), _seg(1, 0, 0), _seg(2, 0, 0), _seg(2, 0, 0))
    assert d == pytest.approx(1.0)
    _, _, d = segment_segment(_seg(0, 0, 0), _seg(0, 0, 0), _seg(0, 3, 4), _seg(0, 3, 4))
    assert d == pytest.approx(5.0)
    t, d = point_segment(_seg(0.5, 1, 0), _seg(0, 0, 0), _seg(1, 0, 0))
    assert (t, d) == pytest.approx((0.5, 1.0))


def test_random_segments_match_brute_force():
    rng = np.random.default_rng(2)
    for _ in range(200):
        p0, p1, q0, q1 = rng.normal(size=(4, 3))
        s, t, d = segment_segment(p0, p1, q0, q1)
        assert 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0
        assert d == pytest.approx(np.linalg.norm(p0 + s * (p1 - p0) - q0 - t * (q1 - q0)), abs=1e-14)
        brute = _brute_segments(p0, p1, q0, q1)
        assert d <= brute + 1e-12 and d >= brute - 5e-4


# ---------------------------------------------------------------------- the model
@pytest.mark.parametrize("name", ["fr3", "panda"])
def test_link_frames_are_pinocchios_dh_frames(name):
    robot = Robot.load(name)
    frames = np.empty((9, 4, 4))
    rng = np.random.default_rng(3)
    jl = robot.joint_limits
    for _ in range(20):
        q = rng.uniform(jl.position_min, jl.position_max)
        link_frames(q, *dh_arrays(robot), frames)
        for i in range(1, 8):
            np.testing.assert_allclose(frames[i], robot.fk(q, f"link{i}"), atol=1e-13)
        np.testing.assert_allclose(frames[8], robot.fk(q, "flange"), atol=1e-13)


def test_capsule_table_is_franka_descriptions():
    hand = Robot.load("fr3", tool="hand").collision
    flange = Robot.load("fr3").collision
    assert len(flange.names) == 10 and len(hand.names) == 12
    assert flange.names.count("link5") == 2 and flange.names.count("link7") == 2 and hand.names.count("hand") == 2
    np.testing.assert_allclose(flange.radius, [0.06, 0.06, 0.06, 0.06, 0.06, 0.06, 0.025, 0.05, 0.04, 0.03])
    k = flange.names.index("link7") + 1  # link7's second capsule: xyz 0.06 0 0.082 along x, in link7_sc = RotZ(π/4)
    np.testing.assert_allclose(0.5 * (flange.p0[k] + flange.p1[k]), [0.06 / math.sqrt(2), 0.06 / math.sqrt(2), 0.082])
    k = hand.names.index("hand")  # hand capsule along the hand's y = flange RotZ(−π/4) y
    direction = (hand.p1[k] - hand.p0[k]) / np.linalg.norm(hand.p1[k] - hand.p0[k])
    np.testing.assert_allclose(direction, [math.sqrt(0.5), math.sqrt(0.5), 0.0], atol=1e-15)
    assert all("hand" not in pair for pair in flange.link_pairs)
    assert Robot.load("panda").collision.link_pairs == flange.link_pairs  # one table for both arms


@pytest.mark.parametrize("name", ["fr3", "panda"])
def test_checked_pairs_are_not_adjacent(name):
    order = [f"link{i}" for i in range(8)] + ["hand"]
    for a, b in Robot.load(name, tool="hand").collision.link_pairs:
        assert abs(order.index(a) - order.index(b)) >= 2, (a, b)


def _libfranka_example_poses() -> np.ndarray:
    """The home pose of every libfranka example (move_to_start) and the joint motions of
    generate_joint_position_motion (joints 4, 6, 7 by π/8 (1 − cos), up to π/4) and
    generate_joint_velocity_motion (joints 4–7 at ω_max/2 (1 − cos(2π t / t_max)), ω_max = 1 rad/s,
    t_max = 1 s: out by 0.5 rad in the first cycle, back in the second)."""
    poses = [HOME]
    for delta in np.linspace(0.0, math.pi / 4, 17):
        q = HOME.copy()
        q[[3, 5, 6]] += delta
        poses.append(q)
    t = np.linspace(0.0, 1.0, 101)
    swing = 0.5 * (t - np.sin(2 * math.pi * t) / (2 * math.pi))  # ∫ ω_max/2 (1 − cos 2πt) dt
    for x in swing:
        q = HOME.copy()
        q[[3, 4, 5, 6]] += x
        poses.append(q)
    return np.array(poses)


def _streamed_ordinary_motions(robot: Robot) -> np.ndarray:
    """Commands of qpik's own streams from home: a figure-eight and two lines (one per axis)."""
    from qpik.stream import StreamingIK

    out = []
    start = robot.fk(HOME)
    for times, poses in (figure_eight(start, duration=4.0), line(start, (0.0, 0.3, -0.2), duration=2.0),
                         line(start, (0.2, -0.2, 0.1), duration=2.0)):
        ik = StreamingIK(robot, HOME, self_collision=False)  # the controller as it moves without distance rows
        out += [ik.step(T).q for T in poses[::2]]
    return np.array(out)


@pytest.mark.parametrize("name", ["fr3", "panda"])
@pytest.mark.parametrize("tool", ["flange", "hand"])
def test_no_checked_pair_in_contact_where_the_arm_moves_freely(name, tool):
    robot = Robot.load(name, tool=tool)
    rng = np.random.default_rng(4)
    near_home = HOME + rng.uniform(-0.3, 0.3, size=(2000, 7))
    for what, Q in (("libfranka examples", _libfranka_example_poses()), ("near home", near_home),
                    ("streamed paths", _streamed_ordinary_motions(robot))):
        d, pairs = robot.self_collision_distance(Q)
        k = int(np.argmin(d))
        assert d[k] > robot.margins.self_collision, f"{what}: {pairs[k]} at {d[k]:.4f} m"


def test_self_collision_distance_is_vectorised_and_consistent():
    robot = Robot.load("fr3", tool="hand")
    rng = np.random.default_rng(5)
    Q = rng.uniform(robot.joint_limits.position_min, robot.joint_limits.position_max, size=(300, 7))
    d, pairs = robot.self_collision_distance(Q)
    assert d.shape == (300,) and len(pairs) == 300
    for k in range(0, 300, 37):
        dk, pk = robot.self_collision_distance(Q[k])
        assert dk == d[k] and pk == pairs[k]
    assert np.all(d == pair_distances(robot, Q).min(axis=1))
    with pytest.raises(ValueError):
        robot.self_collision_distance(np.zeros((3, 6)))


def _surface_points(p0, p1, r, n_axis=24, n_ring=24):
    """Points on a capsule's surface: rings of the cylinder and of both hemispheres."""
    axis = p1 - p0
    length = np.linalg.norm(axis)
    u = axis / length if length > 0 else np.array([0.0, 0.0, 1.0])
    e1 = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    phi = np.linspace(0, 2 * np.pi, n_ring, endpoint=False)
    ring = np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2
    pts = [p0 + s * axis + r * ring for s in np.linspace(0, 1, n_axis)]
    for end, sign in ((p0, -1.0), (p1, 1.0)):
        for theta in np.linspace(0, np.pi / 2, n_axis // 2):
            pts.append(end + r * (np.cos(theta) * ring + sign * np.sin(theta) * u))
    return np.concatenate(pts)


def test_distances_match_brute_force_sampling_of_the_capsule_surfaces():
    """Independent check: the smallest distance between sampled surface points of every
    checked pair (an upper bound, ≥ the exact distance, within the sampling resolution) at
    random configurations where the pair does not overlap."""
    robot = Robot.load("fr3", tool="hand")
    model = robot.collision
    rng = np.random.default_rng(6)
    jl = robot.joint_limits
    checked = 0
    for _ in range(12):
        q = rng.uniform(jl.position_min, jl.position_max)
        w0, w1, r = capsules_world(robot, q)
        exact = pair_distances(robot, q)
        for k, (i, j) in enumerate(zip(model.pair_a, model.pair_b)):
            if exact[k] <= 0:
                continue
            a, b = _surface_points(w0[i], w1[i], r[i]), _surface_points(w0[j], w1[j], r[j])
            brute = np.min(np.linalg.norm(a[:, None] - b[None], axis=2))
            assert exact[k] <= brute + 1e-12
            assert brute - exact[k] <= 0.012, (model.names[i], model.names[j], exact[k], brute)
            checked += 1
    assert checked > 100


def test_distances_match_coal_at_random_configurations():
    """Second implementation: coal's GJK on capsules placed with Pinocchio's frames."""
    from coal_reference import scene_distances, self_distances

    from qpik.scene import Scene

    scene = (Scene.default().add_box((0.4, 0.2, 0.3), (0.1, 0.05, 0.2), _rz(0.4)).add_sphere((0.3, -0.3, 0.4), 0.1)
             .add_capsule((-0.3, 0.3, 0.1), (0.2, 0.5, 0.6), 0.05))
    rng = np.random.default_rng(9)
    for name, tool in (("fr3", "hand"), ("panda", "flange")):
        robot = Robot.load(name, tool=tool)
        jl = robot.joint_limits
        for _ in range(25):
            q = rng.uniform(jl.position_min, jl.position_max)
            ours, theirs = pair_distances(robot, q), self_distances(robot, q)
            apart = (ours > 1e-4) & (theirs > 1e-4)  # penetration depths are defined differently
            np.testing.assert_allclose(ours[apart], theirs[apart], atol=1e-6)
            assert np.all((ours <= 0) == (theirs <= 1e-9))
            ours, theirs = scene.distances(robot, q), scene_distances(robot, scene, q)
            apart = (ours > 1e-4) & (theirs > 1e-4)
            np.testing.assert_allclose(ours[apart], theirs[apart], atol=1e-6)


def _rz(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
