"""Preview: the null space of a streamed path whose future the caller knows.

A per-tick controller cannot anticipate: where a path needs the arm's redundancy ahead of
time (start swinging the elbow before a joint reaches its acceleration limit), it only meets
the limit and falls behind (README, "Lag figures are distributions"). When the caller knows
the path the targets will follow — a planned motion streamed with live corrections, say —
:class:`Preview` optimises it once, before the motion, with the offline optimiser
(:func:`qpik.offline.optimize_path`, fixed mode: every limit, the tolerance tube), and the
streaming controller takes that joint trajectory as its time-varying posture: the posture law
of :mod:`qpik.tick_kernel` becomes the third-order tracking law

    jerk_des = j*(k) − 3ω (a − a*(k−1)) − 3ω² (v − v*(k−1)) − ω³ (q − q*(k−1))   (rad/s³)

on the trajectory's 1 kHz backward differences (q*, v*, a*, j*: rad, rad/s, rad/s², rad/s³;
ω the posture bandwidth, rad/s), which lands exactly on the trajectory's next command when the
arm is on it. It only fills the null space (the posture weight is 10⁻⁴ of the task's): the
Cartesian target still decides the pose, so a target that leaves the preview is tracked as
without one; every row and the certified stop are unchanged, so a wrong preview costs lag,
never a limit.

Timing: the k-th ``step()`` (k = 0, 1, …; with variable periods: the controller clock of the
step minus one period, in ticks) is expected to carry the path's pose at ``times[0] + k·dt``
— the path streamed at 1 kHz from its first pose, as :func:`qpik.playback.playback` does.
Step k's command then corresponds to the trajectory's command k (command 0: the start).
After the path's end the posture holds the trajectory's final configuration.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numba
import numpy as np

from qpik.geometry import relative_rotation_log, so3_exp_kernel, so3_log

if TYPE_CHECKING:
    from qpik.offline.result import OfflineResult
    from qpik.robot import Robot

# rows of the table handed to the compiled tick per step: the state the arm should be in
# before the step and the jerk of the step's command
P_Q, P_V, P_A, P_JERK, P_SHARE = range(5)
PREVIEW_ROWS = 5
#: the caller's target this far off the previewed path (m; rotation counted at ROTATION_LEVER
#: m per rad) still takes the full previewed posture; from FADE_END on none (linear between):
#: a target that left the path gets the controller's own posture law back
FADE_START, FADE_END, ROTATION_LEVER = 2e-3, 10e-3, 0.1


class Preview:
    """The joint trajectory a streamed path is expected to follow (module doc).

    ``Preview.optimise(robot, q_start, times, poses)`` builds it with the offline optimiser;
    ``Preview(q_start, commands, dt)`` takes a 1 kHz joint trajectory the caller already has
    (``commands``: (n, 7) rad, command m at ``(m + 1)·dt`` after the start, as
    :attr:`qpik.offline.OfflineResult.q`). ``result``: the optimiser's result, when built by it."""

    def __init__(self, q_start: Any, commands: Any, dt: float = 1e-3, path: Any = None,
                 result: "OfflineResult | None" = None):
        q_start = np.asarray(q_start, dtype=float)
        commands = np.asarray(commands, dtype=float)
        if q_start.shape != (7,) or commands.ndim != 2 or commands.shape[1] != 7 or len(commands) < 1:
            raise ValueError(f"a preview needs q_start (7,) and commands (n, 7), got {q_start.shape} and "
                             f"{commands.shape}")
        if not (np.all(np.isfinite(q_start)) and np.all(np.isfinite(commands))):
            raise ValueError("a preview's joint trajectory must be finite")
        self.dt, self.result = float(dt), result
        q = np.vstack([q_start[None], commands])  # q[m]: command m, q[0] the start (at rest)
        v = np.zeros_like(q)
        v[1:] = np.diff(q, axis=0) / dt
        a = np.zeros_like(q)
        a[1:] = np.diff(v, axis=0) / dt
        jerk = np.zeros_like(q)
        jerk[1:] = np.diff(a, axis=0) / dt
        self.q, self.v, self.a, self.jerk = q, v, a, jerk
        self.ticks = len(q)
        self.path = self.deviation = None
        if path is not None:
            self.path = np.asarray(path, dtype=float)
            if self.path.shape != (self.ticks, 4, 4):
                raise ValueError(f"a preview's path must be ({self.ticks}, 4, 4), got {self.path.shape}")

    @classmethod
    def optimise(cls, robot: "Robot", q_start: Any, times: Any, poses: Any, dt: float = 1e-3,
                 **options: Any) -> "Preview":
        """Optimise the timed path (``times`` (N,) s, ``poses`` N×4×4 in the base frame, from rest
        at ``q_start``) with :func:`qpik.offline.optimize_path` in fixed mode (``options`` are
        passed on) and preview its commands (:meth:`from_result`). Raises
        :class:`qpik.offline.PathUnreachable` like the optimiser."""
        from qpik.offline import optimize_path

        options.setdefault("verbose", False)
        result = optimize_path(robot, poses, q_start, times=times, mode="fixed", **options)
        return cls.from_result(robot, q_start, times, poses, result, dt)

    @classmethod
    def from_result(cls, robot: "Robot", q_start: Any, times: Any, poses: Any, result: "OfflineResult",
                    dt: float = 1e-3) -> "Preview":
        """The preview of a fixed-mode result of the timed path (``times``, ``poses``), with its
        deviation from the path's C² curve (:class:`qpik.offline.curve.CartesianCurve`, the one
        the optimiser tracked) at every tick, for :meth:`aim`. Raises ``ValueError`` when the
        result breaks a necessary condition (the validator's verdict: it cannot guide a stream
        that must keep them)."""
        from qpik.offline.curve import CartesianCurve

        if not result.report.ok:
            raise ValueError(f"preview: the offline trajectory breaks a necessary condition "
                             f"({', '.join(c.name for c in result.report.failed() if c.kind != 'recommended')}); no preview")
        times = np.asarray(times, dtype=float)
        due = CartesianCurve.timed(times, np.asarray(poses, dtype=float))(times[0] + dt * np.arange(len(result.q) + 1))
        preview = cls(q_start, result.q, dt, due, result)
        preview.set_deviation(robot)
        return preview

    def set_deviation(self, robot: "Robot") -> None:
        """The trajectory's deviation from the path at every tick (for :meth:`aim`): position
        p_fk − p_path (m) and rotation R_fk R_pathᵀ, from ``robot``'s forward kinematics."""
        position, rotation = robot.kinematics.fk_many(self.q, robot.ee_frame)
        deviation = np.zeros((self.ticks, 4, 4))
        deviation[:, 3, 3] = 1.0
        deviation[:, :3, 3] = position - self.path[:, :3, 3]
        deviation[:, :3, :3] = np.einsum("nij,nkj->nik", rotation, self.path[:, :3, :3])
        self.deviation = deviation
        self.deviation_log = np.array([so3_log(R) for R in deviation[:, :3, :3]])

    def aim(self, k: int, target: np.ndarray, out: np.ndarray) -> float:
        """The pose step ``k`` aims at for the caller's ``target`` into ``out`` (4×4): the
        target moved by the optimised trajectory's deviation from the path at that tick,
        p + (p_fk − p_path), (R_fk R_pathᵀ) R — on the path, exactly the trajectory's pose
        (the stream then follows it to rounding); off it, the caller's offset from the path on
        top of it. Without a deviation table, the target itself. Returns how far ``out`` is
        from the trajectory's pose (m, rotation at ROTATION_LEVER m per rad): the caller's
        offset from the path (0 without a deviation table: no path to be off)."""
        if self.deviation is None:
            out[:, :] = target
            return 0.0
        i = min(max(k, 0), self.ticks - 1)
        d = self.deviation[i]
        out[:3, :3] = d[:3, :3] @ target[:3, :3]
        out[:3, 3] = target[:3, 3] + d[:3, 3]
        out[3] = (0.0, 0.0, 0.0, 1.0)
        p = self.path[i]
        return float(np.linalg.norm(target[:3, 3] - p[:3, 3])
                     + ROTATION_LEVER * np.linalg.norm(relative_rotation_log(target[:3, :3], p[:3, :3])))

    def write(self, k: int, target: np.ndarray, out: np.ndarray, aim: np.ndarray) -> None:
        """The posture table of step ``k`` for the caller's ``target`` (4×4) into ``out``
        (PREVIEW_ROWS, 7) and the pose the step aims at into ``aim`` (4×4).

        Rows P_Q, P_V, P_A: the trajectory's state before the step (command k − 1; the start
        for k ≤ 0); P_JERK: the jerk of its command k (0 past the end: the final configuration
        is held at rest); P_SHARE (all entries equal): the share s of the previewed posture in
        the posture law, 1 while ``target`` is within FADE_START of the previewed path (m; its
        rotation counted at ROTATION_LEVER m per rad), falling linearly to 0 at FADE_END.
        ``aim``: the target moved by s × the trajectory's deviation from the path at that tick,
        p + s (p_fk − p_path), exp(s log(R_fk R_pathᵀ)) R — on the path, exactly the
        trajectory's pose (the stream then follows it to rounding); a little off it, the
        caller's offset from the path on top of it; far off, the target itself. Without a path
        (a preview built from commands alone) s = 1 and the target is aimed at as it is."""
        if self.deviation is None:
            _write_table(k, self.q, self.v, self.a, self.jerk, out)
            out[P_SHARE] = 1.0
            aim[:, :] = target
            return
        _write(k, np.ascontiguousarray(target, dtype=float), self.q, self.v, self.a, self.jerk, self.path,
               self.deviation, self.deviation_log, out, aim)


