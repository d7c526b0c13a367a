"""Recommended torque and torque-rate limits as rows on the next command.

τ_jd = M(q) ddq + C(q, dq) dq (gravity excluded, as the robot reports it). At the next
command ddq' = a + Δ/dt², so with M and the bias h = C dq evaluated at the prediction,

    τ' ≈ τ_free + (M/dt²) Δ,   τ_free = M a + h(q₀, v + a dt),

and both recommended conditions are one interval per joint:
``max(−τ_max, τ_k − τ̇_max dt) ≤ τ' ≤ min(τ_max, τ_k + τ̇_max dt)``. These are recommended,
not necessary: the QP enforces them softly (a slack with a large weight), so they never make
the problem infeasible, and the controller reports when they were relaxed.
"""

from __future__ import annotations

import numba


@numba.njit(cache=True)
def torque_rows(M_upper, free, torque_prev, torque_max, torque_rate_max, dt, rows, lower, upper):
    """Write ``rows`` = M/dt² (Nm per rad; M symmetric, read from its upper triangle as
    Pinocchio's CRBA fills it) and the bounds (Nm) so that ``lower ≤ rows Δ ≤ upper``.

    ``free`` = τ_free (Nm) = RNEA(q₀, v + a dt, a) without gravity; ``torque_prev`` = τ_k."""
    n = free.shape[0]
    inv = 1.0 / (dt * dt)
    for r in range(n):
        for c in range(n):
            rows[r, c] = (M_upper[r, c] if r <= c else M_upper[c, r]) * inv
        lower[r] = max(-torque_max[r], torque_prev[r] - torque_rate_max[r] * dt) - free[r]
        upper[r] = min(torque_max[r], torque_prev[r] + torque_rate_max[r] * dt) - free[r]
