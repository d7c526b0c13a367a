"""Time-optimal jerk-limited rest-to-rest motion of a joint: the yardstick for step responses.

For a distance D with |v| ≤ V, |a| ≤ A, |jerk| ≤ J, the fastest rest-to-rest profile is the
classic 7-segment one. With the peak acceleration a_p = min(A, √(v_p J)) at peak velocity v_p,
one acceleration phase lasts v_p/a_p + a_p/J and covers half of v_p (v_p/a_p + a_p/J):

* D ≥ V (V/a_p + a_p/J): cruise at V, T = (V/a_p + a_p/J) + D/V;
* otherwise v_p < V solves D = v_p (v_p/a_p + a_p/J): with a_p = A,
  v_p = (−A²/J + √(A⁴/J² + 4 A D))/2 (valid when v_p ≥ A²/J), else v_p = (D √J / 2)^(2/3);
  T = 2 (v_p/a_p + a_p/J).

On the FR3 the velocity bounds depend on the position (spec, "Limits for Franka Research 3":
the bound towards a limit shrinks as the joint nears it), which the profile above ignores.
:func:`position_bounded_time` is the other half of a lower bound: the fastest move under
|v| ≤ v(q) (the bound in the direction of motion) and |a| ≤ A with the jerk ignored — a
phase-plane pass on the joint's own coordinate, u = v² ≤ v(q)², |du/dq| ≤ 2A, forward from
rest and backward to rest, T = ∫ dq/√u. Both ignore something, so the larger is a lower
bound too.
"""

from __future__ import annotations

import numpy as np

from qpik.robot import Robot


def rest_to_rest_time(distance, velocity, acceleration, jerk) -> np.ndarray:
    """Minimal duration (s) of a jerk-limited rest-to-rest move; vectorised over joints."""
    D = np.abs(np.asarray(distance, dtype=float))
    V, A, J = (np.asarray(x, dtype=float) for x in (velocity, acceleration, jerk))
    a_cruise = np.minimum(A, np.sqrt(V * J))
    ramp = V / a_cruise + a_cruise / J
    cruise_time = ramp + D / V
    v_a = (-A * A / J + np.sqrt((A * A / J) ** 2 + 4.0 * A * D)) / 2.0
    v_j = (D * np.sqrt(J) / 2.0) ** (2.0 / 3.0)
    v_peak = np.where(v_a >= A * A / J, v_a, v_j)
    a_peak = np.minimum(A, np.sqrt(v_peak * J))
    short_time = np.where(D > 0, 2.0 * (v_peak / np.maximum(a_peak, 1e-300) + a_peak / J), 0.0)
    return np.where(D >= V * ramp, cruise_time, short_time)


def time_optimal_joint_move(robot: Robot, q_from, q_to, position_dependent: bool = False) -> float:
    """Duration (s) of the fastest jerk-limited joint-space move between two rest
    configurations under the safe constant limits (the slowest joint decides). On the FR3 the
    position-dependent velocity bounds are ignored, so this is a lower bound; with
    ``position_dependent`` the larger of it and :func:`position_bounded_time` (still a lower
    bound, closer to the true optimum where the bounds bind)."""
    s = robot.safe_joint_limits
    times = rest_to_rest_time(np.asarray(q_to) - np.asarray(q_from), s.velocity_max, s.acceleration_max, s.jerk_max)
    if position_dependent:
        times = np.maximum(times, position_bounded_time(robot, q_from, q_to))
    return float(np.max(times))


def position_bounded_time(robot: Robot, q_from, q_to, samples: int = 2000) -> np.ndarray:
    """Per joint (7,): the fastest rest-to-rest move from q_from to q_to (rad) under the safe
    position-dependent velocity bounds and the safe acceleration limit, jerk ignored (module
    doc), on ``samples`` positions along each joint's way."""
    q_from, q_to = np.asarray(q_from, dtype=float), np.asarray(q_to, dtype=float)
    accel = robot.safe_joint_limits.acceleration_max
    fraction = np.linspace(0.0, 1.0, samples)[:, None]
    path = q_from + fraction * (q_to - q_from)  # (samples, 7): each joint on its own way
    lower, upper = robot.velocity_bounds(path, safe=True)
    bound = np.where(q_to > q_from, upper, -lower)
    step = np.abs(q_to - q_from) / (samples - 1)
    u = bound**2
    u[0] = u[-1] = 0.0
    for k in range(1, samples):
        u[k] = np.minimum(u[k], u[k - 1] + 2.0 * accel * step)
    for k in range(samples - 2, -1, -1):
        u[k] = np.minimum(u[k], u[k + 1] + 2.0 * accel * step)
    speed = np.sqrt(u)
    mean = 0.5 * (speed[1:] + speed[:-1])
    with np.errstate(divide="ignore", invalid="ignore"):  # a joint that does not move: no cells
        cells = np.where(step > 0, step / mean, 0.0)
    return cells.sum(axis=0)
