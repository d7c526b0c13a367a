"""Time-optimal mode, second stage: optimise the joint path too (the arm's redundancy), not only its timing.

The first stage (:mod:`qpik.offline.time_optimal`) fixes the IK chain's joint path ``q(s)``
and finds its fastest timing. Here the joint path becomes a variable as well: on the same
timing grid ``0 = s_0 < … < s_N = 1`` (path parameter, normalised length of the curve) the
joint path is a C² cubic spline in s with its knots at the grid nodes, written stage-wise::

    node n:     q_n, q′_n, q″_n  (rad, rad per unit s, per unit s²),  ṡ_n, s̈_n
    segment n:  q‴_n (constant on [s_n, s_{n+1}]),  s⃛_n, h_n

    q_{n+1} = q_n + Δ q′_n + Δ² q″_n/2 + Δ³ q‴_n/6,  q′_{n+1} = q′_n + Δ q″_n + Δ² q‴_n/2,
    q″_{n+1} = q″_n + Δ q‴_n   (Δ = s_{n+1} − s_n),

and the timing variables and dynamics are those of :mod:`qpik.offline.timing` (scaled by the
nominal duration ``T0``). Objective: the duration ``Σ h_n`` plus ``w Σ Δ |q‴_n/σ₃|²`` (a small
smoothness term, ``w = SMOOTHING``). Rows, every one as a function of its stage only
(FATROP's stage-wise form):

* the pose at each node within a box of ``KNOT_SHARE`` of the tolerances per component:
  ``|fk_p(q_n) − p(s_n)|_∞ ≤ KNOT_SHARE·tol``, ``|e_R(R(s_n), R(q_n))|_∞ ≤ KNOT_SHARE·rot_tol``
  (:func:`qpik.offline.symbolic.rotation_error`): the nodes stay on the curve and the one
  null-space dimension per node is free. (Measured with a box of a quarter of the tolerances:
  the optimum zig-zags inside the tube from node to node, which the fixed Cartesian and torque
  coefficients below do not see: torque-rate and Cartesian excesses at 1 kHz, or, put back on
  the curve by IK, 2.5 % slower than predicted. The 0.1 mm tube itself is not worth more.)
* joint position (safe limits, joint 4 on the start side of the elbow flip): variable bounds;
* joint velocity ``lower(q_n) r ≤ q′_n ṡ_n ≤ upper(q_n) r`` with the robot's (on the FR3
  position-dependent) safe bounds at the *variable* ``q_n``, capped by the safe velocity
  limits (joint 3: the elbow's); Cartesian velocity: a bound on ṡ_n (the curve's p′, w);
* joint acceleration ``q′ s̈ + q″ ṡ²`` at the nodes and segment middles, joint jerk
  ``q′ s⃛ + 3 q″ ṡ s̈ + q‴ ṡ³`` at both ends of each segment, with the variable q′, q″, q‴;
* Cartesian acceleration and jerk, torque and torque rate: the first stage's rows with its
  coefficients (the Cartesian ones depend on the curve only, since fk(q_n) stays on it; the
  torque ones on q, taken at the first stage's path: the third stage below uses the exact ones);
* distances (:mod:`qpik.offline.distance_rows`, the rows of fixed mode: the projection bound
  ``n·(a_i(q_n) − b_j(q_n)) ≥ r_a + r_b + margin + extra``, a lower bound on the capsule
  distance for any unit ``n``) at the nodes, ``SLOTS`` pairs per node: those within
  ``margin + NEAR`` of contact along the first stage's path on the segments either side of the
  node (evaluated at ``DENSE`` points per segment); ``n`` the normal of the pair's closest
  points at the start path, then at the last solution. After each solve the new joint path is
  evaluated at ``DENSE`` points per segment; where a pair is closer than its margin by more
  than ``DISTANCE_SLACK``, its rows at the nodes either side get a slot (if they had none) and
  ``extra`` grows by twice the shortfall, and the NLP is re-solved from the solution (at most
  ``max_refinements`` times). The third stage judges every 1 kHz command (the geometry of a
  joint path does not depend on its timing).

Warm start: the first stage's joint path at the nodes (the cubic spline with knots at the
grid through it: consistent with the path dynamics) and its timing; IPOPT from there with a
small barrier parameter. Third stage: the solution's joint path, that piecewise cubic exactly
(:meth:`qpik.offline.joint_path.CubicSpline.from_pieces`), is timed again by the first
stage's machinery (:func:`qpik.offline.time_optimal.time_path`: every row with its exact
coefficients, the 1 kHz checks against the safe limits, the validator, the deviation of every
command from the curve), warm-started from the stage-2 timing. The faster of the two accepted
results is returned, so this stage never lengthens the motion; when it fails the first stage's
result comes back with a message line saying why.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from qpik.offline.compliance import joint_limit_table
from qpik.offline.distance_rows import (DISTANCE_SLACK, NEAR, ROWS_PER_SLOT, SLOTS, TIGHTEN_MIN, DistanceModel,
                                        distance_rows_expression, slot_parameters)
from qpik.offline.joint_path import CubicSpline, JointPath
from qpik.offline.result import OfflineResult
from qpik.offline.seed import seed_bounds
from qpik.offline.symbolic import fk_expression, rotation_error
from qpik.offline.timing import DYN_ROWS, NODE_ROWS, SEGMENT_ROWS, _end_rows, _node_rows

if TYPE_CHECKING:
    from qpik.offline.time_optimal import _TimingLaw
    from qpik.robot import Robot

NQ = 7
NX = 3 * NQ + 2  # q, q′/σ₁, q″/σ₂, v, a
NU = NQ + 2  # q‴/σ₃, j, H
POSE_ROWS = 6  # (fk_p(q_n) − p(s_n))/tol, e_R(R(s_n), R(q_n))/rot_tol
VEL_ROWS = 2 * NQ
#: stage parameters: p(s_n) 3, R(s_n) 9, Δ, Δ·N, node 26, mid 26, start 39, end 39 (the first stage's
#: Cartesian and torque coefficients), then tol, rot_tol, T0, σ₁, σ₂, σ₃, SMOOTHING weight, velocity ratio r
NP = 3 + 9 + 2 + 26 + 26 + 39 + 39 + 8
STAGE_ROWS = NX + 1 + POSE_ROWS + VEL_ROWS + 4 * NODE_ROWS  # dynamics, Δs, pose, velocity, node, mid, both ends
KNOT_SHARE = 0.01  # share of the tolerances the nodes may use, per component (see the module docs)
#: weight of Σ Δ |q‴/σ₃|² against the scaled duration (≈ 1). Measured (FR3 line, figure-eight):
#: 1e-3 left torque-rate excesses at 1 kHz between the nodes (final 0.761 s, 1.879 s), 1e-2 gave
#: 0.756 s, 1.887 s, 1e-1 0.753 s, 1.892 s with up to twice the iterations
SMOOTHING = 1e-2
_CACHE: dict[tuple, "NullSpaceProblem"] = {}
#: IPOPT from the first stage's solution with a small barrier parameter (measured, FR3 figure-eight:
#: 31 iterations, 1.6 s; FATROP 235 iterations, 5.1 s; IPOPT's adaptive barrier ran off to
#: durations of 50 s and more)
SOLVER = "ipopt"
SOLVER_OPTIONS: dict[str, tuple[dict[str, Any], ...]] = {"fatrop": ({"fatrop.mu_init": 1e-3},), "ipopt": ({},)}
DENSE = 10  # points per grid segment at which the distances along a joint path are evaluated


class NullSpaceProblem:
    """The joint-path-and-timing NLP of one robot on ``N`` segments (built once, cached);
    ``n_slots`` distance pairs per node with rows built with the robot ``capsules`` (indices
    into ``robot.collision``), their slot parameters after the ``NP`` stage parameters."""

    def __init__(self, robot: "Robot", n_segments: int, max_iterations: int, solver: str, variant: int,
                 n_slots: int = 0, capsules: tuple[int, ...] = ()):
        t0 = time.perf_counter()
        N = self.N = int(n_segments)
        caps = joint_limit_table(robot)
        A, J, V = (ca.DM(caps[k]) for k in ("acceleration", "jerk", "velocity"))
        self.n_params = NP + n_slots * slot_parameters(len(capsules)) if n_slots else NP
        self.n_distance = ROWS_PER_SLOT * n_slots
        x, u, p = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("p", self.n_params)
        tol_p, tol_r, T0, s1, s2, s3, weight, r_vel = (p[144 + k] for k in range(8))
        q, dq, ddq, v, a = x[0:7], x[7:14] * s1, x[14:21] * s2, x[21], x[22]
        dddq, j, H = u[0:7] * s3, u[7], u[8]
        delta, ds = p[12], p[13]
        # path dynamics in s (exact for constant q‴) and timing dynamics in t (as qpik.offline.timing)
        h = H / N
        q_end = q + delta * dq + delta**2 * ddq / 2 + delta**3 * dddq / 6
        dq_end = dq + delta * ddq + delta**2 * dddq / 2
        ddq_end = ddq + delta * dddq
        v_end = v + h * a + h**2 * j / 2
        a_end = a + h * j
        F = ca.vertcat(q_end, dq_end / s1, ddq_end / s2, v_end, a_end)
        self.F = ca.Function("F", [x, u, p], [F])
        # rows of the stage
        T = fk_expression(robot, q)
        pose = ca.vertcat((T[:3, 3] - p[0:3]) / tol_p, rotation_error(ca.reshape(p[3:12], 3, 3), T[:3, :3]) / tol_r)
        lower, upper = robot.velocity_bounds(q, safe=True)
        upper, lower = ca.fmin(upper, V), ca.fmax(lower, -V)
        qdot = dq * v / T0  # rad/s
        velocity = ca.vertcat(qdot - r_vel * upper, r_vel * lower - qdot)  # ≤ 0
        node_c, mid_c = p[14:40], p[40:66]
        start_c, end_c = p[66:105], p[105:144]
        self.velocity = ca.Function("velocity", [x, p], [velocity])

        def node_rows(vv: ca.SX, aa: ca.SX, d1: ca.SX, d2: ca.SX, c: ca.SX) -> ca.SX:
            return _node_rows(vv, aa, ca.vertcat(d1 / A / T0**2, d2 / A / T0**2, c))

        def end_rows(vv: ca.SX, aa: ca.SX, jj: ca.SX, d1: ca.SX, d2: ca.SX, d3: ca.SX, c: ca.SX) -> ca.SX:
            return _end_rows(vv, aa, jj, ca.vertcat(d1 / J / T0**3, d2 / J / T0**3, d3 / J / T0**3, c))

        distance = (ca.vertcat(*distance_rows_expression(robot, q, p[NP:], n_slots, capsules)) if n_slots
                    else ca.SX(0, 1))
        half = delta / 2
        dq_mid = dq + half * ddq + half**2 * dddq / 2
        ddq_mid = ddq + half * dddq
        v_mid = v + h * a / 2 + h**2 * j / 8
        a_mid = a + h * j / 2
        path_rows = ca.vertcat(N * (h * v + h**2 * a / 2 + h**3 * j / 6) - ds, pose, velocity,
                               node_rows(v, a, dq, ddq, node_c), node_rows(v_mid, a_mid, dq_mid, ddq_mid, mid_c),
                               end_rows(v, a, j, dq, ddq, dddq, start_c),
                               end_rows(v_end, a_end, j, dq_end, ddq_end, dddq, end_c), distance)
        self.rows = ca.Function("rows", [x, u, p], [path_rows])
        self.final = ca.Function("final", [x, p], [ca.vertcat(pose, velocity, node_rows(v, a, dq, ddq, node_c),
                                                             distance)])
        cost = H / N + weight * delta * ca.sumsqr(u[0:7])
        self.cost = ca.Function("cost", [x, u, p], [cost])
        # the NLP (MX of the stage functions, expanded to SX by the solver)
        X = [ca.MX.sym(f"x{n}", NX) for n in range(N + 1)]
        U = [ca.MX.sym(f"u{n}", NU) for n in range(N)]
        P = ca.MX.sym("P", self.n_params, N + 1)
        Q0 = ca.MX.sym("q0", NQ)
        g, f, w = [], 0, []
        for n in range(N):
            w += [X[n], U[n]]
            g.append(X[n + 1] - self.F(X[n], U[n], P[:, n]))
            if n == 0:  # start at q_start, at rest (after the first gap: FATROP's structure detection
                g += [X[0][0:7] - Q0, X[0][21], X[0][22]]  # takes rows before it for dynamics)
            g.append(self.rows(X[n], U[n], P[:, n]))
            f += self.cost(X[n], U[n], P[:, n])
        w.append(X[N])
        g += [self.final(X[N], P[:, N]), X[N][21], X[N][22]]
        self.n_w, self.n_start = N * (NX + NU) + NX, NQ + 2
        nlp = {"x": ca.vertcat(*w), "p": ca.vertcat(ca.vec(P), Q0), "f": f, "g": ca.vertcat(*g)}
        self.n_g = nlp["g"].numel()
        self.solver_name = solver
        if solver == "fatrop":
            stage = np.zeros(STAGE_ROWS + self.n_distance, bool)
            stage[:NX + 1] = True
            first = np.concatenate([stage[:NX], np.ones(self.n_start, bool), stage[NX:]])
            tail = np.concatenate([np.zeros(POSE_ROWS + VEL_ROWS + NODE_ROWS + self.n_distance, bool), np.ones(2, bool)])
            options = {"print_time": False, "structure_detection": "auto", "fatrop.print_level": 0, "expand": True,
                       "fatrop.tol": 1e-8, "fatrop.max_iter": int(max_iterations),
                       "equality": np.concatenate([first, np.tile(stage, N - 1), tail]).tolist()}
        elif solver == "ipopt":
            # a loose tolerance: the third stage re-times the path exactly (measured, FR3 figure-eight
            # and waypoints_12: 23 and 49 iterations instead of 34 and 62, final durations within 0.4 %)
            options = {"print_time": False, "expand": True, "ipopt.print_level": 0, "ipopt.sb": "yes",
                       "ipopt.tol": 1e-5, "ipopt.acceptable_tol": 1e-3, "ipopt.acceptable_iter": 3,
                       "ipopt.max_iter": int(max_iterations), "ipopt.mu_strategy": "monotone", "ipopt.mu_init": 1e-4,
                       "ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-6,
                       "ipopt.warm_start_mult_bound_push": 1e-6}
        else:
            raise ValueError(f"unknown solver {solver!r}; use 'fatrop' or 'ipopt'")
        options.update(SOLVER_OPTIONS[solver][variant])
        self.solver = ca.nlpsol("null_space", solver, nlp, options)
        self.build_time = time.perf_counter() - t0
        self.first_use = True

    def solve(self, w0: np.ndarray, P: np.ndarray, q0: np.ndarray, lbx: np.ndarray, ubx: np.ndarray,
              lbg: np.ndarray, ubg: np.ndarray) -> dict[str, Any]:
        t0 = time.perf_counter()
        sol = self.solver(x0=w0, p=np.concatenate([P.ravel(), q0]), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        elapsed = time.perf_counter() - t0
        stats = self.solver.stats()
        status = stats.get("return_status")
        return {"x": np.array(sol["x"]).ravel(), "time": elapsed, "success": bool(stats.get("success", False)),
                "status": status if isinstance(status, str) else str(stats.get("unified_return_status", status)),
                "iterations": int(stats.get("iter_count", -1))}

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States (N+1)×23 and controls N×9 (scaled) from the flat vector."""
        body = w[:self.N * (NX + NU)].reshape(self.N, NX + NU)
        return np.vstack([body[:, :NX], w[-NX:][None]]), body[:, NX:]

    def pack(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        return np.concatenate([np.hstack([X[:-1], U]).ravel(), X[-1]])


def null_space_problem(robot: "Robot", n_segments: int, max_iterations: int, solver: str,
                       variant: int, n_slots: int = 0, capsules: tuple[int, ...] = ()) -> NullSpaceProblem:
    """The cached :class:`NullSpaceProblem` (built on the first use per robot, frame, size and
    distance-row layout)."""
    capsules = tuple(capsules) if n_slots else ()
    key = (robot.source, robot.ee_frame, int(n_segments), int(max_iterations), solver, int(variant), int(n_slots),
           capsules)
    if key in _CACHE:
        _CACHE[key].first_use = False
    else:
        _CACHE[key] = NullSpaceProblem(robot, n_segments, max_iterations, solver, variant, n_slots, capsules)
    return _CACHE[key]


def improve(robot: "Robot", path: JointPath, q_start: np.ndarray, fixed: OfflineResult, law: "_TimingLaw",
            z: np.ndarray, *, tolerance: float, orientation_tolerance: float, margin: float, max_refinements: int,
            max_iterations: int, torque: bool, solver: str, verbose: bool,
            distance: DistanceModel | None = None) -> OfflineResult:
    """Stages 2 and 3 (module docs) after the fixed-path result ``fixed`` (its timing law ``law``
    and NLP solution ``z``): the faster accepted result of the two (``fixed`` not accepted: the
    new one if accepted), with a message line on what the null-space stage did. ``distance``:
    the pairs kept apart (rows at the nodes, module docs), None: none."""
    from qpik.offline.time_optimal import time_path

    t_start = time.perf_counter()
    N, grid = law.N, law.grid
    slots = NodeSlots(distance, path, grid) if distance is not None and distance.pairs else None
    q_nodes = path(grid)[0]  # where the slot normals are taken: the first stage's path, then each solution
    build, solve_time, iterations, rounds = 0.0, 0.0, 0, 0
    w0 = None
    new_path, problem = None, ""
    while True:
        n_slots, capsules = slots.layout() if slots is not None else (0, ())
        P, start, lbx, ubx, lbg, ubg = _numbers(robot, path, q_start, law, z, tolerance, orientation_tolerance, margin,
                                                ROWS_PER_SLOT * n_slots)
        if n_slots:
            P = np.hstack([P, slots.parameters(q_nodes, capsules)])
        w0 = start if w0 is None else w0
        for variant in range(len(SOLVER_OPTIONS[SOLVER])):
            nlp = null_space_problem(robot, N, max_iterations, SOLVER, variant, n_slots, capsules)
            build += nlp.build_time if nlp.first_use else 0.0
            sol = nlp.solve(w0, P, q_start, lbx, ubx, lbg, ubg)
            solve_time += sol["time"]
            iterations += sol["iterations"]
            if sol["success"]:
                break
        rounds += 1
        X, U = nlp.unpack(sol["x"])
        T0, s1, s2, s3 = P[0, 146:150]
        predicted = float(np.sum(U[:, 8]) * T0 / N)
        if verbose:
            import sys

            sys.stderr.write(f"qpik optimize (time-optimal null space): {SOLVER}: {sol['status']}, {sol['iterations']} "
                             f"iterations, duration {predicted:.3f} s (fixed path {fixed.duration:.3f} s), "
                             f"{n_slots} distance slots per node, {sol['time']:.2f} s\n")
        if not sol["success"]:
            break
        knots = (X[:, 0:7], X[:, 7:14] * s1, X[:, 14:21] * s2, U[:, 0:7] * s3)
        new_path, problem = _stage_path(robot, path, q_start, grid, knots)
        if new_path is None or slots is None:
            break
        short = slots.short_along(new_path)
        if not short or rounds > max_refinements:
            break
        slots.tighten(short)  # the pairs closer than their margins between the nodes: rows there, tightened
        q_nodes, w0 = X[:, 0:7], sol["x"]

    def keep_fixed(why: str) -> OfflineResult:
        fixed.message += f"\nnull-space stage: {why}; the fixed-path result is kept"
        fixed.build_time += build
        fixed.solve_time += solve_time
        fixed.iterations += iterations
        return fixed

    if not sol["success"]:
        return keep_fixed(f"no solution ({sol['status']} after {sol['iterations']} iterations)")
    if new_path is None:
        return keep_fixed(problem)
    z0 = np.zeros(4 * N + 2)
    z0[0::4], z0[1::4], z0[2::4], z0[3::4] = X[:, 21], X[:, 22], U[:, 7], U[:, 8]
    result, _, _ = time_path(robot, new_path, q_start, N, tolerance, orientation_tolerance, margin, max_refinements,
                             max_iterations, torque, solver, verbose, grid=grid, z0=(T0, z0),
                             label="timing of the new path", distance=distance)
    if not result.ok or (fixed.ok and result.duration > fixed.duration):
        why = ("its joint path was timed at " + f"{result.duration:.3f} s" if result.ok
               else "the timing of its joint path was not accepted: " + result.message.splitlines()[-1])
        return keep_fixed(why)
    total = time.perf_counter() - t_start
    rows = (f"; distance rows for {len(set(slots.pair[slots.pair >= 0].tolist()))} pair(s) at "
            f"{int(np.any(slots.pair >= 0, axis=1).sum())} nodes, {rounds} solve(s)" if slots is not None and n_slots
            else "")
    result.message = (f"null-space stage: joint path optimised with its timing ({SOLVER}, {iterations} iterations, "
                      f"predicted {predicted:.3f} s{rows}), re-timed at {result.duration:.3f} s; the joint path it "
                      f"started from took {fixed.duration:.3f} s" + ("" if fixed.ok else " and was not accepted")
                      + f"; stages 2-3 {total:.2f} s\n" + result.message)
    result.build_time += fixed.build_time + build
    result.solve_time += fixed.solve_time + solve_time
    result.iterations += fixed.iterations + iterations
    result.solves += fixed.solves + rounds
    return result


class NodeSlots:
    """Which pairs have distance rows at which node of the null-space NLP (``SLOTS`` per node,
    −1: inactive; node 0, ``q_start``, has none) and by how much each is tightened (m)."""

    def __init__(self, distance: DistanceModel, path: JointPath, grid: np.ndarray):
        self.distance, self.grid = distance, grid
        N = len(grid) - 1
        self.pair = np.full((N + 1, SLOTS), -1)
        self.extra = np.zeros((N + 1, SLOTS))
        self.capsules: tuple[int, ...] = ()
        s, segment = self.dense()
        below = distance.distances(path(s)[0]) - distance.margins()[None]  # along the first stage's path
        per_segment = np.minimum.reduceat(below, np.searchsorted(segment, np.arange(N)), axis=0)  # (N, P)
        near = np.minimum(np.vstack([per_segment[:1], per_segment]), np.vstack([per_segment, per_segment[-1:]]))
        near[N] = np.minimum(near[N], below[-1])
        for n in range(1, N + 1):  # the nodes either side of each segment see the pairs near on it
            order = [int(i) for i in np.argsort(near[n]) if near[n, i] < NEAR][:SLOTS]
            self.pair[n, :len(order)] = order

    def dense(self) -> tuple[np.ndarray, np.ndarray]:
        """``DENSE`` path parameters per grid segment (from its start node) and s = 1, with the
        segment index of each."""
        N = len(self.grid) - 1
        frac = np.arange(DENSE) / DENSE
        s = (self.grid[:-1, None] + np.diff(self.grid)[:, None] * frac[None]).ravel()
        return np.append(s, 1.0), np.append(np.repeat(np.arange(N), DENSE), N - 1)

    def layout(self) -> tuple[int, tuple[int, ...]]:
        """(slots per node, capsules the rows are built with): (0, ()) while no node has a pair;
        the capsules only grow (a cached NLP per set)."""
        if not np.any(self.pair >= 0):
            return 0, ()
        self.capsules = tuple(sorted(set(self.capsules) | set(self.distance.capsules(self.pair))))
        return SLOTS, self.capsules

    def parameters(self, q_nodes: np.ndarray, capsules: tuple[int, ...]) -> np.ndarray:
        """Slot parameters (N+1, SLOTS·width) at the node configurations ``q_nodes``."""
        C = len(capsules)
        out = []
        for n, q in enumerate(q_nodes):
            out.append(np.concatenate([DistanceModel.inactive(C) if i < 0 else
                                       self.distance.slot(int(i), q, float(e), capsules)
                                       for i, e in zip(self.pair[n], self.extra[n])]))
        return np.array(out)

    def short_along(self, path: JointPath) -> list[tuple[int, int, float]]:
        """(segment, pair, distance (m)) where ``path`` at ``DENSE`` points per segment is closer
        than a margin by more than ``DISTANCE_SLACK``: the worst per segment and pair."""
        s, segment = self.dense()
        d = self.distance.distances(path(s)[0])
        found: dict[tuple[int, int], float] = {}
        for k, i in zip(*np.nonzero(d < self.distance.margins()[None] - DISTANCE_SLACK)):
            key = (int(segment[k]), int(i))
            found[key] = min(found.get(key, np.inf), float(d[k, i]))
        return [(n, i, dist) for (n, i), dist in sorted(found.items())]

    def tighten(self, short: list[tuple[int, int, float]]) -> None:
        """Rows for each short pair at the nodes either side of its segment (the farthest slot
        there replaced when all are taken), their offset raised by twice the shortfall +
        ``TIGHTEN_MIN`` (as fixed mode)."""
        for n, i, dist in short:
            for k in (n, n + 1):
                if k == 0:
                    continue
                row = self.pair[k]
                if i in row:
                    slot = int(np.flatnonzero(row == i)[0])
                else:
                    slot = int(np.flatnonzero(row < 0)[0]) if np.any(row < 0) else SLOTS - 1
                    self.extra[k, slot] = 0.0
                row[slot] = i
                self.extra[k, slot] += 2.0 * (self.distance.pairs[i].margin - dist) + TIGHTEN_MIN


def _numbers(robot: "Robot", path: JointPath, q_start: np.ndarray, law: "_TimingLaw", z: np.ndarray, tol: float,
             rot_tol: float, margin: float, n_distance: int = 0) -> tuple[np.ndarray, ...]:
    """Parameters (N+1)×NP, initial guess and bounds of :class:`NullSpaceProblem` from the first
    stage; ``n_distance`` distance rows per node (≥ 0; their slot parameters are the caller's)."""
    from qpik.offline.time_optimal import INACTIVE_BOUND, MIN_SEGMENT

    N, grid, T0 = law.N, law.grid, law.T0
    d = law.right
    delta = np.diff(grid)
    ref = path.curve(grid)
    # the start: the spline with knots at the grid through the first stage's path there (its
    # q, q′, q″ at the nodes and q‴ per segment meet the path dynamics exactly)
    start_path = CubicSpline(grid, d.q)
    q, dq, ddq, _ = start_path(grid)
    jerks = start_path.d3
    s1, s2, s3 = (max(float(np.abs(x).max()), 1e-6) for x in (dq, ddq, jerks))
    _, node, mid, start, end = law.parameters()
    P = np.zeros((N + 1, NP))
    P[:, 0:3] = ref[:, :3, 3]
    P[:, 3:12] = np.transpose(ref[:, :3, :3], (0, 2, 1)).reshape(N + 1, 9)  # column-major, as ca.reshape
    P[:N, 12], P[:N, 13] = delta, delta * N
    P[:, 14:40] = node[:, 14:]
    P[:N, 40:66], P[:N, 66:105], P[:N, 105:144] = mid[:, 14:], start[:, 21:], end[:, 21:]
    P[:, 144:152] = [tol, rot_tol, T0, s1, s2, s3, SMOOTHING, 1.0 - margin]
    # initial guess: the first stage's path and timing
    X = np.zeros((N + 1, NX))
    X[:, 0:7], X[:, 7:14], X[:, 14:21] = q, dq / s1, ddq / s2
    X[:, 21], X[:, 22] = z[0::4], z[1::4]
    U = np.zeros((N, NU))
    U[:, 0:7], U[:, 7], U[:, 8] = jerks / s3, z[2::4], z[3::4]
    w0 = np.concatenate([np.hstack([X[:-1], U]).ravel(), X[-1]])
    # variable bounds
    lower, upper = seed_bounds(robot, q_start)
    cart = robot.safe_cartesian_limits
    with np.errstate(divide="ignore"):
        cap = np.minimum(cart.translation_velocity_max / np.linalg.norm(d.p1, axis=1),
                         cart.rotation_velocity_max / np.linalg.norm(d.w1, axis=1))
    cap = np.minimum(cap, 1e3) * T0 * (1.0 - margin)
    xlo, xhi = np.full((N + 1, NX), -np.inf), np.full((N + 1, NX), np.inf)
    xlo[:, 0:7], xhi[:, 0:7] = lower, upper
    xlo[1:-1, 21], xhi[1:-1, 21] = 0.0, cap[1:-1]
    ulo, uhi = np.full((N, NU), -np.inf), np.full((N, NU), np.inf)
    ulo[:, 8], uhi[:, 8] = MIN_SEGMENT, 1e3
    lbx = np.concatenate([np.hstack([xlo[:-1], ulo]).ravel(), xlo[-1]])
    ubx = np.concatenate([np.hstack([xhi[:-1], uhi]).ravel(), xhi[-1]])
    # row bounds: pose box, velocity (≤ 0), and the first stage's bounds of the timing rows
    lo, hi = law.row_bounds(law.initial_bounds(1.0 - margin))
    seg_lo = lo[2:2 + N * SEGMENT_ROWS].reshape(N, SEGMENT_ROWS)[:, DYN_ROWS:]
    seg_hi = hi[2:2 + N * SEGMENT_ROWS].reshape(N, SEGMENT_ROWS)[:, DYN_ROWS:]
    last_lo, last_hi = lo[2 + N * SEGMENT_ROWS:-2], hi[2 + N * SEGMENT_ROWS:-2]
    box = np.full(POSE_ROWS, KNOT_SHARE)
    vel_lo, vel_hi = np.full(VEL_ROWS, -INACTIVE_BOUND), np.zeros(VEL_ROWS)
    gap = np.zeros(NX + 1)
    dist_lo, dist_hi = np.zeros(n_distance), np.full(n_distance, np.inf)
    stage_lo = np.hstack([np.tile(gap, (N, 1)), np.tile(-box, (N, 1)), np.tile(vel_lo, (N, 1)), seg_lo,
                          np.tile(dist_lo, (N, 1))])
    stage_hi = np.hstack([np.tile(gap, (N, 1)), np.tile(box, (N, 1)), np.tile(vel_hi, (N, 1)), seg_hi,
                          np.tile(dist_hi, (N, 1))])
    start_rows = np.zeros(NQ + 2)
    lbg = np.concatenate([stage_lo[0, :NX], start_rows, stage_lo[0, NX:], stage_lo[1:].ravel(), -box, vel_lo, last_lo,
                          dist_lo, np.zeros(2)])
    ubg = np.concatenate([stage_hi[0, :NX], start_rows, stage_hi[0, NX:], stage_hi[1:].ravel(), box, vel_hi, last_hi,
                          dist_hi, np.zeros(2)])
    return P, w0, lbx, ubx, lbg, ubg


def _stage_path(robot: "Robot", path: JointPath, q_start: np.ndarray, grid: np.ndarray,
                knots: tuple[np.ndarray, ...]) -> tuple[JointPath | None, str]:
    """The stage-2 joint path, the piecewise cubic ``knots`` = (q, q′, q″ at the nodes, q‴ per
    segment) on ``grid``, as a :class:`JointPath`; (None, why) when it breaks a position or
    elbow limit between the nodes. Its distance from the curve is judged at every 1 kHz command."""
    from qpik.offline.time_optimal import _path_problem

    new_path = JointPath.through(robot, path.curve, CubicSpline.from_pieces(grid, *knots))
    problem = _path_problem(robot, new_path, q_start)
    return (None, problem) if problem else (new_path, "")
