"""``qpik demo``: stream a Cartesian figure-eight with a hostile middle into StreamingIK on the
simulated robot, validate the commands, and report tracking, timing and limit margins.

Target schedule (fractions of ``duration`` D, base frame, around the home pose c):

=================  ============  =======================================================
segment            time          target
=================  ============  =======================================================
figure-eight 1     0 – 0.35 D    first half of ``qpik.paths.figure_eight(c, width=0.2,
                                 height=0.15, duration=0.7 D, plane="yz")``
jump               0.35 – 0.39   c moved by 0.3 m along +x, held
out of reach       0.39 – 0.43   c moved by 1.0 m along +x (beyond the arm's reach), held
into the base      0.43 – 0.48   c's orientation at (0, 0, 0.05): inside the arm's own base
below the table    0.48 – 0.53   c's orientation at (0.15, 0, −0.1): under the mounting plane
return             0.53 – 0.65   c, held (the controller comes back)
figure-eight 2     0.65 – 1.0    second half of the figure-eight (it resumes at c)
stop               after D       ``ik.stop()``; stepped until at rest, 3 identical commands
=================  ============  =======================================================

(D = 10 s gives a 7 s figure-eight, peak speed ≈ 0.33 m/s, and 1.2 s to come back.) The
controller keeps self-collision and the mounting plane (``Scene.default()``): the two
geometric targets are approached only as far as the distance rows allow; the validator
checks both collision conditions, the simulator draws the capsules and the plane, and
``distances.png`` plots the smallest distances over time.

With ``targets`` (a Cartesian CSV, :func:`qpik.io.load_cartesian_path`) the file's path is
streamed instead (one segment; D defaults to the file's last time), sampled by
:class:`qpik.franka.PathSampler`.

Every command ``cmd.q`` is sent to :class:`qpik.sim.Simulator` (the arm under a joint
impedance controller). The "smooth part" on which tracking is reported is the two
figure-eight segments (or the whole file path); the command's tracking error is
``cmd.position_error`` / ``cmd.orientation_error`` (fk(cmd.q) against the target of that
tick), the simulated arm's is fk(q_measured) against the same target.
"""

from __future__ import annotations

import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from qpik.franka import PathSampler, last_commands_identical
from qpik.geometry import so3_log
from qpik.robot import Robot

#: hostile segment: the size of the target jump (m, +x) and of the out-of-reach offset (m, +x)
JUMP = 0.3
OUT_OF_REACH = 1.0
#: hostile targets the distance rows must refuse (m, base frame): inside the base, under the mounting plane
INTO_BASE = (0.0, 0.0, 0.05)
BELOW_TABLE = (0.15, 0.0, -0.1)
#: longest time (s) the demo waits for the controller to come to rest after stop()
MAX_STOP_TIME = 5.0


@dataclass(frozen=True)
class Segment:
    """A piece of the target schedule: ``name``, time span [start, end) (s), target function
    of the time since ``start`` and whether tracking is measured on it (``smooth``)."""

    name: str
    start: float
    end: float
    target: Callable[[float], np.ndarray]
    smooth: bool


@dataclass(frozen=True)
class Percentiles:
    """p50, p99, p99.9 and max of a sample (its unit)."""

    p50: float
    p99: float
    p999: float
    max: float

    @classmethod
    def of(cls, x: Any) -> "Percentiles":
        x = np.asarray(x, dtype=float)
        if len(x) == 0:
            return cls(*(4 * [float("nan")]))
        p = np.percentile(x, [50, 99, 99.9])
        return cls(float(p[0]), float(p[1]), float(p[2]), float(x.max()))

    def row(self, scale: float, fmt: str = "{:9.1f}") -> str:
        return " ".join(fmt.format(scale * v) for v in (self.p50, self.p99, self.p999, self.max))


