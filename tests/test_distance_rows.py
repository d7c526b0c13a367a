"""The distance rows' math: gradients against finite differences of the exact distances, the
braking curve, the cheap filter and the joint feasibility of the rows with the joint box."""

from __future__ import annotations

import numpy as np
import pytest

from qpik.collision import pair_distances
from qpik.limits.distance import DistanceRows, braking_distance, braking_speed
from qpik.paths import HOME
from qpik.robot import Robot
from qpik.scene import Scene


def test_braking_speed_inverts_braking_distance():
    for v in (0.0, 0.01, 0.3, 1.5, 4.0):
        assert braking_speed(braking_distance(v, 2.0, 0.02), 2.0, 0.02) == pytest.approx(v, abs=1e-12)
    assert braking_speed(-0.01, 2.0, 0.02) == 0.0


def _rows_at(robot, scene, q, v, lower, upper):
    rows = DistanceRows(robot, scene, True, 1e-3, row0=0)
    S = np.full(7, 1e-6)
    A, lo, hi = np.zeros((rows.max_rows, 14)), np.zeros(rows.max_rows), np.zeros(rows.max_rows)
    n = rows.write(q, q, v, lower, upper, S, 1e-6, A, lo, hi)
    return rows, n, A[:, :7] * 1e-6 / S, lo * 1e-6  # unscaled gradient rows (m/rad) and needs (m)


def test_row_gradients_are_the_distance_gradients():
    robot = Robot.load("fr3", tool="hand")
    scene = Scene.default().add_box((0.3, 0.0, 0.2), (0.05, 0.1, 0.05))
    rng = np.random.default_rng(11)
    jl = robot.joint_limits
    checked = 0
    for _ in range(200):
        q = rng.uniform(jl.position_min, jl.position_max)
        box = np.full(7, 1e-3)
        rows, n, G, _ = _rows_at(robot, scene, q, rng.normal(size=7), -box, box)
        self_d = pair_distances(robot, q)
        scene_d = scene.distances(robot, q)
        for r in range(n):
            p = int(rows.out_pair[r])
            k_self = p if p < len(self_d) else None
            value = self_d[k_self] if k_self is not None else scene_d[p - len(self_d)]
            if abs(rows.out_values[r, 2] - value) > 1e-12 or value <= 0:
                continue  # a component other than the pair's minimum
            u = rng.normal(size=7)
            u /= np.linalg.norm(u)
            eps = 1e-6
            f = (lambda x: pair_distances(robot, x)[k_self]) if k_self is not None else \
                (lambda x: scene.distances(robot, x)[p - len(self_d)])
            numeric = (f(q + eps * u) - f(q - eps * u)) / (2 * eps)
            assert G[r] @ u == pytest.approx(numeric, abs=1e-5), rows.names[p]
            checked += 1
    assert checked > 50


def test_pairs_far_away_at_rest_get_no_rows_and_near_ones_do():
    robot = Robot.load("fr3", tool="hand")
    box = np.full(7, 1e-3)
    _, n, _, _ = _rows_at(robot, Scene.default(), HOME, np.zeros(7), -box, box)
    assert n == 0  # at rest at home every pair is more than its margin + look-ahead away
    into = HOME + np.array([0.0, 0.0, 0.0, -0.45, -0.45, -0.45, -0.45])  # the hand ~5 mm from link 2
    rows, n, _, _ = _rows_at(robot, Scene.default(), into, np.zeros(7), -box, box)
    assert n > 0 and any("link2-hand" == rows.names[int(p)] for p in rows.out_pair[:n])


def test_rows_are_jointly_feasible_with_the_joint_box():
    """Whatever the state, one point of the joint box satisfies every row (the witness)."""
    from scipy.optimize import linprog

    robot = Robot.load("panda", tool="hand")
    rng = np.random.default_rng(12)
    jl = robot.joint_limits
    for _ in range(100):
        q = rng.uniform(jl.position_min, jl.position_max)
        lower = -rng.uniform(0.0, 1e-5, 7)
        upper = rng.uniform(0.0, 1e-5, 7)
        rows, n, G, need = _rows_at(robot, Scene.default(), q, rng.normal(scale=2.0, size=7), lower, upper)
        if n == 0:
            continue
        res = linprog(np.zeros(7), A_ub=-G[:n], b_ub=-need[:n], bounds=list(zip(lower, upper)))
        assert res.status == 0
