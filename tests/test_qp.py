"""The per-tick QP helpers (qpik.qp)."""

from __future__ import annotations

import numpy as np

from qpik.qp import smallest_singular_value


def test_closed_form_smallest_singular_value_matches_the_svd():
    rng = np.random.default_rng(7)
    for k in range(3000):
        J = rng.normal(size=(3, 7)) * rng.uniform(0.0, 1.0, size=(1, 7))
        if k % 3 == 0:  # rank-deficient: the stretched arm, two rows parallel, or one row only
            J[1] = 2.0 * J[0] if k % 2 else 0.0
        if k % 7 == 0:
            J = np.zeros((3, 7))
        reference = np.linalg.svd(J, compute_uv=False).min()
        assert abs(smallest_singular_value(np.ascontiguousarray(J)) - reference) < 1e-6, (k, reference)


def test_infeasible_problems_are_reported_as_such_and_feasible_ones_solved():
    """Both direct backends: contradictory rows (x₀ ≥ 1, x₁ ≥ −1 and x₀ + x₁ ≤ −1) give no
    solution and ``infeasible``; the controller then skips its backup solver. A feasible problem
    is solved and not flagged."""
    from qpik.qp import TickProblem, make_solver

    P, q = np.eye(2), np.zeros(2)
    A = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    for name in ("daqp", "osqp"):
        solver = make_solver(name, 2, 3, 2)
        bad = solver.solve(TickProblem(P, q, A, np.array([1.0, -1.0, -10.0]), np.array([10.0, 0.0, -1.0])))
        assert bad.z is None and bad.infeasible, (name, bad.status)
        solver = make_solver(name, 2, 3, 2)
        good = solver.solve(TickProblem(P, q, A, np.array([1.0, -10.0, -10.0]), np.array([10.0, 0.0, 5.0])))
        assert good.z is not None and not good.infeasible and abs(good.z[0] - 1.0) < 1e-6, (name, good.status)
