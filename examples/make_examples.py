"""Regenerate the example files in this directory:

    .venv/bin/python examples/make_examples.py

* ``fr3_compliant.csv``: a rest-to-rest joint motion from the home pose (all joints, septic
  timing law, 3 s) that the FR3 accepts (``qpik check`` exits 0).
* ``fr3_violating.csv``: joint 1 driven towards its upper limit at up to 1.9 rad/s — inside the
  suggested rectangular cap (2.0 rad/s) but above the FR3's position-dependent velocity curve
  near the limit (``qpik check`` exits 1, condition ``joint_velocity``).
* ``malformed.csv``: a joint trajectory with a non-numeric entry on line 4 (exit 2).
* ``fr3_figure_eight.csv``: a Cartesian path, 2:1 figure-eight (0.2 m wide, 0.15 m high, 8 s)
  in the y-z plane through the FR3 flange's home pose, at 1 kHz.
* ``fr3_compliant.png`` / ``fr3_compliant_pv.png`` and ``fr3_violating.png`` / ``fr3_violating_pv.png``:
  the figures of ``qpik plot`` for the two joint trajectories.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from qpik.io import save_cartesian_path, save_joint_trajectory
from qpik.paths import figure_eight, home_configuration, home_pose, smooth_step
from qpik.plot import plot_joint_signals, plot_position_velocity
from qpik.robot import Robot

HERE = Path(__file__).resolve().parent
DT = 1e-3


def rest_to_rest(q_a: np.ndarray, q_b: np.ndarray, duration: float) -> np.ndarray:
    """Commands q_a + (q_b − q_a)·s(t/T) at t = dt..T (septic s), then q_b twice (ends at rest)."""
    t = np.arange(1, int(round(duration / DT)) + 1) * DT
    q = q_a + (q_b - q_a) * smooth_step(t / duration)[:, None]
    return np.vstack([q, q[-1], q[-1]])


def main() -> None:
    fr3 = Robot.load("fr3")
    home = home_configuration(fr3)
    target = home + np.array([0.6, 0.3, -0.4, 0.5, 0.5, -0.4, 0.8])
    compliant = rest_to_rest(home, target, 3.0)
    save_joint_trajectory(HERE / "fr3_compliant.csv", home, compliant, DT)

    start = home.copy()
    start[0] = 2.0
    end = start.copy()
    end[0] = 2.72
    violating = rest_to_rest(start, end, 0.8)
    save_joint_trajectory(HERE / "fr3_violating.csv", start, violating, DT)

    lines = (HERE / "fr3_compliant.csv").read_text().splitlines()[:6]
    cells = lines[3].split(",")
    cells[2] = "0.1.2"
    lines[3] = ",".join(cells)
    (HERE / "malformed.csv").write_text("\n".join(lines) + "\n")

    times, poses = figure_eight(home_pose(fr3))
    save_cartesian_path(HERE / "fr3_figure_eight.csv", times, poses)

    for name, q_start, commands in (("fr3_compliant", home, compliant), ("fr3_violating", start, violating)):
        plot_joint_signals(fr3, q_start, commands, HERE / f"{name}.png", DT)
        plot_position_velocity(fr3, q_start, commands, HERE / f"{name}_pv.png", DT)


if __name__ == "__main__":
    main()
