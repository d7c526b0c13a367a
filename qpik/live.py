"""A policy in one thread, the 1 kHz loop in another: :class:`PolicyThread` and :func:`run_simulated`.

The policy thread calls ``pose = policy(t)`` at ``rate`` Hz of ``clock`` and hands the pose
to the controller with ``ik.set_target(pose, stamp=t)`` (thread-safe); the loop calls
``ik.step()`` once per tick with no target, so it uses the latest sample, through the
stamped-stream interpolation (:mod:`qpik.target_stream`). The loop never waits for the
policy: a slow or stalled policy makes samples late or the stream stale, never a tick late.

``clock`` is the policy's time base: ``time.monotonic`` on a real robot (the loop then runs
in real time too), or ``lambda: ik.time`` — the controller's own clock — in a simulation
that runs faster or slower than real time (samples then come at ``rate`` Hz of simulated
time, as far as the thread gets scheduled).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from qpik.stream import Command, StreamingIK

MAX_STOP_TICKS = 10_000
POLL = 2e-4  # s between clock checks of the policy thread


class PolicyThread:
    """Calls ``policy(t) -> 4×4 pose`` every ``1/rate`` s of ``clock()`` and sends the pose to
    ``ik.set_target(pose, stamp=t)``; ``start()``/``stop()``, or use as a context manager.
    An exception of the policy ends the thread and is kept in ``error`` (the stream then goes
    stale and the arm comes to rest on the last sample)."""

    def __init__(self, ik: StreamingIK, policy: Callable[[float], Any], rate: float,
                 clock: Callable[[], float] = time.monotonic):
        if not rate > 0:
            raise ValueError(f"rate must be positive (Hz), got {rate!r}")
        self.ik, self.policy, self.period, self.clock = ik, policy, 1.0 / rate, clock
        self.samples = 0
        self.error: BaseException | None = None
        self._halt = threading.Event()
        self._thread = threading.Thread(target=self._run, name="qpik-policy", daemon=True)

    def _run(self) -> None:
        next_time = self.clock()
        try:
            while not self._halt.is_set():
                t = self.clock()
                if t < next_time:
                    time.sleep(min(POLL, next_time - t) if self.clock is time.monotonic else POLL)
                    continue
                self.ik.set_target(self.policy(t), stamp=t)
                self.samples += 1
                next_time += self.period
                if next_time < t:  # fell behind by more than a period: skip, do not burst
                    next_time = t + self.period
        except BaseException as exc:  # noqa: BLE001 - reported to the caller through .error
            self.error = exc

    def start(self) -> "PolicyThread":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._halt.set()
        self._thread.join(timeout=5.0)

    def __enter__(self) -> "PolicyThread":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


@dataclass
class LoopResult:
    """commands (N, 7) rad: every command sent, from the first tick to rest; outputs: the
    Command of each tick; measured (N, 7): the simulated arm's joint positions."""

    commands: np.ndarray
    outputs: list[Command] = field(repr=False)
    measured: np.ndarray
    at_rest: bool


def run_simulated(ik: StreamingIK, sim: Any, duration: float, realtime: bool = False,
                  on_tick: Callable[[int, Command], None] | None = None) -> LoopResult:
    """Step ``ik`` (no target: the latest set_target sample) and the simulator ``sim``
    (:class:`qpik.sim.Simulator`) for ``duration`` s, then ``stop()`` until at rest plus
    two identical commands. ``realtime`` paces the ticks to the wall clock (sleeping to each
    1 ms deadline; a late tick is not made up for)."""
    commands, outputs, measured = [], [], []
    n = int(round(duration / ik.dt))
    start = time.monotonic()

    def tick(k: int) -> Command:
        if realtime:
            delay = start + k * ik.dt - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        cmd = ik.step()
        state = sim.step(cmd.q, cmd.dq)
        commands.append(cmd.q)
        outputs.append(cmd)
        measured.append(np.array(state.q))
        if on_tick is not None:
            on_tick(k, cmd)
        return cmd

    for k in range(n):
        tick(k)
    ik.stop()
    k = n
    while not ik.at_rest and k < n + MAX_STOP_TICKS:
        tick(k)
        k += 1
    for _ in range(2):
        tick(k)
        k += 1
    return LoopResult(np.array(commands), outputs, np.array(measured), ik.at_rest)
