"""qpik.Scene: obstacle distances against closed forms and brute force, loading, defaults."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from qpik.collision import capsules_world
from qpik.paths import HOME
from qpik.robot import Robot
from qpik.scene import BOX, Scene, SceneError, capsule_obstacle

SCENES = Path(__file__).resolve().parent.parent / "configs" / "scenes"


def _one(scene: Scene, w0, w1, r):
    o = scene.obstacles[0]
    witness, normal = np.empty(3), np.empty(3)
    d = capsule_obstacle(np.asarray(w0, float), np.asarray(w1, float), r, o.kind, o.params, witness, normal)
    return d, witness, normal


def _rotation(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def _box_sdf_numpy(p, c, h, R):
    """Independent sdf of a box (vectorised over points p, (M, 3))."""
    x = (p - c) @ R
    e = np.abs(x) - h
    return np.linalg.norm(np.maximum(e, 0.0), axis=1) + np.minimum(e.max(axis=1), 0.0)


def test_plane_distance_is_the_lowest_end_minus_the_radius():
    s = Scene.empty().add_plane((0, 0, 2.0), 0.2)  # normalised: z = 0.1
    d, w, n = _one(s, (0, 0, 0.5), (1, 0, 0.3), 0.05)
    assert d == pytest.approx(0.3 - 0.1 - 0.05) and np.allclose(w, (1, 0, 0.3)) and np.allclose(n, (0, 0, 1))
    d, w, _ = _one(s, (0, 0, 0.0), (1, 0, 0.0), 0.05)  # level: witness in the middle; below: negative
    assert d == pytest.approx(-0.15) and np.allclose(w, (0.5, 0, 0))


def test_sphere_and_capsule_distances_are_exact():
    s = Scene.empty().add_sphere((0, 1, 0), 0.25)
    d, w, n = _one(s, (-1, 0, 0), (1, 0, 0), 0.1)
    assert d == pytest.approx(1 - 0.25 - 0.1) and np.allclose(w, 0) and np.allclose(n, (0, -1, 0))
    s = Scene.empty().add_capsule((0, -1, 0.5), (0, 1, 0.5), 0.1)
    d, w, n = _one(s, (-1, 0, 0), (1, 0, 0), 0.1)
    assert d == pytest.approx(0.3) and np.allclose(n, (0, 0, -1))


def test_box_distance_matches_a_dense_sampling_of_the_segment():
    rng = np.random.default_rng(7)
    t = np.linspace(0, 1, 20001)
    for _ in range(200):
        c, h, R = rng.normal(size=3) * 0.3, rng.uniform(0.02, 0.3, size=3), _rotation(rng)
        w0, w1 = rng.normal(size=(2, 3)) * 0.4
        r = rng.uniform(0.0, 0.1)
        s = Scene.empty().add_box(c, h, R)
        d, w, n = _one(s, w0, w1, r)
        brute = _box_sdf_numpy(w0 + t[:, None] * (w1 - w0), c, h, R).min() - r
        assert d <= brute + 1e-12 and d >= brute - 1e-4 * np.linalg.norm(w1 - w0), (d, brute)
        assert np.linalg.norm(n) == pytest.approx(1.0)
        # the normal is the sdf's gradient at the witness: a small step along it adds its length
        step = 1e-6
        assert _box_sdf_numpy((w + step * n)[None], c, h, R)[0] - _box_sdf_numpy(w[None], c, h, R)[0] == \
            pytest.approx(step, rel=1e-3)


def test_box_inside_is_negative():
    s = Scene.empty().add_box((0, 0, 0), (0.1, 0.2, 0.3))
    d, _, n = _one(s, (0.05, -0.05, 0), (0.05, 0.05, 0), 0.01)
    assert d == pytest.approx(-0.05 - 0.01) and np.allclose(n, (1, 0, 0))


def test_default_scene_is_the_mounting_plane_with_the_base_exempt():
    robot = Robot.load("fr3", tool="hand")
    scene = Scene.default()
    assert len(scene) == 1 and scene.obstacles[0].exempt == ("link0", "link1")
    names = scene.pair_names(robot)
    assert {link for link, _ in names} == set(robot.collision.names) - {"link0", "link1"}
    d, pair = scene.smallest_distance(robot, HOME)
    w0, w1, r = capsules_world(robot, HOME)
    checked = [k for k, n in enumerate(robot.collision.names) if n not in ("link0", "link1")]
    assert d == pytest.approx(min(min(w0[k, 2], w1[k, 2]) - r[k] for k in checked))
    assert d > 0.1  # home is well above the table
    q = np.tile(HOME, (5, 1))
    q[:, 1] = np.linspace(-0.8, 1.7, 5)  # bending forward takes the hand below z = 0
    ds, _ = scene.smallest_distance(robot, q)
    assert ds.shape == (5,) and ds[-1] < 0 < ds[0]
    assert Scene.empty().smallest_distance(robot, HOME)[0] == math.inf


def test_load_the_table_scene_and_reject_bad_files(tmp_path):
    scene = Scene.load(SCENES / "table.toml")
    assert [o.name for o in scene.obstacles] == ["table", "box"] and scene.obstacles[1].kind == BOX
    assert "box" in scene.summary()
    bad = tmp_path / "bad.toml"
    bad.write_text("[[box]]\ncenter = [0, 0, 0]\nhalf_extents = [0.1, -0.1, 0.1]\n")
    with pytest.raises(SceneError, match="box 0"):
        Scene.load(bad)
    bad.write_text("[[cone]]\n")
    with pytest.raises(SceneError, match="unknown obstacle"):
        Scene.load(bad)
    with pytest.raises(SceneError):
        Scene.empty().add_plane((0, 0, 0), 1.0)
    with pytest.raises(SceneError):
        Scene.empty().add_box((0, 0, 0), (1, 1, 1), rotation=np.diag([1.0, 1.0, -1.0]))


def test_smallest_distance_with_pruning_equals_the_minimum_over_all_pairs():
    robot = Robot.load("panda", tool="hand")
    scene = Scene.load(SCENES / "table.toml").add_sphere((0.3, -0.3, 0.5), 0.1).add_capsule((0.5, 0, 0.0), (0.5, 0, 1), 0.05)
    rng = np.random.default_rng(8)
    Q = rng.uniform(robot.joint_limits.position_min, robot.joint_limits.position_max, size=(500, 7))
    all_pairs = scene.distances(robot, Q)
    d, pairs = scene.smallest_distance(robot, Q)
    np.testing.assert_array_equal(d, all_pairs.min(axis=1))
    names = scene.pair_names(robot)
    assert pairs == [names[k] for k in all_pairs.argmin(axis=1)]


def test_mujoco_model_carries_the_capsules_and_the_scene_as_visual_geoms():
    import mujoco

    from qpik.collision import capsules_world
    from qpik.sim import build_model

    robot = Robot.load("fr3", tool="hand")
    scene = Scene.load(SCENES / "table.toml")
    model = build_model(robot, scene=scene)
    data = mujoco.MjData(model)
    q = HOME + np.array([0.3, -0.2, 0.1, 0.2, -0.3, 0.2, 0.4])
    data.qpos[:] = q
    mujoco.mj_forward(model, data)
    w0, w1, r = capsules_world(robot, q)
    names = robot.collision.names
    for k in range(len(names)):
        g = model.geom(f"sc_{names[k]}_{names[:k].count(names[k])}")
        assert g.contype[0] == 0 and g.conaffinity[0] == 0 and g.size[0] == pytest.approx(r[k])
        axis = data.geom_xmat[g.id].reshape(3, 3)[:, 2]
        centre = data.geom_xpos[g.id]
        half = g.size[1]
        ends = sorted([centre - half * axis, centre + half * axis], key=lambda p: np.linalg.norm(p - w0[k]))
        np.testing.assert_allclose(ends[0], w0[k], atol=1e-9)
        np.testing.assert_allclose(ends[1], w1[k], atol=1e-9)
    box = model.geom("scene_box")
    np.testing.assert_allclose(data.geom_xpos[box.id], scene.obstacles[1].params[:3])
    assert model.geom("scene_table").conaffinity[0] == 0


def test_an_obstacle_exempting_a_link_the_robot_does_not_have_is_refused():
    """A typo in ``exempt`` exempted nothing: with ``lnk0`` for ``link0`` the base sat on the
    table at 0 mm and every command was refused. Links of any tool of the robot are known."""
    from qpik.paths import home_configuration
    from qpik.robot import Robot
    from qpik.stream import StreamingIK

    robot = Robot.load("fr3")
    q0 = home_configuration(robot)
    typo = Scene.empty().add_plane((0.0, 0.0, 1.0), 0.0, name="table", exempt=("lnk0", "link1"))
    with pytest.raises(SceneError, match=r"'table' exempts unknown link\(s\) \['lnk0'\]"):
        StreamingIK(robot, q0, scene=typo)
    with pytest.raises(SceneError, match="lnk0"):
        typo.smallest_distance(robot, q0)
    shared = Scene.empty().add_plane((0.0, 0.0, 1.0), 0.0, name="table", exempt=("link0", "link1", "hand"))
    assert shared.smallest_distance(robot, q0)[0] > 0.1  # the hand's link, exempted for a flange robot: fine


@pytest.mark.parametrize("text, match", [
    # a misspelt key was ignored: the sphere loaded without the exemption it was written with
    ('[[sphere]]\ncenter = [0.5, 0, 0.3]\nradius = 0.1\nexmept = ["link0"]\n', r"unknown key\(s\) \['exmept'\]"),
    # a string exempted its characters ('l', 'i', 'n', 'k', '0')
    ('[[sphere]]\ncenter = [0.5, 0, 0.3]\nradius = 0.1\nexempt = "link0"\n', "exempt must be a list of link names"),
    # [sphere] instead of [[sphere]]: TypeError "string indices must be integers"
    ("[sphere]\ncenter = [0.5, 0, 0.3]\nradius = 0.1\n", r"must be an array of tables, \[\[sphere\]\]"),
])
def test_a_scene_file_with_a_typo_is_refused_naming_it(tmp_path, text, match):
    path = tmp_path / "scene.toml"
    path.write_text(text)
    with pytest.raises(SceneError, match=match):
        Scene.load(path)
