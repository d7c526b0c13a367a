"""The timing NLP: the fastest jerk-limited law s(t) along a fixed joint path (CasADi; FATROP or IPOPT).

Grid: path parameters ``0 = s_0 < … < s_N = 1`` (numbers). Unknowns, scaled by a nominal
duration ``T0`` (a parameter) so that all are of order one::

    node n = 0…N:     v_n = ṡ_n T0,  a_n = s̈_n T0²
    segment n < N:    j_n = s⃛ T0³ (constant on the segment),  H_n = h_n N / T0 (its duration)

Dynamics (exact for constant s⃛), with ``Δs_n = s_{n+1} − s_n``::

    Δs_n = h ṡ_n + h² s̈_n/2 + h³ s⃛/6,   ṡ_{n+1} = ṡ_n + h s̈_n + h² s⃛/2,   s̈_{n+1} = s̈_n + h s⃛

Objective: the duration ``Σ h_n``. Start and end at rest: ``ṡ = s̈ = 0`` at nodes 0 and N
(equality rows). Every row of segment n is written as a function of its start state and
control only (the end state through the dynamics): the stage-wise form FATROP exploits.

Every limit is a row in ratio form (value / limit), its bound ``±r`` given at solve time
per row (``r = 1 − margin``, tightened locally by the caller where the 1 kHz check finds
an excess). With ``y′, y″, y‴`` the s-derivatives of :mod:`qpik.offline.path_derivatives`
divided by the limit:

* velocity: variable bounds ``0 ≤ ṡ_n ≤ cap_n`` (computed by the caller from
  ``robot.velocity_bounds(q(s_n), safe=True)`` and the Cartesian velocity limits);
* at each node: joint acceleration ``q′ s̈ + q″ ṡ²`` (7 rows), Cartesian translation and
  rotation acceleration ``|y′ s̈ + y″ ṡ²|²`` (2 rows, bound r²), torque ``m s̈ + c ṡ²`` (7);
  the same 16 rows at each segment's middle in time (state after h/2, coefficients at the
  middle ``(s_n + s_{n+1})/2`` of its path interval): the acceleration bulges between
  nodes where the path turns sharply;
* at both ends of each segment (with that segment's s⃛): joint jerk ``q′ s⃛ + 3q″ ṡ s̈ +
  q‴ ṡ³`` (7), Cartesian jerk norms² (2), torque rate ``m s⃛ + (m′ + 2c) ṡ s̈ + c′ ṡ³`` (7).

The caller leaves out rows that cannot become active by giving them a far finite bound
(finite, never infinite: a FATROP instance keeps the pattern of finite bounds of its first
solve). The problem depends on the path only through parameters, so one built solver per
grid size ``N`` serves every robot and path (:func:`timing_problem`, cached).
"""

from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np

from qpik.offline.progress import Progress

#: parameters per node (acceleration rows) and per segment end (jerk rows)
NODE_PARAMS = 40  # q′ q″ (7+7) /A, p′ p″ (3+3) /A_t, w w′ (3+3) /A_r, m c (7+7) /τ_max
END_PARAMS = 60  # q′ q″ q‴ (21) /J, p′ p″ p‴ (9) /J_t, w w′ w″ (9) /J_r, m (m′+2c) c′ (21) /τ̇_max
NODE_ROWS = 16  # 7 joint acceleration, translation, rotation, 7 torque
END_ROWS = 16  # 7 joint jerk, translation, rotation, 7 torque rate
DYN_ROWS = 3
REST_ROWS = 2  # ṡ = s̈ = 0, first and last rows
SEGMENT_ROWS = DYN_ROWS + 2 * NODE_ROWS + 2 * END_ROWS  # rows of segment n: dynamics, node n, middle, both ends
NORM_ROWS = (7, 8)  # rows within a node/end block that are squared norms (bound r²)
_CACHE: dict[tuple, "TimingProblem"] = {}
#: solver options tried in turn when a solve fails. FATROP's initial barrier parameter,
#: measured on 20 paths (both robots; figure-eights, circles, lines): default 4 failures,
#: 1e-2 two, 1e-3 none (26–107 iterations)
SOLVER_VARIANTS: dict[str, tuple[dict[str, Any], ...]] = {
    "fatrop": ({"fatrop.mu_init": 1e-3}, {"fatrop.mu_init": 1e-2}), "ipopt": ({},)}


