"""The per-tick quadratic program and its solvers.

Decision variables z = [x, t]: x = Δ / s is the next command's deviation from the zero-jerk
prediction in units of one tick of the jerk limit (s = jerk_max dt³ per joint, so |x| ≤ 1
is the jerk box and every entry of the problem is O(1)), and t ≥ 0-free slacks (Nm) that let
the recommended torque rows give way. With the task Jacobian J (6×7), pose error e and the
posture proposal Δ_des::

    minimise  ‖W (J S x − e)‖² + w_p ‖S x − Δ_des‖² + w_t ‖t‖²         (all divided by s̄²)
    subject to  x_lo ≤ x ≤ x_hi                      joint intervals (limits/joint.py)
                c_lo ≤ F J S x ≤ c_hi                Cartesian rows (limits/cartesian.py, 12)
                τ_lo ≤ (M/dt²) S x − t ≤ τ_hi        torque rows (limits/torque.py)

``DaqpTickSolver`` (the default) calls DAQP's dual active-set method directly: exact on these
small dense problems, one iteration per tick when the active set does not change.
``OsqpTickSolver`` keeps one OSQP workspace with a fixed dense sparsity pattern and updates
its values every tick (warm-started). ``QpsolversTickSolver`` hands the same problem to any
qpsolvers backend by name. Solver tolerance does not decide safety: the controller clips the
solution to the exact joint intervals. ``fill_tick_problem`` writes each tick's values into
preallocated arrays (compiled with numba).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import scipy.sparse as sp

INFINITY = 1e30  # what DAQP and OSQP treat as an absent bound
DAQP_INFEASIBLE = -1  # DAQP's exit flag for a primal infeasible problem


@dataclass
class TickProblem:
    """One tick's QP in the scaled variables (see module doc)."""

    P: np.ndarray  # (n, n) symmetric
    q: np.ndarray  # (n,)
    A: np.ndarray  # (m, n)
    lower: np.ndarray  # (m,), an absent bound is −INFINITY
    upper: np.ndarray  # (m,), an absent bound is +INFINITY


@dataclass
class TickSolution:
    """The solution z (None if the solver failed), the solver's status and iterations, and
    whether the solver *proved* the problem infeasible (then another solver need not try)."""

    z: np.ndarray | None
    status: str
    iterations: int
    infeasible: bool = False


class OsqpTickSolver:
    """Warm-started OSQP on a fixed dense pattern; only the values change between ticks."""

    name = "osqp"

    def __init__(self, n: int, m: int, eps: float = 1e-9, max_iter: int = 2000):
        import osqp

        self._osqp = osqp
        self.n, self.m = n, m
        self.eps, self.max_iter = eps, max_iter
        rows, cols = np.triu_indices(n)
        order = np.lexsort((rows, cols))  # CSC: column-major, rows ascending
        self._p_rows, self._p_cols = rows[order], cols[order]
        a_cols, a_rows = np.meshgrid(np.arange(n), np.arange(m))
        self._a_rows, self._a_cols = a_rows.T.ravel(), a_cols.T.ravel()
        self._solver = None

    def _csc_P(self, P: np.ndarray) -> sp.csc_matrix:
        return sp.csc_matrix((P[self._p_rows, self._p_cols], (self._p_rows, self._p_cols)), shape=(self.n, self.n))

    def _csc_A(self, A: np.ndarray) -> sp.csc_matrix:
        return sp.csc_matrix((A[self._a_rows, self._a_cols], (self._a_rows, self._a_cols)), shape=(self.m, self.n))

    def solve(self, prob: TickProblem) -> TickSolution:
        if self._solver is None:
            self._solver = self._osqp.OSQP()
            self._solver.setup(self._csc_P(prob.P), prob.q, self._csc_A(prob.A), prob.lower, prob.upper,
                               eps_abs=self.eps, eps_rel=self.eps, max_iter=self.max_iter, polishing=False,
                               verbose=False, warm_starting=True, adaptive_rho=True)
        else:
            self._solver.update(q=prob.q, l=prob.lower, u=prob.upper,
                                Px=prob.P[self._p_rows, self._p_cols], Ax=prob.A[self._a_rows, self._a_cols])
        res = self._solver.solve(raise_error=False)
        status = str(res.info.status).lower()
        ok = "solved" in status and "inaccurate" not in status and res.x is not None and np.all(np.isfinite(res.x))
        return TickSolution(np.array(res.x) if ok else None, status, int(res.info.iter),
                            infeasible=status == "primal infeasible")


class DaqpTickSolver:
    """DAQP (dual active-set, dense) called directly: exact on these small problems, no
    tolerance-dependent noise. Rows of A that are identity rows on x are passed as bounds."""

    name = "daqp"

    def __init__(self, n_bounds: int):
        import daqp
        from ctypes import c_int

        self._daqp = daqp
        self.n_bounds = n_bounds
        self._c_int = c_int
        self._sense = None

    def solve(self, prob: TickProblem) -> TickSolution:
        nb = self.n_bounds
        if self._sense is None or len(self._sense) != len(prob.upper):
            self._sense = np.zeros(len(prob.upper), dtype=self._c_int)
        x, _, exitflag, info = self._daqp.solve(prob.P, prob.q, np.ascontiguousarray(prob.A[nb:]), prob.upper,
                                                prob.lower, self._sense)
        if exitflag <= 0 or not math.isfinite(x.sum()):  # exit flag −1: primal infeasible (a certificate)
            return TickSolution(None, f"daqp exit flag {exitflag}", int(info.get("iterations", 0)),
                                infeasible=exitflag == DAQP_INFEASIBLE)
        return TickSolution(np.asarray(x), "solved", int(info.get("iterations", 0)))


