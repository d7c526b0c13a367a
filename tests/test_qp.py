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
