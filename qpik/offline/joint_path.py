"""The joint path q(s) of a geometric Cartesian path: IK at dense path samples, then a cubic spline.

The path parameter ``s ∈ [0, 1]`` is the normalised length (translation + 0.1 m/rad ×
rotation) of the C² curve through the given poses (:class:`qpik.offline.curve.GeometricCurve`),
so the joint path does not depend on how the input sampled that curve. The curve is
sampled at ``n + 1`` equidistant values ``s_i``, the IK chain (:func:`qpik.offline.seed.ik_chain`, continuous from ``q_start``)
gives ``q_i``, and a not-a-knot cubic spline through ``(s_i, q_i)`` gives ``q(s)`` with
``q′``, ``q″`` continuous and ``q‴`` piecewise constant (constant on each ``[s_i, s_{i+1}]``).
Between the samples ``fk(q(s))`` leaves the curve by the spline's interpolation error,
measured by :meth:`JointPath.path_deviation`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from qpik.geometry import so3_log
from qpik.offline.curve import GeometricCurve
from qpik.offline.errors import PathUnreachable
from qpik.offline.seed import ik, ik_chain, seed_bounds

if TYPE_CHECKING:
    from qpik.robot import Robot


class CubicSpline:
    """Not-a-knot cubic spline through ``(x_i, y_i)`` (x strictly increasing, y (n+1)×d).

    On piece ``i`` with ``t = x − x_i``, ``h_i = x_{i+1} − x_i`` and second derivatives
    ``M_i`` at the knots::

        y(t) = y_i + b_i t + M_i t²/2 + (M_{i+1} − M_i) t³/(6 h_i),
        b_i  = (y_{i+1} − y_i)/h_i − h_i (2 M_i + M_{i+1})/6.

    ``M`` solves the continuity of y′ at the interior knots,
    ``h_{i−1} M_{i−1} + 2(h_{i−1} + h_i) M_i + h_i M_{i+1} = 6 (slope_i − slope_{i−1})``, and the
    not-a-knot conditions (y‴ continuous at ``x_1`` and ``x_{n−1}``), which give
    ``M_0 = (1 + h_0/h_1) M_1 − (h_0/h_1) M_2`` and its mirror for ``M_n``; substituted into
    the first and last interior rows they leave a tridiagonal system for ``M_1 … M_{n−1}``,
    solved by forward elimination and back substitution (O(n), no dense solve)."""

    def __init__(self, x: np.ndarray, y: np.ndarray):
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if x.ndim != 1 or len(x) < 4 or np.any(np.diff(x) <= 0) or y.shape[0] != len(x):
            raise ValueError("CubicSpline needs ≥ 4 strictly increasing knots and one row of y per knot")
        n = len(x) - 1
        h = np.diff(x)
        slope = np.diff(y, axis=0) / h[:, None]
        lower, diag, upper = h[1:-1].copy(), 2 * (h[:-1] + h[1:]), h[1:-1].copy()  # rows i = 1 … n−1
        rhs = 6 * np.diff(slope, axis=0)
        diag[0] += h[0] * (1 + h[0] / h[1])
        upper[0] -= h[0] ** 2 / h[1]
        diag[-1] += h[-1] * (1 + h[-1] / h[-2])
        lower[-1] -= h[-1] ** 2 / h[-2]
        for i in range(1, n - 1):  # forward elimination
            w = lower[i - 1] / diag[i - 1]
            diag[i] -= w * upper[i - 1]
            rhs[i] -= w * rhs[i - 1]
        inner = np.empty_like(rhs)
        inner[-1] = rhs[-1] / diag[-1]
        for i in range(n - 3, -1, -1):  # back substitution
            inner[i] = (rhs[i] - upper[i] * inner[i + 1]) / diag[i]
        M = np.empty_like(y)
        M[1:n] = inner
        M[0] = (1 + h[0] / h[1]) * inner[0] - h[0] / h[1] * inner[1]
        M[n] = (1 + h[-1] / h[-2]) * inner[-1] - h[-1] / h[-2] * inner[-2]
        self.x, self.y, self.h, self.M = x, y, h, M
        self.b = slope - h[:, None] * (2 * M[:-1] + M[1:]) / 6
        self.d3 = np.diff(M, axis=0) / h[:, None]  # y‴ on each piece

    @classmethod
    def from_pieces(cls, x: np.ndarray, y: np.ndarray, dy: np.ndarray, ddy: np.ndarray, d3: np.ndarray) -> "CubicSpline":
        """The piecewise cubic with values ``y``, first and second derivatives ``dy``, ``ddy`` at
        the knots ``x`` ((n+1)×d each) and third derivative ``d3`` (n×d) on each piece, as given
        (C² when ``ddy_{i+1} = ddy_i + h_i d3_i`` and likewise for y, y′; not checked)."""
        spline = cls.__new__(cls)
        spline.x, spline.y, spline.h = np.asarray(x, dtype=float), np.asarray(y, dtype=float), np.diff(x)
        spline.M, spline.b, spline.d3 = np.asarray(ddy, dtype=float), np.asarray(dy, dtype=float)[:-1], np.asarray(d3, dtype=float)
        return spline

    def piece(self, s: np.ndarray, side: str = "right") -> np.ndarray:
        """Index of the piece holding each ``s``; at a knot, ``side`` picks the piece after
        ("right") or before ("left") it (y‴ differs between them)."""
        return np.clip(np.searchsorted(self.x, s, side=side) - 1, 0, len(self.h) - 1)

    def __call__(self, s: np.ndarray, side: str = "right") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(y, y′, y″, y‴) at ``s`` (len(s)×d each)."""
        s = np.asarray(s, dtype=float)
        i = self.piece(s, side)
        t = (s - self.x[i])[:, None]
        M0, d3 = self.M[i], self.d3[i]
        y = self.y[i] + t * (self.b[i] + t * (M0 / 2 + t * d3 / 6))
        dy = self.b[i] + t * (M0 + t * d3 / 2)
        return y, dy, M0 + t * d3, d3