class QpsolversTickSolver:
    """Any qpsolvers backend by name (e.g. "daqp", "proxqp", "osqp"), dense, cold-started."""

    def __init__(self, name: str):
        import qpsolvers

        if name not in qpsolvers.available_solvers:
            raise ValueError(f"QP solver {name!r} is not installed; available: {qpsolvers.available_solvers}")
        self._qpsolvers = qpsolvers
        self.name = name

    def solve(self, prob: TickProblem) -> TickSolution:
        G = np.vstack([prob.A, -prob.A])
        h = np.concatenate([prob.upper, -prob.lower])
        finite = np.abs(h) < INFINITY  # absent bounds are stored as ±INFINITY
        try:
            z = self._qpsolvers.solve_qp(prob.P, prob.q, G[finite], h[finite], solver=self.name)
        except Exception as exc:  # a backend failing must not escape the control loop
            return TickSolution(None, f"error: {exc}", 0)
        if z is None or not np.all(np.isfinite(z)):
            return TickSolution(None, "failed", 0)
        return TickSolution(np.asarray(z), "solved", 0)


@numba.njit(cache=True)
def fill_tick_problem(P, q, A, lo, hi, J, Jc, e, W, S, s_ref, damping, delta_des, lower, upper, c_lo, c_hi,
                      torque_rows, t_lo, t_hi, rate_scale, enforce_torque):
    """Write this tick's values into the preallocated arrays (module doc; n = 7 joints):

    P[:n,:n] = ((W J S)ᵀ (W J S) + diag(d S²)) / s̄²,  q[:n] = −((W J S)ᵀ W e + d S Δ_des) / s̄²,
    A[n:n+rows,:n] = Jc S / s̄ with bounds c/s̄ (Jc: the Cartesian rows' Jacobian, rows =
    CARTESIAN_ROWS), box rows bounds Δ/S, torque rows (M/dt²) S / rate."""
    n = S.shape[0]
    rows = Jc.shape[0]
    WJS = np.empty((6, n))
    for r in range(6):
        for c in range(n):
            WJS[r, c] = W[r] * J[r, c] * S[c]
    for r in range(rows):
        for c in range(n):
            A[n + r, c] = Jc[r, c] * S[c] / s_ref
        lo[n + r], hi[n + r] = c_lo[r] / s_ref, c_hi[r] / s_ref
    inv = 1.0 / (s_ref * s_ref)
    for a in range(n):
        for b in range(a, n):
            acc = 0.0
            for r in range(6):
                acc += WJS[r, a] * WJS[r, b]
            P[a, b] = acc * inv
            P[b, a] = acc * inv
        P[a, a] += damping[a] * S[a] * S[a] * inv
        acc = 0.0
        for r in range(6):
            acc += WJS[r, a] * W[r] * e[r]
        q[a] = -(acc + damping[a] * S[a] * delta_des[a]) * inv
        lo[a], hi[a] = lower[a] / S[a], upper[a] / S[a]
    if enforce_torque:
        for r in range(n):
            for c in range(n):
                A[n + rows + r, c] = torque_rows[r, c] * S[c] / rate_scale[r]
            lo[n + rows + r], hi[n + rows + r] = t_lo[r] / rate_scale[r], t_hi[r] / rate_scale[r]


@numba.njit(cache=True)
def smallest_singular_value(J):
    """σ_min of a 3×n matrix (m per rad for J_p): √λ_min of the symmetric A = J Jᵀ, in closed
    form (10× faster than LAPACK here): with q = tr(A)/3, p = √(‖A − qI‖²_F / 6) and
    B = (A − qI)/p, λ_min = q + 2p cos(acos(det(B)/2)/3 + 2π/3). Near σ = 0 the square root
    amplifies rounding to ~1e-7, far below the damping threshold it is compared with."""
    a = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(J.shape[1]):
                acc += J[i, k] * J[j, k]
            a[i, j] = acc
    p1 = a[0, 1] ** 2 + a[0, 2] ** 2 + a[1, 2] ** 2
    q = (a[0, 0] + a[1, 1] + a[2, 2]) / 3.0
    p = math.sqrt(((a[0, 0] - q) ** 2 + (a[1, 1] - q) ** 2 + (a[2, 2] - q) ** 2 + 2.0 * p1) / 6.0)
    if p < 1e-300:  # A = qI
        return math.sqrt(max(q, 0.0))
    b00, b11, b22 = (a[0, 0] - q) / p, (a[1, 1] - q) / p, (a[2, 2] - q) / p
    b01, b02, b12 = a[0, 1] / p, a[0, 2] / p, a[1, 2] / p
    half_det = 0.5 * (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02))
    phi = math.acos(min(1.0, max(-1.0, half_det))) / 3.0
    return math.sqrt(max(q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0), 0.0))


def make_solver(name: str, n: int, m: int, n_bounds: int):
    """"daqp" (default): DAQP called directly; "osqp": warm-started direct OSQP; any other
    name (or "qpsolvers:NAME"): that qpsolvers backend. ``n_bounds``: the first rows of A are
    the identity on the first variables (bounds)."""
    if name == "osqp":
        return OsqpTickSolver(n, m)
    if name == "daqp":
        return DaqpTickSolver(n_bounds)
    if name.startswith("qpsolvers:"):
        name = name.split(":", 1)[1]
    return QpsolversTickSolver(name)
