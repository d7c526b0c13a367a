"""Play a sequence of Cartesian targets through StreamingIK the way the robot would run it.

``playback`` calls ``step`` once per 1 ms tick, optionally drops packets (the robot then
extrapolates the last command at constant acceleration, reports the extrapolated desired
state and a 2 ms period on the next call), stops at a given tick, and after the targets
keeps stepping until the arm is at rest, plus ``hold_ticks`` identical commands. The result
holds the 1 kHz command sequence the robot saw (extrapolated ticks included), which is what
``qpik.check.check_trajectory`` must accept. ``playback_stamped`` does the same for a stamped
stream (:mod:`qpik.target_stream`): each sample handed in with its stamp on the tick it arrives.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

from qpik.stream import Command, Status, StreamingIK

MAX_STOP_TICKS = 10_000


@dataclass
class Playback:
    """commands (N×7, rad): what the robot saw at 1 kHz; statuses/commands_out per step call;
    stop_ticks: ticks from stop() to rest; reached_rest: whether it got there."""

    q_start: np.ndarray
    commands: np.ndarray
    outputs: list[Command] = field(repr=False)
    lost_ticks: list[int]
    stop_ticks: int
    reached_rest: bool

    @property
    def statuses(self) -> Counter:
        return Counter(c.status.value for c in self.outputs)

    def step_times(self) -> np.ndarray:
        return np.array([c.step_time for c in self.outputs])

    def solve_times(self) -> np.ndarray:
        return np.array([c.solve_time for c in self.outputs])


def playback(ik: StreamingIK, targets: Iterable, stop_at: int | None = None, lost: Iterable[int] = (),
             hold_ticks: int = 3, elbow=None, elbows=None) -> Playback:
    """Run ``targets`` (one 4×4 pose — or anything, hostile input included — per tick).
    ``elbow``: one elbow request for every tick; ``elbows``: one per target (None = none)."""
    lost = set(lost)
    q_start = ik.q
    seen: list[np.ndarray] = []
    outputs: list[Command] = []
    lost_ticks: list[int] = []
    pending_period = None

    def tick(target, elbow=elbow) -> None:
        nonlocal pending_period
        k = len(seen)
        if k in lost and pending_period is None and seen:
            # the packet is lost: the robot extrapolates q_d at constant acceleration
            prev, prev2, prev3 = seen[-1], seen[-2] if k > 1 else q_start, seen[-3] if k > 2 else q_start
            v = (prev - prev2) / ik.dt
            a = (prev - 2 * prev2 + prev3) / ik.dt**2
            v_new = v + a * ik.dt
            seen.append(prev + v_new * ik.dt)
            lost_ticks.append(k)
            pending_period = (seen[-1], v_new, a)
            return
        if pending_period is not None:
            q_d, dq_d, ddq_d = pending_period
            cmd = ik.step(target, elbow, q_d=q_d, dq_d=dq_d, ddq_d=ddq_d, period=2 * ik.dt)
            pending_period = None
        else:
            cmd = ik.step(target, elbow)
        seen.append(cmd.q)
        outputs.append(cmd)

    for i, target in enumerate(targets):
        if stop_at is not None and i == stop_at:
            ik.stop()
        if elbows is None:
            tick(target)
        else:
            tick(target, elbows[i])
    ik.stop()
    stop_ticks = 0
    while not ik.at_rest and stop_ticks < MAX_STOP_TICKS:
        tick(None)
        stop_ticks += 1
    for _ in range(hold_ticks):
        tick(None)
    return Playback(q_start, np.array(seen), outputs, lost_ticks, stop_ticks, ik.at_rest and outputs[-1].status == Status.AT_REST)


def playback_stamped(ik: StreamingIK, poses: Sequence, stamps: Sequence[float], arrivals: Sequence[float] | None = None,
                     ticks: int | None = None, hold_ticks: int = 2) -> Playback:
    """Run a stamped stream: ``poses[k]`` is handed in as ``step(pose, stamp=stamps[k])`` on
    the first tick at or after ``arrivals[k]`` (s on the controller's clock, default the
    stamps; tick n is at n·dt), ``step()`` on the ticks between; ``ticks`` ticks in all
    (default: up to the last arrival), then the stop to rest and ``hold_ticks`` identical
    commands."""
    stamps = np.asarray(stamps, dtype=float)
    due = np.ceil(np.asarray(stamps if arrivals is None else arrivals, dtype=float) / ik.dt - 1e-9).astype(int)
    ticks = int(due[-1]) + 1 if ticks is None else int(ticks)
    q_start = ik.q
    outputs: list[Command] = []
    k = 0
    for n in range(ticks):
        if k < len(stamps) and due[k] <= n:
            outputs.append(ik.step(poses[k], stamp=float(stamps[k])))
            k += 1
        else:
            outputs.append(ik.step())
    ik.stop()
    stop_ticks = 0
    while not ik.at_rest and stop_ticks < MAX_STOP_TICKS:
        outputs.append(ik.step())
        stop_ticks += 1
    outputs += [ik.step() for _ in range(hold_ticks)]
    return Playback(q_start, np.array([c.q for c in outputs]), outputs, [], stop_ticks,
                    ik.at_rest and outputs[-1].status == Status.AT_REST)
