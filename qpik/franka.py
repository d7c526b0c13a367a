"""Bridge to a real robot through pylibfranka (optional extra: ``pip install 'qpik[franka]'``).

:func:`run_path` streams a Cartesian path into :class:`qpik.stream.StreamingIK` inside
pylibfranka's external joint position control loop::

    robot   = pylibfranka.Robot(ip, RealtimeConfig.kEnforce)
    control = robot.start_joint_position_control(ControllerMode.JointImpedance)
    loop:   state, period = control.readOnce()
            cmd = ik.step(target(t), q_d=state.q_d, dq_d=state.dq_d, ddq_d=state.ddq_d,
                          period=period.to_sec())
            control.writeOnce(JointPositions(cmd.q))

* The controller starts at rest at ``state.q_d`` of the first read (the robot's desired
  position, which an idle robot holds at its measured position; libfranka's own motion
  generators start from it too), so the first command satisfies the start condition
  (``q = q_c``). On that first tick the controller's own state is used (the robot has not
  run a cycle of this motion yet); afterwards every tick
  hands the controller the robot's reported previous desired state and the measured period,
  so after lost packets (period 2 ms or more, desired state extrapolated by the robot at
  constant acceleration) it continues from what the robot actually executed.
* The target of each tick is the path sampled at the robot's time ``t`` (the sum of the
  measured periods since the first read): positions interpolated linearly, orientations
  along the geodesic (:class:`PathSampler`); before the first sample the first pose, after
  the last the last pose.
* At the end of the path (or when ``stop_requested()`` returns true) ``ik.stop()`` is
  called and the loop keeps stepping; the motion is finished (``motion_finished = True``)
  only when the controller is at rest and the last three commands written are identical,
  since the robot repeats the final command and rejects a finish while moving.
* The robot's exceptions (``ControlException``, ``NetworkException``, …) are caught at the
  loop boundary and returned in :class:`FrankaRunResult` with the ticks run and the statuses
  seen; they never escape :func:`run_path`.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from types import ModuleType
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from qpik.errors import QpikError
from qpik.geometry import so3_exp, so3_log, validate_pose
from qpik.paths import jump_intervals

if TYPE_CHECKING:
    from qpik.robot import Robot

#: pylibfranka's exception types (those present in the installed module are caught)
FRANKA_EXCEPTIONS = ("ControlException", "CommandException", "NetworkException", "RealtimeException",
                     "InvalidOperationException", "FrankaException")
#: nominal control period of the FCI (s)
CONTROL_PERIOD = 1e-3


class FrankaUnavailable(QpikError):
    """pylibfranka (the optional extra ``qpik[franka]``) is not installed."""


def load_pylibfranka() -> ModuleType:
    """Import pylibfranka, or raise :class:`FrankaUnavailable` saying how to install it."""
    try:
        import pylibfranka
    except ImportError as exc:
        raise FrankaUnavailable(f"pylibfranka is not installed ({exc}); install the optional extra: "
                                "pip install 'qpik[franka]'") from None
    return pylibfranka


class PathSampler:
    """A Cartesian path ``(times (N,) s, poses (N, 4, 4))`` as a function of time.

    Between samples k and k+1, with s = (t − t_k) / (t_{k+1} − t_k)::

        p(t) = (1 − s) p_k + s p_{k+1},   R(t) = exp(s · log(R_{k+1} R_kᵀ)) R_k

    Before ``times[0]`` the first pose is held, after ``times[-1]`` the last one. With
    ``jump_speed = (v, ω)`` (m/s, rad/s; the robot's Cartesian velocity limits), an interval
    crossed faster than that is a jump (:func:`qpik.paths.jump_intervals`, as ``qpik stream``
    reads a file): p_k is held until t_{k+1}, where the target jumps."""

    def __init__(self, times: Any, poses: Any, jump_speed: tuple[float, float] | None = None):
        t = np.asarray(times, dtype=float)
        if t.ndim != 1 or len(t) == 0 or not np.all(np.isfinite(t)):
            raise ValueError(f"times must be a non-empty 1-D array of finite seconds, got shape {t.shape}")
        if np.any(np.diff(t) <= 0):
            raise ValueError("times must be strictly increasing")
        p = np.asarray(poses, dtype=float)
        if p.shape != (len(t), 4, 4):
            raise ValueError(f"poses must have shape ({len(t)}, 4, 4), got {p.shape}")
        self.times = t
        self.poses = np.array([validate_pose(T) for T in p])
        self.jumps = np.zeros(max(len(t) - 1, 0), bool)
        if jump_speed is not None and len(t) > 1:
            self.jumps[jump_intervals(t, self.poses, jump_speed)] = True

    @property
    def start(self) -> float:
        return float(self.times[0])

    @property
    def end(self) -> float:
        return float(self.times[-1])

    def __call__(self, t: float) -> np.ndarray:
        """The target pose (4×4) at time ``t`` (s)."""
        times = self.times
        if t <= times[0]:
            return self.poses[0].copy()
        if t >= times[-1]:
            return self.poses[-1].copy()
        k = int(np.searchsorted(times, t, side="right")) - 1
        if self.jumps[k]:
            return self.poses[k].copy()
        s = (t - times[k]) / (times[k + 1] - times[k])
        a, b = self.poses[k], self.poses[k + 1]
        out = np.eye(4)
        out[:3, 3] = (1.0 - s) * a[:3, 3] + s * b[:3, 3]
        out[:3, :3] = so3_exp(s * so3_log(b[:3, :3] @ a[:3, :3].T)) @ a[:3, :3]
        return out


@dataclass
class FrankaRunResult:
    """Outcome of :func:`run_path`.

    ``finished``: the motion was finished at rest (``motion_finished`` written);
    ``error``: ``"<ExceptionType>: message"`` of the robot's exception, or of the bridge's own
    failure to come to rest, else None; ``ticks``: commands written; ``lost_cycles``: robot
    cycles without a command of ours (Σ round(period / 1 ms) − 1); ``statuses``: count of each
    :class:`qpik.stream.Status` value; ``commands`` (ticks, 7) rad as written; ``periods``
    (ticks,) s as measured (0 on the first read); ``solve_times`` (ticks,) s."""

    finished: bool = False
    error: str | None = None
    ticks: int = 0
    lost_cycles: int = 0
    statuses: dict[str, int] = field(default_factory=dict)
    q_start: np.ndarray | None = None
    commands: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))
    periods: np.ndarray = field(default_factory=lambda: np.zeros(0))
    solve_times: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def ok(self) -> bool:
        return self.finished and self.error is None

    def summary(self) -> str:
        statuses = ", ".join(f"{k} {v}" for k, v in sorted(self.statuses.items())) or "none"
        verdict = "finished at rest" if self.ok else f"ABORTED: {self.error}"
        solve = (f"; solve time p50 {1e6 * np.percentile(self.solve_times, 50):.0f} µs, max "
                 f"{1e6 * self.solve_times.max():.0f} µs" if len(self.solve_times) else "")
        return (f"{verdict}; {self.ticks} ticks, {self.lost_cycles} lost cycles{solve}\n"
                f"statuses: {statuses}")


def run_path(robot_ip: str, times: Any, poses: Any, robot: "Robot", *, franka: Any = None,
             frame: str | None = None, solver: str | None = None, realtime: bool = True,
             stop_requested: Callable[[], bool] | None = None, max_stop_time: float = 5.0,
             on_start: Callable[[Any], None] | None = None,
             on_tick: Callable[[int, Any], None] | None = None) -> FrankaRunResult:
    """Drive the robot at ``robot_ip`` along the Cartesian path (``times`` s, ``poses`` 4×4 in
    the base frame, of ``frame``, default ``robot.ee_frame``) with :class:`StreamingIK`; see
    the module docstring. ``franka`` is the pylibfranka module (default: imported; tests pass a
    stand-in). ``solver`` None keeps StreamingIK's default QP solver. ``realtime=False`` uses
    ``RealtimeConfig.kIgnore``. If the controller is not at rest ``max_stop_time`` s after
    ``stop()``, the motion is stopped with ``robot.stop()`` and reported as an error. Bad
    arguments raise ValueError/QpikError before connecting.

    Every tick the loop hands the path's pose to ``ik.set_target`` and calls ``ik.step()``
    without a target, so other threads can drive it: ``times=poses=None`` has no path —
    ``on_start(ik)`` is called once the controller exists (e.g. to start a
    :class:`qpik.live.PolicyThread` that calls ``ik.set_target(pose, stamp=t)``), the arm
    holds its start pose until a target arrives, and the motion ends when ``stop_requested()``
    returns true. ``on_tick(k, command)`` is called with each tick's
    :class:`qpik.stream.Command` before it is written (k counts commands, from 0; keep it
    cheap: it runs inside the 1 ms cycle)."""
    if times is None and poses is None:
        if stop_requested is None:
            raise ValueError("without a path, stop_requested is needed to end the motion")
        sampler = None
    else:
        c = robot.cartesian_limits
        sampler = PathSampler(times, poses, (c.translation_velocity_max, c.rotation_velocity_max))
    if not (math.isfinite(max_stop_time) and max_stop_time > 0):
        raise ValueError(f"max_stop_time must be a positive number of seconds, got {max_stop_time!r}")
    franka = load_pylibfranka() if franka is None else franka
    errors = tuple(getattr(franka, name) for name in FRANKA_EXCEPTIONS if hasattr(franka, name))
    result = FrankaRunResult()
    log = _Log()
    handle = None
    try:
        config = franka.RealtimeConfig.kEnforce if realtime else franka.RealtimeConfig.kIgnore
        handle = franka.Robot(robot_ip, config)
        control = handle.start_joint_position_control(franka.ControllerMode.JointImpedance)
        _control_loop(control, franka, robot, sampler, frame, solver, stop_requested, max_stop_time, result, log,
                      on_start, on_tick)
        if not result.finished and result.error is not None:
            _stop_quietly(handle, errors)
    except errors as exc:
        result.error = f"{type(exc).__name__}: {exc}"
    except BaseException:
        if handle is not None:
            _stop_quietly(handle, errors)
        raise
    finally:
        log.fill(result)
    return result


@dataclass
class _Log:
    commands: list[np.ndarray] = field(default_factory=list)
    periods: list[float] = field(default_factory=list)
    solve_times: list[float] = field(default_factory=list)
    statuses: Counter = field(default_factory=Counter)

    def fill(self, result: FrankaRunResult) -> None:
        result.ticks = len(self.commands)
        result.commands = np.array(self.commands).reshape(-1, 7)
        result.periods = np.array(self.periods)
        result.solve_times = np.array(self.solve_times)
        result.statuses = dict(self.statuses)
        result.lost_cycles = int(sum(max(0, round(p / CONTROL_PERIOD) - 1) for p in self.periods))


def _control_loop(control: Any, franka: Any, robot: "Robot", sampler: PathSampler | None, frame: str | None,
                  solver: str | None, stop_requested: Callable[[], bool] | None, max_stop_time: float,
                  result: FrankaRunResult, log: _Log, on_start: Callable[[Any], None] | None = None,
                  on_tick: Callable[[int, Any], None] | None = None) -> None:
    from qpik.stream import StreamingIK

    state, _ = control.readOnce()
    q_start = np.array(state.q_d, dtype=float)
    result.q_start = q_start
    ik = StreamingIK(robot, q_start, dt=CONTROL_PERIOD, frame=frame, **({} if solver is None else {"solver": solver}))
    t, dt, stop_time = (0.0 if sampler is None else sampler.start), 0.0, None
    ik.set_target(ik.kin.fk(q_start, ik.frame) if sampler is None else sampler(t))
    if on_start is not None:
        on_start(ik)
    cmd = ik.step()  # first tick: the controller's own rest state at q_start
    while True:
        q = np.array(cmd.q, dtype=float)
        log.commands.append(q)
        log.periods.append(dt)
        log.solve_times.append(float(cmd.solve_time))
        log.statuses[str(cmd.status.value)] += 1
        if on_tick is not None:
            on_tick(len(log.commands) - 1, cmd)
        if stop_time is None and ((sampler is not None and t >= sampler.end)
                                  or (stop_requested is not None and stop_requested())):
            ik.stop()
            stop_time = t
        out = franka.JointPositions(q.tolist())
        finish = stop_time is not None and ik.at_rest and last_commands_identical(log.commands, 3)
        out.motion_finished = finish
        control.writeOnce(out)
        if finish:
            result.finished = True
            return
        if stop_time is not None and t - stop_time > max_stop_time:
            result.error = f"controller not at rest {max_stop_time:g} s after stop(); motion stopped with robot.stop()"
            return
        state, period = control.readOnce()
        dt = float(period.to_sec())
        t += dt
        if sampler is not None:
            ik.set_target(sampler(t))
        cmd = ik.step(q_d=np.asarray(state.q_d, dtype=float), dq_d=np.asarray(state.dq_d, dtype=float),
                      ddq_d=np.asarray(state.ddq_d, dtype=float), period=dt)


def last_commands_identical(commands: list[np.ndarray], n: int = 3) -> bool:
    """Whether the last ``n`` commands are bit-identical (the robot repeats the final command)."""
    return len(commands) >= n and all(np.array_equal(commands[-1], c) for c in commands[-n:-1])


def _stop_quietly(handle: Any, errors: tuple[type, ...]) -> None:
    try:
        handle.stop()
    except errors:
        pass
