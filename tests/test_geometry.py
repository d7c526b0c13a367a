"""The written-out rotation products of qpik.geometry against numpy."""

from __future__ import annotations

import numpy as np

from qpik.geometry import relative_rotation_log, rotation_product, so3_exp, so3_log


def test_written_out_rotation_products_equal_numpy():
    rng = np.random.default_rng(3)
    for _ in range(500):
        Ra, Rb = so3_exp(rng.normal(size=3) * 2.0), so3_exp(rng.normal(size=3) * 2.0)
        Ta = np.eye(4)
        Ta[:3, :3] = Ra  # a non-contiguous 3×3 view, as the kernels pass slices of poses
        assert np.allclose(rotation_product(Ra, Rb), Ra @ Rb, atol=1e-15)
        assert np.allclose(relative_rotation_log(Ta[:3, :3], Rb), so3_log(Ra @ Rb.T), atol=1e-12)
