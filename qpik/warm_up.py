"""``python -m qpik.warm_up``: compile (or load) the streaming controller's cached kernels once.

A fresh install has an empty numba cache: the first ``StreamingIK`` of a process compiles its
kernels (~1–1.5 min on 2 cores) and writes them to the cache, and every later process loads
them in a second or two. Processes started together — pytest-xdist workers, Dask workers,
a test's subprocess — each compile the same kernels at once instead (measured, the suite from a
clean clone on 2 cores: 10 min 3 s; after this warm-up, 84 s + 5 min 57 s). ``make test``
runs it first; it is also what a container build would run.
"""

from __future__ import annotations

import time


def warm_up() -> float:
    """Build one StreamingIK per robot (its construction calls every kernel a tick uses, a
    jump's planning included); returns the seconds it took. (The offline mode's few kernels
    compile on first use, in whichever process gets there.)"""
    t0 = time.perf_counter()
    from qpik.paths import home_configuration
    from qpik.robot import Robot
    from qpik.stream import StreamingIK

    for name in ("fr3", "panda"):
        robot = Robot.load(name)
        StreamingIK(robot, home_configuration(robot))
    return time.perf_counter() - t0


if __name__ == "__main__":
    print(f"qpik kernels compiled or loaded in {warm_up():.1f} s")
