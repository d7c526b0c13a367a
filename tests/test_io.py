"""File formats: exact round trips, and every malformed file named with its line and problem."""

from __future__ import annotations

import numpy as np
import pytest

from qpik.errors import TrajectoryFileError
from qpik.geometry import so3_exp
from qpik.io import (
    load_cartesian_path,
    load_joint_trajectory,
    save_cartesian_path,
    save_joint_trajectory,
)
from qpik.paths import HOME

HEADER = "t,q1,q2,q3,q4,q5,q6,q7"
CART_HEADER = "t,x,y,z,qx,qy,qz,qw"


def random_commands(n: int = 50, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return HOME + np.cumsum(rng.normal(scale=1e-4, size=(n, 7)), axis=0) + rng.normal(scale=1e-17, size=(n, 7))


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_joint_trajectory_round_trip_is_exact(tmp_path, suffix):
    cmds = random_commands()
    start = HOME + 1e-13
    path = save_joint_trajectory(tmp_path / f"traj{suffix}", start, cmds, dt=1e-3)
    traj = load_joint_trajectory(path)
    np.testing.assert_array_equal(traj.commands, cmds)
    np.testing.assert_array_equal(traj.q_start, start)
    np.testing.assert_array_equal(traj.q, np.vstack([start, cmds]))
    assert traj.dt == pytest.approx(1e-3, rel=1e-12)
    assert traj.t[0] == 0.0 and len(traj.t) == len(cmds) + 1


def test_csv_layout(tmp_path):
    path = save_joint_trajectory(tmp_path / "t.csv", HOME, random_commands(3), dt=2e-3)
    lines = path.read_text().splitlines()
    assert lines[0] == HEADER and len(lines) == 5
    assert lines[1].split(",")[0] == "0.0" and lines[2].split(",")[0] == "0.002"
    assert load_joint_trajectory(path).dt == pytest.approx(2e-3)


def test_cartesian_path_round_trip(tmp_path):
    t = np.arange(20) * 1e-3
    poses = np.tile(np.eye(4), (20, 1, 1))
    for k in range(20):
        poses[k, :3, :3] = so3_exp(np.array([0.1, -0.2, 0.3]) * k)
        poses[k, :3, 3] = [0.3 + 1e-3 * k, -0.1, 0.5]
    path = save_cartesian_path(tmp_path / "p.csv", t, poses)
    assert path.read_text().splitlines()[0] == CART_HEADER
    t2, p2 = load_cartesian_path(path)
    np.testing.assert_array_equal(t2, t)
    np.testing.assert_array_equal(p2[:, :3, 3], poses[:, :3, 3])
    np.testing.assert_allclose(p2, poses, atol=1e-14)
    # file → load → save → file: times and positions identical, quaternions to rounding
    again = save_cartesian_path(tmp_path / "q.csv", t2, p2)
    a = np.loadtxt(path, delimiter=",", skiprows=1)
    b = np.loadtxt(again, delimiter=",", skiprows=1)
    np.testing.assert_array_equal(a[:, :4], b[:, :4])
    np.testing.assert_allclose(a[:, 4:], b[:, 4:], atol=1e-15)


def _row(t, q=HOME):
    return ",".join(repr(float(x)) for x in [t, *q])


GOOD_ROWS = [_row(0.0), _row(0.001), _row(0.002)]


@pytest.mark.parametrize("text, line, problem", [
    ("", 1, "empty file"),
    ("t,q1,q2,q3,q4,q5,q6\n" + "\n".join(GOOD_ROWS), 1, "header"),
    ("t,q1,q2,q3,q4,q5,q6,q7,q8\n" + "\n".join(GOOD_ROWS), 1, "header"),
    ("time,q1,q2,q3,q4,q5,q6,q7\n" + "\n".join(GOOD_ROWS), 1, "header"),
    (HEADER + "\n", 2, "no data rows"),
    (HEADER + "\n" + GOOD_ROWS[0] + "\n" + GOOD_ROWS[1] + ",0.5\n", 3, "9 columns"),
    (HEADER + "\n" + GOOD_ROWS[0] + "\n" + ",".join(GOOD_ROWS[1].split(",")[:-1]) + "\n", 3, "7 columns"),
    (HEADER + "\n" + GOOD_ROWS[0] + "\n" + GOOD_ROWS[1].replace("-0.78", "abc", 1) + "\n", 3, "column q2.*not a number"),
    (HEADER + "\n" + GOOD_ROWS[0] + "\n" + _row(0.001, [0, 0, float("nan"), 0, 0, 0, 0]), 3, "column q3.*not finite"),
    (HEADER + "\n" + GOOD_ROWS[0] + "\n" + _row(0.001, [0, 0, 0, float("inf"), 0, 0, 0]), 3, "column q4.*not finite"),
    (HEADER + "\n" + GOOD_ROWS[0] + "\n" + GOOD_ROWS[1] + "\n" + _row(0.001), 4, r"time 0\.001 is not greater than the previous 0\.001$"),
    (HEADER + "\n" + GOOD_ROWS[0] + "\n" + GOOD_ROWS[1] + "\n" + _row(0.003), 4, r"time step 0\.002 s differs from the first step 0\.001 s"),
    (HEADER + "\n" + _row(0.5) + "\n" + _row(0.501), 2, r"t = 0, got t = 0\.5$"),  # numbers, not np.float64(…) reprs
])
def test_bad_joint_csv(tmp_path, text, line, problem):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(TrajectoryFileError, match=rf"bad\.csv, line {line}: .*{problem}"):
        load_joint_trajectory(path)


def test_blank_lines_keep_line_numbers(tmp_path):
    path = tmp_path / "gap.csv"
    path.write_text(HEADER + "\n" + GOOD_ROWS[0] + "\n\n" + GOOD_ROWS[1].replace("0.001", "x", 1) + "\n")
    with pytest.raises(TrajectoryFileError, match=r"gap\.csv, line 4: column t"):
        load_joint_trajectory(path)


def test_only_start_row_needs_dt(tmp_path):
    path = tmp_path / "one.csv"
    path.write_text(HEADER + "\n" + GOOD_ROWS[0] + "\n")
    with pytest.raises(TrajectoryFileError, match="only the start row"):
        load_joint_trajectory(path)
    assert load_joint_trajectory(path, dt=1e-3).commands.shape == (0, 7)


def test_missing_file_and_unknown_extension(tmp_path):
    with pytest.raises(TrajectoryFileError, match="nope.csv"):
        load_joint_trajectory(tmp_path / "nope.csv")
    (tmp_path / "x.txt").write_text(HEADER)
    with pytest.raises(TrajectoryFileError, match="extension"):
        load_joint_trajectory(tmp_path / "x.txt")


@pytest.mark.parametrize("arrays, problem", [
    ({"t": np.arange(3) * 1e-3}, "missing"),
    ({"t": np.arange(3) * 1e-3, "q": np.zeros((3, 7)), "extra": np.zeros(1)}, "unexpected"),
    ({"t": np.arange(3) * 1e-3, "q": np.zeros((3, 6))}, "shapes"),
    ({"t": np.arange(4) * 1e-3, "q": np.zeros((3, 7))}, "shapes"),
    ({"t": np.arange(3) * 1e-3, "q": np.array([[0.0] * 7, [0.0] * 7, [np.nan] + [0.0] * 6])}, r"row 2 .*q1 is not finite"),
    ({"t": np.array([0.0, 2e-3, 1e-3]), "q": np.zeros((3, 7))}, r"row 2 .*not greater"),
    ({"t": np.array(["a", "b", "c"]), "q": np.zeros((3, 7))}, "numeric"),
])
def test_bad_npz(tmp_path, arrays, problem):
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    with pytest.raises(TrajectoryFileError, match=rf"bad\.npz.*{problem}"):
        load_joint_trajectory(path)


def test_corrupt_npz(tmp_path):
    path = tmp_path / "junk.npz"
    path.write_bytes(b"not a zip file")
    with pytest.raises(TrajectoryFileError, match="junk.npz"):
        load_joint_trajectory(path)


def _cart(t, x=0.3, qx=0.0, qy=0.0, qz=0.0, qw=1.0):
    return ",".join(repr(float(v)) for v in (t, x, 0.0, 0.5, qx, qy, qz, qw))


@pytest.mark.parametrize("text, line, problem", [
    ("t,x,y,z,qw,qx,qy,qz\n" + _cart(0), 1, "header"),
    (CART_HEADER + "\n" + _cart(0) + "\n" + _cart(0.001, qw=0.0), 3, "zero-norm quaternion"),
    (CART_HEADER + "\n" + _cart(0) + "\n" + _cart(0.001, qw=2.0), 3, "quaternion norm 2"),
    (CART_HEADER + "\n" + _cart(0) + "\n" + _cart(0.0), 3, "not greater"),
    (CART_HEADER + "\n" + _cart(0) + "\n" + _cart(0.001) + ",1", 3, "9 columns"),
    (CART_HEADER + "\n" + _cart(0) + "\n" + _cart(0.001).replace("0.3", "nan"), 3, "column x.*not finite"),
])
def test_bad_cartesian_csv(tmp_path, text, line, problem):
    path = tmp_path / "path.csv"
    path.write_text(text)
    with pytest.raises(TrajectoryFileError, match=rf"path\.csv, line {line}: .*{problem}"):
        load_cartesian_path(path)


def test_cartesian_quaternion_is_normalised(tmp_path):
    path = tmp_path / "p.csv"
    c = np.cos(0.2)
    path.write_text(CART_HEADER + "\n" + _cart(0, qz=np.sin(0.2) * 1.001, qw=c * 1.001) + "\n")
    _, poses = load_cartesian_path(path)
    R = poses[0, :3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(R, so3_exp(np.array([0, 0, 0.4])), atol=1e-12)


def test_save_rejects_bad_data(tmp_path):
    with pytest.raises(TrajectoryFileError, match="shape"):
        save_joint_trajectory(tmp_path / "a.csv", HOME[:6], random_commands(2))
    with pytest.raises(TrajectoryFileError, match="row 2.*joint 1"):
        cmds = random_commands(3)
        cmds[1, 0] = np.nan
        save_joint_trajectory(tmp_path / "a.csv", HOME, cmds)
    bad = np.tile(np.eye(4), (2, 1, 1))
    bad[1, :3, :3] *= 2.0
    with pytest.raises(TrajectoryFileError, match="sample 1.*orthonormal"):
        save_cartesian_path(tmp_path / "p.csv", [0.0, 1e-3], bad)
