"""Tick-work regression guard: qpik's StreamingIK.step must not do much more work per tick
than the committed baseline (benchmarks/tick_work_baseline.json) on a fixed stream.

Work is counted, not timed (QP iterations, Python-level calls, peak traced allocation per
tick; see benchmarks/tick_work.py), so the guard is immune to CI wall-clock noise. It fails
only above benchmarks.tick_work.THRESHOLD × baseline. After an intended change of the
per-tick work, refresh the baseline with ``python benchmarks/tick_work.py --update``.
"""

from __future__ import annotations

import copy
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import qpik.stream  # noqa: E402,F401  the controller under guard: an import error fails the guard, never skips it
from benchmarks import tick_work  # noqa: E402


@pytest.fixture(scope="module")
def baseline() -> dict:
    assert tick_work.BASELINE.exists(), "benchmarks/tick_work_baseline.json is missing: run tick_work.py --update"
    return tick_work.load_baseline()


@pytest.fixture(scope="module")
def current() -> dict:
    return tick_work.measure()


def test_baseline_was_measured_on_the_guards_stream(baseline):
    assert baseline["robot"] == tick_work.ROBOT
    assert baseline["ticks"] == {"circle": tick_work.CIRCLE_TICKS, "step": tick_work.STEP_TICKS}
    assert set(baseline["streams"]) == {"circle", "step"}


def test_every_counter_counts_something(current):
    for stream, counters in current["streams"].items():
        for name in tick_work.COUNTERS:
            assert counters[name] > 0, f"{stream}/{name} measured zero: the counter is not wired up"


def test_work_per_tick_within_threshold_of_baseline(current, baseline):
    bad = tick_work.regressions(current, baseline)
    assert not bad, ("per-tick work regressed (refresh the baseline only if intended):\n  " + "\n  ".join(bad)
                     + "\n" + tick_work.report(current, baseline))


def test_counters_see_work_added_inside_step(monkeypatch):
    """Extra work inside StreamingIK.step (here: 40 more numpy calls per tick) must show up
    in the call counter: the profiler really looks inside step."""
    from qpik.robot import Robot
    from qpik.stream import StreamingIK

    robot = Robot.load(tick_work.ROBOT)
    q_start, poses = tick_work.fixed_streams(robot)["step"]
    poses = poses[:150]
    plain = tick_work.count_work(robot, q_start, poses)
    original = StreamingIK.step

    def heavier_step(self, *args, **kwargs):
        for _ in range(40):
            np.linalg.norm(poses[0])
        return original(self, *args, **kwargs)

    monkeypatch.setattr(StreamingIK, "step", heavier_step)
    heavier = tick_work.count_work(robot, q_start, poses)
    assert heavier["python_calls"] >= plain["python_calls"] + 40
    assert heavier["qp_iterations"] == plain["qp_iterations"]  # same QPs: same iterations


def test_guard_flags_a_large_regression_and_tolerates_a_small_one(baseline):
    inflated = copy.deepcopy(baseline)
    inflated["streams"]["step"]["python_calls"] *= tick_work.THRESHOLD * 1.05
    flagged = tick_work.regressions(inflated, baseline)
    assert len(flagged) == 1 and flagged[0].startswith("step/python_calls")
    slightly = copy.deepcopy(baseline)
    for counters in slightly["streams"].values():
        for name in tick_work.COUNTERS:
            counters[name] *= tick_work.THRESHOLD * 0.95
    assert tick_work.regressions(slightly, baseline) == []
