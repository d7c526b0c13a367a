"""Work per tick of qpik's StreamingIK.step on a fixed stream, counted without clocks: the
regression guard behind ``tests/test_tick_work.py``.

Wall-clock latency on a shared 2-core CI machine is noise; these counts are not. On a fixed
target stream (FR3 from home: the first ``CIRCLE_TICKS`` ticks of the ramped 0.15 m circle,
and ``STEP_TICKS`` ticks of the 0.3 m step), three counters are averaged per tick:

* ``qp_iterations``: the QP solver's iterations (``Command.qp_iterations``);
* ``python_calls``: Python-level function calls plus calls into C functions made inside
  ``step`` (``sys.setprofile`` events ``call`` and ``c_call``): interpreter overhead, which
  dominates a 1 kHz Python loop;
* ``peak_bytes``: the peak of Python-traced memory allocated during one ``step`` above what
  was allocated before it (``tracemalloc``, measured in a separate pass so the profiler's
  own allocations are not counted).

All three are deterministic for fixed code and package versions; each stream is run once
uncounted before counting, so first-use work (imports, numba compilation) is left out. The guard fails only on a
large relative regression: a counter above ``THRESHOLD`` × the committed baseline
(``benchmarks/tick_work_baseline.json``). Refresh the baseline after an intended change:

    python benchmarks/tick_work.py            # compare with the baseline
    python benchmarks/tick_work.py --update   # write the baseline
"""

from __future__ import annotations

import argparse
import json
import sys
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import package_version  # noqa: E402
from benchmarks.streams import make_streams  # noqa: E402
from qpik.robot import Robot  # noqa: E402

BASELINE = Path(__file__).resolve().parent / "tick_work_baseline.json"
THRESHOLD = 1.5  # fail when a counter exceeds THRESHOLD × baseline
ROBOT = "fr3"
CIRCLE_TICKS = 1000
STEP_TICKS = 600
COUNTERS = ("qp_iterations", "python_calls", "peak_bytes")


def fixed_streams(robot: Robot) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """name -> (q_start, poses) of the guard's streams (prefixes of the benchmark streams)."""
    streams = {s.name: s for s in make_streams(robot)}
    return {"circle": (streams["circle"].q_start, streams["circle"].poses[:CIRCLE_TICKS]),
            "step": (streams["step"].q_start, streams["step"].poses[:STEP_TICKS])}


def _count_calls(ik: Any, poses: np.ndarray) -> tuple[float, float]:
    """(mean Python+C calls per step, mean QP iterations per step)."""
    calls = 0

    def profiler(frame: Any, event: str, arg: Any) -> None:
        nonlocal calls
        if event == "call" or event == "c_call":
            calls += 1

    iterations = 0
    for target in poses:
        sys.setprofile(profiler)
        cmd = ik.step(target)
        sys.setprofile(None)
        iterations += cmd.qp_iterations
    return calls / len(poses), iterations / len(poses)


def _peak_bytes(ik: Any, poses: np.ndarray) -> float:
    """Mean over steps of the traced-memory peak during the step above its start (bytes)."""
    total = 0
    tracemalloc.start()
    try:
        for target in poses:
            tracemalloc.reset_peak()
            before, _ = tracemalloc.get_traced_memory()
            ik.step(target)
            _, peak = tracemalloc.get_traced_memory()
            total += peak - before
    finally:
        tracemalloc.stop()
    return total / len(poses)


def count_work(robot: Robot, q_start: np.ndarray, poses: np.ndarray) -> dict[str, float]:
    """The three counters per tick of a fresh StreamingIK (defaults) fed ``poses``.

    The stream is run once uncounted first, so one-off work on first use (lazy imports,
    numba compiling its kernels into an empty cache on a fresh clone) is not counted as
    per-tick work."""
    from qpik.stream import StreamingIK

    warm = StreamingIK(robot, q_start)
    for target in poses:
        warm.step(target)
    calls, iterations = _count_calls(StreamingIK(robot, q_start), poses)
    peak = _peak_bytes(StreamingIK(robot, q_start), poses)
    return {"qp_iterations": iterations, "python_calls": calls, "peak_bytes": peak}


def measure() -> dict[str, Any]:
    """Counters per tick for each fixed stream, plus the context they were measured in."""
    robot = Robot.load(ROBOT)
    out: dict[str, Any] = {"robot": ROBOT, "ticks": {"circle": CIRCLE_TICKS, "step": STEP_TICKS},
                           "versions": {p: package_version(p) for p in ("numpy", "pin", "osqp", "daqp", "qpsolvers")},
                           "python": sys.version.split()[0], "streams": {}}
    for name, (q_start, poses) in fixed_streams(robot).items():
        out["streams"][name] = count_work(robot, q_start, poses)
    return out


def load_baseline(path: Path = BASELINE) -> dict[str, Any]:
    return json.loads(path.read_text())


def regressions(current: dict[str, Any], baseline: dict[str, Any], threshold: float = THRESHOLD) -> list[str]:
    """Human-readable list of counters above threshold × baseline (empty when all is well)."""
    bad = []
    for stream, counters in baseline["streams"].items():
        for name in COUNTERS:
            base, now = counters[name], current["streams"][stream][name]
            if now > threshold * base:
                bad.append(f"{stream}/{name}: {now:.1f} per tick > {threshold} × baseline {base:.1f}")
    return bad


def report(current: dict[str, Any], baseline: dict[str, Any] | None) -> str:
    lines = [f"{'stream':8s} {'counter':14s} {'now':>12s} {'baseline':>12s} {'ratio':>7s}"]
    for stream, counters in current["streams"].items():
        for name in COUNTERS:
            now = counters[name]
            base = None if baseline is None else baseline["streams"][stream][name]
            ratio = "" if not base else f"{now / base:7.3f}"
            lines.append(f"{stream:8s} {name:14s} {now:12.1f} {'' if base is None else f'{base:12.1f}'} {ratio}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="qpik's work per tick against the committed baseline")
    parser.add_argument("--update", action="store_true", help=f"write {BASELINE.name} from this measurement")
    args = parser.parse_args(argv)
    current = measure()
    baseline = load_baseline() if BASELINE.exists() else None
    print(report(current, baseline))
    if args.update:
        BASELINE.write_text(json.dumps(current, indent=1) + "\n")
        print(f"wrote {BASELINE}")
        return 0
    if baseline is None:
        print(f"no baseline at {BASELINE}; run with --update")
        return 1
    bad = regressions(current, baseline)
    for line in bad:
        print("REGRESSION " + line)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
