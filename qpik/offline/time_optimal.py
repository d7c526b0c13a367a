"""Time-optimal mode: fix the joint path, optimise its timing (a 1-D problem), then the path too.

Pipeline of :func:`optimize_time_optimal` (steps 2–6: :func:`time_path`):

1. joint path ``q(s)``: the C² curve through the poses in its normalised length ``s``
   (:class:`qpik.offline.curve.GeometricCurve`), IK at samples equidistant in ``s``, cubic
   spline (:class:`qpik.offline.joint_path.JointPath`; the samples are doubled until fk(q(s))
   stays within a quarter of the tolerances (SPLINE_SHARE) halfway between them — measured: bisecting only
   the intervals outside gave 8 % longer motions, the timing rows need q′, q″, q‴ accurate
   everywhere); checked densely against the safe joint
   position limits and the elbow side (joint 4 stays on ``q_start``'s side of
   ``robot.q_elbow_flip``; joint 3's elbow limits are rate limits, handled below);
2. timing grid (:func:`timing_grid`): nodes equidistant in an estimate of the time spent
   along the path (dense where the joint path turns sharply or nears a velocity bound, and
   at the ends, where the motion starts from and ends at rest), every s-derivative the
   limits need at the nodes (:mod:`qpik.offline.path_derivatives`);
3. the timing NLP (:mod:`qpik.offline.timing`, cached per grid size, FATROP by default)
   against the SAFE limits (``robot.safe_joint_limits``, ``robot.safe_cartesian_limits``,
   ``robot.velocity_bounds(q, safe=True)``, joint 3 also within the safe elbow limits)
   scaled by ``1 − margin``; Cartesian and torque rows that provably cannot reach half
   their limit are left out; if no timing meets the recommended torque rows, it is solved
   without them (reported);
4. exact 1 kHz output: the duration ``T`` is rounded up to whole ticks, ``T' = ⌈T/dt⌉ dt``,
   and the law slowed uniformly, ``s'(t) = s(t T/T')`` (velocity, acceleration and jerk
   divided by c, c², c³ with c = T'/T ≥ 1); ``q_k = q(s'(k dt))``, then two copies of the
   last command (the last three are identical: at rest);
5. verify: every tick against the safe limits (:func:`qpik.offline.compliance.check_safe`)
   and the torques the validator recomputes. The NLP bounds hold at the grid nodes; where a
   tick between them exceeds a limit, the rows of that limit around it are tightened by the
   excess and the NLP re-solved warm (at most ``max_refinements`` times, and only when
   the excess would cost more than a 1 % slow-down); what remains is removed by a uniform
   slow-down (c from the worst excess: c, √c, ∛c for velocity, acceleration, jerk). The 1 kHz backward differences average the continuous derivatives
   over the last ticks, so a law within the limits everywhere stays within them at 1 kHz;
6. the validator (:func:`qpik.check.check_trajectory`, spec limits, with the ``scene``) on
   the final commands, and the distances: every self-collision pair (robot with a collision
   model) and every pair of a robot capsule and a ``scene`` obstacle at every 1 kHz command
   against its margin (``robot.margins``; :class:`qpik.offline.distance_rows.DistanceModel`,
   exact distances). The joint path's geometry does not depend on the timing, so the commands
   sample it densely (Δs per tick ≤ ṡ_max dt); a pair closer than its margin by more than
   ``DISTANCE_SLACK`` makes the result ``ok=False``, naming the command, its path sample and
   the pair;
7. (``null_space=True``, the default) the null-space stage (:mod:`qpik.offline.null_space`):
   the joint path and its timing optimised together from this solution (the redundancy
   of 7 joints for a 6-D task; with distance rows at the nodes for the pairs that come near
   along the path), then steps 2–6 on the new joint path; the faster accepted result is
   returned. When the fixed-path result failed only by its distances (the IK chain too close;
   no timing changes that), the joint path is first moved away through the redundancy
   (:mod:`qpik.offline.clearance`, geometry only), timed by steps 2–6, and this stage started
   from there; if that fails too, the fixed-path result comes back with a line saying why.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from qpik.offline.compliance import Excess, check_safe, joint_limit_table, position_range
from qpik.offline.curve import GeometricCurve, pose_spread
from qpik.offline.distance_rows import DistanceModel
from qpik.offline.errors import PathUnreachable
from qpik.offline.integration import differences
from qpik.offline.joint_path import JointPath
from qpik.offline.path_derivatives import PathDerivatives, path_derivatives, third_derivatives
from qpik.offline.result import OfflineResult
from qpik.offline.timing import (DYN_ROWS, END_ROWS, NODE_ROWS, NORM_ROWS, REST_ROWS, SEGMENT_ROWS,
                                 SOLVER_VARIANTS, timing_problem)

if TYPE_CHECKING:
    from qpik.robot import Robot
    from qpik.scene import Scene

DT = 1e-3
MODE = "time_optimal"
JOINT_PATH_SAMPLES = 200
MAX_JOINT_PATH_SAMPLES = 3200
INACTIVE_BOUND = 1e6  # bound of a left-out row (ratio units: never reached)
SPLINE_SHARE = 0.25  # share of the path tolerance the joint-path spline may use between its samples (the commands are q(s_k): the rest is margin)
MIN_SEGMENT = 1e-4  # lower bound of a scaled segment duration H (h ≥ 1e-4 T0/N)
SLOW_DOWN_ROUNDS = 5
SLOW_DOWN_INSTEAD = 0.01  # a uniform slow-down by at most this fraction replaces a re-solve (measured: saves the second solve on both figure-eights, costs <= 0.5 % of duration)
NODE_NAMES = ([f"joint acceleration joint {i}" for i in range(1, 8)] + ["Cartesian translation acceleration",
              "Cartesian rotation acceleration"] + [f"torque joint {i}" for i in range(1, 8)])
END_NAMES = ([f"joint jerk joint {i}" for i in range(1, 8)] + ["Cartesian translation jerk", "Cartesian rotation jerk"]
             + [f"torque rate joint {i}" for i in range(1, 8)])


@dataclass
class _Bounds:
    """Row bounds as fractions of the safe limits: velocity caps per node, acceleration rows
    per node and per segment middle, jerk rows per segment end (start, end)."""

    velocity: np.ndarray
    node: np.ndarray
    mid: np.ndarray
    end: np.ndarray


def optimize_time_optimal(robot: "Robot", poses: np.ndarray, q_start: np.ndarray, *, segments: int = 100,
                          samples: int = JOINT_PATH_SAMPLES, tolerance: float = 1e-4,
                          orientation_tolerance: float = math.radians(0.05), margin: float = 0.01,
                          max_refinements: int = 3, max_iterations: int = 300, q_init: Any = None,
                          torque: bool = True, solver: str = "fatrop", null_space: bool = True,
                          scene: "Scene | None" = None, verbose: bool = True) -> OfflineResult:
    """Shortest-duration 1 kHz commands along the geometric path ``poses`` (N×4×4, already
    validated, starting at ``fk(q_start)``) from rest at ``q_start`` to rest.

    ``segments``: timing grid size N; ``samples``: IK samples of the joint path (doubled,
    up to 3200, until fk(q(s)) halfway between samples is within SPLINE_SHARE of the tolerances); ``margin``:
    fraction kept below every safe limit in the NLP; ``torque``: include the recommended
    torque and torque-rate limits as constraints (else they are only reported by the
    validator). ``solver``: "fatrop" (default; stage-wise, measured 0.12 s and 31 iterations
    on the FR3 figure-eight) or "ipopt" (with the progress line; measured to need far more
    iterations on the same problem). ``null_space``: after the fixed-path result, run the
    null-space stage (step 7; it never returns a longer motion). ``scene`` (a :class:`qpik.Scene`):
    obstacles kept ``robot.margins.scene`` away (step 6, and rows of the null-space stage);
    self-collision is kept ``robot.margins.self_collision`` apart in either case. With ``verbose`` each solve reports one line on stderr
    (IPOPT: updated every iteration). Raises :class:`qpik.offline.PathUnreachable` when the
    IK chain fails."""
    if segments < 4:
        raise ValueError("segments (knots) must be ≥ 4")
    if solver not in SOLVER_VARIANTS:
        raise ValueError(f"unknown timing solver {solver!r}; use 'fatrop' or 'ipopt'")
    if not 0 <= margin < 0.5:
        raise ValueError("margin (timing_margin) must be in [0, 0.5)")
    if isinstance(q_init, str):
        raise ValueError(f"q_init={q_init!r} is a fixed-mode seed; time-optimal mode takes N×7 joint angles")
    if q_init is not None:
        q_init = np.asarray(q_init, dtype=float)
        if q_init.shape != (len(poses), 7) or not np.all(np.isfinite(q_init)):
            raise ValueError(f"q_init must be {len(poses)}×7 finite joint angles, got shape {q_init.shape}")
    sl = robot.safe_joint_limits
    outside = np.flatnonzero((q_start < sl.position_min) | (q_start > sl.position_max))
    if len(outside):  # the IK chain's limit potential is unbounded at the range's ends (measured: a wild chain)
        j = int(outside[0])
        return _failed(robot, q_start, tolerance, orientation_tolerance,
                       f"q_start puts joint {j + 1} at {q_start[j]:.4f} rad, outside its safe position limits "
                       f"[{sl.position_min[j]:.4f}, {sl.position_max[j]:.4f}]: time-optimal mode keeps the whole "
                       f"joint path inside them; fixed mode plans from such a start (never further out), or start inside")
    _check_moves(poses, tolerance, orientation_tolerance)
    curve = GeometricCurve(poses)
    path = JointPath(robot, poses, q_start, samples, q_init, curve=curve)
    while len(_intervals_outside(path, SPLINE_SHARE * tolerance, SPLINE_SHARE * orientation_tolerance)):
        if samples >= MAX_JOINT_PATH_SAMPLES:
            break  # the 1 kHz deviation check reports it
        samples *= 2  # uniformly: the timing rows need q′, q″, q‴ accurate everywhere, not only fk(q)
        path = JointPath(robot, poses, q_start, samples, q_init, curve=curve)
    problem = _path_problem(robot, path, q_start)
    if problem is not None:
        return _failed(robot, q_start, tolerance, orientation_tolerance, problem)
    distance = DistanceModel.build(robot, scene)
    fixed, law, z = time_path(robot, path, q_start, segments, tolerance, orientation_tolerance, margin,
                              max_refinements, max_iterations, torque, solver, verbose, distance=distance)
    if not null_space or law is None or not (fixed.ok or failed_by_distances_only(fixed)):
        return fixed
    from qpik.offline.null_space import improve

    stage = dict(tolerance=tolerance, orientation_tolerance=orientation_tolerance, margin=margin,
                 max_refinements=max_refinements, max_iterations=max_iterations, torque=torque, solver=solver,
                 verbose=verbose, distance=distance)
    if fixed.ok:
        return improve(robot, path, q_start, fixed, law, z, **stage)
    # only the distances failed: mend the geometry first (qpik.offline.clearance), time it, then the null space
    from qpik.offline.clearance import clear_path

    cleared, note = clear_path(robot, path, q_start, law.grid, distance, tolerance, orientation_tolerance,
                               max_iterations)
    if cleared is None:
        fixed.message += f"\n{note}"
        return fixed
    timed, law2, z2 = time_path(robot, cleared, q_start, segments, tolerance, orientation_tolerance, margin,
                                max_refinements, max_iterations, torque, solver, verbose,
                                label="timing of the cleared path", distance=distance)
    result = timed if law2 is None else improve(robot, cleared, q_start, timed, law2, z2, **stage)
    if not result.ok:
        fixed.message += f"\n{note}; its result was not accepted: " + result.message.splitlines()[-1]
        return fixed
    result.message = f"{note}; the IK chain's joint path did not keep them\n" + result.message
    return result


COLLISION_CONDITIONS = ("self_collision", "scene_collision")


def failed_by_distances_only(result: OfflineResult) -> bool:
    """The timing was found and its commands are within the tolerances and pass every validator
    condition apart from the collision ones: only the joint path's distances failed (which the
    null-space stage may mend; no timing can)."""
    if result.report is None or not result.success:
        return False
    tol, rot_tol = result.tolerance
    within = result.max_position_deviation <= tol and result.max_orientation_deviation <= rot_tol
    return bool(within and all(c.passed for c in result.report.conditions
                               if c.kind != "recommended" and c.name not in COLLISION_CONDITIONS))


def time_path(robot: "Robot", path: JointPath, q_start: np.ndarray, segments: int, tolerance: float,
              orientation_tolerance: float, margin: float, max_refinements: int, max_iterations: int, torque: bool,
              solver: str, verbose: bool, grid: np.ndarray | None = None,
              z0: tuple[float, np.ndarray] | None = None, label: str = "timing",
              distance: DistanceModel | None = None) -> tuple[OfflineResult, "_TimingLaw | None", np.ndarray | None]:
    """Steps 2–6 of the module docs on the joint path ``path``: the fastest timing, its 1 kHz
    commands, checks and verdicts (``distance``: the pairs kept apart and the scene the
    validator is given, None: neither). ``grid``: the timing grid (default :func:`timing_grid`);
    ``z0 = (T0, z)``: a starting point of the NLP scaled by the nominal duration T0 (default:
    the grid law). Returns (result, the timing law and
    the NLP solution it was sampled from; both None when no timing can follow the path)."""
    elbow_below = bool(q_start[3] < robot.q_elbow_flip)
    scene = None if distance is None else distance.scene
    grid = timing_grid(robot, path, segments) if grid is None else grid
    law = _TimingLaw(robot, path, grid, torque)
    law.solver = solver
    stuck = np.flatnonzero(law.cap[1:-1] <= 0) + 1
    if len(stuck):
        n = int(stuck[0])
        return _failed(robot, q_start, tolerance, orientation_tolerance,
                       f"no timing can follow this path: at path sample {int(path.sample_of(grid[n:n + 1])[0])} "
                       f"(s = {grid[n]:.4f}) the {law.cap_name[n]} bound is zero in the direction of motion"), None, None
    bounds = law.initial_bounds(1.0 - margin)
    z = law.initial_guess() if z0 is None else law.rescaled(*z0)
    build, solve_time, iterations, solves = 0.0, 0.0, 0, 0
    best = None  # (solution, samples, commands, excess, report) of the last successful solve
    while True:
        for variant in range(len(SOLVER_VARIANTS[solver])):  # on failure, the next variant from the same start
            nlp = timing_problem(law.N, max_iterations, solver, variant)
            build += nlp.build_time if nlp.first_use else 0.0
            sol = nlp.solve(z, *law.parameters(), *law.variable_bounds(bounds), *law.row_bounds(bounds),
                            verbose=verbose)
            solve_time += sol["time"]
            iterations += sol["iterations"]
            solves += 1
            if verbose and nlp.progress is None:
                sys.stderr.write(f"qpik optimize (time-optimal {label}): {solver} solve {solves}: {sol['status']}, "
                                 f"{sol['iterations']} iterations, duration {law.node_times(sol['x'], 1.0)[-1]:.3f} s, "
                                 f"{sol['time']:.2f} s\n")
            if sol["success"]:
                break
        if not sol["success"] and best is not None:  # a refinement failed: keep the last solved law
            break
        if not sol["success"] and law.torque:  # the recommended torque rows may be what fails: drop them
            law.torque = False
            law.notes.append(f"no timing found with the recommended torque and torque-rate limits as constraints "
                             f"({sol['status']}); solved without them, the validator reports them")
            continue
        z = sol["x"]
        s = law.sample(z)
        q = _commands(path, s)
        excess, report = _verify(robot, q_start, q, elbow_below, scene)
        if sol["success"]:
            best = (sol, s, q, excess, report)
        if (not sol["success"] or not excess or solves > max_refinements
                or _slow_down_factor(excess) <= 1 + SLOW_DOWN_INSTEAD or not law.tighten(bounds, excess, s)):
            break
    if best is not None:
        sol, s, q, excess, report = best
        z = sol["x"]
    slowed = 1.0
    for _ in range(SLOW_DOWN_ROUNDS):
        if not sol["success"] or not excess or any(e.condition in _UNFIXABLE for e in excess):
            break
        slowed *= _slow_down_factor(excess)
        s = law.sample(z, slowed)
        q = _commands(path, s)
        excess, report = _verify(robot, q_start, q, elbow_below, scene)
    return _result(robot, path, law, sol, z, s, q, q_start, excess, report, tolerance, orientation_tolerance,
                   build, solve_time, iterations, solves, slowed, distance), law, z


# ---------------------------------------------------------------------------- joint path checks
def _intervals_outside(path: JointPath, tol: float, rot_tol: float) -> np.ndarray:
    """Indices of the IK-sample intervals halfway along which (where the spline's
    interpolation error peaks) fk(q(s)) is more than ``tol`` (m) or ``rot_tol`` (rad) off the curve."""
    s = (path.s_samples[1:] + path.s_samples[:-1]) / 2
    dev_p, dev_r = path.path_deviation(s, path(s)[0])
    return np.flatnonzero((dev_p > tol) | (dev_r > rot_tol))


def _path_problem(robot: "Robot", path: JointPath, q_start: np.ndarray, per_piece: int = 20) -> str | None:
    """Why the joint path from ``q_start`` itself breaks a limit no timing can fix (position
    range, elbow side), or None."""
    s = np.linspace(0.0, 1.0, per_piece * (len(path.s_samples) - 1) + 1)
    q = path(s)[0]
    lowest, highest = position_range(robot, q_start)
    elbow_below = bool(q_start[3] < robot.q_elbow_flip)
    for name, bad in (("above", q > highest), ("below", q < lowest)):
        if bad.any():
            k, j = np.argwhere(bad)[0]
            return (f"no timing can follow this path: at path sample {path.sample_of(s[k:k + 1])[0]} (s = {s[k]:.4f}) "
                    f"the joint path puts joint {j + 1} at {q[k, j]:.4f} rad, {name} its safe position limit")
    side = q[:, 3] - robot.q_elbow_flip if elbow_below else robot.q_elbow_flip - q[:, 3]
    if np.any(side >= 0):
        k = int(np.argmax(side >= 0))
        return (f"no timing can follow this path: at path sample {path.sample_of(s[k:k + 1])[0]} (s = {s[k]:.4f}) "
                f"joint 4 crosses q_elbow_flip = {robot.q_elbow_flip:.4f} rad (the elbow branch would flip)")
    return None


# ---------------------------------------------------------------------------- the timing grid
def timing_grid(robot: "Robot", path: JointPath, n_segments: int, dense: int = 4000,
                uniform_share: float = 0.25) -> np.ndarray:
    """Grid ``0 = s_0 < … < s_N = 1`` equidistant in the estimated time ``∫ ds / ṡ_lim(s)``,
    blended with ``uniform_share`` of a uniform grid in s. ``ṡ_lim`` (1/s) is the smallest of
    the joint velocity bounds over |q′|, √(acceleration / |q″|), ∛(jerk / |q‴|) (safe limits,
    per joint) and the rest-to-rest ramps √(2 s A_s), √(2 (1 − s) A_s) with
    ``A_s = min(acceleration / |q′|)``; evaluated at the midpoints of ``dense`` intervals."""
    caps = joint_limit_table(robot)
    edges = np.linspace(0.0, 1.0, dense + 1)
    s = (edges[1:] + edges[:-1]) / 2
    q, d1, d2, d3 = path(s)
    lower, upper = robot.velocity_bounds(q, safe=True)
    upper, lower = np.minimum(upper, caps["velocity"]), np.maximum(lower, -caps["velocity"])
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # a zero or denormal |q′|: no bound
        velocity = np.where(d1 > 0, upper / d1, np.where(d1 < 0, lower / d1, np.inf)).min(axis=1)
        acceleration = np.sqrt(caps["acceleration"] / np.abs(d2)).min(axis=1)
        jerk = np.cbrt(caps["jerk"] / np.abs(d3)).min(axis=1)
        ramp = np.sqrt(2 * np.minimum(s, 1 - s) * (caps["acceleration"] / np.abs(d1)).min(axis=1))
    limit = np.maximum(np.minimum.reduce([velocity, acceleration, jerk, ramp]), 1e-9)
    density = 1.0 / limit
    density = (1 - uniform_share) * density / np.sum(density / dense) + uniform_share
    cumulative = np.concatenate([[0.0], np.cumsum(density)])
    grid = np.interp(np.linspace(0.0, cumulative[-1], n_segments + 1), cumulative, edges)
    grid[0], grid[-1] = 0.0, 1.0
    return grid


# ---------------------------------------------------------------------------- the timing law
class _TimingLaw:
    """The numbers of one path on one grid: NLP parameters, bounds, initial guess, sampling."""

    def __init__(self, robot: "Robot", path: JointPath, grid: np.ndarray, torque: bool):
        self.robot, self.path, self.grid, self.torque = robot, path, grid, torque
        self.notes: list[str] = []
        self.N = len(grid) - 1
        self.right = path_derivatives(robot, path, grid, "right")  # q‴ of the piece after each node
        self.left = third_derivatives(robot, path, self.right, "left")  # … and before it
        self.middle = path_derivatives(robot, path, (grid[1:] + grid[:-1]) / 2)
        caps = joint_limit_table(robot)
        self.acc, self.jerk, self.vel = caps["acceleration"], caps["jerk"], caps["velocity"]
        self.cart = robot.safe_cartesian_limits
        self.sl = robot.safe_joint_limits
        self.cap, self.cap_name = self._velocity_caps(self.right)
        # the grid as a law s(τ) over τ = n/N (equal times): its derivatives seed the NLP
        self.v0 = np.gradient(grid, 1.0 / self.N)
        self.v0[[0, -1]] = 0.0
        self.a0 = np.gradient(self.v0, 1.0 / self.N)
        self.a0[[0, -1]] = 0.0
        self.j0 = np.diff(self.a0) * self.N
        self.T0 = self._nominal_duration()
        self.inactive_node = self._inactive_acceleration_rows(self.right, self.cap)
        self.inactive_mid = self._inactive_acceleration_rows(self.middle, np.maximum(self.cap[:-1], self.cap[1:]))
        self.inactive_end = np.stack([self._inactive_jerk_rows(self.right, self.cap)[:-1],
                                      self._inactive_jerk_rows(self.left, self.cap)[1:]], axis=1)

    # -- limits
    def _velocity_caps(self, d: PathDerivatives) -> tuple[np.ndarray, list[str]]:
        """Largest ṡ (1/s) at each node and the limit that sets it: joint velocity bounds at
        q(s_n) (position-dependent on the FR3), elbow (joint 3) and Cartesian velocity."""
        lower, upper = self.robot.velocity_bounds(d.q, safe=True)
        upper, lower = np.minimum(upper, self.vel), np.maximum(lower, -self.vel)
        with np.errstate(divide="ignore", invalid="ignore"):
            joint = np.where(d.dq > 0, upper / d.dq, np.where(d.dq < 0, lower / d.dq, np.inf))
            trans = self.cart.translation_velocity_max / np.linalg.norm(d.p1, axis=1)
            rot = self.cart.rotation_velocity_max / np.linalg.norm(d.w1, axis=1)
        table = np.column_stack([joint, trans, rot])
        names = [f"joint velocity joint {i}" for i in range(1, 8)] + ["Cartesian translation velocity",
                                                                       "Cartesian rotation velocity"]
        return table.min(axis=1), [names[i] for i in table.argmin(axis=1)]

    def _node_coefficients(self, d: PathDerivatives, scale: float) -> np.ndarray:
        """(N+1)×40 acceleration-row coefficients y′/limit, y″/limit, times ``scale``."""
        tau_max = self.sl.torque_max if self.torque else np.full(7, np.inf)
        return scale * np.hstack([d.dq / self.acc, d.ddq / self.acc, d.p1 / self.cart.translation_acceleration_max,
                                  d.p2 / self.cart.translation_acceleration_max,
                                  d.w1 / self.cart.rotation_acceleration_max,
                                  d.w2 / self.cart.rotation_acceleration_max, d.m / tau_max, d.c / tau_max])

    def _end_coefficients(self, d: PathDerivatives, scale: float) -> np.ndarray:
        """rows×60 jerk-row coefficients y′, y″, y‴ over the limit, times ``scale``."""
        rate = self.sl.torque_rate_max if self.torque else np.full(7, np.inf)
        jt, jr = self.cart.translation_jerk_max, self.cart.rotation_jerk_max
        return scale * np.hstack([d.dq / self.jerk, d.ddq / self.jerk, d.dddq / self.jerk, d.p1 / jt, d.p2 / jt,
                                  d.p3 / jt, d.w1 / jr, d.w2 / jr, d.w3 / jr, d.m / rate, (d.m1 + 2 * d.c) / rate,
                                  d.c1 / rate])

    def parameters(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(Δs·N, node, mid, start, end) for :meth:`qpik.offline.timing.TimingProblem.solve`, scaled by T0."""
        T0 = self.T0
        node = self._node_coefficients(self.right, 1 / T0**2)
        mid = self._node_coefficients(self.middle, 1 / T0**2)
        start = self._end_coefficients(self.right, 1 / T0**3)[:-1]
        end = self._end_coefficients(self.left, 1 / T0**3)[1:]
        return np.diff(self.grid) * self.N, node, mid, start, end

    def _acceleration_bound(self, d: PathDerivatives, cap: np.ndarray) -> np.ndarray:
        """Upper bound on |s̈| (1/s²) the joint acceleration rows allow at ṡ ≤ cap:
        min over joints of (A + |q″| cap²) / |q′|."""
        with np.errstate(divide="ignore", over="ignore"):
            return np.min((self.acc + np.abs(d.ddq) * (cap**2)[:, None]) / np.abs(d.dq), axis=1)

    def _inactive_acceleration_rows(self, d: PathDerivatives, cap: np.ndarray, share: float = 0.5) -> np.ndarray:
        """Cartesian and torque acceleration-type rows that cannot reach ``share`` of their
        limit at any ṡ ≤ cap, |s̈| ≤ the joint rows' bound: left out of the NLP (the 1 kHz
        check still judges them). Joint rows are always kept. Boolean (n, 16)."""
        sdd = self._acceleration_bound(d, cap)
        c = self._node_coefficients(d, 1.0)
        sd2 = (cap**2)[:, None]
        bound = np.zeros((len(cap), NODE_ROWS))
        for row, (first, second) in ((7, (14, 17)), (8, (20, 23))):
            bound[:, row] = (np.linalg.norm(c[:, first:first + 3], axis=1) * sdd
                             + np.linalg.norm(c[:, second:second + 3], axis=1) * cap**2)
        bound[:, 9:] = np.abs(c[:, 26:33]) * sdd[:, None] + np.abs(c[:, 33:40]) * sd2
        inactive = bound < share
        inactive[:, :7] = False
        return inactive

    def _inactive_jerk_rows(self, d: PathDerivatives, cap: np.ndarray, share: float = 0.5) -> np.ndarray:
        """The same for the jerk-type rows, with |s⃛| bounded by the joint jerk rows:
        min over joints of (J + 3|q″| cap |s̈| + |q‴| cap³) / |q′|. Boolean (n, 16)."""
        sdd = self._acceleration_bound(d, cap)
        with np.errstate(divide="ignore"):
            sddd = np.min((self.jerk + 3 * np.abs(d.ddq) * (cap * sdd)[:, None] + np.abs(d.dddq) * (cap**3)[:, None])
                          / np.abs(d.dq), axis=1)
        c = self._end_coefficients(d, 1.0)
        terms = np.column_stack([sddd, 3 * cap * sdd, cap**3])
        bound = np.zeros((len(cap), END_ROWS))
        for row, first in ((7, 21), (8, 30)):
            bound[:, row] = sum(np.linalg.norm(c[:, first + 3 * k:first + 3 * k + 3], axis=1) * terms[:, k] for k in range(3))
        bound[:, 9:] = sum(np.abs(c[:, 39 + 7 * k:46 + 7 * k]) * terms[:, k:k + 1] for k in range(3))
        inactive = bound < share
        inactive[:, :7] = False
        return inactive

    def _nominal_duration(self) -> float:
        """Duration (s) at which the grid law (equal times between nodes) meets the joint
        velocity, acceleration and jerk rows at every node (ratios at T = 1 s scaled by T, T², T³)."""
        r = self.right
        v, a, j = self.v0, self.a0, np.append(self.j0, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            r_vel = np.max(v / self.cap)
        acc = np.abs(r.dq * a[:, None] + r.ddq * (v**2)[:, None]) / self.acc
        jerk = np.abs(r.dq * j[:, None] + 3 * r.ddq * (v * a)[:, None] + r.dddq * (v**3)[:, None]) / self.jerk
        return float(max(r_vel, math.sqrt(acc.max()), jerk.max() ** (1 / 3), 1e-3))

    def initial_bounds(self, fraction: float) -> _Bounds:
        N = self.N
        return _Bounds(np.full(N + 1, fraction), np.full((N + 1, NODE_ROWS), fraction),
                       np.full((N, NODE_ROWS), fraction), np.full((N, 2, END_ROWS), fraction))

    def rescaled(self, T0: float, z: np.ndarray) -> np.ndarray:
        """An NLP point ``z`` scaled by another nominal duration ``T0`` in this law's scaling
        (v ∝ T0, a ∝ T0², j ∝ T0³, H ∝ 1/T0)."""
        c = self.T0 / T0
        out = np.array(z, dtype=float)
        out[0::4] *= c
        out[1::4] *= c**2
        out[2::4] *= c**3
        out[3::4] /= c
        return out

    def initial_guess(self) -> np.ndarray:
        """The grid law itself at duration T0 (scaled: H = 1, v = dτ-derivatives)."""
        N = self.N
        z = np.zeros(4 * N + 2)
        z[0::4], z[1::4] = self.v0, self.a0
        z[2::4] = self.j0
        z[3::4] = 1.0
        return z

    def variable_bounds(self, b: _Bounds) -> tuple[np.ndarray, np.ndarray]:
        N = self.N
        lo, hi = np.full(4 * N + 2, -np.inf), np.full(4 * N + 2, np.inf)
        lo[0::4] = 0.0
        hi[0::4] = b.velocity * self.cap * self.T0
        lo[3::4], hi[3::4] = MIN_SEGMENT, 1e3
        lo[[0, 4 * N]] = -np.inf  # rest at both ends: equality rows of the NLP
        return lo, hi

    def row_bounds(self, b: _Bounds) -> tuple[np.ndarray, np.ndarray]:
        N = self.N
        node_hi, mid_hi, end_hi = b.node.copy(), b.mid.copy(), b.end.copy()
        for x in (node_hi, mid_hi, end_hi):
            x[..., list(NORM_ROWS)] **= 2
        node_lo, mid_lo, end_lo = -node_hi, -mid_hi, -end_hi
        for x in (node_lo, mid_lo, end_lo):
            x[..., list(NORM_ROWS)] = -np.inf
        for lo, hi, inactive in ((node_lo, node_hi, self.inactive_node), (mid_lo, mid_hi, self.inactive_mid),
                                 (end_lo, end_hi, self.inactive_end)):
            # finite: a FATROP instance keeps which rows have finite bounds from its first solve
            # (measured: a path solved after another with other infinite rows failed)
            lo[inactive], hi[inactive] = -INACTIVE_BOUND, INACTIVE_BOUND
        segment_hi = np.hstack([np.zeros((N, DYN_ROWS)), node_hi[:-1], mid_hi, end_hi.reshape(N, 2 * END_ROWS)])
        segment_lo = np.hstack([np.zeros((N, DYN_ROWS)), node_lo[:-1], mid_lo, end_lo.reshape(N, 2 * END_ROWS)])
        rest = np.zeros(REST_ROWS)
        return (np.concatenate([rest, segment_lo.ravel(), node_lo[-1], rest]),
                np.concatenate([rest, segment_hi.ravel(), node_hi[-1], rest]))

    # -- the solution as a law s(t)
    def unpack(self, z: np.ndarray, slowed: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Physical (ṡ, s̈ at the nodes; s⃛ and h of the segments), slowed uniformly by ``slowed``."""
        T0, N = self.T0 * slowed, self.N
        return z[0::4] / T0, z[1::4] / T0**2, z[2::4] / T0**3, z[3::4] * T0 / N

    def sample(self, z: np.ndarray, slowed: float = 1.0) -> np.ndarray:
        """s at every 1 kHz tick k = 1…K of the law, slowed by ``slowed`` and then by the
        least factor that makes the duration whole ticks; s(K dt) = 1."""
        v, a, j, h = self.unpack(z, slowed)
        knots = np.concatenate([[0.0], np.cumsum(h)])
        ticks = math.ceil(knots[-1] / DT - 1e-9)
        t = np.arange(1, ticks + 1) * DT * (knots[-1] / (ticks * DT))
        n = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, self.N - 1)
        x = t - knots[n]
        s = self.grid[n] + x * (v[n] + x * (a[n] / 2 + x * j[n] / 6))
        s = np.maximum.accumulate(np.clip(s, 0.0, 1.0))
        s[-1] = 1.0
        return s

    def node_times(self, z: np.ndarray, slowed: float) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum(self.unpack(z, slowed)[3])])

    # -- refinement
    def tighten(self, b: _Bounds, excess: list[Excess], s: np.ndarray) -> bool:
        """Shrink the bound of each exceeded limit at the nodes around the worst tick of each
        segment (by that tick's excess ratio, 0.5 % more; once per row and node, however
        many ticks exceeded it). False when nothing can be tightened (position, elbow side)."""
        worst: dict[tuple[str, int, int], float] = {}
        for e in excess:
            row = _row_of(e)
            if row is None:
                continue
            n = int(np.clip(np.searchsorted(self.grid, s[min(e.tick, len(s) - 1)]) - 1, 0, self.N - 1))
            key = (*row, n)
            worst[key] = max(worst.get(key, 1.0), e.ratio)
        factors: dict[tuple[str, int, int], float] = {}
        for (kind, index, n), ratio in worst.items():
            near = range(max(n - 1, 0), min(n + 3, self.N + 1)) if kind != "end" else range(max(n - 1, 0), min(n + 2, self.N))
            for m in near:
                factors[(kind, index, m)] = min(factors.get((kind, index, m), 1.0), 0.995 / ratio)
        for (kind, index, m), factor in factors.items():
            if kind == "velocity":
                b.velocity[m] *= factor
            elif kind == "node":  # a row left out as unreachable is put back where it was exceeded
                b.node[m, index] *= factor
                self.inactive_node[m, index] = False
                if m < self.N:
                    b.mid[m, index] *= factor
                    self.inactive_mid[m, index] = False
            else:
                b.end[m, :, index] *= factor
                self.inactive_end[m, :, index] = False
        return bool(factors)


_UNFIXABLE = ("joint position", "elbow side (joint 4 crosses q_elbow_flip)")


def _row_of(e: Excess) -> tuple[str, int] | None:
    """Which NLP row bounds the condition of ``e``: ("velocity" | "node" | "end", index)."""
    c = e.condition
    if c == "joint velocity" or c.endswith("velocity"):
        return "velocity", 0
    if c == "joint acceleration":
        return "node", e.joint - 1
    if c == "joint jerk":
        return "end", e.joint - 1
    if c.startswith("Cartesian"):
        index = NORM_ROWS[0] if "translation" in c else NORM_ROWS[1]
        return ("node", index) if "acceleration" in c else ("end", index)
    if c == "torque":
        return "node", 9 + e.joint - 1
    if c == "torque rate":
        return "end", 9 + e.joint - 1
    return None


def _slow_down_factor(excess: list[Excess]) -> float:
    """Uniform slow-down c ≥ 1 that brings each excess within its limit: velocity scales
    with 1/c, acceleration 1/c², jerk and torque rate 1/c³ (torque: 1/c² bounds its
    acceleration part), plus 0.1 %."""
    worst = 1.0
    for e in excess:
        ratio = e.ratio
        if not math.isfinite(ratio):
            continue  # a zero bound: no slow-down meets it (the validator reports it)
        c = e.condition
        order = 3 if ("jerk" in c or c == "torque rate") else 2 if ("acceleration" in c or c == "torque") else 1
        worst = max(worst, ratio ** (1 / order))
    return worst * 1.001


# ---------------------------------------------------------------------------- 1 kHz commands and checks
def _commands(path: JointPath, s: np.ndarray) -> np.ndarray:
    """q(s_k) at every tick, then two copies of the last command (three identical: at rest)."""
    q = path(s)[0]
    return np.vstack([q, q[-1:], q[-1:]])


def _verify(robot: "Robot", q_start: np.ndarray, q: np.ndarray, elbow_below: bool,
            scene: "Scene | None" = None) -> tuple[list[Excess], Any]:
    """Excesses of the safe limits at 1 kHz (joint, Cartesian, elbow; torque and torque rate
    from the validator's recomputed signals) and the validator's report (with ``scene``)."""
    from qpik.check import check_trajectory

    excess = check_safe(robot, q_start, q, DT, elbow_below)
    report = check_trajectory(robot, q, q_start, scene=scene)
    sl = robot.safe_joint_limits
    for name, signal, limit in (("torque", report.tau, sl.torque_max), ("torque rate", report.tau_rate, sl.torque_rate_max)):
        for k, j in np.argwhere(np.abs(signal) > limit):
            excess.append(Excess(int(k), name, int(j) + 1, float(abs(signal[k, j])), float(limit[j])))
    return excess, report


# ---------------------------------------------------------------------------- results
def _active_limits(law: _TimingLaw, sol: dict[str, Any], z: np.ndarray, slowed: float, count: int = 5) -> list[str]:
    """The constraints with the largest multipliers, named with their time and path sample."""
    N = law.N
    times = law.node_times(z, slowed)
    lam = np.abs(sol["lam_g"][REST_ROWS:-REST_ROWS])
    rows = []
    body = lam[:N * SEGMENT_ROWS].reshape(N, SEGMENT_ROWS)
    node = np.vstack([body[:, DYN_ROWS:DYN_ROWS + NODE_ROWS], lam[N * SEGMENT_ROWS:][None]])
    node[:-1] = np.maximum(node[:-1], body[:, DYN_ROWS + NODE_ROWS:DYN_ROWS + 2 * NODE_ROWS])  # segment middles
    ends = body[:, DYN_ROWS + 2 * NODE_ROWS:].reshape(N, 2, END_ROWS)
    for n, i in np.argwhere(node > 1e-8):
        rows.append((node[n, i], NODE_NAMES[i], n))
    for n, side, i in np.argwhere(ends > 1e-8):
        rows.append((ends[n, side, i], END_NAMES[i], n + side))
    lam_v = np.abs(sol["lam_x"][0::4])
    for n in np.flatnonzero(lam_v[1:-1] > 1e-8) + 1:
        rows.append((lam_v[n], law.cap_name[n], n))
    rows.sort(key=lambda r: -r[0])
    out, seen = [], set()
    for value, name, n in rows:
        if name in seen:
            continue
        seen.add(name)
        sample = int(law.path.sample_of(law.grid[n:n + 1])[0])
        out.append(f"{name} (multiplier {value:.3g}) at t = {times[n]:.3f} s, s = {law.grid[n]:.4f}, path sample {sample}")
        if len(out) == count:
            break
    return out


def _result(robot: "Robot", path: JointPath, law: _TimingLaw, sol: dict[str, Any], z: np.ndarray, s: np.ndarray,
            q: np.ndarray, q_start: np.ndarray, excess: list[Excess], report: Any, tol: float, rot_tol: float,
            build: float, solve_time: float, iterations: int, solves: int, slowed: float,
            distance: DistanceModel | None = None) -> OfflineResult:
    """The :class:`OfflineResult` of the final law: deviations at every command, distances of
    the ``distance`` pairs at every command against their margins, verdicts, messages."""
    dq, ddq, _ = differences(q_start, q, DT)
    s_all = np.concatenate([s, [1.0, 1.0]])
    dev_p, dev_r = path.path_deviation(s_all, q)
    within = bool(dev_p.max() <= tol and dev_r.max() <= rot_tol)
    active = _active_limits(law, sol, z, slowed)
    side = np.sign(q_start[3] - robot.q_elbow_flip) * (q[:, 3] - robot.q_elbow_flip)  # > 0: the start side
    messages = [f"timing NLP: {law.N} segments, {len(path.s_samples)} joint-path samples, {solves} solve(s); "
                f"rounded up to whole ticks" + (f"; slowed uniformly by {slowed:.4f} to clear the 1 kHz check"
                                                if slowed > 1 else ""),
                (f"elbow: joint 4 stays on the start side of q_elbow_flip (closest {side.min():.3f} rad)" if side.min() > 0
                 else "elbow: joint 4 crosses q_elbow_flip") + "; joint 3's elbow rate limits are among the joint limits"]
    messages += law.notes
    if not sol["success"]:
        messages.append(f"no timing found that meets every limit ({law.solver}: {sol['status']} after {sol['iterations']} "
                        f"iterations); most binding: " + "; ".join(active[:3]))
    if excess:
        worst = max(excess, key=lambda e: e.ratio)
        sample = int(path.sample_of(s_all[min(worst.tick, len(s_all) - 1):][:1])[0])
        messages.append(f"safe limit exceeded at 1 kHz: {worst} (path sample {sample})")
    if not within:
        k = int(np.argmax(dev_p / tol + dev_r / rot_tol))
        messages.append(f"path deviation {dev_p[k] * 1e3:.4f} mm / {np.degrees(dev_r[k]):.4f} deg exceeds the tolerance "
                        f"at command {k} (path sample {int(path.sample_of(s_all[k:k + 1])[0])}): the joint path "
                        f"spline needs more samples")
    short = distance.shortfalls(q) if distance is not None else []
    if short:
        k, i, dist = short[0]
        more = f"; {len(short) - 1} more pair(s) below their margins" if len(short) > 1 else ""
        messages.append("distance margin not kept by the joint path (no timing changes its geometry): "
                        + distance.shortfall_text(k, i, dist, int(path.sample_of(s_all[k:k + 1])[0])) + more)
    if not report.ok:
        from qpik.collision import contact_message

        contact = contact_message(report, lambda k: int(path.sample_of(s_all[k:k + 1])[0]))
        messages += [contact] if contact else []
        messages.append(f"validator found violations: {report}")
    ok = bool(sol["success"] and report.ok and within and not short)
    return OfflineResult(mode=MODE, t=DT * np.arange(1, len(q) + 1), q=q, dq=dq, ddq=ddq, q_start=q_start,
                         duration=len(q) * DT, position_deviation=dev_p, orientation_deviation=dev_r,
                         tolerance=(tol, rot_tol), solver=law.solver, status=sol["status"], success=sol["success"],
                         iterations=iterations, build_time=build, solve_time=solve_time, report=report, ok=ok,
                         message="\n".join(messages), active_limits=active, excess=excess, solves=solves,
                         path_parameter=s_all, pose_parameter=path.s_poses)


def _check_moves(poses: np.ndarray, tolerance: float, orientation_tolerance: float) -> None:
    """PathUnreachable when every pose lies within the tolerance (m, rad) of the first: such
    a path has no length to time (before, a 1 nm path ran the timing NLP for > 20 min)."""
    position, angle = pose_spread(poses)
    if position <= tolerance and angle <= orientation_tolerance:
        raise PathUnreachable(f"the path has zero length: every pose is within the tolerance ({tolerance * 1e3:g} mm, "
                              f"{math.degrees(orientation_tolerance):g}°) of the first ({position * 1e3:.3g} mm, "
                              f"{math.degrees(angle):.3g}° at most), so there is nothing to time; hold q_start, "
                              "or use fixed mode with times")


def _failed(robot: "Robot", q_start: np.ndarray, tol: float, rot_tol: float, message: str) -> OfflineResult:
    """``ok=False`` with no commands: the joint path already breaks a limit no timing can fix."""
    empty = np.zeros((0, 7))
    return OfflineResult(mode=MODE, t=np.zeros(0), q=empty, dq=empty, ddq=empty, q_start=q_start, duration=0.0,
                         position_deviation=np.zeros(0), orientation_deviation=np.zeros(0), tolerance=(tol, rot_tol),
                         solver="", status="not solved", success=False, iterations=0, build_time=0.0,
                         solve_time=0.0, report=None, ok=False, message=message)
