"""Time-optimal jerk-limited rest-to-rest motion of a joint: the yardstick for step responses.

For a distance D with |v| ≤ V, |a| ≤ A, |jerk| ≤ J, the fastest rest-to-rest profile is the
classic 7-segment one. With the peak acceleration a_p = min(A, √(v_p J)) at peak velocity v_p,
one acceleration phase lasts v_p/a_p + a_p/J and covers half of v_p (v_p/a_p + a_p/J):

* D ≥ V (V/a_p + a_p/J): cruise at V, T = (V/a_p + a_p/J) + D/V;
* otherwise v_p < V solves D = v_p (v_p/a_p + a_p/J): with a_p = A,
  v_p = (−A²/J + √(A⁴/J² + 4 A D))/2 (valid when v_p ≥ A²/J), else v_p = (D √J / 2)^(2/3);
  T = 2 (v_p/a_p + a_p/J).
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


def time_optimal_joint_move(robot: Robot, q_from, q_to) -> float:
    """Duration (s) of the fastest jerk-limited joint-space move between two rest
    configurations under the safe constant limits (the slowest joint decides). On the FR3 the
    position-dependent velocity bounds are ignored, so this is a lower bound."""
    s = robot.safe_joint_limits
    times = rest_to_rest_time(np.asarray(q_to) - np.asarray(q_from), s.velocity_max, s.acceleration_max, s.jerk_max)
    return float(np.max(times))