@dataclass
class DemoResult:
    """Everything the demo measured. Arrays have one row per command tick."""

    robot: Robot
    q_start: np.ndarray
    commands: np.ndarray
    measured: np.ndarray
    target_positions: np.ndarray
    commanded_positions: np.ndarray
    measured_positions: np.ndarray
    segment_of_tick: np.ndarray
    segments: list[Segment]
    report: Any
    statuses: dict[str, dict[str, int]]
    command_position_error: Percentiles
    command_orientation_error: Percentiles
    measured_position_error: Percentiles
    measured_orientation_error: Percentiles
    joint_tracking_error: float
    segment_position_error: dict[str, Percentiles]
    solve_time: Percentiles
    step_time: Percentiles
    at_rest: bool
    stream_ticks: int
    stop_ticks: int
    wall_time: float
    files: list[Path] = field(default_factory=list)
    status_of_tick: list[str] = field(default_factory=list)  # the controller's status of every command

    @property
    def ok(self) -> bool:
        """The validator accepts the commands and the motion ended at rest."""
        return bool(self.report.ok) and self.at_rest

    def summary(self) -> str:
        """The summary table printed by ``qpik demo``."""
        r, dt = self.report, self.report.dt
        lines = [f"qpik demo: {self.robot.description}, end effector {self.robot.ee_frame}; "
                 f"{self.stream_ticks} streaming ticks + {self.stop_ticks} stopping ticks at {1e3 * dt:g} ms "
                 f"({self.wall_time:.1f} s wall)",
                 "",
                 f"validator: {'ACCEPTED' if r.ok else 'REJECTED'} (necessary/start/end "
                 f"{'ok' if r.ok else 'violated: ' + ', '.join(c.name for c in r.failed() if c.kind != 'recommended')})"
                 f"; recommended (torque) {'ok' if r.recommended_ok else 'violated'}; "
                 f"ended at rest: {'yes' if self.at_rest else 'NO'}",
                 "",
                 f"{'tracking on the smooth part':<42}{_HEADER}",
                 _row("command position (mm)", self.command_position_error, 1e3),
                 *(_row(f"  in {name}", p, 1e3) for name, p in self.segment_position_error.items()),
                 _row("command orientation (mrad)", self.command_orientation_error, 1e3),
                 _row("sim arm position (mm)", self.measured_position_error, 1e3),
                 _row("sim arm orientation (mrad)", self.measured_orientation_error, 1e3),
                 f"  sim arm joint error vs command, max over all ticks: {1e3 * self.joint_tracking_error:.2f} mrad",
                 "",
                 f"{'tick time (µs)':<42}{_HEADER}",
                 _row("solve (cmd.solve_time)", self.solve_time, 1e6),
                 _row("whole ik.step call", self.step_time, 1e6),
                 "",
                 "closest approach to each limit (max value/limit; >= 1 violates)"]
        for c in r.conditions:
            where = f"tick {c.worst_tick}" + (f", joint {c.worst_joint}" if c.worst_joint is not None else "")
            lines.append(f"  {c.name:<36} {c.kind:<12} {c.worst_ratio:8.4f}  {'ok' if c.passed else 'FAIL'}  ({where})")
        lines += ["", "statuses seen per segment"]
        for name, counts in self.statuses.items():
            lines.append(f"  {name:<14} " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1])))
        if self.files:
            lines += ["", "wrote " + ", ".join(str(p) for p in self.files)]
        return "\n".join(lines)


_HEADER = "      p50       p99     p99.9       max"


def _row(label: str, p: Percentiles, scale: float) -> str:
    return f"  {label:<40}{p.row(scale)}"


