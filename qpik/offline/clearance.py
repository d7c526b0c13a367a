"""Time-optimal mode: move a joint path that comes too close away, through the redundancy, geometry only.

When the IK chain's joint path comes closer than a margin (self-collision or scene), the
null-space stage (:mod:`qpik.offline.null_space`) started from it begins far outside its
distance rows (measured, FR3 line past a box behind the elbow, the path 64 mm into it:
300 IPOPT iterations, 18 s, no solution; with an adaptive barrier 240 iterations, 52 s).
So the geometry is mended first, without the timing: on the timing grid nodes
``0 = s_0 < … < s_N = 1`` the joint angles ``q_1 … q_N`` (``q_0 = q_start``) solve

    minimise   Σ_{n=1}^{N−1} |(q_{n+1} − q_n)/Δ_n − (q_n − q_{n−1})/Δ_{n−1}|² · 2/(Δ_{n−1} + Δ_n)
               (the bending energy ∫|q″|² ds of the piecewise linear path, Δ_n = s_{n+1} − s_n)
    subject to |fk_p(q_n) − p(s_n)|_∞ ≤ KNOT_SHARE·tol,  |e_R(R(s_n), R(q_n))|_∞ ≤ KNOT_SHARE·rot_tol
               (on the curve, as the null-space stage), the distance rows of fixed mode at each
               node (:mod:`qpik.offline.distance_rows`, slots chosen along the first path,
               :class:`qpik.offline.null_space.NodeSlots`), the IK chain's joint range
               (:func:`qpik.offline.seed.seed_bounds`),

with IPOPT from the first path. Each slot's four rows share a slack ``σ ≥ 0`` (m) with the
exact L1 penalty ``SLACK_WEIGHT·Σσ``: rows that cannot hold with the normals of a path deep
in contact (the normal of the nearest face is not a direction the null space can move in)
do not make the problem infeasible; while a slack remains the normals are re-taken at the
solution and the problem re-solved (at most ``ROUNDS`` solves). The cubic spline through the
solution at the nodes is evaluated at ``DENSE`` points per segment; where a pair is closer
than its margin by more than ``DISTANCE_SLACK`` its rows are tightened there and the problem
re-solved. The spline is then timed like any joint path and handed to the
null-space stage; the 1 kHz commands are judged as always (distances, deviation, validator).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from qpik.offline.distance_rows import ROWS_PER_SLOT, distance_rows_expression, slot_parameters
from qpik.offline.joint_path import CubicSpline, JointPath
from qpik.offline.null_space import KNOT_SHARE, NodeSlots
from qpik.offline.seed import seed_bounds
from qpik.offline.symbolic import fk_expression, rotation_error

if TYPE_CHECKING:
    from qpik.offline.distance_rows import DistanceModel
    from qpik.robot import Robot

POSE_PARAMETERS = 3 + 9 + 2  # p(s_n), R(s_n) (column-major), tol, rot_tol
SLACK_WEIGHT = 1e4  # per m of slack of a slot's rows (an exact L1 penalty: the rows hold when they can; one value tried)
SLACK_KEPT = 1e-6  # m: a largest slack below this counts as every row kept
# solves at most: normals re-taken at each solution while a slack or a shortfall remains (measured: FR3
# line past a box behind the elbow, 64 mm into it, 1 solve; the hand driven into link 2, no contact-free
# path, 8 solves ending 8.4 mm apart against the 10 mm margin)
ROUNDS = 8
_CACHE: dict[tuple, "ClearanceProblem"] = {}


class ClearanceProblem:
    """The geometric NLP of the module docs for ``N`` segments and one slot layout (cached)."""

    def __init__(self, robot: "Robot", n_segments: int, n_slots: int, capsules: tuple[int, ...], max_iterations: int):
        t0 = time.perf_counter()
        N = self.N = int(n_segments)
        self.n_params = POSE_PARAMETERS + n_slots * slot_parameters(len(capsules))
        q, p, slack = ca.SX.sym("q", 7), ca.SX.sym("p", self.n_params), ca.SX.sym("slack", n_slots)
        T = fk_expression(robot, q)
        pose = ca.vertcat((T[:3, 3] - p[0:3]) / p[12], rotation_error(ca.reshape(p[3:12], 3, 3), T[:3, :3]) / p[13])
        distance = distance_rows_expression(robot, q, p[POSE_PARAMETERS:], n_slots, capsules)
        rows = ca.vertcat(pose, *[row + slack[k // ROWS_PER_SLOT] for k, row in enumerate(distance)])
        node = ca.Function("node", [q, slack, p], [rows]).map(N)
        Q = ca.SX.sym("Q", 7, N)  # q_1 … q_N
        S = ca.SX.sym("S", n_slots, N)  # slack of each slot's rows (m, ≥ 0)
        P = ca.SX.sym("P", self.n_params, N)
        q0 = ca.SX.sym("q0", 7)
        s = ca.SX.sym("s", N + 1)  # the grid
        full = ca.horzcat(q0, Q)
        slopes = [(full[:, n + 1] - full[:, n]) / (s[n + 1] - s[n]) for n in range(N)]
        bending = sum(ca.sumsqr(slopes[n] - slopes[n - 1]) * 2 / (s[n + 1] - s[n - 1]) for n in range(1, N))
        self.n_rows = 6 + ROWS_PER_SLOT * n_slots
        self.box = KNOT_SHARE
        self.n_slots = n_slots
        nlp = {"x": ca.vertcat(ca.vec(Q), ca.vec(S)), "p": ca.vertcat(ca.vec(P), q0, s),
               "f": bending + SLACK_WEIGHT * ca.sum1(ca.vec(S)), "g": ca.vec(node(Q, S, P))}
        self.solver = ca.nlpsol("clearance", "ipopt", nlp, {
            "print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.max_iter": int(max_iterations),
            "ipopt.tol": 1e-6})
        self.build_time = time.perf_counter() - t0
        self.first_use = True

    def solve(self, Q0: np.ndarray, P: np.ndarray, q_start: np.ndarray, grid: np.ndarray, lower: np.ndarray,
              upper: np.ndarray) -> tuple[np.ndarray, float, dict]:
        """``Q0`` (N×7) initial joint angles at nodes 1…N, ``P`` (N × n_params) → (N×7, the
        largest slack (m), stats)."""
        N, m = self.N, self.n_slots
        lbg = np.tile(np.concatenate([np.full(6, -self.box), np.zeros(self.n_rows - 6)]), N)
        ubg = np.tile(np.concatenate([np.full(6, self.box), np.full(self.n_rows - 6, np.inf)]), N)
        sol = self.solver(x0=np.concatenate([Q0.ravel(), np.zeros(m * N)]), p=np.concatenate([P.ravel(), q_start, grid]),
                          lbx=np.concatenate([np.tile(lower, N), np.zeros(m * N)]),
                          ubx=np.concatenate([np.tile(upper, N), np.full(m * N, np.inf)]), lbg=lbg, ubg=ubg)
        x = np.array(sol["x"]).ravel()
        return x[:7 * N].reshape(N, 7), float(x[7 * N:].max(initial=0.0)), self.solver.stats()


def clearance_problem(robot: "Robot", n_segments: int, n_slots: int, capsules: tuple[int, ...],
                      max_iterations: int) -> ClearanceProblem:
    """The cached :class:`ClearanceProblem` (built on first use per robot, frame, size and slot layout)."""
    key = (robot.source, robot.ee_frame, int(n_segments), int(n_slots), tuple(capsules), int(max_iterations))
    if key not in _CACHE:
        _CACHE[key] = ClearanceProblem(robot, n_segments, n_slots, capsules, max_iterations)
    else:
        _CACHE[key].first_use = False
    return _CACHE[key]


def clear_path(robot: "Robot", path: JointPath, q_start: np.ndarray, grid: np.ndarray, distance: "DistanceModel",
               tolerance: float, orientation_tolerance: float, max_iterations: int) -> tuple[JointPath | None, str]:
    """The cubic spline through the solution of the module docs' NLP on ``grid`` (the first
    stage's timing grid) as a :class:`JointPath` keeping every ``distance`` pair's margin at
    ``DENSE`` points per segment, with a message line on what was done; or (None, why)."""
    t0 = time.perf_counter()
    N = len(grid) - 1
    slots = NodeSlots(distance, path, grid)
    ref = path.curve(grid[1:])
    pose = np.hstack([ref[:, :3, 3], np.transpose(ref[:, :3, :3], (0, 2, 1)).reshape(N, 9),
                      np.tile([tolerance, orientation_tolerance], (N, 1))])
    lower, upper = seed_bounds(robot, q_start)
    Q = path(grid[1:])[0]
    iterations, rounds, build = 0, 0, 0.0
    while True:
        n_slots, capsules = slots.layout()
        if not n_slots:
            return None, "no pair comes near along the path"
        nlp = clearance_problem(robot, N, n_slots, capsules, max_iterations)
        build += nlp.build_time if nlp.first_use else 0.0
        q_nodes = np.vstack([q_start[None], Q])
        P = np.hstack([pose, slots.parameters(q_nodes, capsules)[1:]])
        Q, slack, stats = nlp.solve(Q, P, q_start, grid, lower, upper)
        iterations += int(stats.get("iter_count", 0))
        rounds += 1
        if not stats.get("success", False):
            return None, f"no joint path found that keeps the distances ({stats.get('return_status')})"
        cleared = JointPath.through(robot, path.curve, CubicSpline(grid, np.vstack([q_start[None], Q])))
        short = slots.short_along(cleared)
        if slack > SLACK_KEPT and rounds < ROUNDS:
            continue  # the rows could not all hold with these normals: re-take them at this solution
        if not short:
            return cleared, (f"clearance: the joint path moved through the null space to keep the distances "
                             f"({rounds} solve(s), {iterations} iterations, build {build:.2f} s, "
                             f"{time.perf_counter() - t0:.2f} s)")
        if rounds >= ROUNDS:
            n, i, dist = short[0]
            a, b = distance.pairs[i].name
            return None, (f"no joint path found that keeps the distances: after {rounds} solves {a}-{b} at "
                          f"{dist * 1e3:.2f} mm between nodes {n} and {n + 1}")
        slots.tighten(short)