class JointPath:
    """``q(s)`` of the Cartesian path ``poses`` (N×4×4) from ``q_start``: IK solutions at
    ``samples + 1`` values equidistant in the length ``s`` of the curve through the poses
    (or at the given increasing values ``samples``, 0 … 1) and the cubic spline through them. ``curve``: that curve, when the caller has built it already.

    ``q_init`` (N×7, rad; optional) seeds the IK at each sample with the joint angles given
    for the nearest pose instead of the previous sample's solution. Raises
    :class:`PathUnreachable` naming the first sample the IK cannot reach."""

    def __init__(self, robot: "Robot", poses: np.ndarray, q_start: np.ndarray, samples: int | np.ndarray = 200,
                 q_init: np.ndarray | None = None, ik_tolerance: float = 1e-7,
                 curve: GeometricCurve | None = None):
        if np.ndim(samples) == 0:
            if samples < 3:
                raise ValueError("the joint path needs at least 3 samples")
            samples = np.linspace(0.0, 1.0, int(samples) + 1)
        samples = np.asarray(samples, dtype=float)
        if len(samples) < 4 or samples[0] != 0.0 or samples[-1] != 1.0 or np.any(np.diff(samples) <= 0):
            raise ValueError("the joint path samples must increase strictly from 0 to 1 (at least 4)")
        self.robot, self.poses = robot, poses
        self.curve = curve if curve is not None else GeometricCurve(poses)
        self.s_poses = self.curve.s_poses
        self.s_samples = samples
        targets = self.curve(self.s_samples)
        lower, upper = seed_bounds(robot, q_start)
        if q_init is None:
            q = ik_chain(robot, targets, q_start, lower, upper, ik_tolerance)
        else:
            nearest = np.clip(np.searchsorted(self.s_poses, self.s_samples), 0, len(poses) - 1)
            q = np.empty((len(targets), 7))
            for k, (target, seed) in enumerate(zip(targets, np.asarray(q_init, dtype=float)[nearest])):
                q[k], err = ik(robot, target, seed, lower, upper)
                if err > ik_tolerance:
                    raise PathUnreachable(f"path sample {nearest[k]} (s = {self.s_samples[k]:.4f}) cannot be reached "
                                          f"from the given q_init: IK error {err:.3g}")
        q[0] = q_start
        self.q_samples = q
        self.spline = CubicSpline(self.s_samples, q)

    @classmethod
    def through(cls, robot: "Robot", curve: GeometricCurve, spline: CubicSpline) -> "JointPath":
        """The joint path ``spline`` (knots at path parameters 0 … 1 of ``curve``), without IK: the
        caller has kept it near the curve."""
        path = cls.__new__(cls)
        path.robot, path.poses, path.curve = robot, curve.poses, curve
        path.s_poses, path.s_samples, path.q_samples = curve.s_poses, spline.x, spline.y
        path.spline = spline
        return path

    def __call__(self, s: np.ndarray, side: str = "right") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(q, q′, q″, q‴) at the path parameters ``s`` (rad and rad per unit s, s², s³)."""
        return self.spline(np.clip(s, 0.0, 1.0), side)

    def sample_of(self, s: np.ndarray) -> np.ndarray:
        """Index of the input pose nearest (in s) to each path parameter."""
        return np.clip(np.searchsorted(self.s_poses, s), 0, len(self.poses) - 1)

    def path_deviation(self, s: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position (m) and orientation (rad) distance of ``fk(q[k])`` from the curve's pose at
        parameter ``s[k]`` (an upper bound on the distance to the nearest point of the curve)."""
        ref = self.curve(s)
        pos, rot = self.robot.kinematics.fk_many(q, self.robot.ee_frame)
        dp = np.linalg.norm(ref[:, :3, 3] - pos, axis=1)
        dr = np.array([np.linalg.norm(so3_log(R_ref @ R.T)) for R_ref, R in zip(ref[:, :3, :3], rot)])
        return dp, dr
