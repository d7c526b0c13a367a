"""Throughput of qpik.batch (Dask LocalCluster) against worker count, and a multiprocessing.Pool baseline.

A dataset from ``examples/make_dataset.py`` (``--count`` files, seeded; or ``--dataset DIR``
made before) is checked (every joint trajectory) and optimised (the first
``--optimize-count`` Cartesian paths, fixed mode) with 1, 2, … worker processes
(``--workers``). For each count a fresh cluster is started and warmed (one small batch
first: robot built, compiled kernels loaded, for optimize one NLP built), then the batch is
timed from submission to the last row (``--repeats`` times; the median is printed with the
range). Printed per row: files, wall time, files per second, speed-up over one worker of
the same method, the workers' summed task time over the wall time (parallel efficiency ×
workers), the task time per file (median, p90), and the resident memory per worker process
after the batch (median, max; psutil). The baseline runs the same task function in a
``multiprocessing.Pool`` (spawned processes warmed by the same initializer, ``imap_unordered``
with chunksize 1, one BLAS / OpenMP thread per process as Dask's workers have). JSON goes to ``bench-output/batch_throughput.json``.

    python benchmarks/batch_throughput.py [--count 1000] [--dataset DIR] [--workers 1 2]
                                          [--optimize-count 40] [--repeats 1] [--skip-optimize]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import machine_line, output_dir, print_machine, print_tables, write_markdown  # noqa: E402


#: Dask's nanny starts every worker with these (distributed.nanny.pre-spawn-environ): one BLAS /
#: OpenMP thread per worker process; the Pool baseline gets the same, so both compare like for like
SINGLE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _rss() -> int:
    import psutil

    return psutil.Process().memory_info().rss


def _pool_init(spec, kinds) -> None:
    from qpik.batch.robots import warm

    warm(spec, kinds)


def _pool_task(args):
    from qpik.batch.tasks import check_task, optimize_task

    kind, spec, item = args
    return check_task(spec, item) if kind == "check" else optimize_task(spec, item, None, {})


def _pool_rss(_: int) -> tuple[int, int]:
    time.sleep(0.2)  # keep this worker busy so that every worker answers once
    return os.getpid(), _rss()


def run_dask(kind: str, spec, items, warm_items, workers: int, repeats: int) -> dict:
    from qpik.batch import check_many, connect, optimize_many

    many = check_many if kind == "check" else optimize_many
    walls, tables = [], []
    with connect(workers=workers) as client:
        many(spec, warm_items, scheduler=client, progress=False)  # warm: plugin, kernels, first NLP
        for _ in range(repeats):
            t0 = time.perf_counter()
            tables.append(many(spec, items, scheduler=client, progress=False))
            walls.append(time.perf_counter() - t0)
        rss = list(client.run(_rss).values())
    return _summary(walls, tables[-1], rss)


def run_pool(kind: str, spec, items, warm_items, workers: int, repeats: int) -> dict:
    from qpik.batch.items import resolve

    kinds = ("check",) if kind == "check" else ("check", "optimize")
    todo = [(kind, spec, it) for it in resolve(items, kind)]
    walls, rows = [], []
    ctx = multiprocessing.get_context("spawn")
    saved = {k: os.environ.get(k) for k in SINGLE_THREAD}
    os.environ.update(SINGLE_THREAD)  # inherited by the spawned processes, as Dask's nanny does for its workers
    try:
        pool = ctx.Pool(workers, initializer=_pool_init, initargs=(spec, kinds))
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    with pool:
        list(pool.imap_unordered(_pool_task, [(kind, spec, it) for it in resolve(warm_items, kind)]))
        for _ in range(repeats):
            t0 = time.perf_counter()
            rows = list(pool.imap_unordered(_pool_task, todo, chunksize=1))
            walls.append(time.perf_counter() - t0)
        rss = dict(pool.map(_pool_rss, range(4 * workers), chunksize=1)).values()
    import pandas as pd

    return _summary(walls, pd.DataFrame(rows), list(rss))


def _summary(walls, table, rss) -> dict:
    wall = float(np.median(walls))
    task = table["task_time"].to_numpy(dtype=float)
    return {"files": len(table), "wall_s": wall, "wall_min": float(min(walls)), "wall_max": float(max(walls)),
            "files_per_s": len(table) / wall, "busy_share": float(np.nansum(task)) / wall,
            "task_p50": float(np.nanpercentile(task, 50)), "task_p90": float(np.nanpercentile(task, 90)),
            "rss_mb_median": float(np.median(rss)) / 2**20, "rss_mb_max": float(np.max(rss)) / 2**20,
            "ok": int((table["ok"] == True).sum()), "errors": int((table["error"] != "").sum())}  # noqa: E712


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--count", type=int, default=1000, help="files to generate (default 1000)")
    p.add_argument("--dataset", default=None, help="use this dataset folder (made by examples/make_dataset.py)")
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    p.add_argument("--optimize-count", type=int, default=40, help="Cartesian paths optimised per run (default 40)")
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--skip-optimize", action="store_true")
    p.add_argument("--skip-pool", action="store_true", help="no multiprocessing.Pool baseline")
    args = p.parse_args(argv)
    info = print_machine()
    from benchmarks.common import package_version

    print("batch packages: " + ", ".join(f"{n} {package_version(n)}" for n in ("dask", "distributed", "pandas", "pyarrow", "tqdm")))

    from qpik.batch import RobotSpec

    spec = RobotSpec.of("fr3")
    tmp = None
    if args.dataset is None:
        sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "examples"))
        import make_dataset

        tmp = tempfile.TemporaryDirectory(prefix="qpik-batch-bench-")
        dataset = Path(tmp.name)
        t0 = time.perf_counter()
        make_dataset.generate(dataset, count=args.count, seed=0)
        print(f"generated {args.count} files in {time.perf_counter() - t0:.1f} s")
    else:
        dataset = Path(args.dataset)
    joint = sorted(str(f) for f in (dataset / "joint").iterdir())
    cartesian = sorted(str(f) for f in (dataset / "cartesian").iterdir())[: args.optimize_count]
    jobs = [("check", joint)] + ([] if args.skip_optimize else [("optimize", cartesian)])
    results, sections = [], []
    for kind, files in jobs:
        rows = []
        for method, runner in (("dask LocalCluster", run_dask), ("multiprocessing.Pool", run_pool)):
            if method.startswith("multi") and args.skip_pool:
                continue
            base = None
            for n in args.workers:
                r = runner(kind, spec, files, files[:2 * n], n, args.repeats)
                base = base or r["files_per_s"]
                r.update(kind=kind, method=method, workers=n, speedup=r["files_per_s"] / base)
                results.append(r)
                rows.append([method, n, r["files"], f"{r['wall_s']:.2f} ({r['wall_min']:.2f}–{r['wall_max']:.2f})",
                             r["files_per_s"], f"{r['speedup']:.2f}×", r["busy_share"],
                             f"{r['task_p50']:.3f} / {r['task_p90']:.3f}",
                             f"{r['rss_mb_median']:.0f} / {r['rss_mb_max']:.0f}", f"{r['ok']} ok, {r['errors']} errors"])
                print(f"{kind} {method} {n} workers: {r['files_per_s']:.2f} files/s", flush=True)
        sections.append(print_tables(f"qpik batch {kind}: throughput against workers", [
            "method", "workers", "files", "wall s (median, range)", "files/s", "speed-up", "busy / wall",
            "task s p50 / p90", "RSS MB/worker med / max", "verdicts"], rows,
            caption=f"{machine_line(info)}, load average at start {info['load_average_1_5_15min'][0]:.2f}; "
                    f"{args.repeats} repeat(s)"))
    write_markdown("batch_throughput", sections, info)
    out = output_dir() / "batch_throughput.json"
    out.write_text(json.dumps({"machine": info, "results": results}, indent=2))
    print(f"\nwrote {out}")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