def _node_rows(v: ca.SX, a: ca.SX, c: ca.SX) -> ca.SX:
    """Acceleration-type rows ``y′ s̈ + y″ ṡ²`` (times T0², the scaled units) of one node."""
    v2 = v * v
    joint = c[0:7] * a + c[7:14] * v2
    trans = ca.sumsqr(c[14:17] * a + c[17:20] * v2)
    rot = ca.sumsqr(c[20:23] * a + c[23:26] * v2)
    torque = c[26:33] * a + c[33:40] * v2
    return ca.vertcat(joint, trans, rot, torque)


def _end_rows(v: ca.SX, a: ca.SX, j: ca.SX, c: ca.SX) -> ca.SX:
    """Jerk-type rows ``y′ s⃛ + 3y″ ṡ s̈ + y‴ ṡ³`` (times T0³) at one segment end."""
    va, v3 = v * a, v * v * v
    joint = c[0:7] * j + 3 * c[7:14] * va + c[14:21] * v3
    trans = ca.sumsqr(c[21:24] * j + 3 * c[24:27] * va + c[27:30] * v3)
    rot = ca.sumsqr(c[30:33] * j + 3 * c[33:36] * va + c[36:39] * v3)
    rate = c[39:46] * j + c[46:53] * va + c[53:60] * v3  # (m′ + 2c) is given as is: no factor 3
    return ca.vertcat(joint, trans, rot, rate)


