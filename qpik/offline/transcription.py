"""The fixed-mode NLP: multiple shooting on blocks of constant jerk, built once and reused.

Decision variables, stage-wise (the order FATROP needs): for block ``n = 0…K−1`` the knot
state ``x_n = (q, dq, ddq)`` (rad, rad/s, rad/s²) then the block control
``u_n = (jerk (rad/s³), m)``, ``m`` the block length in 1 kHz ticks (given: fixed by its
bounds); then ``x_K``. Knot ``n`` is at time ``n·M·dt``.

Dynamics: :func:`qpik.offline.integration.advance` over the block's ``m`` ticks. Path
constraints of stage ``n``, on ``x_n``: velocity ``dq − lower(q) − δ ≥ 0`` and
``upper(q) − dq − δ ≥ 0`` with ``(lower, upper) = robot.velocity_bounds(q, safe=True)``
(the same function the validator and the streaming controller use) and ``δ`` (rad/s) a
per-knot tightening; the same rows for the velocity at the block's middle (m/2 ticks)
(``dq`` is quadratic inside a block, so the knots alone do not bound it).

Joint position (safe limits; joint 4 on the start side of ``q_elbow_flip``),
acceleration and jerk (safe limits; joint 3 also within the safe elbow limits) are
simple variable bounds, given at solve time as well, so one built solver serves every
path of ``K`` blocks. The Cartesian limits are not in the NLP (their exact third
derivative makes the Hessian two orders of magnitude larger): they are checked at every
tick after the solve and, if touched, the joint limits of the blocks concerned are
tightened and the NLP re-solved.

With ``n_slots > 0`` each stage also has ``4·n_slots`` distance rows on ``q`` (self-collision
and scene, :mod:`qpik.offline.distance_rows`), their parameters after the ``NP`` above.

Objective, per stage: ``w_track·(|e_p|²/tol_p² + |e_r|²/tol_r²) + w_posture·|q − q_seed|²
+ w_jerk·|jerk/jerk_max|²`` with the tracking error ``e = (p − p_ref,
vee(R_ref Rᵀ − R R_refᵀ)/2)`` (m, rad) (weights are parameters, see :class:`Weights`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from qpik.offline.distance_rows import ROWS_PER_SLOT, distance_rows_expression, slot_parameters
from qpik.offline.integration import advance
from qpik.offline.progress import Progress
from qpik.offline.symbolic import fk_expression, rotation_error

if TYPE_CHECKING:
    from qpik.robot import Robot

NX, NU, NP = 21, 8, 27
N_VEL = 28  # path rows per stage: 14 velocity rows at the knot, 14 at the block's middle tick
# stage parameter layout
P_REF_POS, P_REF_ROT, P_POSTURE, P_DELTA, P_W_TRACK = slice(0, 3), slice(3, 12), slice(12, 19), slice(19, 26), 26


@dataclass(frozen=True)
class Weights:
    """Objective weights. ``tracking`` × ((|e_p|/tol_p)² + (|e_r|/tol_r)²) per knot (fixed
    mode); ``posture`` × |q − q_seed|² (rad²) per knot, so the redundant joint stays near the
    IK seed; ``jerk`` × |jerk/jerk_max|² per block.
    The posture weight also gives the redundant direction curvature: with 1e-3 IPOPT crept
    along it (FR3 4 s line: 38 iterations, inertia corrections) and with 1.0 it needs 5,
    while tracking ((1e-4 m)⁻² per m²) still dominates."""

    tracking: float = 1.0
    posture: float = 1.0
    jerk: float = 1e-3


class Transcription:
    """The NLP and its solver for one robot and ``K`` blocks; built once, solved many times."""

    def __init__(self, robot: "Robot", n_blocks: int, dt: float, solver: str = "ipopt",
                 scale: tuple[float, float] = (1e-4, 1e-3), solver_options: dict | None = None,
                 scale_jerk: bool = False, n_slots: int = 0, capsules: tuple[int, ...] = ()):
        t0 = time.perf_counter()
        self.robot, self.K, self.dt, self.solver_name = robot, n_blocks, dt, solver
        # distance rows (qpik.offline.distance_rows): n_slots pairs per knot, their parameters after NP
        self.n_slots, self.capsules = n_slots, capsules
        self.n_params = NP + n_slots * slot_parameters(len(capsules))
        self.n_path = N_VEL + ROWS_PER_SLOT * n_slots
        self.tol_p, self.tol_r = scale
        jerk_scale = ca.DM(robot.safe_joint_limits.jerk_max)

        # scaling: with ``scale_jerk`` the solver's variable is jerk / jerk_max
        self.u_scale = np.concatenate([robot.safe_joint_limits.jerk_max, [1.0]]) if scale_jerk else np.ones(NU)
        x, us, p = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("p", self.n_params)
        u = us * ca.DM(self.u_scale)
        q, dq, ddq, jerk, m = x[0:7], x[7:14], x[14:21], u[0:7], u[7]
        self.F = ca.Function("block", [x, us], [ca.vertcat(*advance(q, dq, ddq, jerk, dt, m))])

        T = fk_expression(robot, q)
        track = ca.vertcat(T[:3, 3] - p[P_REF_POS], rotation_error(ca.reshape(p[P_REF_ROT], 3, 3), T[:3, :3]))
        lower, upper = robot.velocity_bounds(q, safe=True)
        delta = p[P_DELTA]
        dq_mid = advance(q, dq, ddq, jerk, dt, m / 2)[1]  # guard row; every tick is checked after the solve
        rows = [dq - lower - delta, upper - dq - delta, dq_mid - lower - delta, upper - dq_mid - delta]
        if n_slots:
            rows += distance_rows_expression(robot, q, p[NP:], n_slots, capsules)
        self.G = ca.Function("path", [x, us, p], [ca.vertcat(*rows)])
        tracking = p[P_W_TRACK] * (ca.sumsqr(track[:3]) / self.tol_p**2 + ca.sumsqr(track[3:]) / self.tol_r**2)
        posture = ca.sumsqr(q - p[P_POSTURE])
        self.track_cost = ca.Function("track_cost", [x, p], [tracking])
        wts = ca.SX.sym("weights", 2)  # posture, jerk
        self.L = ca.Function("cost", [x, us, p, wts], [tracking + wts[0] * posture + wts[1] * ca.sumsqr(jerk / jerk_scale)])

        K = n_blocks
        Wv = ca.MX.sym("w", NX + NU, K)
        xK = ca.MX.sym("xK", NX)
        P = ca.MX.sym("P", self.n_params, K + 1)
        WTS = ca.MX.sym("WTS", 2)
        X, U = Wv[:NX, :], Wv[NX:, :]
        gap = ca.horzcat(X[:, 1:], xK) - self.F.map(K)(X, U)
        g_path = self.G.map(K)(X, U, P[:, :K])
        cost = ca.sum2(self.L.map("cost_map", "serial", K, [3], [])(X, U, P[:, :K], WTS)) + self.track_cost(xK, P[:, K])
        cost += WTS[0] * ca.sumsqr(xK[0:7] - P[P_POSTURE, K])
        g = ca.vec(ca.vertcat(gap, g_path))
        nlp = {"x": ca.vertcat(ca.vec(Wv), xK), "p": ca.vertcat(ca.vec(P), WTS), "f": cost, "g": g}
        self.n_w, self.n_g = (NX + NU) * K + NX, (NX + self.n_path) * K
        options = self._options(solver, solver_options or {})
        self.progress = None
        if solver == "ipopt":
            self.progress = Progress(self.n_w, self.n_g, self.n_params * (K + 1) + 2)
            options["iteration_callback"] = self.progress
        else:  # FATROP's structure detection needs to know which rows are equalities (the gaps)
            stage = np.concatenate([np.ones(NX, bool), np.zeros(self.n_path, bool)])
            options["equality"] = np.tile(stage, K).tolist()
        self.solver = ca.nlpsol("offline", solver, nlp, options)
        self.build_time = time.perf_counter() - t0

    @staticmethod
    def _options(solver: str, extra: dict) -> dict:
        """Solver options. The initial guess is already on the path at every knot (see
        :meth:`qpik.offline.api._FixedProblem.initial_guess`), so IPOPT starts at it with a
        small barrier parameter (1e-6) and small bound multipliers instead of re-centring it
        (measured on the FR3 8 s figure-eight, 40-tick blocks: 9 iterations instead of 40 with
        the adaptive barrier, whose first steps leave the optimum); FATROP likewise (FR3 8 s
        figure-eight 3 iterations, was 50 in 2 solves; 4 s line 2, was 82). IPOPT also stops at
        an *acceptable* point: the rows met to the same 1e-9, the objective changed by less than
        1e-8 (relative) over 5 iterations, the scaled optimality error below 1 — the re-solves
        with raised tracking weights of a timing the limits cannot follow otherwise spent 50–75
        iterations at an unchanged objective (measured, figure-eight in 3 s: FR3 462 → 387
        iterations, Panda 400 → 241, 7.97 → 2.83 s; every result of 1–16 s figure-eights and
        1–4 s lines unchanged, deviations within 1 µm). The validator judges every result anyway."""
        if solver == "ipopt":
            opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.constr_viol_tol": 1e-9,
                    "ipopt.max_iter": 300, "expand": True, "ipopt.tol": 1e-6, "ipopt.mu_strategy": "monotone",
                    "ipopt.mu_init": 1e-6, "ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-6,
                    "ipopt.warm_start_mult_bound_push": 1e-6, "ipopt.acceptable_tol": 1.0, "ipopt.acceptable_iter": 5,
                    "ipopt.acceptable_constr_viol_tol": 1e-9, "ipopt.acceptable_obj_change_tol": 1e-8}
        elif solver == "fatrop":
            opts = {"print_time": False, "structure_detection": "auto", "fatrop.print_level": 0,
                    "fatrop.max_iter": 300, "expand": True, "fatrop.tol": 1e-6, "fatrop.mu_init": 1e-6}
        else:
            raise ValueError(f"unknown solver {solver!r}; use 'ipopt' or 'fatrop'")
        opts.update(extra)
        return opts

    # ------------------------------------------------------------------ layout helpers
    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Knot states (K+1)×21 and block controls K×8 from the flat variable vector."""
        w = np.asarray(w, dtype=float).ravel()
        body = w[: (NX + NU) * self.K].reshape(self.K, NX + NU)
        return np.vstack([body[:, :NX], w[-NX:][None]]), body[:, NX:] * self.u_scale

    def pack(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Flat variable vector from knot states (K+1)×21 and controls K×8."""
        return np.concatenate([np.hstack([X[:-1], np.asarray(U) / self.u_scale]).ravel(), X[-1]])

    def pack_g(self, stage: np.ndarray) -> np.ndarray:
        """Flat constraint bounds from the stage rows K×(21+n_path)."""
        return np.asarray(stage, dtype=float).ravel()

    def solve(self, w0: np.ndarray, params: np.ndarray, weights: np.ndarray, lbx: np.ndarray, ubx: np.ndarray,
              lbg: np.ndarray, ubg: np.ndarray, verbose: bool = False, label: str = "qpik optimize",
              lam_x0: np.ndarray | None = None, lam_g0: np.ndarray | None = None) -> dict[str, Any]:
        """Run the solver; ``params`` is (K+1)×n_params (see the stage layout), ``weights`` (posture, jerk).
        ``lam_x0``/``lam_g0``: starting multipliers (a warm-started IPOPT uses them; default 0).
        With ``verbose`` (IPOPT only) one progress line on stderr is updated every iteration."""
        p = np.concatenate([np.asarray(params, dtype=float).ravel(), weights])
        if self.progress is not None:
            self.progress.start(lbg, ubg, verbose, label)
        t0 = time.perf_counter()
        start = {"x0": w0}
        if lam_x0 is not None:
            start["lam_x0"] = lam_x0
        if lam_g0 is not None:
            start["lam_g0"] = lam_g0
        sol = self.solver(p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, **start)
        elapsed = time.perf_counter() - t0
        if self.progress is not None:
            self.progress.finish()
        stats = self.solver.stats()
        return {"x": np.array(sol["x"]).ravel(), "lam_x": np.array(sol["lam_x"]).ravel(),
                "lam_g": np.array(sol["lam_g"]).ravel(), "g": np.array(sol["g"]).ravel(),
                "f": float(sol["f"]), "time": elapsed, "success": bool(stats.get("success", False)),
                "status": str(stats.get("return_status", "unknown")), "iterations": int(stats.get("iter_count", -1))}