@numba.njit(cache=True)
def _write_table(k, q, v, a, jerk, out):
    """Rows P_Q, P_V, P_A, P_JERK of step k (see :meth:`Preview.write`)."""
    last = q.shape[0] - 1
    before = min(max(k - 1, 0), last)
    out[P_Q], out[P_V], out[P_A] = q[before], v[before], a[before]
    if 0 < k <= last:
        out[P_JERK] = jerk[k]
    else:
        out[P_JERK] = 0.0


@numba.njit(cache=True)
def _write(k, target, q, v, a, jerk, path, deviation, deviation_log, out, aim):
    """:meth:`Preview.write` with a path, compiled (one call per tick)."""
    _write_table(k, q, v, a, jerk, out)
    i = min(max(k, 0), q.shape[0] - 1)
    p = path[i]
    dp = target[:3, 3] - p[:3, 3]
    dr = relative_rotation_log(target[:3, :3], p[:3, :3])
    off = math.sqrt(dp[0] ** 2 + dp[1] ** 2 + dp[2] ** 2) + ROTATION_LEVER * math.sqrt(dr[0] ** 2 + dr[1] ** 2 + dr[2] ** 2)
    share = min(1.0, max(0.0, (FADE_END - off) / (FADE_END - FADE_START)))
    out[P_SHARE] = share
    aim[:, :] = target
    if share > 0.0:
        aim[:3, 3] += share * deviation[i, :3, 3]
        aim[:3, :3] = so3_exp_kernel(share * deviation_log[i]) @ np.ascontiguousarray(target[:3, :3])
