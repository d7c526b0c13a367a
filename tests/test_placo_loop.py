"""The placo adapter of benchmarks/geometry_probes.py: the URDF it writes carries qpik's
capsules and scene (checked with Pinocchio/coal distances), and, when placo is installed,
one probe streamed through placo's kinematics solver."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.geometry_probes import PROBES, probe_scene  # noqa: E402
from benchmarks.placo_loop import DT, PlacoLoop, write_model  # noqa: E402
from qpik.collision import pair_distances  # noqa: E402
from qpik.paths import HOME  # noqa: E402
from qpik.robot import Robot  # noqa: E402


def _urdf_distances(path: Path, q: np.ndarray) -> np.ndarray:
    """Distance (m) of every pair of collisions.json at q, by Pinocchio + coal on the URDF."""
    model = pin.buildModelFromUrdf(str(path))
    geoms = pin.buildGeomFromUrdf(model, str(path), pin.COLLISION)
    pairs = json.loads((path.parent / "collisions.json").read_text())
    for a, b in pairs:
        geoms.addCollisionPair(pin.CollisionPair(a, b))
    data, gdata = model.createData(), pin.GeometryData(geoms)
    pin.computeDistances(model, data, geoms, gdata, q)
    return np.array([r.min_distance for r in gdata.distanceResults])


@pytest.mark.parametrize("tool", ["hand", "flange"])
def test_urdf_geometry_is_qpiks_capsules_and_scene(tool, tmp_path):
    """Each capsule pair's smallest primitive-pair distance in the URDF equals qpik's exact
    capsule distance, and the scene pairs' smallest equals qpik's smallest scene distance,
    at poses where nothing touches (cylinder + end spheres = the capsule)."""
    robot = Robot.load("fr3", tool=tool)
    scene = probe_scene(robot, "through box")
    path = write_model(robot, scene, tmp_path)
    model = robot.collision
    n_self = 9 * len(model.pair_a)  # 3 primitives per capsule (all have nonzero length)
    rng = np.random.default_rng(3)
    poses = [HOME] + [HOME + rng.uniform(-0.4, 0.4, 7) for _ in range(20)]
    checked = 0
    for q in poses:
        qpik_self = pair_distances(robot, q)
        qpik_scene, _ = scene.smallest_distance(robot, q)
        if qpik_self.min() <= 0.0 or qpik_scene <= 0.0:
            continue
        d = _urdf_distances(path, q)
        assert len(d) == n_self + 3 * len(scene.arrays(model)[2])
        per_pair = d[:n_self].reshape(-1, 9).min(axis=1)
        np.testing.assert_allclose(per_pair, qpik_self, atol=1e-6)
        assert d[n_self:].min() == pytest.approx(qpik_scene, abs=1e-6)
        checked += 1
    assert checked >= 10


def test_placo_streams_a_probe(tmp_path):
    """200 ticks of the "below table" probe: (200, 7) finite commands that move towards the
    target, each step within placo's velocity limit (qpik's safe velocities · dt)."""
    pytest.importorskip("placo")
    robot = Robot.load("fr3", tool="hand")
    scene = probe_scene(robot, "below table")
    target = robot.fk(HOME).copy()
    target[:3, 3] = PROBES["below table"]
    loop = PlacoLoop(robot, scene, HOME, tmp_path)
    q = np.array([loop.step(target) for _ in range(200)])
    assert q.shape == (200, 7)
    assert np.all(np.isfinite(q))
    assert loop.failures == 0
    steps = np.abs(np.diff(np.vstack([HOME, q]), axis=0))
    assert np.all(steps <= robot.safe_joint_limits.velocity_max * DT * (1 + 1e-6))
    start = np.linalg.norm(robot.fk(HOME)[:3, 3] - target[:3, 3])
    assert np.linalg.norm(robot.fk(q[-1])[:3, 3] - target[:3, 3]) < start - 0.1
