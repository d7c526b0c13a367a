"""PNG figures of a joint trajectory against the robot's spec limits (matplotlib, Agg backend).

* :func:`plot_position_velocity`: per joint, velocity (rad/s) over position (rad): the
  trajectory, the velocity bounds (FR3: the position-dependent curves; Panda: constant), the
  suggested rectangular limits as a box (FR3) and the joint position limits as vertical lines —
  the figure of the spec's "Visualization of the joint limits of FR3".
* :func:`plot_joint_signals`: q, dq, ddq, dddq over time per joint against their limits,
  with the ticks the validator flags marked in red.
* :func:`plot_distances`: the smallest self-collision distance (and, with a scene, the
  smallest distance to an obstacle) over time, against the controllers' margins and contact.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from qpik.check import Report, check_trajectory  # noqa: E402

if TYPE_CHECKING:
    from qpik.robot import Robot

TRAJECTORY = "tab:blue"
BOUND_UPPER = "tab:red"
BOUND_LOWER = "tab:blue"
LIMIT = "black"
VIOLATION = "red"


def _report(robot: "Robot", q_start, commands, dt: float) -> Report:
    return check_trajectory(robot, commands, q_start, dt=dt)


def _title(report: Report) -> str:
    bad = ", ".join(c.name for c in report.failed()) or "none"
    verdict = "accepted" if report.ok else "REJECTED"
    return f"{report.robot.description}: {report.n_ticks} ticks, {verdict}; failing: {bad}"


def plot_position_velocity(robot: "Robot", q_start, commands, path: str | Path, dt: float = 1e-3) -> Path:
    """Write the position–velocity figure (one panel per joint) to ``path`` (PNG). Returns the path."""
    report = _report(robot, q_start, commands, dt)
    jl = robot.joint_limits
    rect = robot.rectangular_limits
    fig, axes = plt.subplots(2, 4, figsize=(18, 8.5), layout="constrained")
    q = np.vstack([report.q_start[None], report.q])
    dq = np.vstack([np.zeros((1, 7)), report.dq])
    for i, ax in enumerate(axes.flat[:7]):
        lo_q, hi_q = jl.position_min[i], jl.position_max[i]
        pad = 0.05 * (hi_q - lo_q)
        grid = np.linspace(lo_q - pad, hi_q + pad, 600)
        samples = np.tile(report.q_start, (len(grid), 1))
        samples[:, i] = grid
        lower, upper = robot.velocity_bounds(samples)
        kind = "position-dependent" if robot.has_position_dependent_velocity else "constant"
        ax.plot(grid, upper[:, i], color=BOUND_UPPER, lw=1.5, label=f"max velocity ({kind})")
        ax.plot(grid, lower[:, i], color=BOUND_LOWER, lw=1.5, label=f"min velocity ({kind})")
        ax.axvline(lo_q, color=LIMIT, ls="--", lw=1, label="position limits")
        ax.axvline(hi_q, color=LIMIT, ls="--", lw=1)
        if rect is not None:
            r_lo, r_hi, r_v = rect["position_min"][i], rect["position_max"][i], rect["velocity_max"][i]
            ax.add_patch(Rectangle((r_lo, -r_v), r_hi - r_lo, 2 * r_v, fill=False, ec=LIMIT, lw=1.5,
                                   label="suggested rectangular limits"))
        ax.plot(q[:, i], dq[:, i], color="tab:green", lw=1.5, label="trajectory")
        ax.plot(q[0, i], dq[0, i], "o", color="tab:green", ms=5, label="start")
        bad = report.mask("joint_velocity")[:, i] | report.mask("joint_position")[:, i]
        if bad.any():
            ax.plot(report.q[bad, i], report.dq[bad, i], "x", color=VIOLATION, ms=5, label="violation")
        cap = jl.velocity_max[i]
        ax.set_ylim(-1.15 * cap, 1.15 * cap)
        ax.set_xlim(grid[0], grid[-1])
        ax.set_title(f"joint {i + 1}")
        ax.set_xlabel("position q (rad)")
        ax.set_ylabel("velocity dq (rad/s)")
        ax.grid(alpha=0.3)
    legend_ax = axes.flat[7]
    legend_ax.axis("off")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    for ax in axes.flat[1:7]:  # a violation may appear on another joint only
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    legend_ax.legend(handles, labels, loc="center", fontsize=11)
    fig.suptitle(_title(report) + " — joint velocity over position", fontsize=13)
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_joint_signals(robot: "Robot", q_start, commands, path: str | Path, dt: float = 1e-3) -> Path:
    """Write q, dq, ddq, dddq over time (rows: joints; columns: signals) with their spec limits
    and the validator's violations to ``path`` (PNG). Returns the path."""
    report = _report(robot, q_start, commands, dt)
    jl = robot.joint_limits
    t = np.arange(1, report.n_ticks + 1) * dt
    columns = [
        ("q (rad)", report.q, "joint_position", (jl.position_min, jl.position_max)),
        ("dq (rad/s)", report.dq, "joint_velocity", None),
        ("ddq (rad/s²)", report.ddq, "joint_acceleration", (-jl.acceleration_max, jl.acceleration_max)),
        ("dddq (rad/s³)", report.dddq, "joint_jerk", (-jl.jerk_max, jl.jerk_max)),
    ]
    fig, axes = plt.subplots(7, 4, figsize=(18, 17), sharex=True, layout="constrained")
    for c, (label, signal, condition, limits) in enumerate(columns):
        mask = report.mask(condition)
        for i in range(7):
            ax = axes[i, c]
            ax.plot(t, signal[:, i], color=TRAJECTORY, lw=1)
            if limits is None:  # velocity: the tighter bound at the previous/new command, per tick
                ax.plot(t, report.velocity_upper[:, i], color=LIMIT, ls="--", lw=0.8)
                ax.plot(t, report.velocity_lower[:, i], color=LIMIT, ls="--", lw=0.8)
            else:
                ax.axhline(limits[0][i], color=LIMIT, ls="--", lw=0.8)
                ax.axhline(limits[1][i], color=LIMIT, ls="--", lw=0.8)
            bad = mask[:, i]
            if bad.any():
                ax.plot(t[bad], signal[bad, i], ".", color=VIOLATION, ms=4)
                ax.set_facecolor("#fff0f0")
            ax.grid(alpha=0.3)
            if i == 0:
                ax.set_title(f"{label}  [{condition}: {'ok' if report[condition].passed else 'FAIL'}]", fontsize=10)
            if c == 0:
                ax.set_ylabel(f"joint {i + 1}")
        axes[-1, c].set_xlabel("t (s)")
    fig.suptitle(_title(report) + " — dashed: spec limits; red: violating ticks", fontsize=13)
    path = Path(path)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def plot_distances(robot: "Robot", commands, path: str | Path, dt: float = 1e-3, scene=None) -> Path:
    """Write the smallest capsule distances (mm) over time to ``path`` (PNG): self-collision
    (:meth:`qpik.Robot.self_collision_distance`) and, with ``scene``, to its obstacles; dashed:
    the config's margins; red: contact (0). Returns the path."""
    q = np.asarray(commands, dtype=float)
    t = np.arange(1, len(q) + 1) * dt
    fig, ax = plt.subplots(figsize=(12, 4), layout="constrained")
    series = [("self-collision", *robot.self_collision_distance(q), robot.margins.self_collision, "C0")]
    if scene is not None and len(scene):
        series.append(("scene", *scene.smallest_distance(robot, q), robot.margins.scene, "C2"))
    for label, d, pairs, margin, color in series:
        k = int(np.argmin(d))
        ax.plot(t, d * 1e3, color=color, lw=1.2,
                label=f"{label}: smallest {d[k] * 1e3:.1f} mm ({pairs[k][0]}-{pairs[k][1]}, t = {t[k]:.3f} s)")
        ax.axhline(margin * 1e3, color=color, ls="--", lw=0.8)
    ax.axhline(0.0, color=VIOLATION, lw=1.0, label="contact")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("smallest distance (mm)")
    ax.set_ylim(bottom=min(-5.0, ax.get_ylim()[0]))
    ax.legend(loc="upper right", fontsize=9)
    ax.set_title(f"{robot.description} ({robot.ee_frame}): smallest capsule distances; dashed: controller margins")
    path = Path(path)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
