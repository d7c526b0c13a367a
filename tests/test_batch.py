"""qpik.batch on a LocalCluster of 2 worker processes, on a small generated dataset.

One cluster for the module (its start costs seconds); the killed-worker test runs last
because it kills one of its workers (the nanny restarts it).
"""

from __future__ import annotations

import csv
import importlib.util
import math
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")
pd = pytest.importorskip("pandas")

from qpik.batch import RobotSpec, check_many, optimize_many  # noqa: E402
from qpik.batch.robots import builds  # noqa: E402
from qpik.check import RECOMMENDED, check_trajectory  # noqa: E402
from qpik.errors import TrajectoryFileError  # noqa: E402
from qpik.io import load_cartesian_path, load_joint_trajectory, save_cartesian_path  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
#: one pytest-xdist worker runs the whole module (``make test`` uses ``--dist loadgroup``): one cluster, tests in order
pytestmark = pytest.mark.xdist_group("qpik_batch_cluster")


def _make_dataset_module():
    spec = importlib.util.spec_from_file_location("make_dataset", ROOT / "examples" / "make_dataset.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    """16 joint trajectories and malformed files of every joint kind (seeded), no Cartesian paths."""
    out = tmp_path_factory.mktemp("dataset")
    make_dataset = _make_dataset_module()
    make_dataset.generate(out, count=12, seed=3, cartesian_share=0.0, malformed_share=0.0)
    robot = make_dataset.Robot.load("fr3")
    for kind in range(7):  # the joint-file kinds of malformed_file
        make_dataset.malformed_file(out / "joint" / f"broken_{kind}", kind, np.random.default_rng(kind), robot)
    return out


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as c:
        yield c


@pytest.fixture(scope="module")
def small(dataset, tmp_path_factory) -> Path:
    """4 good and 2 malformed files of the dataset, for the tests that run a batch several times."""
    out = tmp_path_factory.mktemp("small")
    files = sorted((dataset / "joint").iterdir())
    good = [p for p in files if not p.name.startswith("broken")][:4]
    for p in good + [dataset / "joint" / "broken_0.csv", dataset / "joint" / "broken_5.npz"]:
        (out / p.name).write_bytes(p.read_bytes())
    return out


def _manifest(dataset: Path) -> dict[str, str]:
    with open(dataset / "manifest.csv") as f:
        return {row["file"]: row["intended"] for row in csv.DictReader(f)}


def _expected_check(fr3, path: str) -> dict:
    """What the one-at-a-time functions say about one file."""
    try:
        traj = load_joint_trajectory(path)
    except TrajectoryFileError as exc:
        return {"error": f"TrajectoryFileError: {exc}"}
    report = check_trajectory(fr3, traj.commands, traj.q_start, dt=traj.dt)
    return {"error": "", "ok": report.ok, "failing": ";".join(c.name for c in report.failed()),
            "ratios": {c.name: c.worst_ratio for c in report.conditions},
            "worst": max(c.worst_ratio for c in report.conditions if c.kind != RECOMMENDED)}


def _assert_rows_match(fr3, table: pd.DataFrame, source=lambda f: f) -> None:
    """Every row equals the one-at-a-time result for ``source(row's file)``."""
    expected: dict[str, dict] = {}
    for _, row in table.iterrows():
        src = source(row["file"])
        want = expected.get(src) or expected.setdefault(src, _expected_check(fr3, src))
        assert row["error"] == want["error"], row["file"]
        if want["error"]:
            assert row["ok"] is None or (isinstance(row["ok"], float) and math.isnan(row["ok"]))
            continue
        assert row["ok"] == want["ok"] and row["failing"] == want["failing"], row["file"]
        for name, ratio in want["ratios"].items():
            assert row[f"ratio_{name}"] == ratio, (row["file"], name)
        assert row["worst_ratio"] == want["worst"]


def test_check_many_equals_check_trajectory(fr3, dataset, client, tmp_path):
    out = tmp_path / "out"
    table = check_many(fr3, dataset / "joint", out=out, scheduler=client, progress=False)
    files = sorted(str(p) for p in (dataset / "joint").iterdir())
    assert sorted(table["file"]) == files  # every file exactly once
    assert table["key"].is_unique
    _assert_rows_match(fr3, table)
    assert table["ok"].eq(True).any() and table["ok"].eq(False).any()  # both verdicts occur in the sample
    # the summary files hold the same rows
    for summary in (pd.read_csv(out / "summary.csv"), pd.read_parquet(out / "summary.parquet")):
        assert list(summary["file"]) == list(table["file"])
        assert np.array_equal(summary["worst_ratio"].to_numpy(float), table["worst_ratio"].to_numpy(float),
                              equal_nan=True)


def test_malformed_files_are_error_rows(fr3, dataset, client):
    table = check_many(fr3, str(dataset / "joint" / "*"), scheduler=client, progress=False)
    bad = table[table["error"] != ""]
    assert sorted(Path(f).name for f in bad["file"]) == sorted(f"broken_{k}.{'npz' if k in (5, 6) else 'csv'}"
                                                               for k in range(7))
    assert all(e.startswith("TrajectoryFileError: ") for e in bad["error"])
    intended = _manifest(dataset)
    good = table[table["error"] == ""]
    assert len(good) == len(intended)  # the generated good files all load


def test_robot_built_once_per_worker(fr3, small, client):
    check_many(fr3, small, scheduler=client, progress=False)
    key = RobotSpec.of(fr3).key
    per_worker = client.run(builds)
    assert len(per_worker) == 2
    assert all(counts.get(key) == 1 for counts in per_worker.values()), per_worker


def test_in_memory_items_and_resume(fr3, small, client, tmp_path):
    files = sorted(small.glob("*.csv"))
    good = [p for p in files if not p.name.startswith("broken")][:3]
    trajs = [load_joint_trajectory(p) for p in good]
    items = [(t.q_start, t.commands, t.dt) for t in trajs]
    out = tmp_path / "out"
    first = check_many(fr3, items, out=out, scheduler=client, progress=False)
    assert list(first["key"]) == ["item-000000", "item-000001", "item-000002"]
    assert not first["resumed"].any()
    for (_, row), t in zip(first.iterrows(), trajs):
        assert row["ok"] == check_trajectory(fr3, t.commands, t.q_start).ok
    again = check_many(fr3, items, out=out, scheduler=client, progress=False)
    assert again["resumed"].all()
    assert again["worst_ratio"].tolist() == first["worst_ratio"].tolist()
    changed = items[:1] + [(items[1][0], items[1][1][: len(items[1][1]) // 2], items[1][2])] + items[2:]
    third = check_many(fr3, changed, out=out, scheduler=client, progress=False)
    assert third["resumed"].tolist() == [True, False, True]  # only the changed input is redone


def test_resume_files_and_settings(fr3, panda, small, client, tmp_path):
    out = tmp_path / "out"
    first = check_many(fr3, small, out=out, scheduler=client, progress=False)
    assert not first["resumed"].any()
    victim = next(p for p in sorted(small.iterdir()) if not p.name.startswith("broken"))
    (out / "rows" / f"{victim.name}.json").unlink()  # as if the batch had been killed before this one
    second = check_many(fr3, small, out=out, scheduler=client, progress=False)
    assert second.loc[~second["resumed"], "file"].tolist() == [str(victim)]
    pd.testing.assert_frame_equal(first.drop(columns=["resumed", "task_time", "worker"]),
                                  second.drop(columns=["resumed", "task_time", "worker"]), check_dtype=False)
    other_robot = check_many(panda, small, out=out, scheduler=client, progress=False)
    assert not other_robot["resumed"].any()  # another robot's results are not reused


def test_optimize_many_equals_optimize_path(fr3, dataset, client, tmp_path):
    from qpik import optimize_path
    from qpik.batch.tasks import start_configuration

    make_dataset = _make_dataset_module()
    paths_dir = tmp_path / "paths"
    paths_dir.mkdir()
    times, poses = make_dataset.cartesian_file(fr3, "wander", np.random.default_rng([11, 1]))
    save_cartesian_path(paths_dir / "wander.csv", times, poses)
    lines = (paths_dir / "wander.csv").read_text().splitlines()
    lines[3] = ",".join(lines[3].split(",")[:4] + ["0.0"] * 4)  # a zero quaternion
    (paths_dir / "zero_quaternion.csv").write_text("\n".join(lines) + "\n")
    far = poses.copy()
    far[:, 0, 3] += 1.5  # out of reach from the first pose on
    save_cartesian_path(paths_dir / "unreachable.csv", times, far)

    out = tmp_path / "out"
    table = optimize_many(fr3, paths_dir, out=out, scheduler=client, progress=False).set_index("key")
    assert sorted(table.index) == ["unreachable.csv", "wander.csv", "zero_quaternion.csv"]
    assert table.loc["zero_quaternion.csv", "error"].startswith("TrajectoryFileError: ")
    assert "not reachable" in table.loc["unreachable.csv", "error"]
    for key in ("wander.csv",):
        row = table.loc[key]
        assert row["error"] == ""
        t, p = load_cartesian_path(paths_dir / key)
        q0 = start_configuration(fr3, p[0])
        direct = optimize_path(fr3, p, q0, times=t, verbose=False)
        assert row["ok"] == direct.ok
        assert row["duration"] == pytest.approx(direct.duration)
        assert row["max_position_deviation"] == pytest.approx(float(np.max(direct.position_deviation)), abs=1e-6)
        if direct.report.ok:  # accepted results are written, in the joint trajectory format
            saved = load_joint_trajectory(row["output"])
            assert np.allclose(saved.q_start, q0)
            assert check_trajectory(fr3, saved.commands, saved.q_start, dt=saved.dt).ok
            assert np.allclose(saved.commands, direct.q, atol=1e-6)
        else:
            assert row["output"] == ""
    assert table["ok"].eq(True).any()


def test_cli_batch_check(small, client, tmp_path, capsys):
    from qpik.cli import main

    out = tmp_path / "results"
    code = main(["batch", "check", str(small), "--robot", "fr3", "--scheduler",
                 client.scheduler.address, "--out", str(out), "--quiet"])
    text = capsys.readouterr().out
    assert code == 1  # the sample has rejected and malformed files
    assert "failing condition" in text and "bad files" in text
    assert (out / "summary.csv").exists() and (out / "summary.parquet").exists()
    assert (out / "summary.png").stat().st_size > 10_000
    summary = pd.read_csv(out / "summary.csv")
    assert len(summary) == len(list(small.iterdir()))


def test_cli_batch_optimize(fr3, client, tmp_path, capsys):
    from qpik.cli import main

    make_dataset = _make_dataset_module()
    paths_dir = tmp_path / "paths"
    paths_dir.mkdir()
    times, poses = make_dataset.cartesian_file(fr3, "wander", np.random.default_rng([11, 1]))
    save_cartesian_path(paths_dir / "wander.csv", times, poses)
    (paths_dir / "empty.csv").write_text("")
    out = tmp_path / "results"
    code = main(["batch", "optimize", str(paths_dir), "--scheduler", client.scheduler.address, "--out", str(out),
                 "--quiet"])
    text = capsys.readouterr().out
    assert code == 1  # the empty file
    assert "1 bad files" in text and "solve time (s)" in text
    summary = pd.read_csv(out / "summary.csv").set_index("key")
    assert summary.loc["empty.csv", "error"].startswith("TrajectoryFileError: ")
    assert bool(summary.loc["wander.csv", "ok"])  # the same path as in test_optimize_many_equals_optimize_path
    saved = load_joint_trajectory(summary.loc["wander.csv", "output"])
    assert check_trajectory(fr3, saved.commands, saved.q_start, dt=saved.dt).ok


def test_killed_worker_loses_and_duplicates_nothing(fr3, dataset, client, tmp_path):
    files = [p for p in sorted((dataset / "joint").iterdir()) if not p.name.startswith("broken")]
    copies = tmp_path / "copies"
    copies.mkdir()
    paths = []
    for k in range(2):  # 2 copies of every good file: enough tasks to still be running at the kill
        for p in files:
            target = copies / f"{k}_{Path(p).name}"
            target.write_bytes(Path(p).read_bytes())
            paths.append(target)
    out = tmp_path / "out"
    pids = client.run(os.getpid)
    result: dict = {}

    def batch() -> None:
        result["table"] = check_many(fr3, copies, out=out, scheduler=client, progress=False)

    thread = threading.Thread(target=batch)
    thread.start()
    deadline = time.monotonic() + 120
    while len(list((out / "rows").glob("*.json"))) < 3 and time.monotonic() < deadline and thread.is_alive():
        time.sleep(0.02)
    done_at_kill = len(list((out / "rows").glob("*.json")))
    victim = sorted(pids.values())[0]
    os.kill(victim, signal.SIGKILL)
    thread.join(timeout=300)
    assert not thread.is_alive()
    assert done_at_kill < len(paths), "the batch finished before the kill: the test proves nothing"
    table = result["table"]
    assert len(table) == len(paths) and table["key"].is_unique
    assert sorted(table["file"]) == sorted(str(p) for p in paths)
    assert (table["error"] == "").all()  # retried on the surviving / restarted worker, not lost
    assert len(list((out / "rows").glob("*.json"))) == len(paths)
    _assert_rows_match(fr3, table, source=lambda f: str(dataset / "joint" / Path(f).name.split("_", 1)[1]))
    client.wait_for_workers(2, timeout=60)
    assert victim not in client.run(os.getpid).values()  # the worker really died (and its nanny restarted it)


def test_mixed_inputs_keep_their_order(tmp_path):
    """Files and in-memory items mixed in one iterable come back in input order (as the
    summary's rows are documented); before, every file was moved to the front."""
    from qpik.batch.items import resolve

    for name in ("a.csv", "b.csv"):
        (tmp_path / name).write_text("t,q1,q2,q3,q4,q5,q6,q7\n")
    memory = (np.zeros(7), np.zeros((3, 7)))
    items = resolve([memory, str(tmp_path / "b.csv"), memory, str(tmp_path / "a.csv")], "check")
    assert [it.key for it in items] == ["item-000000", "b.csv", "item-000002", "a.csv"]
    assert items[1].path == str(tmp_path / "b.csv") and items[0].data is memory
