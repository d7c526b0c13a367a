"""Running a batch on Dask distributed: connect, warm the workers, submit, collect, summarise.

Where it runs (``scheduler``):

* ``None`` (default): a :class:`distributed.LocalCluster` on this machine, one process per
  worker (``workers``, default: the number of cores) and one thread each — the validator and
  the optimiser hold the GIL, so processes, not threads, give the parallelism.
* ``"tcp://host:8786"``: the scheduler of a running cluster (``dask scheduler`` and
  ``dask worker tcp://host:8786`` on each node); ``workers`` then waits until that many
  workers are connected. Workers read the input files and write the optimised trajectories
  themselves: paths must mean the same on every node (a shared file system).
* a :class:`distributed.Client` already connected: used as it is and left open.

One task per item. Dask reschedules the tasks of a worker that dies (up to its
``distributed.scheduler.allowed-failures``, default 3, per task); a task that exhausts them
becomes an error row (not stored, so a re-run does it again). Results are collected as they
complete and keyed by the item, so none is lost or counted twice.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import logging
import math
import os
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

from qpik.batch.items import Item, resolve
from qpik.batch.robots import RobotSpec, WarmupPlugin
from qpik.batch.store import ResultStore
from qpik.batch.tasks import base_row, check_task, optimize_task

if TYPE_CHECKING:
    import pandas as pd
    from distributed import Client

    from qpik.robot import Robot

#: seconds to wait for the requested number of workers of an external cluster
WAIT_FOR_WORKERS_TIMEOUT = 120.0
#: keyword arguments of optimize_path that the batch sets itself (per item or fixed)
_RESERVED = {"robot", "poses", "q_start", "times", "verbose"}


@contextmanager
def connect(scheduler: "str | Client | None" = None, workers: int | None = None) -> Iterator["Client"]:
    """A Dask client: ``scheduler`` as in the module docstring."""
    from distributed import Client, LocalCluster

    if workers is not None and workers < 1:
        raise ValueError(f"workers must be ≥ 1, got {workers}")
    if isinstance(scheduler, Client):
        if workers:
            scheduler.wait_for_workers(workers, timeout=WAIT_FOR_WORKERS_TIMEOUT)
        yield scheduler
        return
    if scheduler is not None:
        with Client(scheduler) as client:
            if workers:
                client.wait_for_workers(workers, timeout=WAIT_FOR_WORKERS_TIMEOUT)
            yield client
        return
    n = workers or os.cpu_count() or 1
    with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        yield client


def check_many(robot: "Robot | str", trajectories: Any, *, out: str | os.PathLike | None = None,
               workers: int | None = None, scheduler: "str | Client | None" = None, resume: bool = True,
               progress: bool = True, tool: str = "flange") -> "pd.DataFrame":
    """Validate many 1 kHz joint trajectories with :func:`qpik.check.check_trajectory`.

    ``trajectories``: a folder (``*.csv`` / ``*.npz`` below it), a glob, a file, or an
    iterable of paths, :class:`qpik.io.JointTrajectory` objects or ``(q_start, commands[, dt])``
    tuples. ``robot``: a :class:`qpik.Robot` or a name / config path (with ``tool``).
    With ``out``, every row is stored there as it arrives, plus ``summary.csv`` /
    ``summary.parquet`` at the end; ``resume`` skips items already stored. Returns one row per
    item, in input order (columns: :mod:`qpik.batch.tasks`; ``resumed`` marks stored rows)."""
    spec = RobotSpec.of(robot, tool)
    items = resolve(trajectories, "check")
    return _run("check", spec, items, check_task, {}, out, workers, scheduler, resume, progress, ("check",))


def optimize_many(robot: "Robot | str", paths: Any, *, out: str | os.PathLike | None = None,
                  workers: int | None = None, scheduler: "str | Client | None" = None, resume: bool = True,
                  progress: bool = True, tool: str = "flange", **options: Any) -> "pd.DataFrame":
    """Optimise many Cartesian paths with :func:`qpik.optimize_path` (its keyword arguments,
    e.g. ``mode="time_optimal"``, ``tolerance``, ``solver``, go in ``options``).

    ``paths``: a folder (``*.csv``), a glob, a file, or an iterable of paths or ``(times,
    poses[, q_start])`` tuples; without q_start the path starts at the IK of its first pose
    from the home configuration. With ``out``, each validator-accepted trajectory is written
    to ``out/trajectories/<key>.npz`` and the rows as in :func:`check_many`."""
    accepted = set(inspect.signature(_optimize_path()).parameters) - _RESERVED
    unknown = set(options) - accepted
    if unknown:
        raise TypeError(f"unknown optimize_path option(s) {sorted(unknown)}; accepted: {sorted(accepted)}")
    spec = RobotSpec.of(robot, tool)
    items = resolve(paths, "optimize")
    out_dir = None if out is None else os.path.abspath(out)
    return _run("optimize", spec, items, optimize_task, {"out_dir": out_dir, "options": options}, out, workers,
                scheduler, resume, progress, ("check", "optimize"))


def _optimize_path() -> Callable[..., Any]:
    from qpik.offline import optimize_path

    return optimize_path


def settings_fingerprint(kind: str, spec: RobotSpec, options: dict[str, Any]) -> str:
    text = json.dumps([kind, spec.key, options], sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _run(kind: str, spec: RobotSpec, items: list[Item], task: Callable[..., dict[str, Any]], task_kwargs: dict[str, Any],
         out: str | os.PathLike | None, workers: int | None, scheduler: "str | Client | None", resume: bool,
         progress: bool, warm_kinds: tuple[str, ...]) -> "pd.DataFrame":
    import pandas as pd

    settings = settings_fingerprint(kind, spec, task_kwargs.get("options", {}))
    store = None if out is None else ResultStore(out)
    rows: dict[str, dict[str, Any]] = {}
    fingerprints = {it.key: f"{settings}:{it.fingerprint()}" for it in items}
    if store is not None and resume:
        for it in items:
            row = store.load(it, fingerprints[it.key])
            if row is not None:
                rows[it.key] = {**row, "resumed": True}
    todo = [it for it in items if it.key not in rows]
    if todo:
        with connect(scheduler, workers) as client:
            client.register_plugin(WarmupPlugin(spec, warm_kinds))
            for key, row in _submit(client, kind, spec, todo, task, task_kwargs, progress):
                if store is not None and not row.pop("_lost", False):
                    store.save(row, fingerprints[key])
                rows[key] = {**row, "resumed": False}
    table = pd.DataFrame([rows[it.key] for it in items])
    if store is not None:
        store.write_summary(table)
    return table


def _submit(client: "Client", kind: str, spec: RobotSpec, items: list[Item], task: Callable[..., dict[str, Any]],
            task_kwargs: dict[str, Any], progress: bool) -> Iterator[tuple[str, dict[str, Any]]]:
    """(key, row) per item as results complete; a task Dask gave up on becomes an error row
    marked ``_lost`` (not to be stored)."""
    from distributed import as_completed
    from tqdm.auto import tqdm

    batch = uuid.uuid4().hex[:8]
    keys = [f"qpik-{kind}-{batch}-{k}" for k in range(len(items))]
    futures = client.map(task, [spec] * len(items), items, key=keys, **task_kwargs)
    by_key = {f.key: it for f, it in zip(futures, items)}
    bar = tqdm(total=len(items), desc=f"qpik batch {kind}", unit="file", disable=not progress, dynamic_ncols=True)
    try:
        for future in as_completed(futures):
            item = by_key[future.key]
            try:
                row = future.result()
            except Exception as exc:  # KilledWorker after Dask's retries, a cancelled task, …
                row = base_row(item, kind)
                row.update(worker="", task_time=math.nan, error=f"{type(exc).__name__}: {exc}", _lost=True)
            future.release()
            bar.update(1)
            yield item.key, row
    finally:
        bar.close()
