"""The result of :func:`qpik.offline.optimize_path`: a 1 kHz joint trajectory and its verdicts."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from qpik.offline.compliance import Excess


@dataclass
class OfflineResult:
    """A 1 kHz joint command stream for a Cartesian path, and how it was obtained.

    ``t`` (s, from the path start; ``t[0] = dt``), ``q``/``dq``/``ddq`` (N×7, rad, rad/s,
    rad/s²: the commands and their backward differences, as the robot sees them; ``q[0]``
    is the first command after ``q_start``; the last three commands are identical).
    ``position_deviation`` (m) and ``orientation_deviation`` (rad) per command: distance of
    ``fk(q[k])`` from the path (fixed mode: from the pose due at ``t[k]``; time-optimal:
    from the nearest point of the geometric path). ``ok`` is solver success AND the
    validator's ``report.ok`` AND both deviations within the requested tolerances."""

    mode: str
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    q_start: np.ndarray
    duration: float
    position_deviation: np.ndarray
    orientation_deviation: np.ndarray
    tolerance: tuple[float, float]
    solver: str
    status: str
    success: bool
    iterations: int
    build_time: float
    solve_time: float
    report: Any
    ok: bool
    message: str
    active_limits: list[str] = field(default_factory=list)
    excess: list[Excess] = field(default_factory=list)
    solves: int = 1
    blocks: int = 0  # fixed mode: blocks of constant jerk the path was optimised on (0: not reported)
    ticks_per_block: int = 0  # fixed mode: their length in 1 kHz ticks (the last one may be shorter)
    # time-optimal: the length parameter s ∈ [0, 1] of the curve at each command, and of each input pose
    path_parameter: np.ndarray | None = None
    pose_parameter: np.ndarray | None = None
    # fixed mode, when the given times cannot be followed within the tolerance: time stamps (s) for
    # the same poses that can (the given timing slowed uniformly, verified by a solve), or None
    suggested_times: np.ndarray | None = None

    @property
    def max_position_deviation(self) -> float:
        return _max(self.position_deviation)

    @property
    def rms_position_deviation(self) -> float:
        return _rms(self.position_deviation)

    @property
    def max_orientation_deviation(self) -> float:
        return _max(self.orientation_deviation)

    @property
    def rms_orientation_deviation(self) -> float:
        return _rms(self.orientation_deviation)

    @property
    def commands(self) -> np.ndarray:
        """The joint commands (N×7), alias of ``q``."""
        return self.q

    def summary(self) -> str:
        """A few human-readable lines: duration, deviation, solver, timing and verdicts."""
        verdict = "not run (no commands)" if self.report is None else (
            "ok" if getattr(self.report, "ok", False) else "VIOLATIONS")
        lines = [
            f"mode {self.mode}: {len(self.q)} commands at 1 kHz, duration {self.duration:.3f} s",
            f"deviation from the path: position max {self.max_position_deviation * 1e3:.4f} mm, "
            f"rms {self.rms_position_deviation * 1e3:.4f} mm; orientation max "
            f"{np.degrees(self.max_orientation_deviation):.4f} deg, rms {np.degrees(self.rms_orientation_deviation):.4f} deg "
            f"(tolerance {self.tolerance[0] * 1e3:g} mm, {np.degrees(self.tolerance[1]):g} deg)",
            f"solver {self.solver}: {self.status}, {self.iterations} iterations over {self.solves} solve(s); "
            f"build {self.build_time:.2f} s, solve {self.solve_time:.2f} s",
            f"validator: {verdict}; result {'ok' if self.ok else 'NOT ok'}",
        ]
        if self.suggested_times is not None:
            lines.append(f"suggested timing: the same poses over {self.suggested_times[-1] - self.suggested_times[0]:.3f} s "
                         f"(result.suggested_times) can be followed within the tolerance")
        if self.message:
            lines.append(self.message)
        return "\n".join(lines)


def _max(x: np.ndarray) -> float:
    """Largest entry (0 for an empty array)."""
    return float(np.max(x)) if len(x) else 0.0


def _rms(x: np.ndarray) -> float:
    """Root mean square (0 for an empty array)."""
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else 0.0