# ---------------------------------------------------------------------------- schedule
def demo_segments(robot: Robot, duration: float) -> list[Segment]:
    """The figure-eight / jump / out-of-reach / return / figure-eight schedule (module docstring)."""
    from qpik.paths import figure_eight, home_pose

    centre = home_pose(robot)
    half = 0.35 * duration
    eight = PathSampler(*figure_eight(centre, width=0.2, height=0.15, duration=2 * half, plane="yz"))
    spans = [("figure-eight 1", 0.0, 0.35, eight, True),
             ("jump", 0.35, 0.39, _held(centre, [JUMP, 0, 0]), False),
             ("out of reach", 0.39, 0.43, _held(centre, [OUT_OF_REACH, 0, 0]), False),
             ("into the base", 0.43, 0.48, _at(centre, INTO_BASE), False),
             ("below the table", 0.48, 0.53, _at(centre, BELOW_TABLE), False),
             ("return", 0.53, 0.65, _held(centre, [0, 0, 0]), False),
             ("figure-eight 2", 0.65, 1.0, lambda u: eight(u + half), True)]
    return [Segment(name, a * duration, b * duration, target, smooth) for name, a, b, target, smooth in spans]


def file_segments(robot: Robot, path: str | Path, duration: float | None) -> tuple[list[Segment], float]:
    """One segment streaming the Cartesian CSV at ``path`` (its jumps as jumps: samples further
    apart than ``robot``'s Cartesian velocity limits allow); duration defaults to its last time."""
    from qpik.io import load_cartesian_path

    c = robot.cartesian_limits
    sampler = PathSampler(*load_cartesian_path(path), (c.translation_velocity_max, c.rotation_velocity_max))
    total = sampler.end if duration is None else duration
    return [Segment(Path(path).name, 0.0, total, sampler, True)], total


def _at(pose: np.ndarray, position: tuple[float, float, float]) -> Callable[[float], np.ndarray]:
    """A constant target: ``pose``'s orientation at ``position`` (m, base frame)."""
    target = pose.copy()
    target[:3, 3] = position
    return lambda _t: target


def _held(pose: np.ndarray, offset: list[float]) -> Callable[[float], np.ndarray]:
    """A constant target: ``pose`` translated by ``offset`` (m, base frame)."""
    target = pose.copy()
    target[:3, 3] += offset
    return lambda _t: target