class TimingProblem:
    """The timing NLP on ``N`` segments, built once; :meth:`solve` runs IPOPT on a path's numbers.

    Variable layout (length 4N + 2): ``[v_0, a_0, j_0, H_0, v_1, …, v_N, a_N]``. Constraint
    layout: ``v_0, a_0`` (rest), then per segment n: 3 dynamics rows, the 16 acceleration rows
    of node n, the 16 at its middle, the 16 jerk rows at its start, the 16 at its end; then
    the 16 acceleration rows of node N and ``v_N, a_N`` (rest)."""

    def __init__(self, n_segments: int, max_iterations: int = 300, solver: str = "ipopt", variant: int = 0):
        t0 = time.perf_counter()
        N = self.N = int(n_segments)
        self.solver_name = solver
        z = ca.SX.sym("z", 4 * N + 2)
        ds = ca.SX.sym("ds", N)  # Δs_n · N
        node_c = ca.SX.sym("node", NODE_PARAMS, N + 1)
        mid_c = ca.SX.sym("mid", NODE_PARAMS, N)
        start_c = ca.SX.sym("start", END_PARAMS, N)
        end_c = ca.SX.sym("end", END_PARAMS, N)
        v, a = z[0::4], z[1::4]
        j, H = z[2::4], z[3::4]
        rows = [v[0], a[0]]  # at rest at the start (equality rows, not fixed variable bounds: FATROP
        # reported a rank-deficient constraint Jacobian and stalled with the rest as bounds)
        for n in range(N):
            # stage n holds every row of segment n as a function of (x_n, u_n) only (the
            # stage-wise form FATROP needs): the end state through the dynamics
            h = H[n] / N  # h / T0
            v_end = v[n] + h * a[n] + h**2 * j[n] / 2
            a_end = a[n] + h * j[n]
            v_mid = v[n] + h * a[n] / 2 + h**2 * j[n] / 8
            a_mid = a[n] + h * j[n] / 2
            rows += [v[n + 1] - v_end, a[n + 1] - a_end, N * (h * v[n] + h**2 * a[n] / 2 + h**3 * j[n] / 6) - ds[n],
                     _node_rows(v[n], a[n], node_c[:, n]), _node_rows(v_mid, a_mid, mid_c[:, n]), _end_rows(v[n], a[n], j[n], start_c[:, n]),
                     _end_rows(v_end, a_end, j[n], end_c[:, n])]
        rows += [_node_rows(v[N], a[N], node_c[:, N]), v[N], a[N]]  # … and at rest at the end
        g = ca.vertcat(*rows)
        p = ca.vertcat(ds, ca.vec(node_c), ca.vec(mid_c), ca.vec(start_c), ca.vec(end_c))
        self.n_x, self.n_g, self.n_p = z.numel(), g.numel(), p.numel()
        nlp = {"x": z, "p": p, "f": ca.sum1(H) / N, "g": g}
        self.progress = None
        if solver == "ipopt":
            self.progress = Progress(self.n_x, self.n_g, self.n_p)
            options = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-8,
                       "ipopt.constr_viol_tol": 1e-9, "ipopt.max_iter": int(max_iterations),
                       "ipopt.mu_strategy": "adaptive", "iteration_callback": self.progress}
        elif solver == "fatrop":
            stage = np.zeros(SEGMENT_ROWS, bool)
            stage[:DYN_ROWS] = True
            rest = np.ones(REST_ROWS, bool)
            options = {"print_time": False, "structure_detection": "auto", "fatrop.print_level": 0,
                       "fatrop.tol": 1e-8, "fatrop.max_iter": int(max_iterations),
                       "equality": np.concatenate([rest, np.tile(stage, N), np.zeros(NODE_ROWS, bool), rest]).tolist()}
        else:
            raise ValueError(f"unknown solver {solver!r}; use 'ipopt' or 'fatrop'")
        options.update(SOLVER_VARIANTS[solver][variant])
        self.solver = ca.nlpsol("timing", solver, nlp, options)
        self.build_time = time.perf_counter() - t0
        self.first_use = True

    def solve(self, z0: np.ndarray, ds: np.ndarray, node: np.ndarray, mid: np.ndarray, start: np.ndarray, end: np.ndarray,
              lbx: np.ndarray, ubx: np.ndarray, lbg: np.ndarray, ubg: np.ndarray, verbose: bool = False,
              label: str = "qpik optimize (time-optimal timing)") -> dict[str, Any]:
        """Run the solver. ``ds`` (N,) = Δs_n·N; ``node`` (N+1)×40, ``mid`` N×40, ``start``/``end``
        N×60 row coefficients (already divided by the limits and scaled by T0, see the module docs)."""
        p = np.concatenate([ds, node.ravel(), mid.ravel(), start.ravel(), end.ravel()])
        if self.progress is not None:
            self.progress.start(lbg, ubg, verbose, label)
        t0 = time.perf_counter()
        sol = self.solver(x0=z0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        elapsed = time.perf_counter() - t0
        if self.progress is not None:
            self.progress.finish()
        stats = self.solver.stats()
        return {"x": np.array(sol["x"]).ravel(), "lam_x": np.array(sol["lam_x"]).ravel(),
                "lam_g": np.array(sol["lam_g"]).ravel(), "f": float(sol["f"]), "time": elapsed,
                "success": bool(stats.get("success", False)), "status": _status(stats),
                "iterations": int(stats.get("iter_count", -1))}


def _status(stats: dict[str, Any]) -> str:
    """The solver's return status as text (IPOPT's ``return_status``; FATROP's is a number,
    its ``unified_return_status`` is text)."""
    status = stats.get("return_status")
    return status if isinstance(status, str) else str(stats.get("unified_return_status", status))


def timing_problem(n_segments: int, max_iterations: int = 300, solver: str = "ipopt", variant: int = 0) -> TimingProblem:
    """The cached :class:`TimingProblem` for ``n_segments``, ``solver`` and its options
    ``SOLVER_VARIANTS[solver][variant]`` (built on first use)."""
    key = (int(n_segments), int(max_iterations), solver, int(variant))
    if key in _CACHE:
        _CACHE[key].first_use = False
    else:
        _CACHE[key] = TimingProblem(n_segments, max_iterations, solver, variant)
    return _CACHE[key]
