"""The certified stop's work per tick: simulated stop ticks spent checking the QP's command
and spent on the blends of a refused one (``CertifiedStop.recover``), on the geometry probes
(a target held 2.5 s into the base, below the table, behind the arm: FR3 with its hand,
default scene) and on the fuzzer's hostile streams (``benchmarks/fuzz.py``'s generator).
Machine-independent (a count, not a time; one simulated tick is ~0.4 µs of compiled work):
both share one budget per tick (``qpik.limits.certified_stop.WORK_BUDGET``), so the
worst case per tick is the budget whatever the blends do. Writes
``bench-output/certified_work.json|.md``.

    python benchmarks/certified_work.py [--seeds 30]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import machine_info, print_machine, publish  # noqa: E402
from benchmarks.fuzz import make_stream  # noqa: E402
from benchmarks.geometry_probes import PROBES, probe_scene  # noqa: E402
from qpik.limits.certified_stop import WORK_BUDGET  # noqa: E402
from qpik.paths import HOME  # noqa: E402
from qpik.playback import playback  # noqa: E402
from qpik.robot import Robot  # noqa: E402
from qpik.scene import Scene  # noqa: E402
from qpik.stream import BLENDED, Status, StreamingIK  # noqa: E402

HOLD_TICKS = 2500
FIRST_SEED = 7000


class WorkLog:
    """Per step: the check's and the recovery's simulated ticks, and the status."""

    def __init__(self):
        self.check, self.recover, self.fallback, self.blended = [], [], 0, 0

    def record(self, ik: StreamingIK, cmd) -> None:
        stop = ik.certified
        self.check.append(stop.check_work)
        self.recover.append(stop.recover_work)
        self.fallback += cmd.status == Status.FALLBACK
        self.blended += BLENDED in cmd.reason

    def row(self, label: str) -> list:
        c, r = np.array(self.check, float), np.array(self.recover, float)
        total = c + r
        used = r[r > 0]
        return [label, len(c), self.blended, self.fallback, f"{c.mean():.1f}", f"{r.mean():.2f}",
                f"{100 * r.sum() / max(c.sum(), 1):.1f}", f"{np.median(used):.0f}" if used.size else "-",
                int(total.max()), WORK_BUDGET]


class _Recorder(StreamingIK):
    """StreamingIK whose every step is logged (playback drives step())."""

    log: WorkLog

    def step(self, *args, **kwargs):
        self.certified.check_work = self.certified.recover_work = 0
        cmd = super().step(*args, **kwargs)
        self.log.record(self, cmd)
        return cmd


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=30, help="fuzzer streams, from seed 7000")
    args = parser.parse_args(argv)
    info = print_machine(machine_info())
    rows = []
    robot = Robot.load("fr3", tool="hand")
    for name, position in PROBES.items():
        ik = _Recorder(robot, HOME, scene=probe_scene(robot, name))
        ik.log = WorkLog()
        target = robot.fk(HOME).copy()
        target[:3, 3] = position
        for _ in range(HOLD_TICKS):
            ik.step(target)
        rows.append(ik.log.row(f"FR3 hand, probe {name}"))
    log = WorkLog()
    for seed in range(FIRST_SEED, FIRST_SEED + args.seeds):
        stream = make_stream(seed, ["fr3", "panda"])
        ik = _Recorder(Robot.load(stream["robot"], tool=stream["tool"]), stream["q_start"], scene=Scene.default())
        ik.log = log
        playback(ik, stream["targets"], stop_at=stream["stop_at"], lost=stream["lost"], elbows=stream["elbow"])
    rows.append(log.row(f"fuzzer streams {FIRST_SEED}–{FIRST_SEED + args.seeds - 1}"))
    headers = ["input", "ticks", "blended", "fallback", "check ticks/tick", "blend ticks/tick", "blends (% of check)",
               "blend ticks when used (p50)", "max per tick", "budget"]
    return publish("certified_work", "Certified stop: simulated stop ticks per controller tick", headers, rows,
            {"rows": rows, "headers": headers}, info,
            "check: the QP command's stop (the ladder); blends: CertifiedStop.recover after a refusal; "
            "both within one budget per tick")


if __name__ == "__main__":
    raise SystemExit(main())
