"""Keyboard teleop of the simulated arm: keys move the target, a 50 Hz thread streams it.

    w/s: +x/−x   a/d: +y/−y   r/f: +z/−z   (0.1 m/s while a key repeats), space: hold, q: quit

A thread reads the keyboard (raw terminal, non-blocking) and every 20 ms (of the
controller's clock) moves the target pose by the keys seen since and sends it with
``ik.set_target(pose, stamp=t)``; the 1 kHz loop runs in real time meanwhile and never
waits for it. Without a terminal (CI, a pipe) a
scripted sequence of key presses plays instead, so the example also runs headless:

    python examples/teleop_keyboard.py [--robot fr3] [--duration 8] [--script "dddd....wwww"]

Each script character lasts one 20 ms sample; '.' is no key. Prints the validator's verdict
and what the stream saw; when the keys stop, the arm comes to rest on the last sample.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import select
import sys
import time

import numpy as np

import qpik
from qpik.live import PolicyThread, run_simulated
from qpik.paths import home_configuration, home_pose
from qpik.sim import Simulator

RATE = 50.0  # Hz
SPEED = 0.1  # m/s while a key is held (terminals repeat keys at ~30 Hz)
KEYS = {"w": (0, 1), "s": (0, -1), "a": (1, 1), "d": (1, -1), "r": (2, 1), "f": (2, -1)}
SCRIPT = "d" * 25 + "." * 10 + "w" * 25 + "." * 10 + "a" * 25 + "r" * 25 + "." * 20 + "s" * 25 + "f" * 25


class Keys:
    """Characters typed since the last ``read()``: from the terminal, or from ``script``."""

    def __init__(self, script: str | None):
        self.script = None if script is None and sys.stdin.isatty() else (script or SCRIPT)
        self.quit = False

    def read(self) -> str:
        if self.script is not None:
            key, self.script = self.script[:1], self.script[1:]
            return key if key != "." else ""
        out = ""
        while select.select([sys.stdin], [], [], 0)[0]:
            out += os.read(sys.stdin.fileno(), 1).decode(errors="ignore")
        self.quit = self.quit or "q" in out
        return out

    @contextlib.contextmanager
    def terminal(self):
        if self.script is not None:
            yield
            return
        import termios
        import tty

        saved = termios.tcgetattr(sys.stdin)
        tty.setcbreak(sys.stdin.fileno())
        try:
            yield
        finally:
            termios.tcsetattr(sys.stdin, termios.TCSADRAIN, saved)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--robot", default="fr3")
    parser.add_argument("--duration", type=float, default=8.0, help="s (a terminal session also ends with q)")
    parser.add_argument("--script", default=None, help="key presses to play instead of the keyboard")
    args = parser.parse_args()
    robot = qpik.Robot.load(args.robot)
    q0 = home_configuration(robot)
    ik = qpik.StreamingIK(robot, q0)
    sim = Simulator(robot, q0)
    target = home_pose(robot)
    keys = Keys(args.script)

    def teleop(t: float) -> np.ndarray:
        for key in keys.read():
            if key in KEYS:
                axis, sign = KEYS[key]
                target[axis, 3] += sign * SPEED / RATE
        return target.copy()

    if keys.script is None:
        print("w/s a/d r/f move the flange (x, y, z), q quits", flush=True)
    # stamps on the controller's clock (a real robot's loop is real time; this simulated one
    # may fall behind on a loaded machine, and the stream follows only slow clock drift)
    with keys.terminal(), PolicyThread(ik, teleop, RATE, clock=lambda: ik.time) as thread:
        start = time.monotonic()
        result = run_simulated(ik, sim, args.duration, realtime=True,
                               on_tick=lambda k, cmd: keys.quit and ik.stop())
    report = qpik.check_trajectory(robot, result.commands, q0)
    end = robot.kinematics.fk(result.commands[-1], robot.ee_frame)[:3, 3]
    counts = ik.stream.counts
    print(f"{time.monotonic() - start:.1f} s, {thread.samples} samples at {RATE:g} Hz: {counts.new} new, "
          f"{counts.held} held ticks, {counts.stops} stop segments; final stream status "
          f"{result.outputs[-1].stream!r}")
    print(f"flange at rest {1e3 * np.linalg.norm(end - target[:3, 3]):.2f} mm from the last target; "
          f"validator: {'accepted' if report.ok else 'REJECTED'}")
    return 0 if report.ok and result.at_rest else 1


if __name__ == "__main__":
    raise SystemExit(main())
