"""An independent distance implementation for the tests: coal (GJK/EPA, shipped with the pin
wheel) on capsules placed with Pinocchio's frames — not qpik's FK, segment or box code."""

from __future__ import annotations

import coal
import numpy as np

from qpik.scene import BOX, CAPSULE, PLANE, SPHERE

_FRAMES = [f"link{i}" for i in range(1, 8)] + ["flange"]


def _capsule(p0: np.ndarray, p1: np.ndarray, radius: float):
    """coal capsule (axis z, centred) and its placement for the segment p0–p1."""
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    z = axis / length if length > 1e-12 else np.array([0.0, 0.0, 1.0])
    x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z])
    return coal.Capsule(radius, length), coal.Transform3s(R, 0.5 * (p0 + p1))  # (radius, full length)


def world_capsules(robot, q):
    """[(link name, coal shape, placement)] of the robot's capsules at q, placed with
    Pinocchio's frames (robot.fk)."""
    model = robot.collision
    poses = [np.eye(4)] + [robot.fk(q, f) for f in _FRAMES]
    out = []
    for k, name in enumerate(model.names):
        T = poses[model.frame[k]]
        p0 = T[:3, :3] @ model.p0[k] + T[:3, 3]
        p1 = T[:3, :3] @ model.p1[k] + T[:3, 3]
        shape, placement = _capsule(p0, p1, float(model.radius[k]))
        out.append((name, shape, placement))
    return out


def _distance(a, Ta, b, Tb) -> float:
    request, result = coal.DistanceRequest(), coal.DistanceResult()
    coal.distance(a, Ta, b, Tb, request, result)
    return float(result.min_distance)


def self_distances(robot, q) -> np.ndarray:
    """Distance of every checked capsule pair (robot.collision.pair_a/pair_b order)."""
    caps = world_capsules(robot, q)
    m = robot.collision
    return np.array([_distance(caps[i][1], caps[i][2], caps[j][1], caps[j][2]) for i, j in zip(m.pair_a, m.pair_b)])


def _obstacle(o):
    p = o.params
    if o.kind == PLANE:
        return coal.Halfspace(p[:3], p[3]), coal.Transform3s()
    if o.kind == SPHERE:
        return coal.Sphere(p[3]), coal.Transform3s(np.eye(3), p[:3])
    if o.kind == CAPSULE:
        return _capsule(p[:3], p[3:6], p[6])
    assert o.kind == BOX
    return coal.Box(*(2.0 * p[3:6])), coal.Transform3s(p[6:15].reshape(3, 3), p[:3])


def scene_distances(robot, scene, q) -> np.ndarray:
    """Distance of every (capsule, obstacle) pair (scene.arrays order)."""
    caps = world_capsules(robot, q)
    _, _, pc, po = scene.arrays(robot.collision)
    shapes = [_obstacle(o) for o in scene.obstacles]
    return np.array([_distance(caps[c][1], caps[c][2], *shapes[o]) for c, o in zip(pc, po)])