# ---------------------------------------------------------------------------- the run
def run_demo(robot_name: str = "fr3", duration: float | None = 10.0, *, tool: str = "flange",
             targets: str | Path | None = None, out: str | Path | None = "demo-output", viewer: bool = False,
             quiet: bool = False, solver: str | None = None, dt: float = 1e-3) -> DemoResult:
    """Run the demo (module docstring) and return its :class:`DemoResult`; ``out=None`` writes
    no files. ``duration`` None means 10 s for the figure-eight, the file's length for ``targets``;
    ``solver`` None keeps StreamingIK's default QP solver."""
    from qpik.check import check_trajectory
    from qpik.paths import home_configuration
    from qpik.scene import Scene
    from qpik.sim import Simulator, ViewerUnavailable
    from qpik.stream import Status, StreamingIK

    robot = Robot.load(robot_name, tool=tool)
    if targets is not None:
        segments, duration = file_segments(robot, targets, duration)
    else:
        duration = 10.0 if duration is None else duration
        segments = demo_segments(robot, duration)
    if not (np.isfinite(duration) and duration >= 10 * dt):
        raise ValueError(f"duration must be at least {10 * dt:g} s, got {duration!r}")
    q_start = home_configuration(robot)
    scene = Scene.default()  # the mounting plane; self-collision rows are on by default
    ik = StreamingIK(robot, q_start, dt=dt, scene=scene, **({} if solver is None else {"solver": solver}))
    sim = Simulator(robot, q_start, dt=dt, scene=scene)
    if viewer:
        try:
            sim.open_viewer()
        except ViewerUnavailable as exc:
            print(f"qpik demo: {exc}", file=sys.stderr)

    n_stream = int(round(duration / dt))
    log = _TickLog()
    progress = None if quiet else _Progress(n_stream, dt)
    wall = time.perf_counter()
    index = 0
    for tick in range(n_stream):
        t = tick * dt
        while index + 1 < len(segments) and t >= segments[index].end:
            index += 1
        seg = segments[index]
        log.record(ik, sim, seg.target(t - seg.start), index)
        if progress is not None:
            progress.update(tick + 1)
    if progress is not None:
        progress.close()
    ik.stop()
    final_target = log.targets[-1]
    stop_ticks, at_rest = 0, False
    while stop_ticks < int(round(MAX_STOP_TIME / dt)):
        cmd = log.record(ik, sim, final_target, len(segments))
        stop_ticks += 1
        if cmd.status == Status.AT_REST and last_commands_identical(log.q, 3):
            at_rest = True
            break
    wall = time.perf_counter() - wall
    sim.close_viewer()

    commands, measured = np.array(log.q), sim.history().q
    report = check_trajectory(robot, commands, q_start, dt=dt, scene=scene)
    seg_of_tick = np.array(log.segment)
    names = [s.name for s in segments] + ["stop"]
    statuses = {name: dict(Counter(s for s, k in zip(log.status, seg_of_tick) if k == i))
                for i, name in enumerate(names) if np.any(seg_of_tick == i)}
    smooth = np.isin(seg_of_tick, [i for i, s in enumerate(segments) if s.smooth])
    target_pos, target_rot = np.array([T[:3, 3] for T in log.targets]), np.array([T[:3, :3] for T in log.targets])
    cmd_pos, _ = robot.kinematics.fk_many(commands, robot.ee_frame)
    meas_pos, meas_rot = robot.kinematics.fk_many(measured, robot.ee_frame)
    meas_rot_err = np.array([np.linalg.norm(so3_log(a @ b.T)) for a, b in zip(target_rot[smooth], meas_rot[smooth])])
    result = DemoResult(
        robot=robot, q_start=q_start, commands=commands, measured=measured, target_positions=target_pos,
        commanded_positions=cmd_pos, measured_positions=meas_pos, segment_of_tick=seg_of_tick, segments=segments,
        report=report, statuses=statuses,
        command_position_error=Percentiles.of(np.array(log.position_error)[smooth]),
        command_orientation_error=Percentiles.of(np.array(log.orientation_error)[smooth]),
        measured_position_error=Percentiles.of(np.linalg.norm(meas_pos - target_pos, axis=1)[smooth]),
        measured_orientation_error=Percentiles.of(meas_rot_err),
        joint_tracking_error=float(np.abs(measured - commands).max()),
        segment_position_error={s.name: Percentiles.of(np.array(log.position_error)[seg_of_tick == i])
                                for i, s in enumerate(segments) if s.smooth and len(segments) > 1},
        solve_time=Percentiles.of(log.solve_time), step_time=Percentiles.of(log.step_time),
        at_rest=at_rest, stream_ticks=n_stream, stop_ticks=stop_ticks, wall_time=wall, status_of_tick=log.status)
    if out is not None:
        result.files = write_outputs(result, Path(out))
    return result


@dataclass
class _TickLog:
    q: list[np.ndarray] = field(default_factory=list)
    targets: list[np.ndarray] = field(default_factory=list)
    segment: list[int] = field(default_factory=list)
    status: list[str] = field(default_factory=list)
    position_error: list[float] = field(default_factory=list)
    orientation_error: list[float] = field(default_factory=list)
    solve_time: list[float] = field(default_factory=list)
    step_time: list[float] = field(default_factory=list)

    def record(self, ik: Any, sim: Any, target: np.ndarray, segment: int) -> Any:
        start = time.perf_counter()
        cmd = ik.step(target)
        self.step_time.append(time.perf_counter() - start)
        sim.step(cmd.q, cmd.dq)
        self.q.append(np.array(cmd.q, dtype=float))
        self.targets.append(target)
        self.segment.append(segment)
        self.status.append(str(cmd.status.value))
        self.position_error.append(float(cmd.position_error))
        self.orientation_error.append(float(cmd.orientation_error))
        self.solve_time.append(float(cmd.solve_time))
        return cmd


