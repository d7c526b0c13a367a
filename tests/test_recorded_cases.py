"""Recorded inputs that once made qpik emit a command the robot would reject: each replays.

``tests/cases/*.npz`` holds ``q_start`` (7,), ``targets`` (N, 4, 4; all-NaN rows stand for an
invalid target and are passed as they are), ``elbow`` (N, 2; NaN rows = no request), and
optionally ``robot``/``tool`` (default FR3, flange), ``scene`` ("default": the mounting
plane, kept by the controller and judged by the validator; absent: none), ``lost`` (tick
indices whose packet is lost) and ``stop_at`` (−1 = none). ``fr3_cartesian_acceleration_case.npz`` is
``../shared/cases/``'s first recorded case (a QP infeasible while the envelope had two joints
braking; the soft-Cartesian fallback of that time broke the Cartesian acceleration limit by 11.6 %);
the others come from ``benchmarks/fuzz.py`` (``panda_seed43040``, fifteenth session: after a
lost packet the stop verified at the spec limits, with the check's 1e-9 allowance for
rounding, reached 1 + 6.5e-12 of the spec joint acceleration: the spec-level bounds are now
1e-6 inside the spec). Replay: ``StreamingIK(robot, q_start)``, one
``step`` per row, then ``stop()`` and step until at rest; every command must pass the
validator and the stream must end at rest.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from qpik.check import check_trajectory
from qpik.playback import playback
from qpik.robot import Robot
from qpik.scene import Scene
from qpik.stream import StreamingIK

CASES = sorted((Path(__file__).parent / "cases").glob("*.npz"))
#: cases that still break a necessary condition (case stem → what breaks), run as strict
#: xfail so that a fix shows up. None since the certified stop (qpik.limits.certified_stop):
#: fr3_seed211 and fr3_seed264 broke the Cartesian acceleration limit through the
#: soft-Cartesian tier it replaced; fr3_seed20602 and panda_seed20707 passed since the
#: reserve-envelope tier.
OPEN: dict[str, str] = {}


def load_case(path: Path) -> dict:
    data = np.load(path)
    targets = [t for t in data["targets"]]
    elbow = [None if np.all(np.isnan(e)) else (float(e[0]), float(e[1])) for e in data["elbow"]]
    stop_at = int(data["stop_at"]) if "stop_at" in data else -1
    return {"robot": str(data["robot"]) if "robot" in data else "fr3",
            "tool": str(data["tool"]) if "tool" in data else "flange",
            "q_start": data["q_start"], "targets": targets, "elbow": elbow,
            "lost": data["lost"].tolist() if "lost" in data else [], "stop_at": None if stop_at < 0 else stop_at,
            "scene": Scene.default() if "scene" in data and str(data["scene"]) == "default" else None}


def test_the_shared_recorded_case_is_among_the_cases():
    assert "fr3_cartesian_acceleration_case.npz" in {p.name for p in CASES}


@pytest.mark.parametrize("path", [pytest.param(p, marks=pytest.mark.xfail(strict=True, reason=OPEN[p.stem]))
                                  if p.stem in OPEN else p for p in CASES], ids=[p.stem for p in CASES])
def test_recorded_case_is_accepted(path):
    case = load_case(path)
    robot = Robot.load(case["robot"], tool=case["tool"])
    run = playback(StreamingIK(robot, case["q_start"], scene=case["scene"]), case["targets"], stop_at=case["stop_at"],
                   lost=case["lost"], elbows=case["elbow"])
    report = check_trajectory(robot, run.commands, case["q_start"], scene=case["scene"])
    if robot.self_collision_distance(case["q_start"])[0] <= 0:  # recorded before the collision model: the
        # start is inside the capsules (a state the robot cannot be in); every other condition must hold
        failed = [c.name for c in report.failed() if c.kind != "recommended" and c.name != "self_collision"]
        assert not failed, f"{path.name}\n{report.table()}"
    else:
        assert report.ok, f"{path.name}\n{report.table()}"
    assert run.reached_rest