class _Progress:
    """Carriage-return progress bar on stderr, redrawn every 1 % of the ticks."""

    def __init__(self, total: int, dt: float, width: int = 40):
        self.total, self.dt, self.width = total, dt, width
        self.every = max(1, total // 100)

    def update(self, done: int) -> None:
        if done % self.every and done != self.total:
            return
        filled = int(self.width * done / self.total)
        sys.stderr.write(f"\rstreaming [{'#' * filled}{'.' * (self.width - filled)}] "
                         f"{100 * done / self.total:3.0f}%  {done * self.dt:5.2f}/{self.total * self.dt:.2f} s")
        sys.stderr.flush()

    def close(self) -> None:
        sys.stderr.write("\n")
        sys.stderr.flush()


# ---------------------------------------------------------------------------- outputs
def write_outputs(result: DemoResult, out: Path) -> list[Path]:
    """Plots (joints against limits, position–velocity, Cartesian path vs target), the
    command trajectory (``commands.csv``, :func:`qpik.io.save_joint_trajectory`) and the
    browser view (``view.html``, :func:`qpik.viewer.view`, hostile segments marked) in ``out``."""
    from qpik.io import save_joint_trajectory
    from qpik.plot import plot_distances, plot_joint_signals, plot_position_velocity
    from qpik.scene import Scene
    from qpik.viewer import view

    out.mkdir(parents=True, exist_ok=True)
    robot, q_start, commands, dt = result.robot, result.q_start, result.commands, result.report.dt
    return [save_joint_trajectory(out / "commands.csv", q_start, commands, dt=dt),
            plot_joint_signals(robot, q_start, commands, out / "joints.png", dt=dt),
            plot_position_velocity(robot, q_start, commands, out / "position_velocity.png", dt=dt),
            plot_cartesian(result, out / "cartesian.png"),
            plot_distances(robot, commands, out / "distances.png", dt=dt, scene=Scene.default()),
            view(robot, commands, q_start, dt=dt, report=result.report, statuses=result.status_of_tick, scene=Scene.default(),
                 targets=result.target_positions, target_times=dt * np.arange(1, len(commands) + 1),
                 segments=[(s.name, s.start, s.end) for s in result.segments if not s.smooth],
                 title=f"qpik demo: {robot.name}").save(out / "view.html")]


def plot_cartesian(result: DemoResult, path: Path) -> Path:
    """x, y, z (m) of the target, the command (fk(cmd.q)) and the simulated arm against time,
    segments shaded, plus the y–z view of the smooth part."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dt = result.report.dt
    t = dt * np.arange(1, len(result.commands) + 1)
    fig = plt.figure(figsize=(13, 8), constrained_layout=True)
    grid = fig.add_gridspec(3, 2, width_ratios=[2.2, 1])
    for axis, name in enumerate("xyz"):
        ax = fig.add_subplot(grid[axis, 0])
        ax.plot(t, result.target_positions[:, axis], color="0.6", lw=2.5, label="target")
        ax.plot(t, result.commanded_positions[:, axis], color="C0", lw=1.2, label="command fk(q_c)")
        ax.plot(t, result.measured_positions[:, axis], color="C3", lw=0.8, ls="--", label="simulated arm")
        for k, seg in enumerate(result.segments):
            if not seg.smooth:
                ax.axvspan(seg.start, seg.end, color="C1", alpha=0.12, lw=0, label="hostile" if k == 1 and axis == 0 else None)
        ax.set_ylabel(f"{name} (m)")
        if axis == 0:
            ax.set_title(f"{result.robot.description}: {result.robot.ee_frame} position")
            ax.legend(loc="upper right", fontsize=8)
    ax.set_xlabel("time (s)")
    ax = fig.add_subplot(grid[:, 1])
    smooth = np.isin(result.segment_of_tick, [i for i, s in enumerate(result.segments) if s.smooth])
    ax.plot(result.target_positions[smooth, 1], result.target_positions[smooth, 2], ".", color="0.6", ms=3, label="target")
    ax.plot(result.commanded_positions[smooth, 1], result.commanded_positions[smooth, 2], ".", color="C0", ms=1,
            label="command")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("y (m)")
    ax.set_ylabel("z (m)")
    ax.set_title("smooth part, y–z plane")
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
